"""What perfect perception of a window allows: a learner on the world's exact positions.

    python benchmarks/state_oracle.py [--benchmark ttc-synth@2] [--render-size 112]
        [--num-frames 6] [--people 4] [--epochs 20] [--train-step 1] [--held-out]

The learned models read pixels; the tracking baselines extrapolate a straight line. Neither
says how well a window's six frames *can* tell whether, and when, someone will come within
1 m. This script trains the same hazard head the zoo's time-to-event entries use, with the
same censored likelihood on the same windows (event, event-free and censored ones of the
benchmark's training split), on what a perfect perception of those frames would give instead
of pixels: for the ``--people`` nearest people seen in the window's last frame where they
were seen, each frame's exact position relative to the camera (x right, z ahead, metres, from
the world's ground truth) and distance (the horizontal range to their visible surface that
the 1 m rule reads, as a LIDAR measures it), whether they are seen (in the image and not
wholly occluded) and the share of them visible; the platform's speed each frame (what the
scene's motion tells a camera); and cv-oracle's forecast of the window (``--no-cv`` leaves it
out), so the learner starts from constant velocity on the same exact distances. People not
seen in any of the window's frames (behind the camera, behind a door, a pillar or someone
else) are not in the per-person input: no camera sees them either.

It prints, on the test split, the MAE on event windows by horizon bucket (the conditional
median, as the hazard entries report), event AUROC and average precision over event vs
event-free windows, and recall and false alarms per minute at the threshold that catches 95 %
of the validation split's near collisions. It is a reference, not a bound: a model can also
read the scene (doors, junctions, obstacles, gaze) and the learner here is a small MLP.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch
from torch import nn

from ttczoo.baselines import forecasts, score
from ttczoo.data.datamodule import ClipDataModule
from ttczoo.event_metrics import EventDetection
from ttczoo.metrics import whole_second_edges
from ttczoo.models.parts import HEADS
from ttczoo.world import Benchmark

FEATURES_PER_PERSON = 5  # x, z, distance, seen, visible share


def window_features(
    truth: dict, end_frames: np.ndarray, num_frames: int, people: int, frame_stride: int = 1
):
    """``(W, num_frames * (people * 5 + 1))`` float32 features of windows ending at
    ``end_frames`` of one recording (see the module docstring)."""
    positions = truth["positions"].astype(np.float64)  # (F, P, 3)
    seen = truth["in_view"] & (truth["visibility"] > 0) & np.isfinite(positions).all(-1)
    visible = np.where(seen, truth["visibility"], 0.0)
    surface = truth["distances"].astype(np.float64)  # what the 1 m rule reads
    ego = truth["ego_speed_mps"].astype(np.float64)
    n_people = positions.shape[1]
    out = np.zeros((len(end_frames), num_frames, people * FEATURES_PER_PERSON + 1), np.float32)
    for row, end in enumerate(end_frames):
        frames = np.arange(end - (num_frames - 1) * frame_stride, end + 1, frame_stride)
        out[row, :, -1] = ego[frames]
        if n_people == 0:
            continue
        s = seen[frames]  # (T, P)
        # Distance where last seen in the window; people never seen in it are left out.
        last = np.where(s.any(0), (s * np.arange(1, num_frames + 1)[:, None]).argmax(0), -1)
        xz = positions[frames][:, :, [0, 2]]
        dist = np.full(n_people, np.inf)
        for p in np.flatnonzero(last >= 0):
            dist[p] = np.hypot(*xz[last[p], p])
        order = [p for p in np.argsort(dist) if np.isfinite(dist[p])][:people]
        for slot, p in enumerate(order):
            cols = slice(slot * FEATURES_PER_PERSON, (slot + 1) * FEATURES_PER_PERSON)
            values = np.stack(
                [
                    xz[:, p, 0],
                    xz[:, p, 1],
                    surface[frames, p],
                    s[:, p].astype(np.float64),
                    visible[frames, p],
                ],
                1,
            )
            values[~s[:, p], :3] = 0.0
            out[row, :, cols] = values
    return out.reshape(len(end_frames), -1)


def split_features(
    data: ClipDataModule, split: str, people: int, step: int = 1, *, with_cv: bool = True
):
    """Features, TTCs, observed seconds, recordings and end frames of a split's windows."""
    windows = data.windows(split, with_targets_only=False)
    recordings = data.source.recordings()
    keep = np.flatnonzero((windows.end_frame % step) == 0)  # step 1: every window
    rec, end = windows.recording[keep], windows.end_frame[keep]
    ttc, observed = windows.ttc_s[keep], windows.observed_s[keep]
    x = np.zeros((len(rec), windows.num_frames * (people * FEATURES_PER_PERSON + 1)), np.float32)
    for r in np.unique(rec):
        rows = np.flatnonzero(rec == r)
        truth = recordings[r].ground_truth()
        x[rows] = window_features(
            truth, end[rows], windows.num_frames, people, windows.frame_stride
        )
    if with_cv:  # cv-oracle's forecast of the same window: the learner starts from it
        cv, _ = forecasts(data, "cv-oracle", split, every_window=True)
        cv = cv[keep]
        horizon = data.horizon_s
        x = np.concatenate([x, np.stack([cv / horizon, cv < horizon], 1).astype(np.float32)], 1)
    return x, ttc.astype(np.float32), observed.astype(np.float32), rec, end


class StateNet(nn.Module):
    """An MLP over the state features, then the hazard head."""

    def __init__(self, in_features: int, target_mean: float, width: int = 256) -> None:
        super().__init__()
        self.body = nn.Sequential(
            nn.Linear(in_features, width), nn.ReLU(), nn.Linear(width, width), nn.ReLU()
        )
        self.head = HEADS.build(
            "hazard", width, hidden_features=width, dropout=0.1, target_mean=target_mean
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.body(x))


