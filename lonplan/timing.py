"""Timing of a predicted path: one jerk-limited degree of freedom along arc length (ruckig).

LaneOccupancyNet says *where* an actor will be within the horizon, not *when*. This module
turns a path and a reach (where the actor's center is at the horizon) into a trajectory
sampled at ``dt_s``: from the actor's current speed and acceleration along the path to the
reach at the horizon, within the speed cap of the stretch and the acceleration and jerk
limits of the actor's kind (:class:`lonplan.config.TimingConfig`), never reversing
(``min_velocity = 0``). DESIGN section 9.

How the profile is chosen. Ruckig's offline ``calculate`` with one DOF: from
(s0, v0, a0) to the target (s_T, v_T, 0) with ``minimum_duration`` = the reach time T, so
the profile arrives at s_T exactly at T when the limits allow. The target speed is the one
a constant-acceleration profile would have, v_T = clip(2 (s_T - s0) / T - v0, 0, v_cap);
if ruckig finds no profile of duration T with it (a blocked interval), v_cap, 0 and the
mean speed are tried in turn. Ruckig's intermediate waypoints need its cloud service and
are not used.

When the reach cannot be reached within the limits in T, the trajectory is clamped and
says so (``reach_clamped``): too far -> the fastest profile (it stops short of the reach at
T); too near (closer than the actor can stop, or behind it) -> the firmest allowed brake to
a stop, which ends beyond the reach. The target is never behind the current position.

Other choices:

- The speed cap is the minimum over the nominal profile's stretch (current position to its
  target plus half a length; the early and late profiles share it, so that the three stay
  ordered) of ``speed_limit_factor`` x the lane speed limit (the kind's
  ``max_speed_mps`` where the map has none) and sqrt(a_lat_max / |kappa|); it is never
  below the actor's current speed along the path, so that ruckig does not brake at t = 0
  for a car driving a little over the limit (the reach still sets where it is at T).
- The current speed and acceleration are the state's, projected on the path's tangent at
  the actor's projection; speed is floored at 0 and acceleration clipped to the limits.
- Positions follow the path centerline plus the actor's current lateral offset, which
  decays smoothly to 0 over max(``lateral_settle_min_m``, v0 x ``lateral_settle_s``) of
  travel (a lane change onto a neighbour lane's path); heading is the path's tangent plus
  the offset's slope. Beyond the centerline's end the path is extended straight.
- Samples are evaluated from ruckig's piecewise-constant-jerk profile in one vectorized
  pass (checked against ``Trajectory.at_time`` in the tests); past the profile's end the
  final state is held at constant speed, as ruckig does.

Shapes: S stations along a path, T timesteps.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import ruckig

from lonplan.config import TIMING_DEFAULT, KinematicLimits, TimingConfig
from lonplan.errors import ConfigError, SceneError
from lonplan.geometry import FloatArray
from lonplan.predictors.path_occupancy import ActorState

_REACH_TOL_M = 0.05  # a profile within this of its target at T reaches it
_DURATION_TOL_S = 1e-6


@dataclass(frozen=True, eq=False)
class TimedTrajectory:
    """A timed trajectory of one actor along one path (or one mode of a mixture).

    Attributes:
        actor_id: the actor.
        probability: probability of the path (or mode) it follows, in [0, 1].
        t_s: (T,) times from 0 (now) to the horizon, evenly spaced.
        s_m: (T,) arc length travelled along the path (0 now).
        xy_m: (T,2) center position in the world frame.
        heading_rad: (T,) heading.
        v_mps: (T,) speed along the path (>= 0).
        a_mps2: (T,) acceleration along the path.
        length_m / width_m: footprint size.
        early: the fast profile to the farther reach (bracket 0.2), or None.
        late: the slow profile to the nearer reach (bracket 0.8), or None.
        reach_clamped: the target could not be reached at its time within the limits; the
            trajectory is the closest the limits allow (see the module docstring).
        target_s_m: the target arc length (from now) the profile was asked to reach, NaN
            where it was not built by :func:`time_along`.
        speed_cap_mps: the speed cap used (inf where not built by :func:`time_along`).
        lane_ids: the lanes of the path, where it follows a map's lanes (empty otherwise);
            the planner reads the actor's right of way at junctions from them.
        lane_start_s_m: (len(lane_ids),) arc length (from now, as ``s_m``) where each lane
            begins: <= 0 for the lane the actor is on.
    """

    actor_id: str
    probability: float
    t_s: FloatArray = field(repr=False)
    s_m: FloatArray = field(repr=False)
    xy_m: FloatArray = field(repr=False)
    heading_rad: FloatArray = field(repr=False)
    v_mps: FloatArray = field(repr=False)
    a_mps2: FloatArray = field(repr=False)
    length_m: float
    width_m: float
    early: TimedTrajectory | None = field(default=None, repr=False)
    late: TimedTrajectory | None = field(default=None, repr=False)
    reach_clamped: bool = False
    target_s_m: float = math.nan
    speed_cap_mps: float = math.inf
    lane_ids: tuple[str, ...] = ()
    lane_start_s_m: FloatArray = field(default_factory=lambda: np.empty(0), repr=False)

    def __post_init__(self) -> None:
        n = len(self.t_s)
        where = f"TimedTrajectory of {self.actor_id!r}"
        starts = np.asarray(self.lane_start_s_m, dtype=np.float64)
        if starts.shape != (len(self.lane_ids),) or not np.isfinite(starts).all():
            raise ValueError(
                f"{where}: lane_start_s_m must be {len(self.lane_ids)} finite values (one per "
                f"lane id), got shape {starts.shape}"
            )
        object.__setattr__(self, "lane_ids", tuple(self.lane_ids))
        object.__setattr__(self, "lane_start_s_m", starts)
        for name, shape in (
            ("t_s", (n,)),
            ("s_m", (n,)),
            ("xy_m", (n, 2)),
            ("heading_rad", (n,)),
            ("v_mps", (n,)),
            ("a_mps2", (n,)),
        ):
            value = np.asarray(getattr(self, name), dtype=np.float64)
            if value.shape != shape:
                raise ValueError(f"{where}: {name} must have shape {shape}, got {value.shape}")
            if not np.isfinite(value).all():
                raise ValueError(f"{where}: {name} has NaN or infinite values")
            object.__setattr__(self, name, value)  # frozen: float64 copies, set once here
        if n < 1 or (np.diff(self.t_s) <= 0).any():
            raise ValueError(f"{where}: t_s must be non-empty and strictly increasing")
        if not 0.0 <= self.probability <= 1.0:
            raise ValueError(f"{where}: probability must be in [0, 1], got {self.probability}")
        if not (self.length_m > 0 and self.width_m > 0):
            raise ValueError(f"{where}: length_m and width_m must be > 0")

    @property
    def horizon_s(self) -> float:
        """The last sample's time."""
        return float(self.t_s[-1])

    @property
    def jerk_mps3(self) -> FloatArray:
        """(T-1,) jerk between consecutive samples (finite differences of ``a_mps2``)."""
        return np.diff(self.a_mps2) / np.diff(self.t_s)


