"""ST footprints of moving actors on the ego's path, yield / overtake decisions, s-bounds.

Footprints. For each timed trajectory (``CostMap.trajectories``) and each speed QP time t,
the actor's box (its length and width, at its interpolated pose) is expressed in the ego
path's Frenet frame (its corners' arc length and offset) and clipped to the ego's corridor
``|l| <= w_ego/2 + corridor_margin``, widened in curves on the outer side by what the ego's
corners sweep beyond it (0.36 m for a 4.6 m car and a 1.2 m half width at R = 6 m: a car
passing a turning ego there is in its way); the clipped polygon's range of arc length is the
footprint ``[s_lo(t), s_hi(t)]`` (empty when the box misses the corridor). The early and
late profiles of a trajectory (its timing brackets) are projected the same way and joined
(the hull of the intervals at each t), so that the uncertain timing widens the footprint
along t; so is the actor keeping its current speed along the same path (the planner's
``SpeedQPConfig.keep_speed_bracket``). Times past a profile's last sample have no
footprint from it.

Decision rule (no DP; decided once per footprint, before the QP):

- ALONGSIDE: the footprint overlaps the ego's own extent at t = 0 (``s_lo(0) <= L/2`` and
  ``s_hi(0) >= -L/2``): a car beside the ego, brushing its corridor margin. The speed QP
  cannot resolve it (neither behind nor ahead is reachable); it is left to the path QP's
  occupancy cost.
- OVERTAKE: the ego's free profile (jerk-limited acceleration towards v_ref, no moving
  actors, stopping at the stop fences, which the ego cannot pass) stays ahead
  of the footprint by twice the minimum gap at every time the footprint exists: the ego
  would pass first without speeding up (a crossing behind it, a slower car that merges
  in behind it). Constraint ``s(t) >= s_hi(t) + L/2 + min_gap``.
- Hysteresis, on the footprint's last YIELD or OVERTAKE within ``decision_memory_s``: an
  OVERTAKE is kept while the free profile clears the footprint by one minimum gap (it
  still meets the constraint: no speeding up), and a YIELD turns into an OVERTAKE only
  at three minimum gaps, and into a follower only one gap further behind the free
  profile's rear (or where even the hardest braking cannot stay behind the footprint,
  as before). The timed paths' probabilities and timing change a little each cycle;
  without it, a footprint near a margin flipped the decision from cycle to cycle, and
  the ego alternated between speeding up to pass and braking to stay behind. A footprint
  is recognized across cycles by its conflict point (:func:`conflict_points`), not by the
  actor: a remembered yield to one of a car's paths once turned its other two, one
  overtaken and one behind the ego's rear, into yields that no braking met.
- IGNORE: otherwise, a footprint that first appears behind the free profile's rear is
  a follower that would catch up from behind: it is its to yield. So is one whose rear
  first appears behind the rear of the hardest braking profile, even where its front
  reaches past it (a yield to it only clamped the ego to where it is, and held it there),
  unless the ego cuts into its lane (``cuts_in``: a lane change, the ego's centre still
  off its route's lane): then the ego's path meets a car alongside it in the target lane
  at the car's corner, whose rear lies behind the ego's rear while its front reaches past
  it, and the lane changer must wait for it (grid episode 68: the ego changed lanes into
  a car 2 to 3 m behind its centre, which rear-ended it). A cut-in ignores only a
  footprint whose front first appears behind the hardest braking's rear.
  Also trajectories with probability below ``p_ignore``.
- An OVERTAKE, hard or soft, that conflicts with the hard upper bounds (a yield, a fence,
  the path's end) or lies beyond the strongest acceleration becomes a YIELD (hard or
  soft as the OVERTAKE was), unless its footprint first appears behind the rear of the
  hardest braking profile: then it is a follower (IGNORE). Yielding to it would ask the
  ego to stay behind a car that joins its path behind it, which no braking reaches. A
  soft OVERTAKE was once exempt: an ego that must wait for a certain car then waited
  inside the footprint of a less likely one (a car predicted to stand across its path
  in a junction), which the slack of its soft bound allowed.
- Dilemma zone: a footprint that even the hardest braking cannot stay behind by the
  minimum gap, but that the strongest acceleration passes by it, is an OVERTAKE (unless
  it conflicts, as above). Yielding to it only stopped the ego inside where the actor
  was to come: an ego inside a junction, a car predicted late onto a path across its own.
- Held back: the decisions are taken against the free profile, then again against it
  held behind every yield's bound (hard or soft; never nearer than the hardest braking),
  until no new yield holds it farther back. A yield keeps the ego behind where the free
  profile would be, so a car crossing behind the free profile's rear is not a follower
  there: it crosses where the held-back ego waits. Decided against the free profile, one
  car's less likely path was ignored while a yield to another of its paths held the ego
  back into the first one's footprint; an overtake that the held-back ego does not clear
  turns into a yield (or a follower) the same way.
- YIELD: otherwise. Constraint ``s(t) <= max(0, s_lo(t) - L/2 - min_gap)`` at the
  footprint's times (never behind where the ego is: a stopped ego waits in place); since
  v >= 0 this also keeps the ego behind it before it arrives.

Hard or soft. A trajectory with probability >= ``p_hard`` is a hard bound; below, a soft
one whose slack costs ``p (w_slack sigma^2 + w_slack_linear sigma)``. Every yield also adds
the following distance softly, on the actor's speed along the ego's path ``v_a`` (the
footprint's rear's): ``s <= s_lo - L/2 - min_gap - headway v_a`` (weight p, 1 for hard
ones). A headway on the ego's own speed (``s + headway v``, a row coefficient) made OSQP
need thousands of iterations whenever it was active (close cut-ins, emergency braking);
on the actor's speed the bound is a number. Per time step the QP has one soft upper and one
soft lower row: the tightest soft bound at that step and the probability of the actor that
set it; soft bounds never ask for more than the hardest braking (or strongest acceleration)
reaches. The footprints' time step is the speed QP's (0.1 s).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.ndimage import maximum_filter1d
from scipy.spatial import cKDTree

from lonplan.geometry import FloatArray, arc_length, box_corners, interpolate
from lonplan.planning.config import SpeedQPConfig, VehicleLimits
from lonplan.planning.result import Decision
from lonplan.timing import PathGeometry, TimedTrajectory

_MIN_WEIGHT = 1e-2  # slack weight floor (times w_slack) where a row binds nothing
_REACH_MARGIN_M = 0.1
_RELAX_MARGIN_M = 1.0
# Passes of the decisions against the profile the yields allow (a fixed point in one or
# two: each pass can only hold the ego farther back).
_MAX_HOLD_PASSES = 4
# The overtake test's margin in minimum gaps, by the actor's remembered decision.
_OVERTAKE_MARGIN_GAPS: dict[Decision | None, float] = {
    None: 2.0,
    Decision.OVERTAKE: 1.0,
    Decision.YIELD: 3.0,
}


@dataclass(frozen=True, eq=False)
class EgoPath:
    """The planned path as a polyline with its own Frenet frame (arc length, offset).

    Attributes:
        arc_m: (n,) arc length from the ego (0 at the ego).
        xy_m: (n,2) positions.
        heading_rad: (n,) headings.
    """

    arc_m: FloatArray = field(repr=False)
    xy_m: FloatArray = field(repr=False)
    heading_rad: FloatArray = field(repr=False)
    _tree: cKDTree = field(init=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_tree", cKDTree(self.xy_m))

    @property
    def length_m(self) -> float:
        """Arc length of the path."""
        return float(self.arc_m[-1])

    def project(self, points_m: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(arc (...,), offset (...,)) of world points (..., 2)."""
        pts = np.asarray(points_m, dtype=np.float64)
        flat = pts.reshape(-1, 2)
        _, idx = self._tree.query(flat)
        idx = np.asarray(idx, dtype=np.int64)
        d = flat - self.xy_m[idx]
        h = self.heading_rad[idx]
        c, s = np.cos(h), np.sin(h)
        arc = self.arc_m[idx] + d[:, 0] * c + d[:, 1] * s
        off = -d[:, 0] * s + d[:, 1] * c
        return arc.reshape(pts.shape[:-1]), off.reshape(pts.shape[:-1])

    def swept_widening(self, length_m: float, half_width_m: float) -> tuple[FloatArray, FloatArray]:
        """(left, right) (n,): how far a box centered on the path sweeps past the strip.

        The box is ``length_m`` long, the strip ``half_width_m`` to either side, per knot.

        A box tangent to a curve of radius R reaches ``hypot(R + w/2, L/2) - (R + w/2)``
        beyond the strip on the outer side of the curve (its front and rear corners), and
        stays within it on the inner side; taken as the largest over the knots within
        ``L/2`` along the path, since the box spans them.
        """
        n = len(self.arc_m)
        if n < 3 or length_m <= 0:
            return np.zeros(n), np.zeros(n)
        kappa = np.gradient(np.unwrap(self.heading_rad), self.arc_m)
        radius = 1.0 / np.maximum(np.abs(kappa), 1e-9)
        outer = np.hypot(radius + half_width_m, length_m / 2) - (radius + half_width_m)
        left, right = np.where(kappa < 0, outer, 0.0), np.where(kappa > 0, outer, 0.0)
        step = float(np.median(np.diff(self.arc_m)))
        size = 2 * max(1, int(np.ceil(length_m / 2 / max(step, 1e-6)))) + 1
        return (
            maximum_filter1d(left, size, mode="nearest"),
            maximum_filter1d(right, size, mode="nearest"),
        )


