"""The layering of docs/architecture.md: every import of the package points down."""

from __future__ import annotations

import ast
import functools
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "ttczoo"

#: What each part of the package may import of ttczoo (the rest is above it).
ALLOWED = {
    "task": set(),
    "cache": set(),
    "files": set(),
    "registry": set(),
    "metrics": set(),
    "event_metrics": set(),
    "plots": {"task"},
    "results": set(),
    "callbacks": {"plots", "metrics", "results", "task"},
    "models": {"registry", "task"},
    "data": {"task", "cache"},
    "world": {"data", "task", "cache"},
    "annotate": {"data", "task", "cache"},
    "convert": {"models", "registry", "task"},
    "zoo": {"models", "registry", "task", "cache"},  # models: lazily, when a file is loaded
    "module": {"models", "metrics", "event_metrics", "registry", "task"},
    "baselines": {"data", "metrics", "event_metrics", "task", "cache"},
    # Streaming sits on TTCNet and the zoo; it reads sources with the data's image listing.
    "stream": {"models", "data", "zoo", "task"},
    "export": {"models", "stream", "registry", "task", "cache", "files", "__init__"},
    "publish": {
        "__init__",
        "module",
        "baselines",  # an entry's manifest states the tracking baselines beside its MAE
        "zoo",
        "convert",
        "world",
        "annotate",
        "data",
        "models",
        "metrics",
        "event_metrics",
        "registry",
        "task",
        "cache",
    },  # fmt: skip
    # Experiments: the sweep launches `fit` in subprocesses; the report reads run folders.
    "sweep": {"cli", "results"},
    "report": {"plots", "results", "files"},  # files only: nothing that imports torch
    "__main__": {"cli"},
    "__init__": set(),  # its public names are imported lazily, by module name
}


def _unit(path: Path) -> str:
    rel = path.relative_to(PACKAGE).parts
    return rel[0] if len(rel) > 1 else rel[0].removesuffix(".py")


def _imports(path: Path) -> set[str]:
    """The ttczoo units ``path`` imports, lazy (function-level) imports included."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        names = []
        if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names = [node.module]
        elif isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        for name in names:
            parts = name.split(".")
            if parts[0] == "ttczoo":
                found.add(parts[1] if len(parts) > 1 else "__init__")
    return found


@functools.cache
def _edges() -> dict[str, set[str]]:
    edges: dict[str, set[str]] = {}
    for path in PACKAGE.rglob("*.py"):
        unit = _unit(path)
        edges.setdefault(unit, set()).update(_imports(path) - {unit})
    return edges


@pytest.mark.parametrize("unit", sorted(ALLOWED))
def test_imports_point_down(unit) -> None:
    found = _edges().get(unit, set())
    assert found <= ALLOWED[unit], f"ttczoo.{unit} imports {sorted(found - ALLOWED[unit])}"


def test_every_part_of_the_package_has_a_rule() -> None:
    """A new folder or top-level module must say where it stands (cli/ may import anything)."""
    units = set(_edges()) - {"cli"}
    assert units <= set(ALLOWED), f"no layering rule for {sorted(units - set(ALLOWED))}"


def test_models_stay_free_of_lightning_and_the_data() -> None:
    for path in (PACKAGE / "models").rglob("*.py"):
        text = path.read_text()
        assert "import lightning" not in text and "from lightning" not in text, path