@dataclass(frozen=True)
class PathGeometry:
    """A centerline prepared for lookups: stations without repeats, unwrapped headings.

    Attributes:
        s: (S,) stations; xy: (S,2) points; seg_heading / seg_mid_s: (S-1,) each
        segment's unwrapped heading and middle station.
    """

    s: FloatArray  # (S,)
    xy: FloatArray  # (S,2)
    seg_heading: FloatArray  # (S-1,) unwrapped
    seg_mid_s: FloatArray  # (S-1,)

    @classmethod
    def make(cls, centerline_m: FloatArray, stations_s_m: FloatArray) -> PathGeometry:
        xy = np.asarray(centerline_m, dtype=np.float64)
        s = np.asarray(stations_s_m, dtype=np.float64)
        if xy.ndim != 2 or xy.shape[1] != 2 or s.shape != (len(xy),):
            raise SceneError(
                f"centerline_m must be (S,2) and stations_s_m (S,), got {xy.shape} and {s.shape}"
            )
        if not (np.isfinite(xy).all() and np.isfinite(s).all()):
            raise SceneError("centerline_m and stations_s_m must be finite")
        if (np.diff(s) < 0).any():
            raise SceneError("stations_s_m must be non-decreasing")
        keep = np.concatenate([[True], np.diff(s) > 1e-9])
        s, xy = s[keep], xy[keep]
        if len(s) < 2:
            raise SceneError("the centerline needs a positive length (two distinct stations)")
        d = np.diff(xy, axis=0)
        heading = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
        return cls(s, xy, heading, 0.5 * (s[:-1] + s[1:]))

    def heading_at(self, s_m: FloatArray) -> FloatArray:
        """Tangent heading (unwrapped) at arc lengths, interpolated between segments."""
        return np.interp(s_m, self.seg_mid_s, self.seg_heading)

    def curvature(self, s_m: FloatArray, window_m: float) -> FloatArray:
        """|kappa| at arc lengths: heading change over +- ``window_m`` (clamped at the ends)."""
        lo = np.clip(s_m - window_m, self.s[0], self.s[-1])
        hi = np.clip(s_m + window_m, self.s[0], self.s[-1])
        span = np.maximum(hi - lo, 1e-6)
        return np.abs(self.heading_at(hi) - self.heading_at(lo)) / span

    def point_at(self, s_m: FloatArray) -> FloatArray:
        """(Q,2) centerline points; past either end, straight along the end tangent."""
        x = np.interp(s_m, self.s, self.xy[:, 0])
        y = np.interp(s_m, self.s, self.xy[:, 1])
        out = np.stack([x, y], axis=1)
        for end, idx, sign in ((self.s[-1], -1, 1.0), (self.s[0], 0, -1.0)):
            beyond = sign * (s_m - end) > 0
            if beyond.any():
                h = self.seg_heading[idx]
                out[beyond] = self.xy[idx] + (s_m[beyond] - end)[:, None] * np.array(
                    [math.cos(h), math.sin(h)]
                )
        return out

    def project(self, xy_m: FloatArray) -> tuple[float, float]:
        """Arc length of the nearest point to ``xy_m`` and the signed lateral offset (left +)."""
        a, b = self.xy[:-1], self.xy[1:]
        d = b - a
        seg_len2 = np.einsum("ij,ij->i", d, d)
        u = np.clip(np.einsum("ij,ij->i", xy_m - a, d) / seg_len2, 0.0, 1.0)
        foot = a + u[:, None] * d
        dist2 = np.einsum("ij,ij->i", xy_m - foot, xy_m - foot)
        i = int(np.argmin(dist2))
        s0 = float(self.s[i] + u[i] * (self.s[i + 1] - self.s[i]))
        rel = xy_m - foot[i]
        cross = float(d[i, 0] * rel[1] - d[i, 1] * rel[0]) / math.sqrt(seg_len2[i])
        return s0, cross


