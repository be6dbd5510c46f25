"""The plots (ttczoo/plots.py) and the test-plot callback: every plot is a readable PNG, edge cases
(no targets, an empty bucket, NaN predictions) still give one, and ``test`` writes the three into
its run folder."""

from __future__ import annotations

import csv
import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from tests.conftest import QUIET_TRAINER_ARGS, TINY_MODEL_ARGS, write_tiny_recordings
from ttczoo import plots
from ttczoo.callbacks import TestPlots as Plots  # not a pytest class

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
TEST_PLOTS = ("bucket_mae.png", "ttc_over_time.png", "error_hist.png")


def assert_png(path: Path, min_side: int = 200) -> None:
    """``path`` is a PNG matplotlib reads back, at least ``min_side`` pixels each way."""
    from matplotlib.image import imread

    path = Path(path)
    assert path.read_bytes()[:8] == PNG_SIGNATURE
    image = imread(path)
    assert image.ndim == 3 and min(image.shape[:2]) >= min_side, image.shape
    assert image.std() > 0  # not a blank canvas


def fake_results(recordings: int = 5, seed: int = 0) -> dict[str, np.ndarray]:
    """Windows of a few recordings at 10 fps: approaches (TTC 6 s -> 0) amid event-free windows."""
    rng = np.random.default_rng(seed)
    cols: dict[str, list] = {"pred": [], "true": [], "recording": [], "end_frame": []}
    for r in range(recordings):
        frames = np.arange(5, 200)
        true = np.full(len(frames), np.nan)
        for start in (60 + 10 * r, 160)[: 1 + r % 2]:
            near = (frames >= start - 60) & (frames < start)
            true[near] = (start - frames[near]) / 10
        pred = np.clip(np.nan_to_num(true, nan=5.0) + rng.normal(0, 0.5, len(frames)), 0, 6)
        cols["pred"] += list(pred)
        cols["true"] += list(true)
        cols["recording"] += [r] * len(frames)
        cols["end_frame"] += list(frames)
    return {k: np.asarray(v) for k, v in cols.items()}


# --- the plot functions -----------------------------------------------------------------------


def test_bucket_mae_counts_like_horizon_mae():
    from ttczoo.metrics import HorizonMAE

    res = fake_results()
    counts, maes = plots.bucket_mae(res["pred"], res["true"], [0, 1, 2, 3, 4, 5, 6])
    metric = HorizonMAE()
    metric.update(torch.as_tensor(res["pred"]), torch.as_tensor(res["true"]))
    expected = metric.compute()
    for b, label in enumerate(["0-1", "1-2", "2-3", "3-4", "4-5", "5-6"]):
        assert counts[b] == expected[f"count_{label}"]
        assert maes[b] == pytest.approx(expected[f"mae_{label}"])


def test_the_test_plots_are_pngs(tmp_path):
    res = fake_results()
    paths = plots.write_test_plots(
        tmp_path,
        res["pred"],
        res["true"],
        res["recording"],
        res["end_frame"],
        baseline_s=2.9,
        names=[f"rec_{r}" for r in range(5)],
    )
    assert [p.name for p in paths] == list(TEST_PLOTS)
    for path in paths:
        assert_png(path)


def test_choose_recordings_takes_those_with_most_targets_deterministically():
    rec = np.array([0, 0, 1, 1, 1, 2, 2, 2, 3])
    true = np.array([1.0, np.nan, 1.0, 2.0, 3.0, np.nan, np.nan, np.nan, 0.5])
    assert plots.choose_recordings(rec, true, 2) == [0, 1]  # 0 beats 3 on windows
    assert plots.choose_recordings(rec, true, 10) == [0, 1, 2, 3]
    # Without any target, the recordings with the most windows.
    assert plots.choose_recordings(rec, np.full(len(rec), np.nan), 1) == [1]


@pytest.mark.parametrize(
    "case",
    ["no_targets", "empty_bucket", "nan_predictions", "some_nan_predictions", "one_window"],
)
def test_edge_cases_still_give_a_png(tmp_path, case):
    res = fake_results(recordings=2)
    pred, true = res["pred"].copy(), res["true"].copy()
    rec, end = res["recording"], res["end_frame"]
    if case == "no_targets":
        true[:] = np.nan
    elif case == "empty_bucket":
        true[(true >= 2) & (true < 3)] = np.nan
        assert plots.bucket_mae(pred, true, range(7))[0][2] == 0
    elif case == "nan_predictions":
        pred[:] = np.nan
    elif case == "some_nan_predictions":
        pred[::7] = np.nan
    else:
        first = np.flatnonzero(~np.isnan(true))[:1]
        pred, true, rec, end = pred[first], true[first], rec[first], end[first]
    for path in plots.write_test_plots(
        tmp_path, pred, true, rec, end, baseline_s=3.0, num_recordings=1
    ):
        assert_png(path, min_side=100)


def test_no_windows_at_all_gives_a_png(tmp_path):
    for path in plots.write_test_plots(tmp_path, [], [], [], []):
        assert_png(path, min_side=100)


def test_arrays_of_different_lengths_are_refused(tmp_path):
    with pytest.raises(ValueError, match="different lengths"):
        plots.plot_error_hist([1.0, 2.0], [1.0], tmp_path / "e.png")


