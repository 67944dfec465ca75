"""Open-loop planning on logs: plans checked against the recorded futures of the others."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from lonplan.scene import Scene
from lonplan.sim.open_loop import OpenLoopResult, default_steps, open_loop
from tests.synthetic import track_along, two_lane_road

DT = 0.1
STEPS = 80  # 8 s
T0 = 10  # plan after 1 s of history


def _scene(crossing: bool) -> Scene:
    t = np.arange(STEPS) * DT
    ego = track_along("ego", np.stack([20.0 + 10.0 * t, np.zeros(STEPS)], axis=1))
    tracks = [ego]
    if crossing:
        # Unseen at the planning step (valid only from 0.5 s later), then it crosses the
        # ego's lane 20 m ahead of it, at 2 m/s, reaching y = 0 two seconds after T0.
        y = 2.0 * (t - t[T0] - 2.0)
        valid = np.arange(STEPS) >= T0 + 5
        tracks.append(
            track_along("x", np.stack([np.full(STEPS, 40.0 + 10 * t[T0]), y], 1), valid=valid)
        )
    return Scene(
        scene_id="open_loop",
        map=two_lane_road(),
        timestamps_s=t,
        tracks={tr.track_id: tr for tr in tracks},
        sdv_id="ego",
    )


def test_a_recorded_crossing_actor_overlaps_the_plan():
    result = open_loop(_scene(crossing=True), [T0], predictor="cv")
    (step,) = result.steps
    assert step.overlap_actors == ("x",) and step.overlap_actors_ahead == ("x",)
    assert step.first_overlap_s is not None and 1.0 < step.first_overlap_s < 2.5
    assert step.min_clearance_m == 0.0
    assert result.summary()["overlap_events"] == 1


def test_a_clear_road_has_no_overlap_and_progresses():
    sc = _scene(crossing=False)
    steps = default_steps(sc, stride_s=2.0)
    assert steps[0] == T0 and all(sc.timestamps_s[-1] - sc.timestamps_s[s] >= 2.0 for s in steps)
    result = open_loop(sc, steps[:2], predictor="cv")
    summary = result.summary()
    assert summary["overlap_events"] == 0 and summary["min_clearance_m"] is None
    for step in result.steps:
        assert step.plan_progress_m > 0.5 * step.log_progress_m > 0
        assert step.progress_horizon_s > 0 and step.min_ttc_s is None
    assert sum(summary["status_counts"].values()) == 2
    json.dumps(result.to_json())


@pytest.mark.filterwarnings("ignore")
def test_the_real_av2_scenario_gives_finite_numbers(real_scene):
    (scene,), _ = real_scene("av2/motion_forecasting")
    steps = default_steps(scene, stride_s=1.0)
    result = open_loop(scene, steps[4:6], predictor="cv")
    assert isinstance(result, OpenLoopResult) and len(result.steps) == 2
    for step in result.steps:
        assert step.actors_checked > 0 and step.compared_s > 0
        assert math.isfinite(step.plan_progress_m) and math.isfinite(step.log_progress_m)
        assert step.log_progress_m >= 0 and step.plan_progress_m >= 0
        assert step.min_clearance_m is not None and math.isfinite(step.min_clearance_m)
        assert 0.0 <= step.comfort_share <= 1.0 and step.solve_time_s > 0
    summary = result.summary()
    assert summary["solve_time_s_p99"] is not None
    json.dumps(result.to_json())
