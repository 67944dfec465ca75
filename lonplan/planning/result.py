"""What the planner returns: a status, the ego trajectory, the path, decisions and timings.

Shapes: T trajectory steps (t = 0 included), n path knots.
"""

from __future__ import annotations

import enum
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from lonplan.geometry import FloatArray


class PlanStatus(str, enum.Enum):
    """How the returned trajectory was obtained, best first.

    OPTIMAL: both QPs solved. OPTIMAL_INACCURATE: a QP ended at OSQP's "solved inaccurate"
    or at its iteration cap, and its solution passed the planner's checks.
    FALLBACK_REFERENCE: the path QP failed; the ego follows the reference (its offset
    decaying to 0) and the speed QP solved. RELAXED: the speed QP was infeasible with its
    hard actor constraints and solved with them moved within the hardest braking's reach,
    or softened (stop fences and limits still hard; ``PlanResult.violations`` lists the
    original bounds it breaks). FALLBACK_PREVIOUS: the previous plan's speed profile,
    shifted to now. FALLBACK_STOP: a jerk-limited comfortable stop, or an emergency one
    where a hard bound is too close for it (the reason says which; see
    ``PlanResult.violations`` for what it could not respect).
    """

    OPTIMAL = "optimal"
    OPTIMAL_INACCURATE = "optimal_inaccurate"
    FALLBACK_REFERENCE = "fallback_reference"
    RELAXED = "relaxed"
    FALLBACK_PREVIOUS = "fallback_previous"
    FALLBACK_STOP = "fallback_stop"

    @property
    def rank(self) -> int:
        """0 for OPTIMAL, growing with the fallback depth."""
        return list(PlanStatus).index(self)


class Decision(str, enum.Enum):
    """What the planner decided about one actor.

    IGNORE: no conflict (behind, away from the path, below ``p_ignore``). NUDGE_LEFT /
    NUDGE_RIGHT: a static actor passed on that side (hard lateral bound). STOP: a static
    actor blocks the corridor: a stop fence. YIELD / OVERTAKE: a moving actor's footprint
    crosses the ego's path; the ego stays behind / ahead of it. ALONGSIDE: the footprint
    overlaps the ego already at t = 0 (beside it): not constrained longitudinally.
    """

    IGNORE = "ignore"
    ALONGSIDE = "alongside"
    NUDGE_LEFT = "nudge_left"
    NUDGE_RIGHT = "nudge_right"
    OVERTAKE = "overtake"
    YIELD = "yield"
    STOP = "stop"

    @property
    def rank(self) -> int:
        """How constraining it is (an actor with several trajectories reports the highest)."""
        return list(Decision).index(self)


@dataclass(frozen=True)
class RememberedDecision:
    """A YIELD or OVERTAKE of one of an actor's footprints, for the decisions' hysteresis.

    Attributes:
        actor_id: the actor.
        decision: YIELD or OVERTAKE.
        time_s: the scene time it was decided at.
        conflict_xy: (x, y) world point of the ego's path where the footprint first meets
            it. A later cycle recognizes the footprint by it, whatever index its timed
            trajectory has then: an actor's paths (straight on, turning) meet the ego's
            path at different places, and one path's yield must not carry over to another.
    """

    actor_id: str
    decision: Decision
    time_s: float
    conflict_xy: tuple[float, float]


def _check_shapes(owner: str, obj: object, names: tuple[str, ...], n: int) -> None:
    for name in names:
        value = np.asarray(getattr(obj, name), dtype=np.float64)
        want = (n, 2) if name == "xy_m" else (n,)
        if value.shape != want:
            raise ValueError(f"{owner}.{name} must have shape {want}, got {value.shape}")
        if not np.isfinite(value).all():
            raise ValueError(f"{owner}.{name} has NaN or infinite values")
        object.__setattr__(obj, name, value)  # frozen: float64 copies, set once here


@dataclass(frozen=True, eq=False)
class EgoTrajectory:
    """The planned ego motion, sampled every ``dt`` from now.

    Attributes:
        t_s: (T,) times from 0 (now).
        xy_m: (T,2) center position in the world frame.
        heading_rad: (T,) heading.
        v_mps: (T,) speed (>= 0).
        a_mps2: (T,) longitudinal acceleration.
        jerk_mps3: (T,) jerk of the step that starts at each sample (the last repeats).
        s_m: (T,) distance travelled along the planned path (0 now).
        l_m: (T,) lateral offset from the reference line.
        kappa: (T,) path curvature (1/m, left positive; first order in the offset:
            reference curvature + l'').
    """

    t_s: FloatArray = field(repr=False)
    xy_m: FloatArray = field(repr=False)
    heading_rad: FloatArray = field(repr=False)
    v_mps: FloatArray = field(repr=False)
    a_mps2: FloatArray = field(repr=False)
    jerk_mps3: FloatArray = field(repr=False)
    s_m: FloatArray = field(repr=False)
    l_m: FloatArray = field(repr=False)
    kappa: FloatArray = field(repr=False)

    def __post_init__(self) -> None:
        n = len(np.asarray(self.t_s))
        _check_shapes(
            "EgoTrajectory",
            self,
            ("t_s", "xy_m", "heading_rad", "v_mps", "a_mps2", "jerk_mps3", "s_m", "l_m", "kappa"),
            n,
        )
        if n < 2 or (np.diff(self.t_s) <= 0).any():
            raise ValueError("EgoTrajectory.t_s must hold >= 2 strictly increasing times")

    @property
    def num_steps(self) -> int:
        """T."""
        return len(self.t_s)


