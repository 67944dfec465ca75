"""The closed-form comfortable stop and the shifted previous profile."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from lonplan.planning.config import VehicleLimits
from lonplan.planning.fallback import (
    comfortable_stop,
    shifted_profile,
    stop_distance,
    stop_segments,
)

LIMITS = VehicleLimits()
TIMES = np.arange(0, 12.01, 0.1)


def within_limits(v, a, limits=LIMITS, dt=0.1, tol=1e-6):
    jerk = np.diff(a) / dt
    return (
        (v >= -tol).all()
        and (a >= limits.a_min_mps2 - tol).all()
        and (a <= limits.a_max_mps2 + tol).all()
        and (jerk >= limits.jerk_min_mps3 - 1e-3).all()
        and (jerk <= limits.jerk_max_mps3 + 1e-3).all()
    )


@pytest.mark.parametrize(
    ("v0", "a0"),
    [
        (v0, a0)
        for v0, a0 in itertools.product([0.0, 0.3, 2.0, 8.0, 15.0, 20.0], [-2.0, 0.0, 1.5])
        if not (a0 < 0 and v0 < a0 * a0 / (2 * LIMITS.jerk_max_mps3))  # see the next test
    ],
)
def test_stop_ends_at_rest_within_limits(v0, a0):
    s, v, a, decel, _ = comfortable_stop(v0, a0, LIMITS, TIMES)
    assert np.isfinite(s).all() and np.isfinite(v).all() and np.isfinite(a).all()
    assert decel == LIMITS.stop_decel_mps2
    assert within_limits(v, a)
    assert (a >= -LIMITS.stop_decel_mps2 - 1e-9).all()  # never harder than the stop decel
    assert (np.diff(s) >= -1e-9).all()
    assert v[-1] == 0.0 and a[-1] == 0.0
    assert abs(v[0] - v0) < 1e-9


def test_braking_ego_that_would_stop_while_releasing_stops_with_an_acceleration_step():
    # 0.3 m/s at -2 m/s^2: releasing the brake at the jerk limit loses 0.33 m/s.
    _, v, a, _, _ = comfortable_stop(0.3, -2.0, LIMITS, TIMES)
    k = int(np.argmax(v == 0.0))
    assert 0 < k and (v[k:] == 0).all() and (a[k:] == 0).all()
    assert within_limits(v[:k], a[:k]) and (np.diff(a[:k]) > 0).all()


def test_stop_profile_is_exact_kinematics():
    """Speed is the integral of acceleration (piecewise-constant jerk, closed form)."""
    t = np.linspace(0, 8, 8001)
    s, v, a, _, _ = comfortable_stop(12.0, 0.5, LIMITS, t)
    np.testing.assert_allclose(np.diff(v), (a[1:] + a[:-1]) / 2 * np.diff(t), atol=1e-6)
    np.testing.assert_allclose(np.diff(s), (v[1:] + v[:-1]) / 2 * np.diff(t), atol=1e-6)


def test_slow_ego_stops_with_a_lower_peak():
    seg = stop_segments(0.5, 0.0, 3.0, LIMITS.jerk_min_mps3, LIMITS.jerk_max_mps3)
    peak = -sum(d * j for d, j in seg[:1])  # the first ramp ends at -peak
    assert 0 < peak < 3.0
    assert seg[1][0] == pytest.approx(0.0)


def test_stop_before_a_line_raises_the_deceleration_only_as_needed():
    free = stop_distance(15.0, 0.0, LIMITS.stop_decel_mps2, LIMITS)
    stop = comfortable_stop(15.0, 0.0, LIMITS, TIMES, stop_within_m=free - 8.0)
    s, v, a, decel, jerk = stop
    assert LIMITS.stop_decel_mps2 < decel <= LIMITS.emergency_decel_mps2
    assert jerk == -LIMITS.jerk_min_mps3
    assert stop.describe(LIMITS) == f"emergency stop at {decel:.1f} m/s^2"
    assert s[-1] <= free - 8.0 + 1e-3
    assert within_limits(v, a)
    assert comfortable_stop(15.0, 0.0, LIMITS, TIMES).describe(LIMITS) == (
        f"comfortable stop at {LIMITS.stop_decel_mps2:.1f} m/s^2"
    )
    # A line too close for the emergency deceleration: the hardest allowed stop, braking at
    # the emergency jerk (at the comfort jerk it would stop metres further on).
    stop = comfortable_stop(15.0, 0.0, LIMITS, TIMES, stop_within_m=5.0)
    s, v, a, decel, jerk = stop
    assert decel == LIMITS.emergency_decel_mps2 and s[-1] > 5.0
    assert jerk == LIMITS.emergency_jerk_mps3
    assert stop.describe(LIMITS) == (
        f"emergency stop at {decel:.1f} m/s^2, jerk {LIMITS.emergency_jerk_mps3:.0f} m/s^3"
    )
    assert within_limits(v, a, LIMITS.at_emergency_jerk()) and not within_limits(v, a)
    at_comfort_jerk = stop_distance(15.0, 0.0, LIMITS.emergency_decel_mps2, LIMITS)
    assert s[-1] < at_comfort_jerk - 3.0


def test_shifted_profile_rebases_and_extends_with_a_stop():
    t_prev = np.arange(81) * 0.1
    v_prev = np.full(81, 10.0)
    s_prev = 10.0 * t_prev
    s, v, a = shifted_profile(t_prev, s_prev, v_prev, np.zeros(81), 0.5, t_prev, LIMITS)
    assert s[0] == pytest.approx(0.0) and v[0] == pytest.approx(10.0)
    np.testing.assert_allclose(s[:70], 10.0 * t_prev[:70], atol=1e-9)
    assert (v[-5:] < 10.0).all() and within_limits(v, a)
