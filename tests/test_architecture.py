"""The data flows one way: a module imports only from its own or earlier stages (DESIGN 1)."""

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "lonplan"

# Stage of each top-level module or subpackage of lonplan, in data-flow order.
STAGES: dict[str, int] = {
    "errors": 0,
    "config": 0,
    "geometry": 0,
    "map": 1,
    "scene": 1,
    "io": 2,
    "datagen": 2,
    "paths": 3,
    "labels": 3,
    "path_stats": 3,
    "raster": 4,
    "features": 4,
    "models": 5,
    "baselines": 5,
    "training": 5,
    "predictors": 5,
    "grid": 6,
    "evaluation": 7,
    "search": 7,
    "timing": 7,  # search imports it: ActorPath.timed (same stage as search)
    "costmap": 9,
    "planning": 10,
    "sim": 11,
}
# Figures may draw anything up to the stage they illustrate; wiring modules see everything.
SIDE = {"viz": 10}
WIRING = {"cli", "pipeline", "__main__", "__init__"}


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return {n.split(".")[1] for n in names if n.startswith("lonplan.")}


def _modules() -> list[Path]:
    return sorted(p for p in PACKAGE.rglob("*.py"))


@pytest.mark.parametrize("path", _modules(), ids=lambda p: str(p.relative_to(PACKAGE)))
def test_module_imports_only_from_earlier_stages(path):
    part = path.relative_to(PACKAGE).parts[0].removesuffix(".py")
    if part in WIRING:
        return
    assert part in STAGES or part in SIDE, f"lonplan/{part} has no stage: add it to STAGES"
    own = STAGES.get(part, SIDE.get(part))
    for name in _imports(path):
        if name in WIRING:
            pytest.fail(f"{path.name} imports lonplan.{name}, a wiring module")
        stage = STAGES.get(name, SIDE.get(name))
        assert stage is not None, f"lonplan.{name} has no stage"
        assert name not in SIDE or part in SIDE, f"{path.name} imports the side module {name}"
        assert stage <= own, f"lonplan/{part} (stage {own}) imports lonplan.{name} (stage {stage})"


def test_the_check_catches_a_late_import(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text("from lonplan.planning import plan\nimport lonplan.costmap\n")
    assert _imports(bad) == {"planning", "costmap"}
