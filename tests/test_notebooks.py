"""The notebooks are committed without outputs, valid, and readable (markdown between code).

They are executed top to bottom by `make notebooks` (nbmake), which `.ci/run` calls.
"""

import json
from pathlib import Path

import pytest

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("*.ipynb"))


def test_the_three_notebooks_are_there():
    assert [p.name for p in NOTEBOOKS] == [
        "01_cost_map.ipynb",
        "02_most_likely_paths.ipynb",
        "03_qp_planner.ipynb",
    ]


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebook_is_committed_without_outputs(path):
    nb = json.loads(path.read_text())
    assert nb["nbformat"] == 4
    assert nb["metadata"]["kernelspec"]["name"] == "python3"
    for i, cell in enumerate(nb["cells"]):
        assert cell["cell_type"] in {"markdown", "code"}, f"cell {i}"
        if cell["cell_type"] == "code":
            assert cell["outputs"] == [], f"{path.name} cell {i} has outputs: clear them"
            assert cell["execution_count"] is None, f"{path.name} cell {i} has an execution count"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebook_explains_itself(path):
    cells = json.loads(path.read_text())["cells"]
    kinds = [c["cell_type"] for c in cells]
    assert kinds[0] == "markdown" and "".join(cells[0]["source"]).startswith("# ")
    assert kinds.count("markdown") >= kinds.count("code") // 2
    text = "".join("".join(c["source"]) for c in cells if c["cell_type"] == "markdown")
    assert "DESIGN section" in text and "ICRA 2020" in text
