"""Speed profiles of the fallback chain: the comfortable stop, and the previous plan shifted.

Comfortable stop (closed form). A piecewise-constant-jerk profile from (v0, a0): ramp the
acceleration to -P at the jerk limit, hold -P, ramp back to 0 at the jerk limit so that the
speed reaches 0 exactly when the acceleration does. The peak deceleration is P = D (the
stop deceleration) when the speed allows; for a slow ego the hold vanishes and P solves
``v0 + (a0^2 - P^2) / (2 |j_min|) - P^2 / (2 j_max) = 0``, i.e.
``P^2 = (v0 + a0^2 / (2 |j_min|)) / (1 / (2 |j_min|) + 1 / (2 j_max))``. An ego already
braking harder than D first eases off to -D (this costs a0^2 / (2 j_max) of speed whatever
D is); if even releasing the brake at the jerk limit would stop it, the profile releases
and stops where the speed reaches 0 (the acceleration then steps to 0). With a stop line at
distance d ahead (a blocking obstacle), D is raised from ``stop_decel_mps2`` towards
``emergency_decel_mps2`` (bisection on the closed-form stopping distance) until the stop
ends before it, if it can; if it cannot, the stop brakes at ``emergency_decel_mps2`` with
the jerk range widened to ``emergency_jerk_mps3`` (the comfort jerk takes 1.5 s to build
6 m/s^2), to end as short of the line as it can.

Previous plan. The last plan's (s, v, a) at times ``t + elapsed``, with s re-based to 0 now;
past its horizon it continues with the comfortable stop from its last state.

Shapes: T samples.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from lonplan.geometry import FloatArray
from lonplan.planning.config import VehicleLimits

Segments = list[tuple[float, float]]  # (duration s, jerk m/s^3)


class StopProfile(NamedTuple):
    """A stop's (s, v, a) (T,), its peak deceleration and the braking jerk it ramps with."""

    s_m: FloatArray
    v_mps: FloatArray
    a_mps2: FloatArray
    decel_mps2: float
    jerk_mps3: float

    def describe(self, limits: VehicleLimits) -> str:
        """The reason's words: a comfortable or an emergency stop, and a widened jerk."""
        if self.decel_mps2 <= limits.stop_decel_mps2:
            return f"comfortable stop at {self.decel_mps2:.1f} m/s^2"
        text = f"emergency stop at {self.decel_mps2:.1f} m/s^2"
        if self.jerk_mps3 > -limits.jerk_min_mps3:
            text += f", jerk {self.jerk_mps3:.0f} m/s^3"
        return text


def _ramp_dv(a0: float, peak: float, j_min: float, j_max: float) -> float:
    """Speed change of the ramp a0 -> -peak plus the ramp -peak -> 0."""
    if a0 >= -peak:
        first = (a0 * a0 - peak * peak) / (2 * -j_min)
    else:
        first = (peak * peak - a0 * a0) / (2 * j_max)
    return first - peak * peak / (2 * j_max)


def stop_segments(v0: float, a0: float, decel: float, j_min: float, j_max: float) -> Segments:
    """Jerk segments of the comfortable stop from (v0 >= 0, a0) with peak deceleration <= decel."""
    v0 = max(v0, 0.0)
    if v0 <= 1e-9 and abs(a0) <= 1e-9:
        return []
    peak = decel
    rest = v0 + _ramp_dv(a0, peak, j_min, j_max)
    if rest < 0:
        if a0 < 0 and v0 < a0 * a0 / (2 * j_max):
            return [(-a0 / j_max, j_max)]  # releasing the brake stops it: clamp at v = 0
        peak = math.sqrt((v0 + a0 * a0 / (2 * -j_min)) / (1 / (2 * -j_min) + 1 / (2 * j_max)))
        rest = 0.0
    first = (a0 + peak) / -j_min if a0 >= -peak else (-peak - a0) / j_max
    jerk1 = j_min if a0 >= -peak else j_max
    return [(first, jerk1), (rest / peak, 0.0), (peak / j_max, j_max)]