@dataclass(frozen=True)
class _Profile:
    """s(t), v(t), a(t) of one ruckig profile and whether its target was clamped."""

    s: FloatArray
    v: FloatArray
    a: FloatArray
    clamped: bool
    speed_cap_mps: float


class _Solver:
    """Ruckig objects for one-DOF profiles, reused across the calls of one timing."""

    def __init__(self) -> None:
        self.otg = ruckig.Ruckig(1)
        self.inp = ruckig.InputParameter(1)
        self.traj = ruckig.Trajectory(1)

    def ramp(
        self,
        state: tuple[float, float, float],
        v_target: float,
        v_cap: float,
        limits: tuple[float, float, float],
    ) -> ruckig.Trajectory:
        """The time-optimal change from ``state`` (s, v, a) to speed ``v_target`` at a = 0.

        Ruckig's velocity interface (offline ``calculate``, one DOF) within ``limits``
        (accel, decel, jerk), ``max_velocity = v_cap`` and ``min_velocity = 0``.
        """
        inp = self.inp
        inp.control_interface = ruckig.ControlInterface.Velocity
        inp.current_position = [state[0]]
        inp.current_velocity = [state[1]]
        inp.current_acceleration = [state[2]]
        inp.target_velocity = [v_target]
        inp.target_acceleration = [0.0]
        inp.max_velocity = [v_cap]
        inp.min_velocity = [0.0]
        inp.max_acceleration = [limits[0]]
        inp.min_acceleration = [-limits[1]]
        inp.max_jerk = [limits[2]]
        try:
            result = self.otg.calculate(inp, self.traj)
        except ruckig.RuckigError as err:  # not expected for valid limits
            raise SceneError(
                f"ruckig: no speed ramp from {state} to {v_target} m/s: {err}"
            ) from err
        if result not in (ruckig.Result.Working, ruckig.Result.Finished):
            raise SceneError(f"ruckig: no speed ramp from {state} to {v_target} m/s ({result})")
        return self.traj


