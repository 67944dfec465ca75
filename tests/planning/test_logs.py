"""Planning on a recorded AV2 log: routes from the SDV's future, a short 10 Hz replay."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from benchmarks.planning_bench import qp_row, replay
from lonplan.planning import Planner, PlanStatus, route_from_log
from lonplan.planning.reference_line import check_route

MOTION = "av2/motion_forecasting"


@pytest.fixture(scope="module")
def log_scene(real_scene):
    scenes, _ = real_scene(MOTION)
    return scenes[0]


def test_route_from_the_sdv_future_is_chained_and_under_it(log_scene):
    route = route_from_log(log_scene, 20)
    assert len(check_route(log_scene.map, route)) == len(route) >= 1
    plan = Planner().plan(log_scene, 20, cost_map=_costmap(log_scene, 20))
    assert plan.route_lanes == route
    # The SDV's recorded future lies near the planned path's start (same route).
    sdv = log_scene.track(log_scene.sdv_id)
    future = sdv.xy_m[21:41][sdv.valid[21:41]]
    gaps = [np.min(np.linalg.norm(plan.path.xy_m - p, axis=1)) for p in future]
    assert max(gaps) < 2.0


def _costmap(scene, t):
    from lonplan.costmap import costmap

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return costmap(scene, t, predictor="cv", mc_samples=10)


def test_replay_plans_every_cycle_and_qps_agree_with_cvxpy(log_scene):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rec, times, statuses, _ = replay(log_scene, 4)
    assert sum(statuses.values()) == 4 and len(times) == 4
    assert statuses[PlanStatus.FALLBACK_STOP.value] == 0
    log: list[str] = []
    for kind in ("path", "speed"):
        row = qp_row(kind, "log", rec[kind], 2, log)  # asserts tight OSQP == cvxpy (1e-3)
        assert row.notes["solves"] >= 4 and row.reference is not None