@dataclass(frozen=True, eq=False)
class STFootprint:
    """Where one timed trajectory (with its brackets) occupies the ego's path over time.

    Attributes:
        actor_id: the actor.
        index: which of the actor's trajectories.
        probability: the trajectory's probability.
        present: (T,) the footprint exists at the speed QP's step.
        s_lo_m / s_hi_m: (T,) its arc-length range on the ego's path (NaN where absent).
        dt_s: the time step of the samples.
    """

    actor_id: str
    index: int
    probability: float
    present: np.ndarray = field(repr=False)
    s_lo_m: FloatArray = field(repr=False)
    s_hi_m: FloatArray = field(repr=False)
    dt_s: float = 0.1


def conflict_points(
    path: EgoPath, footprints: Sequence[STFootprint]
) -> dict[tuple[str, int], tuple[float, float]]:
    """(actor id, trajectory index) -> where each footprint first meets the ego's path.

    The world point of the path at the middle of the footprint's first arc-length range:
    a crossing's entry stays in place from cycle to cycle while its timing moves.
    """
    s = np.array([(fp.s_lo_m + fp.s_hi_m)[np.argmax(fp.present)] / 2 for fp in footprints])
    xy = interpolate(path.arc_m, path.xy_m, s)  # clamped to the path
    return {
        (fp.actor_id, fp.index): (float(x), float(y))
        for fp, (x, y) in zip(footprints, xy, strict=True)
    }


