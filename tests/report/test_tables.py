"""Tables I-III as Markdown and CSV (ttczoo/report/tables.py) and rendering (compose.py)."""

from __future__ import annotations

import csv
import io
import math
from dataclasses import replace

import numpy as np
import pytest
from matplotlib.patches import Rectangle

from tests.report.helpers import windows, write_run, write_sweep
from ttczoo.report import figures, render, write_report
from ttczoo.report.runs import load_runs
from ttczoo.report.tables import build_tables, group_rows


def _shift(num_frames: int, seed: int) -> float:
    """Every window off by 0.1 s per frame plus 0.1 s per seed: MAEs known exactly."""
    return 0.1 * num_frames + 0.1 * seed


@pytest.fixture
def folders(tmp_path):
    """A seeded sweep over 2 and 3 frames, and baselines at 3 frames (constant, cv-box)."""
    sweep = write_sweep(tmp_path / "frames", frames=(2, 3), seeds=(0, 1, 2), error_s=_shift)
    write_run(tmp_path / "baselines" / "constant", method="constant", seed=None, num_frames=3)
    write_run(
        tmp_path / "baselines" / "cv-box", method="cv-box", seed=None, num_frames=3, error_s=-0.9
    )
    return sweep, tmp_path / "baselines"


def _tables(inputs) -> dict:
    return {t.name: t for t in build_tables(load_runs(inputs)[0])}


def _constant_mae(num_frames: int, constant_s: float = 3.0) -> float:
    return float(np.abs(constant_s - windows(num_frames)[2]).mean())


def test_table_i_mean_and_std_over_seeds_per_frames(folders):
    table = _tables(folders)["table_i"]
    assert table.header == ("frames", "windows", "constant", "frames")
    # MAEs over seeds 0, 1, 2: 0.1 n + (0, 0.1, 0.2) -> mean 0.1 n + 0.1, sample std 0.1.
    two, three = table.cells
    assert two[:2] == ("2", str(len(windows(2)[2])))
    assert two[3] == "0.300 ± 0.100 (3 seeds)" and three[3] == "0.400 ± 0.100 (3 seeds)"
    assert two[2].startswith(f"{_constant_mae(2):.3f} ± ")
    assert "mean ± sample std of the runs' MAE over 3 seeds" in table.caption
    rows = list(csv.DictReader(io.StringIO(table.csv())))
    frames = [r for r in rows if r["method"] == "frames"]
    assert [float(r["mae_std_over_seeds_s"]) for r in frames] == pytest.approx([0.1, 0.1])


def test_table_ii_ratios_to_the_constant_on_the_same_windows(folders):
    table = _tables(folders)["table_ii"]
    names = [c[0] for c in table.cells]
    assert names == ["frames (2 frames)", "frames (3 frames)", "constant", "cv-box"]
    by_name = {c[0]: c for c in table.cells}
    assert by_name["constant"][4] == "1.000"
    assert by_name["cv-box"][3] == "0.900 ± 0.000"
    assert by_name["cv-box"][4] == f"{0.9 / _constant_mae(3):.3f}"
    assert by_name["frames (2 frames)"][4] == f"{0.3 / _constant_mae(2):.3f}"
    assert "constant: the run labelled constant" in table.caption
    markdown = table.markdown()
    assert markdown.splitlines()[2] == "| method | frames | windows | MAE ± std (s) | / constant |"


def test_without_a_constant_run_its_block_is_a_row_and_one_frame_count_has_no_table_i(tmp_path):
    write_run(tmp_path / "a", method="a", num_frames=3, error_s=0.5)
    write_run(tmp_path / "b", method="b", num_frames=3, error_s=0.7)
    tables = _tables([tmp_path])
    assert set(tables) == {"table_ii", "table_iii"}
    last = tables["table_ii"].cells[-1]
    assert last[0] == "constant (training mean)" and last[4] == "1.000"
    assert last[3].startswith(f"{_constant_mae(3):.3f} ± ")
    assert "constant (training mean): on the windows of a (3 frames)" in tables["table_ii"].caption


def test_table_iii_counts_per_bucket(folders):
    table = _tables(folders)["table_iii"]
    assert table.header[:4] == ("method", "frames", "all", "0-1 s")
    true = windows(2)[2]
    counts = np.histogram(true, bins=[0, 1, 2, 3, 4, 5, 6])[0]  # last bin closed, as the metric
    first = table.cells[0]
    assert first[2] == f"0.300 ({len(true)})"
    assert list(first[3:]) == [f"0.300 ({c})" for c in counts]
    rows = list(csv.DictReader(io.StringIO(table.csv())))
    assert [int(rows[0][f"count_{b}-{b + 1}"]) for b in range(6)] == counts.tolist()


def test_rendering_the_summary_gives_the_same_bytes(folders, tmp_path):
    tables = render(folders)
    report = write_report(folders, tmp_path / "out", draws=50)
    assert report.tables == tables
    again = render([tmp_path / "out" / "runs.json"])
    assert again == tables and list(again) == ["table_i", "table_ii", "table_iii"]
    for name, text in tables.items():
        assert (tmp_path / "out" / f"{name}.md").read_text() == text