def sample_profile(traj: ruckig.Trajectory, t_s: FloatArray) -> tuple[FloatArray, ...]:
    """(s, v, a) of a one-DOF ruckig trajectory at times (T,), in one vectorized pass.

    Phases (the brake pre-profile, then the seven constant-jerk phases) are integrated in
    closed form; past the end the final state continues at constant acceleration, as
    ``Trajectory.at_time`` does. Falls back to ``at_time`` per sample for profiles with a
    final acceleration phase (targets outside the limits; not produced here).
    """
    prof = traj.profiles[0][0]
    accel = getattr(prof, "accel", None)
    if accel is not None and accel.duration > 0:
        rows = [traj.at_time(float(t)) for t in t_s]
        return tuple(np.array([r[i][0] for r in rows]) for i in range(3))
    durations, jerks, p0, v0, a0 = [], [], [], [], []
    brake = prof.brake
    if brake.duration > 0:
        for i in range(2):
            if brake.t[i] > 0:
                durations.append(brake.t[i])
                jerks.append(brake.j[i])
                p0.append(brake.p[i])
                v0.append(brake.v[i])
                a0.append(brake.a[i])
    for i in range(7):
        durations.append(prof.t[i])
        jerks.append(prof.j[i])
        p0.append(prof.p[i])
        v0.append(prof.v[i])
        a0.append(prof.a[i])
    # The final state continues with constant acceleration (jerk 0) for ever.
    durations.append(math.inf)
    jerks.append(0.0)
    p0.append(prof.p[7])
    v0.append(prof.v[7])
    a0.append(prof.a[7])
    starts = np.concatenate([[0.0], np.cumsum(durations[:-1])])
    phase = np.clip(np.searchsorted(starts, t_s, side="right") - 1, 0, len(starts) - 1)
    dt = t_s - starts[phase]
    j, a, v, p = (np.asarray(x)[phase] for x in (jerks, a0, v0, p0))
    return (
        p + dt * (v + dt * (a / 2 + dt * j / 6)),
        v + dt * (a + dt * j / 2),
        a + dt * j,
    )


def _speed_cap(
    geometry: PathGeometry,
    s_lo: float,
    s_hi: float,
    speed_limit_mps: FloatArray | None,
    stations_s_m: FloatArray,
    limits: KinematicLimits,
    v0: float,
    config: TimingConfig,
) -> float:
    """Minimum over [s_lo, s_hi] of the (scaled) lane speed limit and the curve speed."""
    cap = limits.max_speed_mps
    if speed_limit_mps is not None:
        lim = np.asarray(speed_limit_mps, dtype=np.float64)
        on = (stations_s_m >= s_lo - 1e-9) & (stations_s_m <= s_hi + 1e-9) & np.isfinite(lim)
        # The station just before the stretch tells which lane the stretch starts on.
        before = np.flatnonzero((stations_s_m <= s_lo) & np.isfinite(lim))
        values = lim[on]
        if len(before):
            values = np.append(values, lim[before[-1]])
        if len(values):
            cap = min(cap, config.speed_limit_factor * float(values.min()))
    grid = np.arange(s_lo, max(s_hi, s_lo) + 1.0, 1.0)
    kappa = float(geometry.curvature(grid, config.curvature_window_m).max())
    if kappa > 1e-9:
        cap = min(cap, math.sqrt(limits.max_lat_accel_mps2 / kappa))
    return max(cap, v0, config.min_speed_cap_mps)


def _root(
    f: Callable[[float], float], a: float, b: float, fa: float, fb: float, tol: float = 1e-6
) -> float:
    """A root of increasing ``f`` in [a, b] with f(a) < 0 < f(b): regula falsi (Illinois).

    Superlinear on smooth f, and the bracket always holds the root; stops when |f| < tol
    (metres here) or the bracket is narrower than ``tol``.
    """
    side = 0
    x = a
    for _ in range(100):
        x = b - fb * (b - a) / (fb - fa)
        fx = f(x)
        if abs(fx) < tol or b - a < tol:
            return x
        if fx < 0:
            a, fa = x, fx
            if side == -1:
                fb /= 2.0
            side = -1
        else:
            b, fb = x, fx
            if side == 1:
                fa /= 2.0
            side = 1
    return x