def _stream_csv(path: Path, *, interval: bool, rows: int = 120) -> Path:
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["frame", "time_s", "ttc_s", "ttc_lo", "ttc_hi", "p_event", "latency_ms"])
        for i in range(rows):
            ttc = 6.0 - (i % 60) / 10
            extra = [f"{ttc - 0.5:.3f}", f"{ttc + 0.5:.3f}", f"{1 / (1 + math.exp(ttc - 3)):.4f}"]
            writer.writerow(
                [i, f"{i / 10:.3f}", f"{ttc:.3f}", *(extra if interval else ["", "", ""]), "7.5"]
            )
    return path


@pytest.mark.parametrize("interval", [True, False])
def test_plot_stream_csv(tmp_path, interval):
    csv_path = _stream_csv(tmp_path / "stream.csv", interval=interval)
    cols = plots.read_stream_csv(csv_path)
    assert np.isnan(cols["p_event"]).all() != interval
    out = plots.plot_stream_csv(csv_path, tmp_path / "plot" / "stream.png", title="a stream")
    assert out == tmp_path / "plot" / "stream.png"
    assert_png(out)


def test_plot_stream_csv_without_rows(tmp_path):
    csv_path = _stream_csv(tmp_path / "stream.csv", interval=False, rows=0)
    assert_png(plots.plot_stream_csv(csv_path, tmp_path / "stream.png"), min_side=100)


def test_importing_ttczoo_plots_imports_no_matplotlib():
    import subprocess
    import sys

    code = "import sys, ttczoo.plots; assert 'matplotlib' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True)


# --- the callback -----------------------------------------------------------------------------


def _fake_trainer(run: Path, loggers=()) -> SimpleNamespace:
    datamodule = SimpleNamespace(fps=10.0, recording_names=lambda: [f"rec_{r}" for r in range(5)])
    return SimpleNamespace(
        log_dir=str(run), is_global_zero=True, world_size=1, global_step=0, loggers=list(loggers),
        datamodule=datamodule,
    )  # fmt: skip


def _feed(callback: Plots, trainer, module, results: dict[str, np.ndarray], batch: int = 64):
    callback.on_test_epoch_start(trainer, module)
    for i, start in enumerate(range(0, len(results["pred"]), batch)):
        part = slice(start, start + batch)
        outputs = {
            "ttc_s_pred": torch.as_tensor(results["pred"][part], dtype=torch.float32),
            "ttc_s": torch.as_tensor(results["true"][part], dtype=torch.float32),
            "recording": torch.as_tensor(results["recording"][part]),
            "end_frame": torch.as_tensor(results["end_frame"][part]),
        }
        callback.on_test_batch_end(trainer, module, outputs, None, i)
    callback.on_test_epoch_end(trainer, module)


def test_the_callback_writes_the_three_plots_into_the_run_folder(tmp_path):
    from lightning.pytorch.loggers import WandbLogger

    class Images(WandbLogger):  # a WandbLogger that only records what it is given
        def __init__(self) -> None:
            self.logged: list[str] = []

        def log_metrics(self, metrics, step=None) -> None:
            self.logged += list(metrics)

    module = SimpleNamespace(horizon_s=6.0, target_mean=3.1, bucket_edges=[0, 2, 4, 6])
    wandb = Images()
    trainer = _fake_trainer(tmp_path / "run", loggers=[wandb])
    _feed(Plots(recordings=2), trainer, module, fake_results(recordings=2))
    for name in TEST_PLOTS:
        assert_png(tmp_path / "run" / name)
    assert wandb.logged == ["test/bucket_mae", "test/ttc_over_time", "test/error_hist"]


def test_the_callback_can_be_turned_off_or_pointed_elsewhere(tmp_path):
    module = SimpleNamespace(horizon_s=6.0, target_mean=3.1, bucket_edges=[0, 3, 6])
    trainer = _fake_trainer(tmp_path / "run")
    _feed(Plots(enabled=False), trainer, module, fake_results())
    assert not (tmp_path / "run").exists()
    _feed(Plots(output=str(tmp_path / "elsewhere"), recordings=1), trainer, module,
          fake_results())  # fmt: skip
    assert sorted(p.name for p in (tmp_path / "elsewhere").iterdir()) == sorted(TEST_PLOTS)
    with pytest.raises(ValueError, match="recordings"):
        Plots(recordings=0)


def test_cli_test_writes_the_plots_into_its_run_folder(tmp_path, monkeypatch):
    """``test`` of an untrained tiny net: no logger, its folder is ``runs/test/untrained``."""
    from ttczoo.cli.train import run_training

    recordings = write_tiny_recordings(tmp_path / "recordings")
    monkeypatch.chdir(tmp_path)
    source = ["--data.source", "Recordings", "--data.source.path", str(recordings)]
    quiet = [*TINY_MODEL_ARGS, *QUIET_TRAINER_ARGS, "--data.batch_size", "8"]
    run_training(["test", *source, *quiet])
    run = tmp_path / "runs" / "test" / "untrained"
    for name in TEST_PLOTS:
        assert_png(run / name)
    # The opt-out reaches the callback (built, not run: the callback's own test runs it).
    cli = run_training([*source, *quiet, "--test_plots.enabled", "false"], run=False)
    (callback,) = [c for c in cli.trainer.callbacks if isinstance(c, Plots)]
    assert callback.enabled is False