def keeping_speed(traj: TimedTrajectory) -> TimedTrajectory:
    """The actor keeping its current speed along its trajectory's path, at its times.

    The path is the farthest of the trajectory's profiles (its early one where it has
    one), extended straight along its last heading (:class:`lonplan.timing.PathGeometry`).
    A bracket of the footprints: a prediction that has a fast car slow down (towards a
    junction, say) must not let the ego plan on the time it would lose.
    """
    far = traj.early if traj.early is not None else traj
    v0 = max(float(traj.v_mps[0]), 0.0)
    s = v0 * (traj.t_s - traj.t_s[0])
    stations = arc_length(far.xy_m)
    if stations[-1] <= 1e-9:  # a standing actor's profiles do not move: it stays
        xy, heading = np.tile(far.xy_m[0], (len(s), 1)), np.full_like(s, far.heading_rad[0])
    else:
        geometry = PathGeometry.make(far.xy_m, stations)
        xy, heading = geometry.point_at(s), geometry.heading_at(s)
    return dataclasses.replace(
        traj,
        s_m=s,
        xy_m=xy,
        heading_rad=heading,
        v_mps=np.full_like(s, v0),
        a_mps2=np.zeros_like(s),
        early=None,
        late=None,
    )


def _poses(traj: TimedTrajectory, times_s: FloatArray) -> tuple[FloatArray, FloatArray, np.ndarray]:
    """Interpolated (T,2) centers, (T,) headings and (T,) validity at the QP's times."""
    t = traj.t_s - traj.t_s[0]
    n = len(times_s)
    valid = times_s <= t[-1] + 1e-9
    same_grid = (  # t_s is evenly spaced (TimedTrajectory): two samples tell
        len(t) >= n
        and abs(t[n - 1] - times_s[-1]) < 1e-9
        and (n < 2 or abs(t[1] - times_s[1]) < 1e-9)
    )
    if same_grid:
        return traj.xy_m[:n], traj.heading_rad[:n], valid
    xy = np.stack([np.interp(times_s, t, traj.xy_m[:, k]) for k in range(2)], axis=1)
    heading = np.interp(times_s, t, np.unwrap(traj.heading_rad))
    return xy, heading, valid