@dataclass(frozen=True, eq=False)
class PathPlan:
    """The lateral plan on the path QP's knots.

    Attributes:
        s_ref_m: (n,) knots on the reference line's s.
        l_m / dl / ddl_1pm: (n,) offset, its slope and its second derivative along s.
        lower_m / upper_m: (n,) the hard lateral bounds of the ego's center.
        xy_m: (n,2) world positions.
        heading_rad: (n,) heading.
        kappa: (n,) curvature (first order, see :class:`EgoTrajectory`).
        arc_m: (n,) arc length along the path from the ego (0 at knot 0).
    """

    s_ref_m: FloatArray = field(repr=False)
    l_m: FloatArray = field(repr=False)
    dl: FloatArray = field(repr=False)
    ddl_1pm: FloatArray = field(repr=False)
    lower_m: FloatArray = field(repr=False)
    upper_m: FloatArray = field(repr=False)
    xy_m: FloatArray = field(repr=False)
    heading_rad: FloatArray = field(repr=False)
    kappa: FloatArray = field(repr=False)
    arc_m: FloatArray = field(repr=False)

    def __post_init__(self) -> None:
        n = len(np.asarray(self.s_ref_m))
        for name in ("lower_m", "upper_m"):  # may be infinite
            value = np.asarray(getattr(self, name), dtype=np.float64)
            if value.shape != (n,) or np.isnan(value).any():
                raise ValueError(f"PathPlan.{name} must be (n,) without NaN")
            object.__setattr__(self, name, value)
        _check_shapes(
            "PathPlan",
            self,
            ("s_ref_m", "l_m", "dl", "ddl_1pm", "xy_m", "heading_rad", "kappa", "arc_m"),
            n,
        )


@dataclass(frozen=True)
class SolveTimes:
    """Wall-clock seconds of one planning cycle.

    Attributes:
        path_s: all path QP solves (the occupancy iterations included).
        speed_s: all speed QP solves (relaxed re-solves included).
        total_s: the whole :func:`plan` call, building the cost map excluded.
        qp_cpu_s: CPU seconds of all QP solves (this thread's: the wall times above also
            count other processes that share the cores).
    """

    path_s: float
    speed_s: float
    total_s: float
    qp_cpu_s: float = 0.0


@dataclass(frozen=True, eq=False)
class PlanResult:
    """One planning cycle's outcome.

    Attributes:
        status: how the trajectory was obtained (:class:`PlanStatus`).
        trajectory: the ego trajectory (always finite; see ``violations``).
        path: the lateral plan it follows.
        solve_time_s: timings.
        iterations: (path, speed) OSQP iterations, summed over the cycle's solves.
        fallback_reason: why a fallback was taken (None when OPTIMAL).
        decisions: actor id -> what the planner decided about it.
        violations: hard constraints or limits the returned trajectory does not respect
            (empty unless a fallback could not do better, e.g. a stop that cannot end
            before a blocking obstacle).
        route_lanes: the route the reference line follows.
        scene_id / sdv_id / t_index / time_s: where and when it was planned (``time_s`` is
            the scene's timestamp at ``t_index``).
        decision_memory: the footprints' last YIELDs and OVERTAKEs within
            ``SpeedQPConfig.decision_memory_s``: what the next cycle's yield / overtake
            test keeps with hysteresis.
        static_ids: the actors this plan took as static (hard lateral bounds and stop
            fences, not ST footprints): the non-vehicles among them the next cycle keeps
            static up to ``PathQPConfig.static_release_mps``.
        actor_overrun_m: how far (m) the trajectory passes into the hard s-bounds of the
            actors it yields to or overtakes (0 where it keeps clear of them; stop fences
            and the path's end not counted): a RELAXED or fallback plan's planned
            collision, which ``violations`` lists among the other bounds.
    """

    status: PlanStatus
    trajectory: EgoTrajectory
    path: PathPlan
    solve_time_s: SolveTimes
    iterations: tuple[int, int]
    fallback_reason: str | None
    decisions: Mapping[str, Decision]
    violations: tuple[str, ...]
    route_lanes: tuple[str, ...]
    scene_id: str
    sdv_id: str
    t_index: int
    time_s: float
    decision_memory: tuple[RememberedDecision, ...] = field(default=(), repr=False)
    static_ids: frozenset[str] = field(default=frozenset(), repr=False)
    actor_overrun_m: float = 0.0

    @property
    def ok(self) -> bool:
        """True when the trajectory respects every hard constraint and limit."""
        return not self.violations
