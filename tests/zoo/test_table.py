"""The zoo's tables (``ttczoo/zoo/table.py``): ``zoo list``'s, the README's, and keeping the README
in sync. The ``zoo table`` command is tested in tests/cli/test_zoo.py."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

import ttczoo.zoo
from tests.zoo.helpers import current_manifest as current
from ttczoo.zoo.manifest import Manifest
from ttczoo.zoo.table import (
    ZOO_TABLE_BEGIN,
    ZOO_TABLE_END,
    markdown_table,
    replace_readme_table,
    text_table,
)

README = Path(__file__).resolve().parents[2] / "README.md"


@pytest.fixture(autouse=True)
def _repo_zoo(monkeypatch) -> None:
    monkeypatch.delenv("TTCZOO_ZOO_DIR", raising=False)


def test_readme_zoo_table_is_up_to_date() -> None:
    """Fails until README.md holds the table: `python -m ttczoo zoo table --write README.md`."""
    text = README.read_text()
    assert replace_readme_table(text, markdown_table(ttczoo.zoo.manifests())) == text


def _entries() -> dict[str, Manifest]:
    """Three entries: with an uncertainty metric, a downloaded backbone, an imported one."""
    a = current()
    a.update(name="b.gauss", description="a gaussian head\nover two lines")
    a["metrics"].update(mae_s=0.81234, benchmark="ttc-synth", coverage90=0.9123)
    a["model"]["parameters"] = 1234567
    b = current()
    b.update(name="a.backbone", kind="backbone", licence="CC-BY-4.0 | MIT")
    b["file"] = {
        "url": "https://example.org/a.safetensors",
        "sha256": "cd" * 32,
        "format": "safetensors",
    }
    b["model"] = {"backbone": "vgg16", "parameters": 42}
    del b["metrics"]
    c = current()
    c.update(name="c.import", description="imported")
    c["file"] = {"sha256": None, "format": "safetensors", "import": {"converter": "nearcollision"}}
    c["metrics"].update(mae_s=1.5, benchmark="nc-test")
    c["model"]["num_frames"] = 6
    return {m["name"]: Manifest(m) for m in (c, a, b)}


def test_text_table() -> None:
    lines = text_table(_entries()).splitlines()
    assert re.split(r"\s{2,}", lines[0]) == [
        "entry", "kind", "frames", "parameters", "test MAE (s)", "benchmark", "file", "licence"
    ]  # fmt: skip
    assert set(lines[1]) == {"-"} and len(lines[1]) == len(lines[0])
    assert [line.split()[0] for line in lines[2:]] == ["a.backbone", "b.gauss", "c.import"]
    backbone, gauss, imported = lines[2:]
    assert backbone.split()[1:5] == ["backbone", "1", "42", "-"]
    assert "download" in backbone and backbone.endswith("CC-BY-4.0 | MIT")
    assert gauss.split()[1:4] == ["ttcnet", "2", "1,234,567"]
    assert "0.812 (90% interval covers 91.2%)" in gauss and "ttc-synth" in gauss
    assert "shipped" in gauss
    assert imported.split()[1:5] == ["ttcnet", "6", "314,677", "1.500"] and "import" in imported
    # Aligned: every column starts where its header does.
    start = lines[0].index("parameters")
    assert all(line[start:].split()[0][0].isdigit() for line in lines[2:])
    assert not any(line.endswith(" ") for line in lines)


def test_markdown_table() -> None:
    lines = markdown_table(_entries()).splitlines()
    assert lines[0] == (
        "| entry | kind | frames | parameters | test MAE (s) | benchmark | file | licence |"
    )
    assert lines[1] == "|---|---|---|---|---|---|---|---|"
    assert lines[2] == "| `a.backbone` | backbone | 1 | 42 | - | - | download | CC-BY-4.0 \\| MIT |"
    assert lines[3] == (
        "| `b.gauss` | ttcnet | 2 | 1,234,567 | 0.812 (90% interval covers 91.2%) | ttc-synth "
        "| shipped | MIT |"
    )
    assert lines[4] == "| `c.import` | ttcnet | 6 | 314,677 | 1.500 | nc-test | import | MIT |"
    assert lines[5] == ""
    assert lines[6:] == [
        "- `a.backbone`: a tiny entry",
        "- `b.gauss`: a gaussian head over two lines",
        "- `c.import`: imported",
    ]


def test_markdown_table_of_the_repo_zoo() -> None:
    table = markdown_table(ttczoo.zoo.manifests())
    for name in ttczoo.zoo.list():
        assert f"| `{name}` |" in table and f"- `{name}`: " in table
    assert "| `dronet` | dronet | 1 | 320,930 | - | - | shipped |" in table


def test_replace_readme_table() -> None:
    text = f"# Title\n\nintro\n\n{ZOO_TABLE_BEGIN}\nold table\n{ZOO_TABLE_END}\n\nmore\n"
    new = replace_readme_table(text, "NEW")
    assert new == f"# Title\n\nintro\n\n{ZOO_TABLE_BEGIN}\nNEW\n{ZOO_TABLE_END}\n\nmore\n"
    assert replace_readme_table(new, "NEW") == new  # idempotent
    # The end marker quoted before the table (e.g. in prose) is not the table's end.
    quoted = f"the table ends at {ZOO_TABLE_END}\n{text}"
    assert replace_readme_table(quoted, "NEW") == f"the table ends at {ZOO_TABLE_END}\n{new}"


@pytest.mark.parametrize(
    "text", ["no markers", f"{ZOO_TABLE_BEGIN}\nonly begin", f"only end\n{ZOO_TABLE_END}"]
)
def test_replace_readme_table_needs_both_markers(text) -> None:
    with pytest.raises(ValueError, match=r"^docs/X.md: no zoo table markers"):
        replace_readme_table(text, "T", source="docs/X.md")