def _clip_to_strip(
    s: FloatArray, off: FloatArray, right_m: FloatArray, left_m: FloatArray
) -> tuple[FloatArray, FloatArray, np.ndarray]:
    """Arc-length range (Q,) of convex quads (Q,4) clipped to ``-right <= offset <= left``.

    ``right_m`` and ``left_m`` (Q,): the strip's sides for each quad.
    """
    right_m, left_m = np.asarray(right_m)[:, None], np.asarray(left_m)[:, None]
    inside = (off >= -right_m) & (off <= left_m)
    lo = np.where(inside, s, np.inf).min(axis=1)
    hi = np.where(inside, s, -np.inf).max(axis=1)
    s1, o1 = np.roll(s, -1, axis=1), np.roll(off, -1, axis=1)
    for c in (-right_m, left_m):
        crosses = (off - c) * (o1 - c) < 0
        with np.errstate(divide="ignore", invalid="ignore"):
            frac = (c - off) / (o1 - off)
        sc = np.where(crosses, s + frac * (s1 - s), np.nan)
        lo = np.fmin(lo, np.where(crosses, sc, np.inf).min(axis=1))
        hi = np.fmax(hi, np.where(crosses, sc, -np.inf).max(axis=1))
    hit = np.isfinite(lo) & np.isfinite(hi)
    return lo, hi, hit


def st_footprints(
    path: EgoPath,
    trajectories: Mapping[str, Sequence[TimedTrajectory]],
    times_s: FloatArray,
    half_width_m: float,
    skip: frozenset[str] = frozenset(),
    ego_length_m: float = 0.0,
    keep_speed: bool = False,
) -> list[STFootprint]:
    """Footprints of every trajectory that meets the ego's corridor (see the module docstring).

    Args:
        path: the ego's planned path.
        trajectories: actor id -> timed trajectories.
        times_s: (T,) the speed QP's times from 0.
        half_width_m: half width of the ego's corridor (its half width plus the margin).
        skip: actor ids left out (the SDV, static actors handled as bounds or fences).
        ego_length_m: the ego's length; in curves the corridor widens on the outer side by
            what its corners sweep (:meth:`EgoPath.swept_widening`). 0: a straight strip.
        keep_speed: join each trajectory's constant-speed profile (:func:`keeping_speed`)
            to its timing brackets.
    """
    n = len(times_s)
    dt = float(times_s[1] - times_s[0]) if n > 1 else 0.1
    owners: list[tuple[str, int, float]] = []  # per trajectory
    rows: list[int] = []  # per profile: its trajectory
    xy, heading, valid, size = [], [], [], []
    for actor_id, trajs in trajectories.items():
        if actor_id in skip:
            continue
        for index, traj in enumerate(trajs):
            owners.append((actor_id, index, float(traj.probability)))
            for prof in (traj, traj.early, traj.late, keeping_speed(traj) if keep_speed else None):
                if prof is None:
                    continue
                p_xy, p_heading, p_valid = _poses(prof, times_s)
                xy.append(p_xy)
                heading.append(p_heading)
                valid.append(p_valid)
                size.append((prof.length_m, prof.width_m))
                rows.append(len(owners) - 1)
    if not owners:
        return []
    # All profiles' poses at once (P, T): those near the path are clipped to its corridor.
    xy_a, heading_a, valid_a = np.stack(xy), np.stack(heading), np.stack(valid)
    sizes = np.asarray(size)
    dist, _ = path._tree.query(xy_a.reshape(-1, 2))
    widen_left, widen_right = path.swept_widening(ego_length_m, half_width_m)
    widest = float(np.maximum(widen_left, widen_right).max(initial=0.0))
    radius = np.hypot(sizes[:, 0], sizes[:, 1]) / 2 + half_width_m + widest + 1.0
    near = valid_a & (np.asarray(dist).reshape(valid_a.shape) <= radius[:, None])
    lo = np.full((len(owners), n), np.inf)
    hi = np.full((len(owners), n), -np.inf)
    p_idx, t_idx = np.nonzero(near)
    if len(p_idx):
        corners = box_corners(
            xy_a[p_idx, t_idx],
            heading_a[p_idx, t_idx],
            sizes[p_idx, 0, None],
            sizes[p_idx, 1, None],
        )
        s, off = path.project(corners)
        s_mid = s.mean(axis=1)
        left = half_width_m + np.interp(s_mid, path.arc_m, widen_left)
        right = half_width_m + np.interp(s_mid, path.arc_m, widen_right)
        p_lo, p_hi, hit = _clip_to_strip(s, off, right, left)
        hit &= (p_hi >= -path.length_m) & (p_lo <= path.length_m)
        owner = np.asarray(rows)[p_idx[hit]]
        np.minimum.at(lo, (owner, t_idx[hit]), p_lo[hit])
        np.maximum.at(hi, (owner, t_idx[hit]), p_hi[hit])
    out = []
    for k, (actor_id, index, probability) in enumerate(owners):
        present = np.isfinite(lo[k])
        if present.any():
            out.append(
                STFootprint(
                    actor_id,
                    index,
                    probability,
                    present,
                    np.where(present, lo[k], np.nan),
                    np.where(present, hi[k], np.nan),
                    dt,
                )
            )
    return out