def test_captions_give_the_data_verbatim_and_nothing_of_the_run_folders(tmp_path):
    """The data's own description is the caption's (the writer keeps paths out of it); the
    folders the runs lie in are not in the tables."""
    data = "/abs/path/recs: 6 recordings x 4 s, 16 px"
    folders = [tmp_path / "kept_apart" / f"run_folder_{i}" for i in (2, 3)]
    for folder, frames in zip(folders, (2, 3)):
        write_run(folder, num_frames=frames, data=data, data_id="0123456789ab")
    tables = render(folders)
    for text in tables.values():
        assert f"test split of {data}, " in text.splitlines()[0]
    markdown = "".join(tables.values())
    for part in (str(tmp_path), "kept_apart", "run_folder_"):
        assert part not in markdown


def test_one_data_at_two_paths_is_one_caption_entry(tmp_path):
    a = write_run(tmp_path / "a", method="a", data="recs at /abs/recs", data_id="0123456789ab")
    b = write_run(tmp_path / "b", method="b", data="recs at ../recs", data_id="0123456789ab")
    caption = render([a, b])["table_ii"].splitlines()[0]
    assert "test split of recs at /abs/recs, " in caption and "../recs" not in caption


@pytest.mark.parametrize(
    ("second", "message"),
    [
        (
            {
                "seed": 1,
                "architecture": {"backbone": "resnet8", "backbone_args": {"in_channels": 1}},
            },
            r"are both 'resnet8\+concat\+regression' but their architectures differ "
            r"\(backbone_args: None vs \{'in_channels': 1\}\): give them labels",
        ),
        (  # a Table I series too: one architecture but for the frames
            {"num_frames": 3, "architecture": {"backbone": "resnet18", "num_frames": 3}},
            r"architectures differ \(backbone: 'resnet8' vs 'resnet18'\)",
        ),
        ({"seed": 1, "architecture": None}, r"architectures differ \(one has none \(a baseline"),
        (
            {"seed": 1, "checkpoint": "runs/x/best.ckpt"},
            r"both test runs/x/best.ckpt: one model tested twice is not two seeds; give them",
        ),
        ({"seed": None}, r"6 frames, with seeds 0 and None: not two seeds of one model; give"),
        ({"seed": 0}, r"6 frames, with seeds 0 and 0: not two seeds of one model; give them"),
    ],
)
def test_runs_that_are_not_seeds_of_one_model_are_not_averaged(tmp_path, second, message):
    a = write_run(tmp_path / "a", checkpoint="runs/x/best.ckpt")
    b = write_run(tmp_path / "b", **{"checkpoint": "runs/y/best.ckpt", **second})
    with pytest.raises(ValueError, match=rf"^runs {a} and {b} .*{message}"):
        render([a, b])
    assert len(render([a, f"other={b}"])["table_ii"].splitlines()) == 2 + 2 + 3  # labelled apart


def test_seeds_of_one_model_and_a_series_over_frames_are_grouped(tmp_path):
    arch = {"backbone": "resnet8", "backbone_args": {"in_channels": 1}}
    runs = [
        write_run(tmp_path / f"s{seed}_{frames}", num_frames=frames, seed=seed,
                  architecture={**arch, "num_frames": frames}, checkpoint=f"{seed}_{frames}.ckpt")
        for seed in (0, 1) for frames in (2, 3)
    ]  # fmt: skip
    table = render(runs)["table_i"]
    assert table.count("(2 seeds)") == 2


def test_the_bootstrap_caption_says_the_seeds_spread_is_not_in_it(folders, tmp_path):
    write_report(folders, tmp_path / "out", draws=20)
    caption = (tmp_path / "out" / "bootstrap.md").read_text().splitlines()[0]
    assert "resamples test recordings only: the spread between seeds is not in these " in caption
    assert "(see the ± over seeds in Tables I and II)" in caption


def test_an_empty_bucket_has_no_bar_but_n_0(folders, tmp_path, monkeypatch):
    """Not a 0 s bar, as if perfect."""
    drawn = []
    monkeypatch.setattr(figures, "_save", lambda fig, path: drawn.append(fig))
    rows = group_rows(load_runs(folders)[0])
    metrics = {**rows[1].metrics, "mae_5-6": math.nan, "count_5-6": 0.0}
    rows[1] = replace(rows[1], metrics=metrics)
    figures.plot_buckets(rows, tmp_path / "b.png")
    (ax,) = drawn[0].axes
    bars = [p for p in ax.patches if isinstance(p, Rectangle)]
    assert len(bars) == len(rows) * 6 - 1
    assert all(b.get_height() > 0 for b in bars)
    (mark,) = [t for t in ax.texts if t.get_text() == "n=0"]
    assert 5 - 0.4 < mark.get_position()[0] < 5 + 0.4  # in the 5-6 s bucket


def test_the_bootstrap_uses_the_seed_mean_error_per_window(folders, tmp_path):
    write_report(folders, tmp_path / "out", draws=50)
    rows = list(csv.DictReader((tmp_path / "out" / "bootstrap.csv").open()))
    assert len(rows) == 6  # every pair of the four rows
    pair = next(r for r in rows if (r["a"], r["b"]) == ("frames (2 frames)", "frames (3 frames)"))
    # On the 3-frame windows: seeds' mean error 0.3 s (2 frames) and 0.4 s (3 frames).
    assert int(pair["windows"]) == len(windows(3)[2])
    assert float(pair["diff_s"]) == pytest.approx(-0.1, abs=1e-3)
    assert float(pair["se_s"]) == pytest.approx(0.0, abs=1e-3)
