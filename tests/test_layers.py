"""The house's layering: every import inside ``src/elmp`` (module level or inside a function) goes
to a lower floor, never sideways or up, so that there is no cycle and, in particular, planning
never imports evaluation, training or the viewer."""

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "elmp"

#: floors from the bottom; units on one floor never import each other
FLOORS = [
    {"errors", "protocol", "cache", "progress", "runtime"},
    {"files"},
    {"geometry"},
    {"robot"},
    {"tools"},
    {"types"},
    {"scenes"},
    {"verification"},
    {"timing"},
    {"problems"},
    {"policy"},
    {"checkpoints"},
    {"planning"},
    {"data", "evaluation", "deploy", "viz"},
    {"training"},
    {"api", "demo"},
    {"serve"},
    {"cli"},
    {"__main__"},
]
FLOOR = {unit: k for k, units in enumerate(FLOORS) for unit in units}


def _unit(path: Path) -> str:
    return path.relative_to(SRC).parts[0].removesuffix(".py")


def _imports(path: Path) -> list[tuple[str, int]]:
    """(imported elmp unit, line) of every import in ``path``."""
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module and node.module.startswith("elmp"):
            parts = node.module.split(".")
            units = [parts[1]] if len(parts) > 1 else [a.name for a in node.names]
        elif isinstance(node, ast.Import):
            units = [a.name.split(".")[1] for a in node.names if a.name.startswith("elmp.")]
        else:
            continue
        out += [(u, node.lineno) for u in units]
    return out


def _modules() -> list[Path]:
    return sorted(p for p in SRC.rglob("*.py") if _unit(p) != "__init__")


def test_every_unit_has_a_floor():
    units = {_unit(p) for p in _modules()}
    missing = sorted(u for u in units if u not in FLOOR)
    assert not missing, f"units without a floor in FLOORS: {missing}"


@pytest.mark.parametrize("path", _modules(), ids=lambda p: str(p.relative_to(SRC)))
def test_imports_go_down(path):
    here = _unit(path)
    bad = [
        f"{path.relative_to(SRC)}:{line} imports elmp.{unit}"
        for unit, line in _imports(path)
        if unit in FLOOR and unit != here and FLOOR[unit] >= FLOOR[here]
    ]
    assert not bad, "imports that do not go down a floor: " + "; ".join(bad)


def test_planning_is_below_evaluation_training_and_the_viewer():
    for unit in ("evaluation", "training", "viz", "data", "deploy"):
        assert FLOOR["planning"] < FLOOR[unit]
    assert FLOOR["verification"] < FLOOR["planning"] and FLOOR["verification"] < FLOOR["evaluation"]