def _profiles(
    solver: _Solver,
    state: tuple[float, float, float],
    targets_s: list[float],
    reach_time_s: float,
    v_cap: float,
    limits: KinematicLimits,
    t_s: FloatArray,
) -> list[_Profile]:
    """One profile per target: change speed to v_c and hold it, s(reach_time_s) = target.

    s(T) grows with v_c, so each v_c is found by regula falsi on [0, cap]. All targets
    share one set of limits, the comfortable ones if they reach every target, else the
    maximum ones: with one start and one set of limits the profiles are ordered like their
    targets at every time (a higher v_c is never slower). A target out of the maximum
    limits' reach is clamped: v_c = 0 (the firmest allowed stop) or v_c = cap (the fastest
    allowed run).

    With the comfortable jerk limit j (the smaller one; used for both levels' start so that
    they start alike), an actor at v0 accelerating at a0 > 0 cannot avoid reaching
    v0 + a0^2 / (2 j): the cap is raised to that. One decelerating at a0 < 0 would pass
    below 0 (reverse) unless a0 >= -sqrt(2 j v0): a0 is raised to that (it stops).
    """
    levels = (
        (limits.comfort_accel_mps2, limits.comfort_decel_mps2, limits.comfort_jerk_mps3),
        (limits.max_accel_mps2, limits.max_decel_mps2, limits.max_jerk_mps3),
    )
    s0, v0, a0 = state
    jerk = min(b[2] for b in levels)
    cap = max(v_cap, v0 + max(a0, 0.0) ** 2 / (2.0 * jerk))
    start = (s0, v0, max(a0, -math.sqrt(2.0 * jerk * v0)))

    def at_reach(v_c: float, bounds: tuple[float, float, float]) -> float:
        return float(solver.ramp(start, v_c, cap, bounds).at_time(reach_time_s)[0][0])

    for bounds in levels:
        lo, hi = at_reach(0.0, bounds), at_reach(cap, bounds)
        if all(lo - _REACH_TOL_M <= x <= hi + _REACH_TOL_M for x in targets_s):
            break
    out = []
    for target in targets_s:
        if target <= lo + _REACH_TOL_M:
            v_c, clamped = 0.0, target < lo - _REACH_TOL_M
        elif target >= hi - _REACH_TOL_M:
            v_c, clamped = cap, target > hi + _REACH_TOL_M
        else:

            def gap(v: float, x: float = target) -> float:
                return at_reach(v, bounds) - x

            v_c, clamped = _root(gap, 0.0, cap, lo - target, hi - target), False
        s, v, a = sample_profile(solver.ramp(start, v_c, cap, bounds), t_s)
        out.append(_Profile(s, v, a, clamped, cap))
    return out


def _check_times(horizon_s: float, dt_s: float, reach_time_s: float) -> FloatArray:
    for name, value in (("horizon_s", horizon_s), ("dt_s", dt_s), ("reach_time_s", reach_time_s)):
        if not (math.isfinite(value) and value > 0):
            raise ConfigError(f"{name} must be a finite number > 0, got {value}")
    steps = horizon_s / dt_s
    if abs(steps - round(steps)) > 1e-6 * max(1.0, steps):
        raise ConfigError(f"horizon_s ({horizon_s}) must be a multiple of dt_s ({dt_s})")
    return np.arange(round(steps) + 1, dtype=np.float64) * dt_s


