"""The speed profile's pure functions: reference, reach of the limits, checks."""

from __future__ import annotations

import numpy as np
import pytest

from lonplan.planning import PLAN_DEFAULT
from lonplan.planning.fallback import stop_distance
from lonplan.planning.speed_profile import (
    anticipate,
    approach,
    comfort_speed,
    fence_gap,
    interval_min,
    limits_reach,
    speed_problems,
)
from lonplan.planning.st import SpeedBounds

LIM = PLAN_DEFAULT.limits
DT = PLAN_DEFAULT.speed.dt_s


def test_a_standstill_that_creeps_back_by_centimetres_is_held_at_rest():
    n = PLAN_DEFAULT.speed.num_steps
    s, a, inf = np.full(n, 3.0), np.zeros(n), np.full(n, np.inf)
    bounds = SpeedBounds(-inf, inf, -inf, inf, *[np.zeros(n)] * 4, decisions={})
    v_cap = np.full(n, 10.0)
    assert speed_problems(s, np.full(n, -0.06), a, bounds, v_cap, PLAN_DEFAULT) == []
    problems = speed_problems(s, np.full(n, -0.3), a, bounds, v_cap, PLAN_DEFAULT)
    assert any("negative speed" in p for p in problems)


def test_the_speed_reference_keeps_the_comfort_limits():
    arc = np.arange(0.0, 80.0, 0.5)
    kappa = 0.25 * np.clip((arc - 30.0) / 8.0, 0.0, 1.0)  # a clothoid into a 4 m radius
    v = comfort_speed(arc, kappa, LIM)
    assert (v**2 * kappa <= LIM.a_lat_comfort_mps2 + 1e-9).all()
    assert (v * kappa <= LIM.yaw_rate_comfort_radps + 1e-9).all()
    ramp = (arc > 30.5) & (arc < 37.5)
    assert (v[ramp] ** 2 * 0.25 / 8.0 <= LIM.yaw_accel_comfort_radps2 + 1e-6).all()
    # The anticipated reference reaches every lower value ahead at the deceleration,
    # the backward recursion it replaces (v_i = min(v_i, sqrt(v_{i+1}^2 + 2 d ds))).
    out = anticipate(np.minimum(v, 13.9), arc, 1.0)
    want = np.minimum(v, 13.9)
    for i in range(len(want) - 2, -1, -1):
        want[i] = min(want[i], np.sqrt(want[i + 1] ** 2 + 2.0 * (arc[i + 1] - arc[i])))
    np.testing.assert_allclose(out, want, atol=1e-9)


def _drive(v_mps: np.ndarray) -> np.ndarray:
    """Positions (T,) of a reference driven from 0 as approach() measures it."""
    return np.concatenate([[0.0], np.cumsum(v_mps[:-1] * DT)])


def test_the_reference_ramps_down_onto_a_stop_fence_at_the_deceleration():
    n, fence, decel = 100, 60.0, 2.0
    out = approach(np.full(n, 12.0), np.full(n, fence), DT, decel)
    s = _drive(out)
    assert s.max() <= fence + 0.05 and out[-1] < 0.5  # at rest on the fence, not past it
    assert (np.diff(out) <= 1e-12).all()  # one braking ramp, no stop short of the fence
    assert out[0] == 12.0  # 60 m before the fence: the reference itself
    gap = fence - s
    assert (out <= np.sqrt(2.0 * decel * np.maximum(gap, 0.0)) + 1e-9).all()


def test_the_reference_follows_a_lead_car_at_its_speed():
    n = 150
    upper = 20.0 + 8.0 * np.arange(n) * DT  # a bound 20 m ahead moving at 8 m/s
    out = approach(np.full(n, 12.0), upper, DT, 1.0)
    assert (_drive(out) <= upper + 0.05).all()
    # the last step too (it has no next one: the bound keeps the speed it had)
    assert out[-2] == pytest.approx(8.0, abs=0.3)
    assert out[-1] == pytest.approx(8.0, abs=0.3)
    unbounded = approach(np.full(n, 12.0), np.full(n, np.inf), DT, 1.0)
    np.testing.assert_array_equal(unbounded, 12.0)


def test_the_limits_reach_is_the_hardest_jerk_limited_braking_and_acceleration():
    n = 60
    reach = limits_reach(10.0, 0.0, PLAN_DEFAULT, n)
    # Braking: jerk -4 m/s^3 to -6 m/s^2 (1.5 s, 12.75 m, 5.5 m/s left), then -6 m/s^2
    # to rest (5.5^2 / 12 m): 15.27 m in all.
    assert reach.s_min_m[-1] == pytest.approx(12.75 + 5.5**2 / 12.0, abs=0.1)
    assert reach.v_min_mps[15] == pytest.approx(5.5, abs=1e-6)
    assert (np.diff(reach.v_min_mps) <= 0).all() and reach.v_min_mps[-1] == 0.0
    decel = np.diff(reach.v_min_mps)[:14] / DT
    assert (decel >= LIM.a_min_mps2 - 1e-9).all()
    # Acceleration: +2 m/s^2 after a 0.5 s jerk ramp, up to the hard speed cap.
    v_up = np.diff(reach.s_max_m) / DT
    assert (np.diff(v_up) <= LIM.a_max_mps2 * DT + 1e-9).all()
    assert v_up.max() <= LIM.v_max_mps and reach.s_max_m[-1] > 10.0 * (n - 1) * DT
    # an ego over the cap is not pulled down by it: it keeps its speed
    fast = limits_reach(LIM.v_max_mps + 2.0, 0.0, PLAN_DEFAULT, n)
    assert np.diff(fast.s_max_m)[-1] / DT == pytest.approx(LIM.v_max_mps + 2.0)


def test_interval_min_reads_the_lowest_knot_between_interpolated_ends():
    arc = np.array([0.0, 1.0, 2.0, 3.0, 4.0])
    values = np.array([5.0, 4.0, 1.0, 4.0, 5.0])
    lo, hi = np.array([0.0, 0.5, 2.5, 3.5]), np.array([0.5, 2.5, 3.0, 4.0])
    # [0, 0.5]: the ends 5 and 4.5; [0.5, 2.5]: knot 2's 1; [2.5, 3]: the end at 2.5
    # reads 2.5; [3.5, 4]: the end at 3.5 reads 4.5
    np.testing.assert_allclose(interval_min(arc, values, lo, hi), [4.5, 1.0, 2.5, 4.5])


def test_the_gap_to_a_fence_shrinks_to_what_a_comfortable_stop_leaves():
    speed = PLAN_DEFAULT.speed
    full, least = speed.stop_gap_m, speed.stop_gap_min_m
    assert fence_gap(np.inf, 10.0, 0.0, PLAN_DEFAULT) == full
    assert fence_gap(40.0, 10.0, 0.0, PLAN_DEFAULT) == full  # a 3 m/s^2 stop needs 20.4 m
    # Handed over 2.84 m behind a car standing at a red light, creeping up at 1.85 m/s
    # and braking at 1.57 m/s^2 (random episode 0): the full gap was out of every reach.
    v0, a0, room = 1.85, -1.57, 2.84
    comfortable = stop_distance(v0, a0, LIM.stop_decel_mps2, LIM)
    assert room - comfortable < full
    gap = fence_gap(room, v0, a0, PLAN_DEFAULT)
    assert least < gap < full
    assert room - gap == pytest.approx(comfortable)  # where the stop ends, no room beyond
    # Where even the smallest gap leaves too little for a comfortable stop: the smallest.
    assert fence_gap(5.0, 10.0, 0.0, PLAN_DEFAULT) == least