def evaluate_segments(
    v0: float, a0: float, segments: Segments, times_s: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(s, v, a) (T,) of a jerk profile from (0, v0, a0) at times; held at rest once v <= 0."""
    t = np.asarray(times_s, dtype=np.float64)
    s, v, a = np.zeros(len(t)), np.full(len(t), v0), np.full(len(t), a0)
    s0, vk, ak, start = 0.0, v0, a0, 0.0
    done = np.zeros(len(t), dtype=bool)
    for duration, jerk in segments:
        end = start + duration
        m = (t >= start) & (t <= end) & ~done
        tau = t[m] - start
        s[m] = s0 + vk * tau + ak * tau**2 / 2 + jerk * tau**3 / 6
        v[m] = vk + ak * tau + jerk * tau**2 / 2
        a[m] = ak + jerk * tau
        done |= m
        s0 = s0 + vk * duration + ak * duration**2 / 2 + jerk * duration**3 / 6
        vk = vk + ak * duration + jerk * duration**2 / 2
        ak = ak + jerk * duration
        start = end
    # After the last segment: at rest if the profile stopped, else constant acceleration.
    m = ~done
    tau = t[m] - start
    if segments:
        vk, ak = max(vk, 0.0), 0.0
    s[m] = s0 + vk * tau + ak * tau**2 / 2
    v[m] = vk + ak * tau
    a[m] = ak
    stopped = np.flatnonzero(v <= 1e-9)
    if len(stopped):
        k = stopped[0]
        s[k:], v[k:], a[k:] = s[k], 0.0, 0.0
    return s, v, a


def stop_distance(v0: float, a0: float, decel: float, limits: VehicleLimits) -> float:
    """Distance the comfortable stop with peak ``decel`` needs."""
    seg = stop_segments(v0, a0, decel, limits.jerk_min_mps3, limits.jerk_max_mps3)
    total = sum(d for d, _ in seg)
    s, _, _ = evaluate_segments(v0, a0, seg, np.array([total + 1e-6]))
    return float(s[-1])


def comfortable_stop(
    v0: float,
    a0: float,
    limits: VehicleLimits,
    times_s: FloatArray,
    stop_within_m: float = math.inf,
) -> StopProfile:
    """The comfortable stop's (s, v, a) (T,), or, before a line, the stop that ends short of it.

    Args:
        v0: the ego's speed now (>= 0).
        a0: its acceleration now (clipped to the limits).
        limits: the ego's limits (stop and emergency decelerations, jerk range).
        times_s: (T,) sample times from 0.
        stop_within_m: stop before this distance if the emergency deceleration allows.
    """
    a0 = float(np.clip(a0, limits.a_min_mps2, limits.a_max_mps2))
    v0 = max(float(v0), 0.0)
    decel = limits.stop_decel_mps2
    if math.isfinite(stop_within_m) and stop_distance(v0, a0, decel, limits) > stop_within_m:
        lo, hi = decel, limits.emergency_decel_mps2
        if stop_distance(v0, a0, hi, limits) > stop_within_m:
            # Not even so does it end short: brake at once, at the emergency jerk.
            limits = limits.at_emergency_jerk()
            decel = hi
        else:
            for _ in range(40):
                mid = (lo + hi) / 2
                lo, hi = (
                    (mid, hi) if stop_distance(v0, a0, mid, limits) > stop_within_m else (lo, mid)
                )
            decel = hi
    seg = stop_segments(v0, a0, decel, limits.jerk_min_mps3, limits.jerk_max_mps3)
    s, v, a = evaluate_segments(v0, a0, seg, times_s)
    return StopProfile(s, v, a, decel, -limits.jerk_min_mps3)


def shifted_profile(
    t_prev_s: FloatArray,
    s_prev_m: FloatArray,
    v_prev_mps: FloatArray,
    a_prev_mps2: FloatArray,
    elapsed_s: float,
    times_s: FloatArray,
    limits: VehicleLimits,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The previous plan's (s, v, a) at ``times_s + elapsed_s``, s re-based to 0 now.

    Past the previous horizon the profile continues with the comfortable stop from its
    last state.
    """
    tq = np.asarray(times_s, dtype=np.float64) + elapsed_s
    end = float(t_prev_s[-1])
    s = np.interp(tq, t_prev_s, s_prev_m)
    v = np.interp(tq, t_prev_s, v_prev_mps)
    a = np.interp(tq, t_prev_s, a_prev_mps2)
    past = tq > end
    if past.any():
        s_stop, v_stop, a_stop, _, _ = comfortable_stop(
            float(v_prev_mps[-1]), float(a_prev_mps2[-1]), limits, tq[past] - end
        )
        s[past] = float(s_prev_m[-1]) + s_stop
        v[past], a[past] = v_stop, a_stop
    s0 = float(np.interp(elapsed_s, t_prev_s, s_prev_m))
    return s - s0, v, a
