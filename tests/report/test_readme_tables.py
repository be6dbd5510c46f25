"""The README's paper tables are ``python -m ttczoo report``'s output, not typed by hand.

``docs/paper/<report>/runs.json`` is what the report read (every run's figures); rendering it
again must give the Markdown committed beside it, and the README must hold that Markdown between
``<!-- report:<report>/<table> -->`` and ``<!-- /report:<report>/<table> -->``. After new runs:
``python -m ttczoo report ... --out docs/paper/<report>`` (the README's commands), then
``python -m tests.report.test_readme_tables`` copies the tables into the README.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from ttczoo.report import render

REPO = Path(__file__).resolve().parents[2]
README = REPO / "README.md"
PAPER = REPO / "docs" / "paper"
#: The README's generated tables: (report folder, table).
BLOCKS = (("frames", "table_i"), ("methods", "table_ii"), ("methods", "table_iii"))


def _block(text: str, report: str, table: str) -> re.Match | None:
    tag = f"report:{report}/{table}"
    return re.search(rf"(<!-- {re.escape(tag)} -->\n)(.*?)(<!-- /{re.escape(tag)} -->)", text, re.S)


def readme_with_tables(text: str) -> str:
    """``text`` (the README) with every block replaced by the committed report's table."""
    for report, table in BLOCKS:
        found = _block(text, report, table)
        if found is None:
            raise ValueError(f"README.md has no <!-- report:{report}/{table} --> block")
        markdown = (PAPER / report / f"{table}.md").read_text()
        text = text[: found.start(2)] + markdown + text[found.end(2) :]
    return text


@pytest.mark.parametrize("report", sorted({r for r, _ in BLOCKS}))
def test_the_committed_tables_are_what_the_runs_give(report):
    tables = render([PAPER / report / "runs.json"])
    for table, markdown in tables.items():
        assert (PAPER / report / f"{table}.md").read_text() == markdown, (report, table)


def test_the_readme_holds_the_committed_tables():
    text = README.read_text()
    assert readme_with_tables(text) == text, "run: python -m tests.report.test_readme_tables"


if __name__ == "__main__":
    README.write_text(readme_with_tables(README.read_text()))