def time_along(
    centerline_m: FloatArray,
    stations_s_m: FloatArray,
    state: ActorState,
    reach_s_m: float,
    horizon_s: float = 9.0,
    *,
    early_s_m: float | None = None,
    late_s_m: float | None = None,
    speed_limit_mps: FloatArray | None = None,
    reach_time_s: float | None = None,
    probability: float = 1.0,
    actor_id: str = "",
    dt_s: float = 0.1,
    config: TimingConfig = TIMING_DEFAULT,
) -> TimedTrajectory:
    """Time an actor along a path so that its center is at ``reach_s_m`` at the reach time.

    Args:
        centerline_m: (S,2) path centerline in the world frame.
        stations_s_m: (S,) arc length of each centerline point (any origin; a
            :class:`~lonplan.paths.LanePath` has 0 at the actor's projection).
        state: the actor's current state; its position is projected onto the centerline.
        reach_s_m: target arc length of the actor's center, in the stations' coordinates
            (clamped to be never behind the current projection).
        horizon_s: the last sample's time; samples every ``dt_s`` from 0.
        early_s_m: target of the early (fast, farther) profile, timed the same way into
            ``early`` (None: no early profile); raised to ``reach_s_m`` if nearer.
        late_s_m: target of the late (slow, nearer) profile, into ``late`` (None: none);
            lowered to ``reach_s_m`` if farther.
        speed_limit_mps: (S,) lane speed limit per station, NaN where unknown (None: none).
        reach_time_s: when the targets are to be reached (None: ``horizon_s``); past it the
            profile holds its final speed.
        probability: carried into the result.
        actor_id: carried into the result.
        dt_s: sample spacing.
        config: limits by actor kind and the speed-cap and lateral-offset settings.

    Returns:
        The nominal :class:`TimedTrajectory` with ``early`` and ``late`` where asked;
        ``s_m`` counts from the current projection.

    Raises:
        SceneError: a non-finite state or centerline, or a centerline of zero length.
        ConfigError: bad times, non-finite targets, or a probability outside [0, 1].
    """
    if not isinstance(state, ActorState):
        raise SceneError(f"state must be an ActorState, got {type(state).__name__}")
    for name, value in (("reach_s_m", reach_s_m), ("early_s_m", early_s_m), ("late_s_m", late_s_m)):
        if value is not None and not math.isfinite(value):
            raise ConfigError(f"{name} must be finite, got {value}")
    if not 0.0 <= probability <= 1.0:
        raise ConfigError(f"probability must be in [0, 1], got {probability}")
    reach_time = horizon_s if reach_time_s is None else reach_time_s
    t_s = _check_times(horizon_s, dt_s, reach_time)
    geometry = PathGeometry.make(centerline_m, stations_s_m)
    stations = np.asarray(stations_s_m, dtype=np.float64)
    if speed_limit_mps is not None and np.shape(speed_limit_mps) != stations.shape:
        raise ConfigError(
            f"speed_limit_mps must have shape {stations.shape}, got {np.shape(speed_limit_mps)}"
        )
    limits = config.limits_for(state.kind)
    s0, l0 = geometry.project(state.xy_m)
    along = math.cos(state.heading_rad - float(geometry.heading_at(np.array([s0]))[0]))
    v0 = max(0.0, state.speed_mps * along)
    a0 = min(max(state.accel_mps2 * along, -limits.max_decel_mps2), limits.max_accel_mps2)
    settle_m = max(config.lateral_settle_min_m, v0 * config.lateral_settle_s)
    # One cap for the three profiles (over the nominal's stretch), so that they stay ordered.
    cap = _speed_cap(
        geometry,
        s0,
        max(reach_s_m, s0) + state.length_m / 2,
        speed_limit_mps,
        stations,
        limits,
        v0,
        config,
    )
    solver = _Solver()  # one per call: cheap (~10 us), and no module-level ruckig objects

    nominal_s = max(reach_s_m, s0)
    targets = [nominal_s]
    if early_s_m is not None:
        targets.append(max(early_s_m, nominal_s))
    if late_s_m is not None:
        targets.append(min(max(late_s_m, s0), nominal_s))
    profiles = _profiles(solver, (s0, v0, a0), targets, reach_time, cap, limits, t_s)

    def one(
        target: float,
        prof: _Profile,
        early: TimedTrajectory | None = None,
        late: TimedTrajectory | None = None,
    ) -> TimedTrajectory:
        s_abs = prof.s
        # Lateral offset: smoothstep from l0 to 0 over settle_m of travel.
        u = np.clip((s_abs - s0) / settle_m, 0.0, 1.0)
        lateral = l0 * (1.0 - u * u * (3.0 - 2.0 * u))
        dl_ds = np.where(u < 1.0, -l0 * 6.0 * u * (1.0 - u) / settle_m, 0.0)
        tangent = geometry.heading_at(s_abs)
        normal = np.stack([-np.sin(tangent), np.cos(tangent)], axis=1)
        xy = geometry.point_at(s_abs) + lateral[:, None] * normal
        heading = (tangent + np.arctan(dl_ds) + np.pi) % (2 * np.pi) - np.pi
        return TimedTrajectory(
            actor_id=actor_id,
            probability=probability,
            t_s=t_s,
            s_m=s_abs - s0,
            xy_m=xy,
            heading_rad=heading,
            v_mps=np.maximum(prof.v, 0.0),
            a_mps2=prof.a,
            length_m=state.length_m,
            width_m=state.width_m,
            early=early,
            late=late,
            reach_clamped=prof.clamped,
            target_s_m=target - s0,
            speed_cap_mps=prof.speed_cap_mps,
        )

    early = None if early_s_m is None else one(targets[1], profiles[1])
    late = None if late_s_m is None else one(targets[-1], profiles[-1])
    return one(targets[0], profiles[0], early, late)


__all__ = ["TimedTrajectory", "sample_profile", "time_along"]
