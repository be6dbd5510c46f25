"""Tables I-III as Markdown and CSV (ttczoo/report/tables.py) and rendering (compose.py)."""

from __future__ import annotations

import csv
import io

import numpy as np
import pytest

from tests.report.helpers import windows, write_run, write_sweep
from ttczoo.report import render, write_report
from ttczoo.report.runs import load_runs
from ttczoo.report.tables import build_tables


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
    assert str(tmp_path) not in "".join(tables.values())  # no absolute paths in the tables


def test_the_bootstrap_uses_the_seed_mean_error_per_window(folders, tmp_path):
    write_report(folders, tmp_path / "out", draws=50)
    rows = list(csv.DictReader((tmp_path / "out" / "bootstrap.csv").open()))
    assert len(rows) == 6  # every pair of the four rows
    pair = next(r for r in rows if (r["a"], r["b"]) == ("frames (2 frames)", "frames (3 frames)"))
    # On the 3-frame windows: seeds' mean error 0.3 s (2 frames) and 0.4 s (3 frames).
    assert int(pair["windows"]) == len(windows(3)[2])
    assert float(pair["diff_s"]) == pytest.approx(-0.1, abs=1e-3)
    assert float(pair["se_s"]) == pytest.approx(0.0, abs=1e-3)
