"""``python -m ttczoo report``: the paper's Tables I-III, their plots and a paired bootstrap from
run and sweep folders (files only: no torch, no Lightning).

    ttczoo.report.render(["runs/sweeps/frames", "baselines/"])    # {"table_i": "...", ...}
    ttczoo.report.render(["docs/paper/runs.json"])                # the same, from a summary
    ttczoo.report.write_report(["runs/sweeps/frames"], "runs/report")

Modules: :mod:`~ttczoo.report.runs` (reading inputs), :mod:`~ttczoo.report.tables` (Markdown
and CSV), :mod:`~ttczoo.report.bootstrap` (resampling test recordings),
:mod:`~ttczoo.report.figures` (PNG), :mod:`~ttczoo.report.compose` (putting them together).
"""

from __future__ import annotations

from ttczoo.report.bootstrap import Bootstrap, Difference, bootstrap_errors, format_bootstrap
from ttczoo.report.compose import REPORT_FILES, Report, render, write_report
from ttczoo.report.runs import Run, load_runs, read_summary

__all__ = [
    "REPORT_FILES",
    "Bootstrap",
    "Difference",
    "Report",
    "Run",
    "bootstrap_errors",
    "format_bootstrap",
    "load_runs",
    "read_summary",
    "render",
    "write_report",
]
