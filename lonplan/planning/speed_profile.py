"""The speed profile's reference, what the limits let it reach, and its checks.

Pure functions of arrays that :class:`lonplan.planning.planner.Planner` composes into a
cycle's speed QP (DESIGN section 10): the comfortable speed along the path
(:func:`comfort_speed`), lowered ahead of lower speeds (:func:`anticipate`) and read over
the stretch a step may cover (:func:`interval_min`); the reference approaching hard upper
s-bounds (:func:`approach`); the acceleration a profile starts from
(:func:`start_acceleration`); the hardest braking and strongest acceleration from the
ego's state (:func:`limits_reach`); the gap kept to a stop fence (:func:`fence_gap`); and
what a profile breaks (:func:`speed_problems`).

Shapes: n path knots, T speed steps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from lonplan.geometry import FloatArray
from lonplan.planning.config import PlanConfig, VehicleLimits
from lonplan.planning.fallback import stop_distance
from lonplan.planning.st import SpeedBounds

S_TOL_M = 5e-2
"""Slack of the checks on positions (hard s-bounds, kinematic residuals)."""
V_TOL_MPS = 5e-2
"""Slack of the checks on speeds (caps, kinematic residuals)."""
STANDSTILL_TOL_MPS = 0.1
"""An ADMM iterate's standstill creeps backwards by a few cm/s: it is clipped to rest (a
stopping QP at the iteration cap rejected for -0.06 m/s cost two more capped solves)."""
A_TOL_MPS2 = 5e-2
"""Slack of the check on the acceleration limits."""
JERK_TOL_MPS3 = 0.5
"""Slack of the check on the jerk limits (an iterate's jerk is a difference of two steps)."""


def comfort_speed(arc_m: FloatArray, kappa_1pm: FloatArray, limits: VehicleLimits) -> FloatArray:
    """(n,) the speed along the path within the comfort limits.

    Lateral acceleration (v^2 kappa), yaw rate (v kappa) and the yaw acceleration of
    curvature changes (v^2 dkappa/ds; the a kappa part is small where these speeds bind).
    """
    kappa_abs = np.maximum(np.abs(kappa_1pm), 1e-6)
    dkappa = np.gradient(kappa_1pm) / np.maximum(np.gradient(arc_m), 1e-3)
    dkappa_abs = np.maximum(np.abs(dkappa), 1e-6)
    return np.minimum.reduce(
        [
            np.sqrt(limits.a_lat_comfort_mps2 / kappa_abs),
            limits.yaw_rate_comfort_radps / kappa_abs,
            np.sqrt(limits.yaw_accel_comfort_radps2 / dkappa_abs),
        ]
    )


def interval_min(
    arc_m: FloatArray, values: FloatArray, lo_m: FloatArray, hi_m: FloatArray
) -> FloatArray:
    """(T,) minimum of per-knot values (n,) over the knots in each [lo, hi] (interpolated ends)."""
    out = np.minimum(np.interp(lo_m, arc_m, values), np.interp(hi_m, arc_m, values))
    i0 = np.searchsorted(arc_m, lo_m, side="left")
    i1 = np.searchsorted(arc_m, hi_m, side="right")
    for k in np.flatnonzero(i1 > i0):
        out[k] = min(out[k], float(values[i0[k] : i1[k]].min()))
    return out


def anticipate(v_mps: FloatArray, arc_m: FloatArray, decel_mps2: float) -> FloatArray:
    """Speeds (n,) lowered so that each lower speed ahead is reached at ``decel_mps2``."""
    # v_i^2 = min over j >= i of (v_j^2 + 2 decel (arc_j - arc_i)): a reversed running min.
    reach = v_mps**2 + 2.0 * decel_mps2 * arc_m
    lowest = np.minimum.accumulate(reach[::-1])[::-1]
    return np.sqrt(np.maximum(lowest - 2.0 * decel_mps2 * arc_m, 0.0))


def approach(
    v_ref_mps: FloatArray, upper_m: FloatArray, dt_s: float, decel_mps2: float
) -> FloatArray:
    """The speed reference (T,) lowered to approach hard upper s-bounds (T,) at ``decel``.

    A forward pass: at each step the reference is at most the bound's own speed plus
    sqrt(2 decel gap), the gap measured from the reference's own position. A stop fence
    is approached by a braking ramp, a lead car followed at its speed; the QP's cost then
    does not fight its hard bounds (which also lets OSQP converge in far fewer iterations).
    """
    out = v_ref_mps.copy()
    finite = np.isfinite(upper_m)
    if not finite[1:].any():
        return out
    upper = np.where(finite, upper_m, np.inf)
    bound_v = np.zeros(len(upper))
    both = np.flatnonzero(finite[1:] & finite[:-1])
    bound_v[both] = np.maximum((upper[both + 1] - upper[both]) / dt_s, 0.0)
    if finite[-1] and finite[-2]:  # the last step has no next one: the bound keeps its speed
        bound_v[-1] = bound_v[-2]
    s = 0.0
    for k in range(len(out)):
        if finite[k]:
            out[k] = min(out[k], bound_v[k] + math.sqrt(2.0 * decel_mps2 * max(upper[k] - s, 0.0)))
        s += out[k] * dt_s
    return out


def fence_gap(room_m: float, v0: float, a0: float, cfg: PlanConfig) -> float:
    """The gap (m) the ego's front keeps to the nearest stop fence, ``room_m`` ahead of it.

    ``stop_gap_m`` where the comfortable stop (``limits.stop_decel_mps2`` at the comfort
    jerk) from (v0, a0) ends that gap short of the fence; else the gap that this stop
    leaves, down to ``stop_gap_min_m`` (from there on the QP brakes harder, and the
    fallback chain takes over where even the limits cannot stop). The full gap is a
    margin, not a wall: an ego handed over 2.8 m behind a car that stands at a red light,
    at 1.85 m/s, stops gently 2.1 m behind it instead of by an emergency stop.

    The fence then lies where that stop ends, with no room beyond it: at the comfort jerk
    (the QP's jerk limit) the stop must start at once. Given room, an ego creeping up to a
    red light took it each cycle, and the faster it crept the more room the next cycle's
    stop left it (random episode 2, CV: from 0.2 to 3 m/s over 2 s, then too near the
    line to stop for it).

    Args:
        room_m: the fence's distance from the ego's front bumper (inf: no fence).
        v0: the ego's speed (>= 0).
        a0: its acceleration (within the limits, :func:`start_acceleration`).
        cfg: the planner's configuration.
    """
    full = cfg.speed.stop_gap_m
    if not math.isfinite(room_m):
        return full
    left = room_m - stop_distance(v0, a0, cfg.limits.stop_decel_mps2, cfg.limits)
    return min(full, max(cfg.speed.stop_gap_min_m, left))


def start_acceleration(v0: float, a_measured: float, limits: VehicleLimits) -> float:
    """The acceleration the speed profile starts from: the measured one, within the limits.

    An ego braking hard at low speed cannot ease its braking within the jerk limit before
    it stops (releasing a0 at jerk J costs a0^2 / (2 J) of speed): with v >= 0, every
    profile from the measured a0 is infeasible. A car comes to rest there with a jolt;
    the plan starts from the braking that a jerk-limited release ends at rest from
    (with a 10 % margin for the 0.1 s steps).
    """
    a0 = float(np.clip(a_measured, limits.a_min_mps2, limits.a_max_mps2))
    return max(a0, -0.9 * math.sqrt(2.0 * limits.jerk_max_mps3 * max(v0, 0.0)))


@dataclass(frozen=True)
class Reach:
    """(T,) what the limits allow: positions and speeds of the hardest braking, farthest s."""

    s_min_m: FloatArray
    v_min_mps: FloatArray
    s_max_m: FloatArray


def limits_reach(v0: float, a0: float, cfg: PlanConfig, n: int) -> Reach:
    """Hardest jerk-limited braking and strongest acceleration from (v0, a0)."""
    lim = cfg.limits
    dt = cfg.speed.dt_s
    out = []
    for a_end, jerk, v_bound in (
        (lim.a_min_mps2, lim.jerk_min_mps3, 0.0),
        (lim.a_max_mps2, lim.jerk_max_mps3, lim.v_max_mps),
    ):
        s, v = np.zeros(n), np.zeros(n)
        v[0], a = v0, a0
        for k in range(n - 1):
            a_next = max(a + jerk * dt, a_end) if jerk < 0 else min(a + jerk * dt, a_end)
            v_next = v[k] + (a + a_next) / 2 * dt
            v[k + 1] = max(v_next, 0.0) if jerk < 0 else min(v_next, max(v_bound, v0))
            s[k + 1] = s[k] + (v[k] + v[k + 1]) / 2 * dt
            a = a_next
        out.append((s, v))
    return Reach(out[0][0], out[0][1], out[1][0])


def speed_problems(
    s: FloatArray, v: FloatArray, a: FloatArray, sb: SpeedBounds, v_cap: FloatArray, cfg: PlanConfig
) -> list[str]:
    """What a speed profile breaks (hard bounds from step 1, limits); empty when fine."""
    lim = cfg.limits
    out = []
    if not (np.isfinite(s).all() and np.isfinite(v).all() and np.isfinite(a).all()):
        return ["NaN or infinite values"]
    k = np.arange(1, len(s))
    over = s[k] - sb.hard_upper_m[k]
    if (over > S_TOL_M).any():
        i = k[int(np.argmax(over))]
        out.append(
            f"passes a hard upper s-bound by {over.max():.2f} m at t = {i * cfg.speed.dt_s:.1f} s"
        )
    under = sb.hard_lower_m[k] - s[k]
    if (under > S_TOL_M).any():
        i = k[int(np.argmax(under))]
        out.append(
            f"falls behind a hard lower s-bound by {under.max():.2f} m "
            f"at t = {i * cfg.speed.dt_s:.1f} s"
        )
    h = cfg.speed.dt_s
    dv = v[1:] - v[:-1] - h * (a[:-1] + a[1:]) / 2
    ds = s[1:] - s[:-1] - h * v[:-1] - h * h * a[:-1] / 3 - h * h * a[1:] / 6
    if np.abs(dv).max() > V_TOL_MPS or np.abs(ds).max() > S_TOL_M:
        out.append(
            f"inconsistent kinematics (residuals {np.abs(ds).max():.3f} m, "
            f"{np.abs(dv).max():.3f} m/s)"
        )
    if (v < -STANDSTILL_TOL_MPS).any():
        out.append(f"negative speed {v.min():.2f} m/s")
    if (v[1:] > v_cap[1:] + V_TOL_MPS).any():
        out.append(f"speed above its cap by {(v - v_cap)[1:].max():.2f} m/s")
    if (a[1:] < lim.a_min_mps2 - A_TOL_MPS2).any() or (a[1:] > lim.a_max_mps2 + A_TOL_MPS2).any():
        out.append(f"acceleration outside [{lim.a_min_mps2}, {lim.a_max_mps2}] m/s^2")
    jerk = np.diff(a) / cfg.speed.dt_s
    if (jerk < lim.jerk_min_mps3 - JERK_TOL_MPS3).any() or (
        jerk > lim.jerk_max_mps3 + JERK_TOL_MPS3
    ).any():
        out.append(f"jerk outside [{lim.jerk_min_mps3}, {lim.jerk_max_mps3}] m/s^3")
    return out