def free_profile(
    v0_mps: float,
    a0_mps2: float,
    arc_m: FloatArray,
    v_ref_along_mps: FloatArray,
    num_steps: int,
    dt_s: float,
    limits: VehicleLimits,
    comfort_mps2: float = 1.5,
    stop_m: float = np.inf,
    stop_decel_mps2: float = 1.0,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(s, v, a) (T,) of the ego without moving actors: jerk-limited tracking of v_ref.

    The acceleration steers towards ``clip(v_ref(s) - v, -comfort, comfort)`` (gain 1 / s)
    within the jerk limits, ``v_ref`` read along the path at the profile's own position;
    speed stays >= 0. A stop (the stop fences) caps v_ref by a braking ramp onto it and s
    at it: the ego cannot pass a fence, so a decision must not assume it does.

    Args:
        v0_mps: the ego's speed now.
        a0_mps2: its acceleration now.
        arc_m: (n,) arc length of the path's knots.
        v_ref_along_mps: (n,) reference speed at the knots.
        num_steps: T.
        dt_s: the step.
        limits: jerk and acceleration limits.
        comfort_mps2: largest acceleration and deceleration it asks for.
        stop_m: arc length the ego's center stops at (inf: none).
        stop_decel_mps2: deceleration of the ramp onto the stop.
    """
    ramp = np.sqrt(2.0 * stop_decel_mps2 * np.maximum(stop_m - arc_m, 0.0))
    v_ref_along_mps = np.minimum(v_ref_along_mps, ramp)
    n = num_steps
    s, v, a = np.zeros(n), np.zeros(n), np.zeros(n)
    v[0] = max(v0_mps, 0.0)
    a[0] = float(np.clip(a0_mps2, limits.a_min_mps2, limits.a_max_mps2))
    j_lo, j_hi = limits.jerk_min_mps3 * dt_s, limits.jerk_max_mps3 * dt_s
    for k in range(n - 1):
        v_ref = float(np.interp(s[k], arc_m, v_ref_along_mps))
        target = min(max(v_ref - v[k], -comfort_mps2), comfort_mps2)
        a[k + 1] = a[k] + min(max(target - a[k], j_lo), j_hi)
        v[k + 1] = v[k] + (a[k] + a[k + 1]) / 2 * dt_s
        if v[k + 1] < 0:
            v[k + 1], a[k + 1] = 0.0, 0.0
        s[k + 1] = s[k] + (v[k] + v[k + 1]) / 2 * dt_s
    return np.minimum(s, max(stop_m, 0.0)), v, a


@dataclass(frozen=True, eq=False)
class SpeedBounds:
    """The s-bounds of the speed QP (T,) each and the decisions behind them.

    Attributes:
        hard_lower_m / hard_upper_m: hard bounds (``-inf`` / ``inf`` where none).
        soft_lower_m / soft_upper_m: soft bounds (the upper one at the following distance).
        w2_lower / w2_upper / w1_lower / w1_upper: slack weights.
        decisions: (actor id, trajectory index) -> decision.
    """

    hard_lower_m: FloatArray = field(repr=False)
    hard_upper_m: FloatArray = field(repr=False)
    soft_lower_m: FloatArray = field(repr=False)
    soft_upper_m: FloatArray = field(repr=False)
    w2_lower: FloatArray = field(repr=False)
    w2_upper: FloatArray = field(repr=False)
    w1_lower: FloatArray = field(repr=False)
    w1_upper: FloatArray = field(repr=False)
    decisions: dict[tuple[str, int], Decision]

    def soft_within_reach(
        self, s_min_m: FloatArray | None, s_max_m: FloatArray | None
    ) -> SpeedBounds:
        """Soft bounds that never ask for more than the limits reach (0.1 m margin).

        ``s_min_m`` / ``s_max_m`` (T,): positions of the hardest braking and the strongest
        acceleration. The slack then holds only what the ego can avoid.
        """
        up, lo = self.soft_upper_m.copy(), self.soft_lower_m.copy()
        if s_min_m is not None:
            up[1:] = np.maximum(up[1:], s_min_m[1:] + _REACH_MARGIN_M)
        if s_max_m is not None:
            lo[1:] = np.minimum(lo[1:], s_max_m[1:] - _REACH_MARGIN_M)
        return dataclasses.replace(self, soft_upper_m=up, soft_lower_m=lo)

    def clamped(self, s_min_m: FloatArray, s_max_m: FloatArray) -> SpeedBounds:
        """Hard bounds moved onto the reach where they lie just beyond it (from step 1).

        ``s_min_m`` / ``s_max_m`` (T,): the hardest braking's and the strongest
        acceleration's positions. The caller has checked that no bound lies beyond them by
        more than its tolerance.
        """
        return self._hard_moved(s_min_m, s_max_m)

    def _hard_moved(self, upper_floor_m: FloatArray, lower_ceiling_m: FloatArray) -> SpeedBounds:
        """Hard bounds moved from step 1 (floor and ceiling (T,) each).

        Upper bounds rise to ``upper_floor_m``, lower ones fall to ``lower_ceiling_m``.
        """
        up = self.hard_upper_m.copy()
        lo = self.hard_lower_m.copy()
        up[1:] = np.maximum(up[1:], upper_floor_m[1:])
        lo[1:] = np.minimum(lo[1:], lower_ceiling_m[1:])
        return dataclasses.replace(self, hard_upper_m=up, hard_lower_m=lo)

    def within_reach(
        self, s_min_m: FloatArray, s_max_m: FloatArray, keep_upper_m: FloatArray
    ) -> SpeedBounds:
        """Hard actor bounds moved to what the limits reach (the RELAXED problem).

        Upper bounds rise to the hardest braking's positions ``s_min_m`` (T,) plus 1 m,
        never past ``keep_upper_m`` (T,: stop fences and the path's end, which stay);
        lower bounds fall to the strongest acceleration's ``s_max_m`` (T,) minus 1 m. The
        metre leaves the QP room (its discretization brakes a little differently from
        :func:`lonplan.planning.planner` 's reach profile).
        """
        return self._hard_moved(
            np.minimum(s_min_m + _RELAX_MARGIN_M, keep_upper_m), s_max_m - _RELAX_MARGIN_M
        )

    def relaxed(
        self,
        config: SpeedQPConfig,
        keep_upper_m: FloatArray,
        s_min_m: FloatArray | None = None,
        s_max_m: FloatArray | None = None,
    ) -> SpeedBounds:
        """The hard actor bounds moved to the soft rows (weight ``relax_weight``).

        ``keep_upper_m`` (T,): the hard upper bounds that stay (stop fences, path end). The
        soft rows are then kept within reach (:meth:`soft_within_reach`).
        """
        w2 = config.w_slack * config.relax_weight
        w1 = config.w_slack_linear * config.relax_weight
        hard_up = np.isfinite(self.hard_upper_m) & (self.hard_upper_m < keep_upper_m)
        soft_up = np.where(
            hard_up, np.minimum(self.soft_upper_m, self.hard_upper_m), self.soft_upper_m
        )
        hard_lo = np.isfinite(self.hard_lower_m)
        soft_lo = np.where(
            hard_lo, np.maximum(self.soft_lower_m, self.hard_lower_m), self.soft_lower_m
        )
        out = SpeedBounds(
            hard_lower_m=np.full_like(self.hard_lower_m, -np.inf),
            hard_upper_m=keep_upper_m.copy(),
            soft_lower_m=soft_lo,
            soft_upper_m=soft_up,
            w2_lower=np.where(hard_lo, w2, self.w2_lower),
            w2_upper=np.where(hard_up, w2, self.w2_upper),
            w1_lower=np.where(hard_lo, w1, self.w1_lower),
            w1_upper=np.where(hard_up, w1, self.w1_upper),
            decisions=self.decisions,
        )
        return out.soft_within_reach(s_min_m, s_max_m)


def _footprint_speed(fp: STFootprint) -> FloatArray:
    """(T,) speed of a footprint's rear along the ego's path (>= 0; 0 where absent)."""
    t = np.flatnonzero(fp.present)
    out = np.zeros(len(fp.present))
    if len(t) >= 2:
        out[t] = np.maximum(np.gradient(fp.s_lo_m[t], t * fp.dt_s), 0.0)
    return out


def _decide(
    fp: STFootprint,
    s_free_m: FloatArray,
    s_nearest_m: FloatArray,
    half: float,
    config: SpeedQPConfig,
    force_yield: bool,
    kept: Decision | None = None,
    s_farthest_m: FloatArray | None = None,
    cuts_in: bool = False,
) -> tuple[Decision, np.ndarray]:
    """One footprint's decision and the steps (T,) it constrains (see the module docstring).

    ``s_nearest_m`` (T,): the nearest the ego can be (hardest braking), against which a
    footprint is tested for coming from behind. ``kept``: the footprint's
    remembered YIELD or OVERTAKE, which sets the overtake test's margin.
    ``s_farthest_m`` (T,): the farthest the ego can be (strongest acceleration), if known,
    for the dilemma zone: a yield that no braking meets is an overtake where it reaches.
    ``cuts_in``: the ego's path leaves its lane for the actors' (a lane change).
    """
    m = fp.present.copy()
    if fp.probability < config.p_ignore:
        return Decision.IGNORE, m
    if m[0] and fp.s_lo_m[0] <= half and fp.s_hi_m[0] >= -half:
        return Decision.ALONGSIDE, m
    m[0] = False
    if not m.any():
        return Decision.IGNORE, m
    gap = config.min_gap_m
    margin = _OVERTAKE_MARGIN_GAPS.get(kept, 2.0) * gap  # 2 after another decision
    ahead = bool((s_free_m[m] - half - margin >= fp.s_hi_m[m]).all())
    if ahead and not force_yield:
        return Decision.OVERTAKE, m
    first = int(np.argmax(m))
    # From behind: where it first meets the path, its rear is behind the rear of even the
    # hardest braking, so a yield to it would mean going back (or, clamped to where the
    # ego is, holding it there: AV2 log adcf7d18, a car closing up from 12 m behind).
    # This also covers an overtake that conflicts, whose footprint lies behind that rear.
    # A lane change meets a car alongside in the target lane at the car's corner, rear
    # behind and front past the ego's rear: it is the ego's to wait for, unless even that
    # front is behind.
    if (fp.s_hi_m if cuts_in else fp.s_lo_m)[first] < s_nearest_m[first] - half:
        return Decision.IGNORE, m
    # A follower catching up from behind the free profile's rear, where the ego would not
    # pass first. A remembered YIELD holds one gap further back, as far as braking gets.
    if not ahead:
        rear = s_free_m[first] - half
        if kept is Decision.YIELD:
            rear = max(rear - gap, s_nearest_m[first] - half)
        if fp.s_hi_m[first] < rear:
            return Decision.IGNORE, m
    if not force_yield and s_farthest_m is not None:
        cannot_stay_behind = (s_nearest_m[m] > fp.s_lo_m[m] - half - gap).any()
        can_pass = (s_farthest_m[m] - _REACH_MARGIN_M - half - gap >= fp.s_hi_m[m]).all()
        if cannot_stay_behind and can_pass:
            return Decision.OVERTAKE, m
    return Decision.YIELD, m


def speed_bounds(
    footprints: list[STFootprint],
    s_free_m: FloatArray,
    ego_length_m: float,
    fences_upper_m: FloatArray,
    path_end_m: float,
    config: SpeedQPConfig,
    s_max_m: FloatArray | None = None,
    s_min_m: FloatArray | None = None,
    kept: Mapping[tuple[str, int], Decision] | None = None,
    cuts_in: bool = False,
) -> SpeedBounds:
    """Decide every footprint and assemble the QP's s-bounds (see the module docstring).

    An OVERTAKE (hard or soft) whose bound cannot be met (above a hard upper bound of the
    other decisions at some step, or beyond ``s_max_m``) is turned into a YIELD, and the
    bounds assembled again. Then every footprint is decided again against the free
    profile held behind the yields' bounds, until they hold it back no farther.

    Args:
        footprints: from :func:`st_footprints`.
        s_free_m: (T,) the ego's free profile.
        ego_length_m: L.
        fences_upper_m: (T,) upper bounds of s from stop fences (hard, and with the
            headway added softly).
        path_end_m: the ego's center must stay at or before this (hard).
        config: the speed QP's configuration.
        s_max_m: (T,) the farthest the ego can be (strongest acceleration), if known.
        s_min_m: (T,) the nearest the ego can be (hardest braking), if known: a soft upper
            bound never asks for less, nor a soft lower bound for more than ``s_max_m``
            (:meth:`SpeedBounds.soft_within_reach`).
        kept: (actor id, trajectory index) -> the footprint's remembered YIELD or
            OVERTAKE (the decisions' hysteresis).
        cuts_in: the ego's path leaves its lane for another (a lane change): the actors
            there are not followers while their front reaches past the ego's rear.
    """
    force: set[tuple[str, int]] = set()
    nearest = s_free_m if s_min_m is None else s_min_m
    s_ref = s_free_m
    for _ in range(_MAX_HOLD_PASSES):
        while True:
            out, conflicts, yields_upper = _assemble(
                footprints,
                s_ref,
                nearest,
                ego_length_m,
                fences_upper_m,
                path_end_m,
                config,
                force,
                s_max_m,
                kept or {},
                cuts_in,
            )
            if not conflicts:
                break
            force |= conflicts
        # Where the yields let the ego be: the other footprints are decided again against
        # it. Against the free profile, a car crossing behind it was a follower (IGNORE)
        # while a yield to another held the ego back into that car's way.
        held = np.maximum(nearest, np.minimum(s_ref, yields_upper))
        if not (held < s_ref - 1e-6).any():
            break
        s_ref = held
    return out.soft_within_reach(s_min_m, s_max_m)


def _assemble(
    footprints: list[STFootprint],
    s_ref_m: FloatArray,
    s_nearest_m: FloatArray,
    ego_length_m: float,
    fences_upper_m: FloatArray,
    path_end_m: float,
    config: SpeedQPConfig,
    force_yield: set[tuple[str, int]],
    s_max_m: FloatArray | None,
    kept: Mapping[tuple[str, int], Decision],
    cuts_in: bool = False,
) -> tuple[SpeedBounds, set[tuple[str, int]], FloatArray]:
    """The decisions against ``s_ref_m`` and their bounds.

    ``s_ref_m`` (T,) is the free profile, or it held back behind the yields' bounds.

    Returns the bounds, the overtakes whose bound conflicts (to be forced into yields),
    and (T,) the tightest of every yield's bound, hard or soft, as a monotone hull.
    """
    n = len(s_ref_m)
    half = ego_length_m / 2
    gap = config.min_gap_m
    hard_up = np.minimum(fences_upper_m, path_end_m).astype(np.float64)
    hard_lo = np.full(n, -np.inf)
    soft_up = fences_upper_m.astype(np.float64).copy()
    soft_lo = np.full(n, -np.inf)
    yields_up = np.full(n, np.inf)
    p_up = np.where(np.isfinite(soft_up), 1.0, _MIN_WEIGHT)
    p_lo = np.full(n, _MIN_WEIGHT)
    decisions: dict[tuple[str, int], Decision] = {}
    overtakes: list[tuple[tuple[str, int], FloatArray]] = []
    for fp in footprints:
        key = (fp.actor_id, fp.index)
        decision, m = _decide(
            fp, s_ref_m, s_nearest_m, half, config, key in force_yield, kept.get(key), s_max_m,
            cuts_in,
        )  # fmt: skip
        decisions[key] = decision
        hard = fp.probability >= config.p_hard
        weight = 1.0 if hard else fp.probability
        if decision is Decision.OVERTAKE:
            bound = np.full(n, -np.inf)
            bound[m] = fp.s_hi_m[m] + half + gap
            overtakes.append((key, bound))
            if hard:
                hard_lo = np.maximum(hard_lo, bound)
            else:
                tighter = bound > soft_lo
                soft_lo = np.where(tighter, bound, soft_lo)
                p_lo = np.where(tighter, weight, p_lo)
        elif decision is Decision.YIELD:
            bound = np.full(n, np.inf)
            bound[m] = np.maximum(fp.s_lo_m[m] - half - gap, 0.0)
            yields_up = np.minimum(yields_up, bound)
            if hard:
                hard_up = np.minimum(hard_up, bound)
            follow = np.full(n, np.inf)
            follow[m] = np.maximum(bound[m] - config.headway_s * _footprint_speed(fp)[m], 0.0)
            tighter = follow < soft_up
            soft_up = np.where(tighter, follow, soft_up)
            p_up = np.where(tighter, weight, p_up)
    reach = np.full(n, np.inf) if s_max_m is None else s_max_m
    # s never decreases, so s(t) <= U(t') for every later t' and s(t) >= L(t') for every
    # earlier t': the hulls have the same feasible set, without gaps or pulses (a footprint
    # flickering at the corridor's edge), which OSQP converges on far faster.
    hard_up = np.minimum.accumulate(hard_up[::-1])[::-1]
    hard_lo = np.maximum.accumulate(hard_lo)
    conflicts = {
        key for key, bound in overtakes if (bound[1:] > np.minimum(hard_up, reach)[1:]).any()
    }
    bounds = SpeedBounds(
        hard_lower_m=hard_lo,
        hard_upper_m=hard_up,
        soft_lower_m=soft_lo,
        soft_upper_m=soft_up,
        w2_lower=config.w_slack * p_lo,
        w2_upper=config.w_slack * p_up,
        w1_lower=config.w_slack_linear * p_lo,
        w1_upper=config.w_slack_linear * p_up,
        decisions=decisions,
    )
    return bounds, conflicts, np.minimum.accumulate(yields_up[::-1])[::-1]
