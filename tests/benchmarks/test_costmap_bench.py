"""The cost-map benchmark's shapely reference computes the layers lonplan computes."""

from __future__ import annotations

import warnings

from benchmarks.costmap_bench import compare, make_case, nearest_actors_scene, ref_costmap_layers
from lonplan.costmap import costmap
from lonplan.grid import GridSpec


def test_reference_layers_equal_lonplan_on_av2(real_scene) -> None:
    (full,), _ = real_scene("av2/motion_forecasting")
    t = 49
    scene = nearest_actors_scene(full, t, 6)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cached, served_by = make_case(scene, t)
    assert len(served_by) == 6 and {"lon", "ukf"} <= set(served_by.values())
    spec = GridSpec.world_aligned(scene.track("AV").xy_m[t], 80.0, 0.5)
    ours = costmap(scene, t, 9.0, cached, spec, mc_samples=3)
    check = compare(ours, ref_costmap_layers(scene, t, spec, cached, 3))
    assert check["occupancy_cells_differing"] == 0
    assert check["by_time_cells_differing"] == 0
    assert check["offroad_cells_differing"] <= 2
