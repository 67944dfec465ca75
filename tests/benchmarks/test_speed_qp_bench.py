"""The speed-QP benchmark's replay: in order, with each solve's cap, against a tight solve."""

from __future__ import annotations

import numpy as np

from benchmarks.speed_qp_bench import RESIDUALS_ONLY, replay
from lonplan.planning.config import SOLVER_SPEED
from tests.planning.test_qp import random_speed


def test_replay_counts_capped_solves_and_measures_the_distance_to_the_optimum() -> None:
    rng = np.random.default_rng(5)
    instances = [random_speed(rng) for _ in range(8)]
    solves = [(data, None) for data in instances]
    capped = [(data, 5) for data in instances]  # 5 iterations: none converges
    free = replay([solves], SOLVER_SPEED)
    assert len(free["times"]) == 8 and free["unsolved"] == 0
    assert free["ds_instances"] == 2  # every 4th solved instance
    assert 0.0 <= free["ds_max_m"] < 0.3
    short = replay([capped, solves], RESIDUALS_ONLY)  # two episodes, two workspaces
    assert len(short["times"]) == 16 and short["unsolved"] == 8
