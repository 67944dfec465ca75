"""The scripts under examples/ run (in this process, with --quick) and print sane numbers."""

import re
import runpy
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _run(name: str, out: Path, capsys) -> tuple[dict, dict[str, str]]:
    main = runpy.run_path(str(EXAMPLES / f"{name}.py"), run_name="example")["main"]
    numbers = main([str(out), "--quick"])
    printed = dict(re.findall(r"^(\w[\w.]*) = (.+)$", capsys.readouterr().out, flags=re.M))
    assert set(numbers) <= set(printed), "every returned number is printed"
    return numbers, printed


def _figure(path: Path) -> None:
    assert path.stat().st_size > 10_000, f"{path} looks empty"


def test_cost_map_example(tmp_path, capsys):
    numbers, printed = _run("cost_map", tmp_path, capsys)
    _figure(tmp_path / "cost_map.png")
    assert numbers["actors"] > 10 and numbers["served_by_lon"] > 5
    assert 0.5 < numbers["occupancy_max"] <= 1.0 and numbers["occupied_cells_p_ge_0.5"] > 0
    assert 0.0 < numbers["offroad_share"] < 1.0
    assert numbers["future_offroad_max"] < 0.5, "the SDV drove on the road"
    assert float(printed["costmap_seconds"]) == numbers["costmap_seconds"] < 60


def test_most_likely_paths_example(tmp_path, capsys):
    numbers, _ = _run("most_likely_paths", tmp_path, capsys)
    _figure(tmp_path / "most_likely_paths.png")
    _figure(tmp_path / "timing.png")
    assert numbers["actors"] >= 1 and numbers["paths"] >= numbers["actors"]
    assert numbers["max_probability_sum"] <= 1.0 + 1e-9
    assert 0.0 < numbers["top_probability_mean"] <= 1.0
    assert numbers["min_speed_mps"] >= 0.0 and numbers["max_speed_mps"] < 30.0
    assert numbers["max_abs_accel_mps2"] < 10.0
    assert 0.0 <= numbers["min_ade_6s_k3_m"] <= numbers["ade_6s_top_m"] < 10.0


def test_plan_example(tmp_path, capsys):
    numbers, printed = _run("plan", tmp_path, capsys)
    _figure(tmp_path / "plan.png")
    assert numbers["status"] in {"optimal", "optimal_inaccurate"}
    assert numbers["violations"] == 0 and printed["within_limits"] == "True"
    assert numbers["horizon_s"] == pytest.approx(8.0)
    assert 0.0 < numbers["distance_m"] < 8.0 * 20.0
    assert numbers["max_abs_offset_m"] < 3.0
    assert 0.0 < numbers["path_qp_ms"] < 2000 and 0.0 < numbers["speed_qp_ms"] < 2000
