"""The packages' rooms form floors (DESIGN.md, "Rooms and floors"): no import, at module level, inside a function or
for type hints only, runs from a room up to a higher one or from a package up to a later one, and no package keeps
more than a handful of modules in one folder."""

from __future__ import annotations

import ast
import importlib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FLOORS = {
    "worldmodel": ["base", "data", "model", "truncation", "run", "evaluation", "training"],
    "envs": ["tasks", "sim", "collection"],
    "mopo": ["imagination", "evaluation", "policy", "diagnostics", "reports", "experiments", "cli"],
}
"""Each package's rooms, lowest first; a room may import its own and lower rooms only."""
PACKAGES = list(FLOORS)
"""worldmodel imports neither of the others, envs may import worldmodel, mopo both."""
MAX_MODULES = 12


def imported_modules(path: Path) -> list[tuple[int, str]]:
    """Every first-party module a file imports, with its line: ``from a.b import c`` gives a.b.c and a.b."""
    found = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found += [(node.lineno, node.module)] + [(node.lineno, f"{node.module}.{a.name}") for a in node.names]
        elif isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names]
    return [(line, name) for line, name in found if name.split(".")[0] in FLOORS]


def place(module: str) -> tuple[int, float] | None:
    """(package rank, floor) of a dotted module name, None when the name is not in a room (a name imported from a
    module)."""
    parts = module.split(".")
    rooms = FLOORS[parts[0]]
    if len(parts) == 1:  # the public API: above every room, except the CLI, which is built on it
        return PACKAGES.index(parts[0]), len(rooms) - 1.5 if "cli" in rooms else len(rooms)
    if parts[1] in rooms:
        return PACKAGES.index(parts[0]), rooms.index(parts[1])
    return None


def source_files() -> list[Path]:
    return sorted(p for package in FLOORS for p in (ROOT / package).rglob("*.py"))


@pytest.mark.parametrize("path", source_files(), ids=lambda p: str(p.relative_to(ROOT)))
def test_no_import_goes_up(path: Path):
    relative = path.relative_to(ROOT).with_suffix("").parts
    if len(relative) == 2:  # a package's __init__: its public API
        assert relative[1] == "__init__", f"{path}: a module directly in {relative[0]}/; it belongs in a room"
        return
    here = place(".".join(relative[:2]))
    assert here is not None, f"{path}: {relative[1]} is not a room of {relative[0]} (tests/test_layers.py FLOORS)"
    for line, name in imported_modules(path):
        there = place(name)
        if there is None:
            continue
        assert there <= here, f"{path}:{line} imports {name}, a higher floor"


@pytest.mark.parametrize("folder", sorted({p.parent for p in source_files()}), ids=lambda p: str(p.relative_to(ROOT)))
def test_rooms_stay_small(folder: Path):
    modules = [p for p in folder.glob("*.py") if p.name != "__init__.py"]
    assert len(modules) <= MAX_MODULES, f"{folder}: {len(modules)} modules; split it into rooms"


@pytest.mark.parametrize("package", PACKAGES)
def test_every_room_is_listed_and_says_what_it_may_import(package: str):
    rooms = sorted(p.name for p in (ROOT / package).iterdir() if (p / "__init__.py").exists())
    assert rooms == sorted(FLOORS[package])
    for room in rooms:
        doc = ast.get_docstring(ast.parse((ROOT / package / room / "__init__.py").read_text()))
        assert doc and "import" in doc.lower(), (
            f"{package}/{room}/__init__.py: say what lives here and what it may import"
        )


def test_the_check_sees_an_upward_import(tmp_path: Path):
    """The floor check itself: a data module importing the trainer is caught."""
    bad = tmp_path / "bad.py"
    bad.write_text("def f():\n    from worldmodel.training.trainer import Trainer\n")
    (_, name), *_ = imported_modules(bad)
    assert place(name) > place("worldmodel.data.windows")


@pytest.mark.parametrize("package", PACKAGES)
def test_the_public_api_lists_what_it_exports(package: str):
    """``__all__`` is what ``_EXPORTS`` serves, and every name there imports from its module."""
    api = importlib.import_module(package)
    assert sorted(api.__all__) == sorted(api._EXPORTS)
    for name in api.__all__:
        assert getattr(api, name).__name__ == name
    with pytest.raises(AttributeError, match="no attribute 'not_a_name'"):
        _ = api.not_a_name


def test_the_cli_is_built_on_the_api():
    """The commands that the API covers import it, not the rooms' modules."""
    found = {name for _, name in imported_modules(ROOT / "mopo" / "cli" / "main.py") if name.count(".") == 1}
    assert {"mopo.train_policy", "mopo.evaluate_policy", "worldmodel.Trainer", "envs.collect"} <= found