def predict(net: StateNet, x: torch.Tensor, horizon_s: float, batch: int = 8192):
    """P(event) and the conditional median in absolute seconds, each ``(W,)``."""
    net.eval()
    p_event, seconds = [], []
    with torch.inference_mode():
        for i in range(0, len(x), batch):
            point, _, _, p = net.head.readings(net(x[i : i + batch]))
            p_event.append(p)
            seconds.append(point + net.head.target_mean)
    return torch.cat(p_event), torch.cat(seconds).clamp(0.0, horizon_s)


def detection(p_event, ttc, observed, rec, end, *, horizon_s, fps, threshold=None) -> dict:
    metric = EventDetection(horizon_s=horizon_s, fps=fps, threshold=threshold)
    metric.update(
        p_event.double(),
        torch.from_numpy(ttc).double(),
        torch.from_numpy(observed).double(),
        torch.from_numpy(rec),
        torch.from_numpy(end),
    )
    return metric.compute()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--benchmark", default="ttc-synth@2")
    parser.add_argument(
        "--render-size", type=int, default=None, help="the rendering to read (one in the cache)"
    )
    parser.add_argument("--num-frames", type=int, default=6, help="frames a window")
    parser.add_argument("--people", type=int, default=4)
    parser.add_argument("--epochs", type=int, default=20)
    parser.add_argument("--train-step", type=int, default=1, help="every k-th training window")
    parser.add_argument("--held-out", action="store_true", help="score the held-out style too")
    parser.add_argument(
        "--no-cv", action="store_true", help="leave cv-oracle's forecast out of the input"
    )
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.manual_seed(args.seed)
    start = time.perf_counter()
    data = ClipDataModule(
        Benchmark(args.benchmark, render_size=args.render_size),
        num_frames=args.num_frames,
        event_free_windows=True,
        stereo=False,
    )
    data.prepare_data()
    horizon = data.horizon_s
    with_cv = not args.no_cv
    train = split_features(data, "train", args.people, args.train_step, with_cv=with_cv)
    val = split_features(data, "val", args.people, with_cv=with_cv)
    test = split_features(data, "test", args.people, with_cv=with_cv)
    print(
        f"{data.source.describe()}: {len(train[0]):,} training, {len(val[0]):,} validation and "
        f"{len(test[0]):,} test windows ({time.perf_counter() - start:.0f} s to read)"
    )
    x_train = torch.from_numpy(train[0])
    mean, std = x_train.mean(0), x_train.std(0).clamp_min(1e-3)

    def norm(x: np.ndarray) -> torch.Tensor:
        return (torch.from_numpy(x) - mean) / std

    net = StateNet(x_train.shape[1], target_mean=data.target_mean)
    optimiser = torch.optim.AdamW(net.parameters(), lr=2e-3, weight_decay=1e-4)
    steps = args.epochs * ((len(x_train) + 1023) // 1024)
    schedule = torch.optim.lr_scheduler.OneCycleLR(optimiser, max_lr=2e-3, total_steps=steps)
    xt, target = norm(train[0]), torch.from_numpy(train[1]) - data.target_mean
    observed = torch.from_numpy(train[2])
    x_val = norm(val[0])
    for epoch in range(args.epochs):
        net.train()
        order = torch.randperm(len(xt))
        total = 0.0
        for i in range(0, len(xt), 1024):
            idx = order[i : i + 1024]
            loss = net.head.loss(net(xt[idx]), target[idx], observed[idx])
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            schedule.step()
            total += loss.item() * len(idx)
        p_val, s_val = predict(net, x_val, horizon)
        event = np.isfinite(val[1]) & (val[1] <= horizon)
        val_mae = float(np.abs(s_val.numpy()[event] - val[1][event]).mean())
        print(f"epoch {epoch}: train loss {total / len(xt):.4f}, val MAE {val_mae:.3f} s")
    threshold = detection(p_val, *val[1:], horizon_s=horizon, fps=data.fps)["threshold"]
    sets = [("test", test)]
    if args.held_out:
        held = ClipDataModule(
            Benchmark(args.benchmark, held_out=True, render_size=args.render_size),
            num_frames=args.num_frames,
            event_free_windows=True,
            stereo=False,
        )
        held.prepare_data()
        held_test = split_features(held, "test", args.people, with_cv=with_cv)
        sets.append(("held-out style (test)", held_test))
    edges = whole_second_edges(horizon)
    for name, (x, ttc, obs, rec, end) in sets:
        p_event, seconds = predict(net, norm(x), horizon)
        event = np.isfinite(ttc) & (ttc <= horizon)
        mae = score(seconds.numpy()[event], ttc[event], edges)
        det = detection(
            p_event, ttc, obs, rec, end, horizon_s=horizon, fps=data.fps, threshold=threshold
        )
        buckets = " / ".join(f"{mae[f'mae_{a:g}-{b:g}']:.3f}" for a, b in zip(edges, edges[1:]))
        print(
            f"\n{name}: MAE {mae['mae']:.3f} s on {int(event.sum()):,} event windows "
            f"(buckets {buckets})\n  AUROC {det['auroc']:.3f}, AP {det['average_precision']:.3f}"
            f" over {int(det['positives']):,} event and {int(det['negatives']):,} event-free "
            f"windows; at the validation threshold {threshold:.3f}: recall {det['recall']:.3f},"
            f" {det['false_alarms_per_min']:.1f} false alarms per minute"
        )
    print(f"\n{time.perf_counter() - start:.0f} s in all")


if __name__ == "__main__":
    main()
