"""The ego planner: one planning cycle from a scene and a cost map (DESIGN section 10).

A cycle (:meth:`Planner.plan`):

1. The ego's state from the SDV's track at ``t_index`` (speed, and the acceleration from
   the last two observed speeds), its route (given, or read from its recorded future:
   :func:`route_from_log`) and the reference line along it (cached per route).
2. Lateral: hard bounds from the corridor and static actors
   (:func:`lonplan.planning.obstacles.lateral_bounds`), then the path QP solved
   ``occupancy_iterations`` times, each time with the cost map's ``occupancy`` layer
   linearized around the last solution (finite differences ``occupancy_probe_m`` apart,
   averaged over the ego's width; the curvature term clipped at 0 so the model stays
   convex, plus a proximal term), warm started. The occupancy only ever enters as this
   soft cost: it means "occupied at some time within the horizon", and a hard bound would
   let a lead car block the ego's lane. Curvature limits: ``|kappa_ref + l''| <=
   kappa_max`` and ``|l''| <= a_lat_max / v0^2`` (0 always allowed), curvature rate
   ``|l'''| <= dkappa_max``.
3. Longitudinal: the moving actors' timed trajectories (``CostMap.trajectories``; an actor
   that must give way to the ego at a junction held at its stop line:
   :mod:`lonplan.planning.right_of_way`) are projected on the path as ST footprints, decided
   (yield / overtake against the ego's free profile, which stops at the fences; see
   :mod:`lonplan.planning.st`) and turned into hard and soft s-bounds; stop fences from
   blocking static actors, at the stop lines of red or yellow signals that the ego can still
   stop for (``stop_lanes``), and before the first knot where the ego's box on the path
   touches one (:func:`lonplan.planning.obstacles.first_contact`: the Frenet bounds do not
   hold the box's swing where the path bends sharply), the ego's front ``stop_gap_m`` short
   of the nearest, or less where a comfortable stop cannot keep all of it (down to
   ``stop_gap_min_m``: :func:`lonplan.planning.speed_profile.fence_gap`); the speed QP:
   v_ref = min(cruise, lane limit, sqrt(a_lat_comfort / |kappa|), yaw_rate_comfort /
   |kappa|, sqrt(yaw_accel_comfort / |dkappa/ds|)), lowered ahead of lower values at
   ``v_ref_decel_mps2`` and never below braking at ``v_ref_brake_mps2`` from the ego's
   speed; braking past ``a_comfort_min`` is a penalized slack; hard cap sqrt(a_lat_max /
   |kappa|), never below what the hardest braking reaches; both the lowest values within 2 m
   of the free profile's positions. Where the solution drives faster than the caps at its
   own positions, the QP is solved once more with the values read there. The reference also
   approaches the hard upper bounds and the following distance of likely actors
   (:func:`lonplan.planning.speed_profile.approach`), so that the cost does not fight the bounds.
   An ego at rest plans from where it is: hard upper bounds behind it (it came to rest
   inside a stop gap) move onto it, and where less than ``_HOLD_GAP_M`` is left within
   the next second, the plan is the hold itself, without a QP.
4. Fallback chain, each step validated before it is accepted (an OSQP iterate stopped at
   the iteration cap is accepted when it passes the same checks: OPTIMAL_INACCURATE): path
   QP failed -> the reference itself (the ego's offset fading to 0), if it respects the
   hard lateral bounds (FALLBACK_REFERENCE; else the ego stops before the first violation)
   -> speed QP infeasible (hard bounds out of the limits' reach are detected before OSQP
   is called) -> RELAXED: the hard actor bounds moved within the hardest braking's reach,
   then, if that fails too, softened (stop fences and the path's end stay hard) -> the
   previous plan's speed profile shifted to now, if it is recent, matches the ego's speed
   and respects the hard bounds (FALLBACK_PREVIOUS) -> a jerk-limited comfortable stop
   (FALLBACK_STOP; :func:`comfortable_stop`) along the path, ending before the tightest
   hard upper bound where the emergency deceleration allows (the reason then says
   "emergency stop", with the jerk where even that was widened).
   The QPs of a cycle share an ADMM iteration budget (``path_iterations_per_cycle`` of
   the path QPs, ``qp_iterations_per_cycle`` in all): a solve stops at what is left, and
   a spent budget moves the chain on, as a deadline would, but reproducibly. The two plans
   of a lane-change cycle share it (:meth:`Planner.plan_lane_change`).
5. The output is checked (finite, limits, hard bounds); whatever it does not respect is
   listed in ``PlanResult.violations`` (never silently).

A :class:`Planner` keeps both QPs' OSQP workspaces (same sparsity every cycle: only values
are updated) and its previous plan, which warm starts the next cycle's solves and is the
FALLBACK_PREVIOUS profile. :func:`plan` uses one planner per configuration in the process;
pass ``planner=`` to hold your own (one per ego and episode).

Where a route changes lanes at once (the closed loop's route lanes start on another lane
of the ego's edge), :meth:`Planner.plan_lane_change` is the gap acceptance: the lane change
is taken where its plan needs no fallback and does not wait, else where keeping the lane
does not plan better (needs no fallback and goes further, or falls back less).

Shapes: n path knots, T speed steps.
"""

from __future__ import annotations

import dataclasses
import enum
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from lonplan.errors import ConfigError, MapError, SceneError
from lonplan.geometry import FloatArray, arc_length, wrap_angle
from lonplan.map.lane_map import LaneMap
from lonplan.planning.config import PLAN_DEFAULT, PathQPConfig, PlanConfig
from lonplan.planning.fallback import comfortable_stop, shifted_profile, stop_distance
from lonplan.planning.obstacles import (
    VEHICLE_KINDS,
    LateralBounds,
    StaticActor,
    first_contact,
    lateral_bounds,
)
from lonplan.planning.qp import PathQP, PathQPData, QPResult, QPStatus, SpeedQP, SpeedQPData
from lonplan.planning.reference_line import ReferenceLine, route_from_log
from lonplan.planning.result import (
    Decision,
    EgoTrajectory,
    PathPlan,
    PlanResult,
    PlanStatus,
    RememberedDecision,
    SolveTimes,
)
from lonplan.planning.right_of_way import hold_at_stop_lines
from lonplan.planning.speed_profile import (
    S_TOL_M,
    V_TOL_MPS,
    Reach,
    anticipate,
    approach,
    comfort_speed,
    fence_gap,
    interval_min,
    limits_reach,
    speed_problems,
    start_acceleration,
)
from lonplan.planning.st import (
    EgoPath,
    SpeedBounds,
    conflict_points,
    free_profile,
    speed_bounds,
    st_footprints,
)
from lonplan.scene import Scene

if TYPE_CHECKING:
    from lonplan.costmap import CostMap

MAX_ROUTE_OFFSET_M = 10.0
"""The SDV farther than this from its reference line is an error (a wrong route)."""
_PATH_TOL_M = 1e-2
_AT_REST_MPS = 0.1  # an ego this slow plans from rest (bounds behind it move onto it)
# An ego whose centre lies farther than half a lane from its route's lane changes lanes
# into it: the traffic there is not from behind (st.speed_bounds' ``cuts_in``).
_CUT_IN_OFFSET_M = 1.6
_HOLD_GAP_M = 0.3  # less room than this within a second ahead of an ego at rest: hold
_CONVERGED_M = 0.02
_MIN_SOLVE_ITERATIONS = 25  # OSQP checks termination every 25 iterations
_PREVIOUS_SPEED_TOL_MPS = 1.0
_CAP_WINDOW_M = 2.0
_FALLBACK_SWERVE_M = 1.0  # largest lateral excursion of the path fallback's heading term
_REFERENCE_CACHE = 8
_CONTACT_MARGIN_M = 0.1  # the world-frame check's clearance to a static actor's box
# The second plan of a lane-change cycle gets what the first left of the cycle's iteration
# budget, but at least this share of it: the own lane is always planned.
_SECOND_PLAN_MIN_SHARE = 1 / 3


class Signal(enum.Enum):
    """A signal's state at a route lane's stop line (the lane's end), as the planner reads it."""

    RED = "red"
    """Stop if a stop braking at up to the emergency deceleration still fits."""
    YELLOW = "yellow"
    """Stop if a comfortable one (``signal_decel_mps2``) still fits; else drive on."""


@dataclass(frozen=True)
class EgoState:
    """The ego now.

    Attributes:
        xy_m: (2,) center.
        heading_rad: heading.
        v_mps: speed (>= 0).
        a_mps2: longitudinal acceleration.
        length_m / width_m: size.
    """

    xy_m: FloatArray
    heading_rad: float
    v_mps: float
    a_mps2: float
    length_m: float
    width_m: float

    @classmethod
    def from_scene(cls, scene: Scene, t_index: int) -> EgoState:
        """The SDV's state at ``t_index``; acceleration from its previous observed step."""
        if scene.sdv_id is None:
            raise SceneError(f"scene {scene.scene_id!r} has no SDV (sdv_id is None)")
        track = scene.track(scene.sdv_id)
        if not track.valid[t_index]:
            raise SceneError(
                f"scene {scene.scene_id!r}: the SDV {scene.sdv_id!r} is not observed at "
                f"t_index {t_index}"
            )
        speed = track.speed_mps
        a = 0.0
        if t_index > 0 and track.valid[t_index - 1]:
            dt = scene.timestamps_s[t_index] - scene.timestamps_s[t_index - 1]
            a = float((speed[t_index] - speed[t_index - 1]) / dt)
        return cls(
            xy_m=track.xy_m[t_index].copy(),
            heading_rad=float(track.heading_rad[t_index]),
            v_mps=float(speed[t_index]),
            a_mps2=a,
            length_m=track.length_m,
            width_m=track.width_m,
        )


@dataclass
class _Stage:
    """Bookkeeping of one cycle (mutable, private to :meth:`Planner.plan`)."""

    status: PlanStatus = PlanStatus.OPTIMAL
    reasons: list[str] | None = None
    notes: list[str] | None = None  # why a step failed, added to the next fallback's reason
    path_time_s: float = 0.0
    speed_time_s: float = 0.0
    qp_cpu_s: float = 0.0
    path_iters: int = 0
    speed_iters: int = 0
    qp_budget: int = 0  # ADMM iterations this plan's QPs may use together

    def note(self, reason: str) -> None:
        self.notes = [*(self.notes or []), reason]

    def worse(self, status: PlanStatus, reason: str | None = None) -> None:
        if status.rank > self.status.rank:
            self.status = status
        if reason:
            if self.notes:
                reason += f" ({'; '.join(self.notes)})"
                self.notes = None
            self.reasons = [*(self.reasons or []), reason]

    def add(self, result: QPResult, path: bool) -> None:
        self.qp_cpu_s += result.solve_cpu_s
        if path:
            self.path_time_s += result.solve_time_s
            self.path_iters += result.iterations
        else:
            self.speed_time_s += result.solve_time_s
            self.speed_iters += result.iterations


class Planner:
    """A planning loop's state: the kept QP workspaces and the previous plan.

    Args:
        config: the planner's configuration.
    """

    def __init__(self, config: PlanConfig = PLAN_DEFAULT) -> None:
        self.config = config
        self.path_qp = PathQP(config.path.num_knots, config.path.ds_m, config.path_solver)
        self.speed_qp = SpeedQP(config.speed.num_steps, config.speed.dt_s, 0.0, config.speed_solver)
        self.previous: PlanResult | None = None
        # The last accepted path QP solution, its reference line's lanes and first knot.
        self._path_warm: tuple[QPResult, tuple[str, ...], float] | None = None
        # The plan of the last cycle that kept its lane for a gap (plan_lane_change).
        self._lane_kept: PlanResult | None = None
        self._route_lanes_cache: tuple[Scene | None, dict[int, set[str]]] = (None, {})
        self._references: dict[tuple[int, tuple[str, ...]], tuple[LaneMap, ReferenceLine]] = {}

    def reset(self) -> None:
        """Forget the previous plan (a new episode); the workspaces are kept."""
        self.previous = None
        self._path_warm = None
        self._lane_kept = None

    def reference_line(self, lane_map: LaneMap, route: Sequence[str]) -> ReferenceLine:
        """The reference line of a route (cached per map and route)."""
        key = (id(lane_map), tuple(route))
        hit = self._references.get(key)
        if hit is not None and hit[0] is lane_map:
            return hit[1]
        ref = ReferenceLine.from_lanes(lane_map, route, ahead_m=self.config.path.length_m + 50.0)
        if len(self._references) >= _REFERENCE_CACHE:
            self._references.pop(next(iter(self._references)))
        self._references[key] = (lane_map, ref)
        return ref

    # --- the cycle ------------------------------------------------------------------------

    def plan(
        self,
        scene: Scene,
        t_index: int | None = None,
        predictor: Any = None,
        route_lanes: Sequence[str] | None = None,
        cost_map: CostMap | None = None,
        stop_at_route_end: bool | None = None,
        stop_lanes: Mapping[str, Signal] | None = None,
        link_states: Mapping[str, str] | None = None,
    ) -> PlanResult:
        """One planning cycle (see the module docstring).

        Args:
            scene: the scene, with an SDV observed at ``t_index``.
            t_index: the current step; None: the SDV's last observed step.
            predictor: the cost map's predictor when ``cost_map`` is None (see
                :func:`lonplan.costmap.costmap`).
            route_lanes: the route's lane ids, each a successor of the one before; None:
                read from the SDV's recorded future.
            cost_map: the cost map; None: ``costmap(scene, t_index, predictor=predictor)``.
            stop_at_route_end: a stop fence where ``route_lanes`` end; None: the config's
                ``stop_at_route_end``.
            stop_lanes: route lanes whose end is the stop line of a red or yellow
                signal, and its state (lanes off the route are ignored); each is a stop
                fence unless it is too late to stop (:class:`Signal`).
            link_states: junction-entry lane -> SUMO link state of its signal now (every
                signal, for the actors' right of way:
                :mod:`lonplan.planning.right_of_way`); None: no signals known.

        Raises:
            SceneError: no SDV, the SDV unobserved at ``t_index``, or too far from its route.
            MapError: ``route_lanes`` empty, unknown, or not chained by successors.
        """
        return self._plan(
            scene, t_index, predictor, route_lanes, cost_map, stop_at_route_end,
            self._cycle_budget(), stop_lanes, link_states,
        )  # fmt: skip

    def _cycle_budget(self) -> int:
        """The cycle's ADMM iterations: more without a previous plan to warm start from."""
        cfg = self.config
        cold = self.previous is None
        return cfg.qp_iterations_cold_cycle if cold else cfg.qp_iterations_per_cycle

    def _plan(
        self,
        scene: Scene,
        t_index: int | None,
        predictor: Any,
        route_lanes: Sequence[str] | None,
        cost_map: CostMap | None,
        stop_at_route_end: bool | None,
        qp_budget: int,
        stop_lanes: Mapping[str, Signal] | None = None,
        link_states: Mapping[str, str] | None = None,
    ) -> PlanResult:
        """:meth:`plan` with the ADMM iterations that this plan's QPs may use together."""
        start = time.perf_counter()
        cfg = self.config
        if scene.sdv_id is None:
            raise SceneError(f"scene {scene.scene_id!r} has no SDV (sdv_id is None)")
        sdv = scene.track(scene.sdv_id)
        if t_index is None:
            t = int(sdv.valid_indices()[-1])
        else:
            t = scene.check_t_index(t_index)
        ego = EgoState.from_scene(scene, t)
        if route_lanes is None:
            if self._route_lanes_cache[0] is not scene:
                self._route_lanes_cache = (scene, {})
            route = route_from_log(scene, t, cfg.path.length_m + 50.0, self._route_lanes_cache[1])
        elif isinstance(route_lanes, str):
            raise MapError(
                f"route_lanes must be a sequence of lane ids, got the string {route_lanes!r}"
            )
        else:
            route = tuple(str(x) for x in route_lanes)
        ref = self.reference_line(scene.map, route)
        costmap_s = 0.0
        if cost_map is None:
            from lonplan.costmap import costmap

            before = time.perf_counter()
            cost_map = costmap(scene, t, predictor=predictor)
            costmap_s = time.perf_counter() - before
        stop_at_end = cfg.stop_at_route_end if stop_at_route_end is None else stop_at_route_end
        result = self._cycle(
            scene, t, ego, ref, cost_map, stop_at_end, qp_budget, dict(stop_lanes or {}),
            link_states,
        )  # fmt: skip
        result = _with_total(result, time.perf_counter() - start - costmap_s)
        self.previous = result
        return result

    def plan_lane_change(
        self,
        scene: Scene,
        t_index: int | None,
        change_lanes: Sequence[str],
        keep_lanes: Sequence[str],
        cost_map: CostMap,
        stop_lanes: Mapping[str, Signal] | None = None,
        link_states: Mapping[str, str] | None = None,
    ) -> tuple[PlanResult, bool]:
        """A cycle where the route needs a lane change now: change lanes, or wait for a gap.

        The plan on ``change_lanes`` (the route from the target lane on) is taken where it
        is OPTIMAL or OPTIMAL_INACCURATE with no violations (it is *acceptable*) and covers
        at least ``config.lane_change_wait_m`` over the horizon. Else the cycle is planned
        again on ``keep_lanes`` (the ego's own lane, with a stop fence where that lane
        leaves the route):

        - an acceptable lane change that waits (a car comes up the target lane from
          behind, and the ego stands until it has passed) gives way to keeping the lane
          where that plan is acceptable and covers at least ``config.lane_change_gain_m``
          more: the ego drives on along its lane and waits for the gap nearer its end, as a
          driver does, not where the lane change first became due;
        - a lane change that needs a fallback gives way to keeping the lane where that
          plans better: first, one that passes into an actor's hard bound is worse than
          one that does not (``PlanResult.actor_overrun_m``), whatever their statuses;
          then the lower status rank, then fewer violations; the lane change on a tie. A
          lane change into a car that the speed QP cannot yield to (the car comes up the
          target lane alongside, or drives just ahead of an ego that is faster) waits, on
          the ego's lane, up to its end: where the ego's lane ends too soon, it stops
          there rather than change lanes into the car.

        Once the lane is kept, the next cycle compares both plans again even where the lane
        change covers more than ``lane_change_wait_m``: a lane change that has started to
        move would otherwise win one cycle and lose the next. This is a gap acceptance read
        from the planner's own predictions. The second plan starts from the same previous
        plan as the first, and gets what the first left of the cycle's iteration budget
        (``config.qp_iterations_per_cycle``), but at least a third of it; the returned
        solve times and iterations are both plans' sums (what the cycle cost).
        ``stop_lanes`` and ``link_states`` (as in :meth:`plan`) hold for both plans.

        Returns:
            The plan, and whether it changes lanes.

        Raises:
            SceneError, MapError: as :meth:`plan`, for ``change_lanes`` (where only
                ``keep_lanes`` fails, the lane change is taken).
        """
        cfg = self.config
        deferring = self.previous is not None and self.previous is self._lane_kept
        before = (self.previous, self._path_warm)
        change = self.plan(
            scene, t_index, route_lanes=change_lanes, cost_map=cost_map,
            stop_lanes=stop_lanes, link_states=link_states,
        )  # fmt: skip
        change_ok = _acceptable(change)
        covers = float(change.trajectory.s_m[-1])
        if change_ok and covers >= cfg.lane_change_wait_m and not deferring:
            return change, True
        after_change = (self.previous, self._path_warm)
        self.previous, self._path_warm = before
        total = self._cycle_budget()
        left = max(
            total - self._budget_used(*change.iterations), int(total * _SECOND_PLAN_MIN_SHARE)
        )
        try:
            keep = self._plan(
                scene, t_index, None, keep_lanes, cost_map, True, left, stop_lanes, link_states
            )
        except (SceneError, MapError):  # the own lane cannot be planned on: change lanes
            self.previous, self._path_warm = after_change
            return change, True
        if change_ok:
            keeps = _acceptable(keep) and (
                float(keep.trajectory.s_m[-1]) >= covers + cfg.lane_change_gain_m
            )
        else:
            keeps = _fallback_order(keep) < _fallback_order(change)
        chosen = keep if keeps else change
        if not keeps:
            self.previous, self._path_warm = after_change
        a, b = change.solve_time_s, keep.solve_time_s
        times = SolveTimes(
            a.path_s + b.path_s, a.speed_s + b.speed_s, a.total_s + b.total_s,
            a.qp_cpu_s + b.qp_cpu_s,
        )  # fmt: skip
        iterations = (
            change.iterations[0] + keep.iterations[0],
            change.iterations[1] + keep.iterations[1],
        )
        chosen = dataclasses.replace(chosen, solve_time_s=times, iterations=iterations)
        self.previous = chosen
        self._lane_kept = chosen if keeps else None
        return chosen, not keeps

    def _cycle(
        self,
        scene: Scene,
        t: int,
        ego: EgoState,
        ref: ReferenceLine,
        cost_map: CostMap,
        stop_at_end: bool,
        qp_budget: int,
        stop_lanes: Mapping[str, Signal] | None = None,
        link_states: Mapping[str, str] | None = None,
    ) -> PlanResult:
        cfg = self.config
        stage = _Stage(qp_budget=qp_budget)
        # The ego is where its route starts (its lane, a little behind), on the pass it
        # drives along: a route that passes near itself again later, or that turns back,
        # must not pull it there.
        s0, l0 = ref.project_near(ego.xy_m, ref.route_start_s_m, ego.heading_rad)
        if abs(l0) > MAX_ROUTE_OFFSET_M or not ref.s_m[0] <= s0 <= ref.s_m[-1]:
            raise SceneError(
                f"scene {scene.scene_id!r}: the SDV is {abs(l0):.1f} m from its route "
                f"{list(ref.lane_ids)} (at s = {s0:.1f} m): wrong route_lanes?"
            )
        knots: FloatArray = s0 + np.arange(cfg.path.num_knots, dtype=np.float64) * cfg.path.ds_m
        statics = _static_actors(scene, t, cfg.path, self._static_memory(scene, t))
        bounds = lateral_bounds(
            ref, knots, l0, ego.length_m, ego.width_m, statics, cfg.path, max(ego.v_mps, 0.0)
        )
        heading_err = float(wrap_angle(ego.heading_rad - ref.heading_at(np.array([s0]))[0]))
        heading_err = float(np.clip(heading_err, -1.2, 1.2))
        kr0 = float(ref.kappa_at(np.array([s0]))[0])
        dl0 = (1.0 - kr0 * l0) * math.tan(heading_err)
        kappa0 = self._continued_curvature(scene, t, ego)
        path, lateral_stop_s = self._plan_path(
            ref, knots, ego, l0, dl0, kappa0, bounds, cost_map, stage
        )
        decisions: dict[str, Decision] = dict(bounds.decisions)
        times: FloatArray = np.arange(cfg.speed.num_steps, dtype=np.float64) * cfg.speed.dt_s
        ego_path = EgoPath(path.arc_m, path.xy_m, path.heading_rad)
        # Stop fences (blocking static actors, the lateral fallback's violation, the route
        # end, signals the ego can still stop for).
        fence_arcs = [
            float(np.interp(s, knots, path.arc_m)) for s in bounds.fences_s_ref_m.values()
        ]
        if lateral_stop_s is not None:
            fence_arcs.append(float(np.interp(lateral_stop_s, knots, path.arc_m)))
        if stop_at_end and ref.route_end_s_m < knots[-1]:
            fence_arcs.append(float(np.interp(ref.route_end_s_m, knots, path.arc_m)))
        for line_s in _signal_lines(ref, stop_lanes or {}, ego, s0, cfg):
            fence_arcs.append(float(np.interp(line_s, knots, path.arc_m)))
        # The Frenet bounds are exact on a straight reference only: where the path bends
        # sharply, its boxes may still touch a static actor. A fence stops before that.
        contact = first_contact(
            path.xy_m, path.heading_rad, path.arc_m, ego.length_m, ego.width_m, statics,
            _CONTACT_MARGIN_M,
        )  # fmt: skip
        if contact is not None:
            contact_arc, contact_id = contact
            fence_arcs.append(contact_arc + ego.length_m / 2)  # the ego's center stops short
            decisions[contact_id] = Decision.STOP
        v0 = max(ego.v_mps, 0.0)
        a0 = start_acceleration(v0, ego.a_mps2, cfg.limits)
        fence_front = min(fence_arcs, default=math.inf) - ego.length_m / 2
        # The gap shrinks where a comfortable stop cannot keep all of it; an ego at rest
        # holds where it is (the speed QP's hold) rather than creeping up.
        gap = fence_gap(fence_front, v0, a0, cfg) if v0 > _AT_REST_MPS else cfg.speed.stop_gap_m
        stop_line = fence_front - gap
        fences = np.full(len(times), stop_line)
        path_end = float(path.arc_m[-1]) - 0.5
        # What no actor sets: the hard upper bound that relaxing keeps, and that an
        # overrun into the actors' bounds is measured against.
        fences_upper = np.minimum(fences, path_end)
        # Speed reference and caps along the path.
        kappa_abs = np.maximum(np.abs(path.kappa), 1e-6)
        limit = ref.speed_limit_at(path.s_ref_m)
        v_ref_along = np.minimum(
            np.where(np.isnan(limit), cfg.speed.v_cruise_mps, limit),
            comfort_speed(path.arc_m, path.kappa, cfg.limits),
        )
        v_ref_along = anticipate(
            np.minimum(v_ref_along, cfg.speed.v_cruise_mps), path.arc_m, cfg.speed.v_ref_decel_mps2
        )
        # The reference never asks for harder braking than v_ref_brake from the ego's speed
        # (an ego handed over too fast for a curve): what must be harder, the hard caps
        # and bounds enforce, and the cost no longer trades comfort for tracking.
        v_now = max(ego.v_mps, 0.0)
        v_ref_along = np.maximum(
            v_ref_along,
            np.sqrt(np.maximum(v_now**2 - 2.0 * cfg.speed.v_ref_brake_mps2 * path.arc_m, 0.0)),
        )
        v_cap_along = np.minimum(
            cfg.limits.v_max_mps, np.sqrt(cfg.limits.a_lat_max_mps2 / kappa_abs)
        )
        # The free profile, which the yield / overtake decisions compare with, stops at the
        # fences. Against one that drove through a fence, a car joining the path near where
        # the ego stops was an overtake: the ego sped up to pass it, then braked the harder.
        s_free, _, _ = free_profile(
            v0, a0, path.arc_m, v_ref_along, len(times), cfg.speed.dt_s, cfg.limits,
            stop_m=stop_line, stop_decel_mps2=cfg.speed.v_ref_decel_mps2,
        )  # fmt: skip
        half_w = ego.width_m / 2 + cfg.speed.corridor_margin_m
        skip = frozenset({scene.sdv_id or "", *(a.actor_id for a in statics)})
        trajectories = cost_map.trajectories
        if cfg.speed.right_of_way:
            trajectories = hold_at_stop_lines(
                trajectories, scene.map, ref.lane_ids, link_states, cfg.speed.give_way_decel_mps2
            )
        footprints = st_footprints(
            ego_path, trajectories, times, half_w, skip,
            ego_length_m=ego.length_m, keep_speed=cfg.speed.keep_speed_bracket,
        )  # fmt: skip
        reach = limits_reach(v0, a0, cfg, len(times))
        memory = self._decision_memory(scene, t)
        points = conflict_points(ego_path, footprints)
        recalled = _recalled(memory, points, cfg.speed.decision_match_m)
        sb = speed_bounds(
            footprints,
            s_free,
            ego.length_m,
            fences,
            path_end,
            cfg.speed,
            reach.s_max_m,
            reach.s_min_m,
            kept={key: memory[j].decision for key, j in recalled.items()},
            cuts_in=abs(l0) > _CUT_IN_OFFSET_M,
        )
        memory = _remembered(memory, recalled, sb.decisions, points, float(scene.timestamps_s[t]))
        for (actor_id, _), decision in sb.decisions.items():
            if decision.rank > decisions.get(actor_id, Decision.IGNORE).rank:
                decisions[actor_id] = decision
        brake_v = reach.v_min_mps

        def caps(
            s_a: FloatArray, s_b: FloatArray, window_m: float = _CAP_WINDOW_M
        ) -> tuple[FloatArray, FloatArray]:
            # The lowest values between two position estimates (and ``window_m`` around them).
            lo = np.minimum(s_a, s_b) - window_m
            hi = np.maximum(s_a, s_b) + window_m
            v_ref = interval_min(path.arc_m, v_ref_along, lo, hi)
            v_cap = np.maximum(interval_min(path.arc_m, v_cap_along, lo, hi), brake_v + 0.1)
            return v_ref, v_cap

        profile = self._solve_speed(sb, v0, a0, s_free, caps, reach, path_end, stage)
        if profile is None:
            # Hard actor bounds moved within reach (fences and the path's end stay), then
            # every actor bound made soft.
            for relaxed, how in (
                (sb.within_reach(reach.s_min_m, reach.s_max_m, fences_upper), "moved within reach"),
                (sb.relaxed(cfg.speed, fences_upper, reach.s_min_m, reach.s_max_m), "softened"),
            ):
                if self._qp_budget(stage) < _MIN_SOLVE_ITERATIONS:
                    break
                profile = self._solve_speed(relaxed, v0, a0, s_free, caps, reach, path_end, stage)
                if profile is not None:
                    stage.worse(
                        PlanStatus.RELAXED,
                        f"speed QP infeasible with its hard actor bounds; bounds {how}",
                    )
                    break
        if profile is None:
            profile = self._previous_profile(scene, t, v0, times, sb, caps(s_free, s_free)[1])
            if profile is not None:
                stage.worse(PlanStatus.FALLBACK_PREVIOUS, "speed QP failed; previous plan reused")
        if profile is None:
            # Stop before the tightest hard upper bound (fences, path end, actors).
            within = float(np.min(sb.hard_upper_m[1:]))
            stop = comfortable_stop(v0, a0, cfg.limits, times, stop_within_m=within)
            profile = (stop.s_m, stop.v_mps, stop.a_mps2)
            stage.worse(
                PlanStatus.FALLBACK_STOP,
                f"no feasible speed profile; {stop.describe(cfg.limits)}",
            )
        trajectory = _compose(path, profile, times)
        s_done = trajectory.s_m
        violations = _violations(trajectory, path, sb, caps(s_done, s_done, 0.0)[1], cfg, ego)
        return PlanResult(
            status=stage.status,
            trajectory=trajectory,
            path=path,
            solve_time_s=SolveTimes(stage.path_time_s, stage.speed_time_s, 0.0, stage.qp_cpu_s),
            iterations=(stage.path_iters, stage.speed_iters),
            fallback_reason="; ".join(stage.reasons) if stage.reasons else None,
            decisions=decisions,
            violations=tuple(violations),
            route_lanes=ref.lane_ids,
            scene_id=scene.scene_id,
            sdv_id=scene.sdv_id or "",
            t_index=t,
            time_s=float(scene.timestamps_s[t]),
            decision_memory=memory,
            static_ids=frozenset(a.actor_id for a in statics),
            actor_overrun_m=_actor_overrun_m(s_done, sb, fences_upper),
        )

    # --- lateral --------------------------------------------------------------------------

    def _plan_path(
        self,
        ref: ReferenceLine,
        knots: FloatArray,
        ego: EgoState,
        l0: float,
        dl0: float,
        kappa0: float | None,
        bounds: LateralBounds,
        cost_map: CostMap,
        stage: _Stage,
    ) -> tuple[PathPlan, float | None]:
        """The path (QP, else the reference) and the s where the fallback path must stop.

        ``kappa0`` (the previous plan's curvature at the ego, None if there is none) pins
        l'' at knot 0, so that the curvature, and the yaw rate, does not jump between
        cycles; a solve that fails with the pin is repeated without it.
        """
        cfg = self.config
        pc, lim = cfg.path, cfg.limits
        n = len(knots)
        kappa_ref = ref.kappa_at(knots)
        k_max = np.maximum(lim.kappa_max_1pm, np.abs(kappa_ref))
        dev = lim.a_lat_max_mps2 / max(ego.v_mps, 3.0) ** 2
        ddl_lo = np.maximum(-k_max - kappa_ref, -dev)
        ddl_hi = np.minimum(k_max - kappa_ref, dev)
        ddl_lo, ddl_hi = np.minimum(ddl_lo, 0.0), np.maximum(ddl_hi, 0.0)
        warm = self._path_warm_start(ref, knots)
        l_bar = warm if warm is not None else bounds.l_ref_m.copy()
        l_bar = np.clip(l_bar, bounds.lower_m, bounds.upper_m)
        l_bar[0] = l0
        ddl0 = None
        if kappa0 is not None:
            ddl0 = float(np.clip(kappa0 - kappa_ref[0], ddl_lo[0], ddl_hi[0]))
        accepted: QPResult | None = None
        status = "failed"
        qp_warm = self._shifted_path_warm_start(ref, knots)
        iterations = pc.occupancy_iterations
        i = 0
        while i < iterations:
            i += 1
            c2, c1 = _occupancy_terms(ref, knots, l_bar, ego.width_m, cost_map, pc)
            data = PathQPData(
                ds_m=pc.ds_m,
                l0_m=l0,
                dl0=dl0,
                l_lower_m=bounds.lower_m,
                l_upper_m=bounds.upper_m,
                ddl_lower_1pm=ddl_lo,
                ddl_upper_1pm=ddl_hi,
                dddl_max_1pm2=lim.dkappa_max_1pm2,
                l_ref_m=bounds.l_ref_m,
                c2=c2,
                c1=c1,
                w_l=pc.w_l,
                w_dl=pc.w_dl,
                w_ddl=pc.w_ddl,
                w_dddl=pc.w_dddl,
                w_ref=pc.w_ref,
                ddl0_1pm=ddl0,
            )
            # A cold start (no previous solution to start from: the first cycle on a
            # route) gets the solver's own cap; the speed QPs' budget does not pay for it.
            cold = i == 1 and qp_warm is None
            budget = min(cfg.path_iterations_per_cycle, stage.qp_budget) - stage.path_iters
            if budget < _MIN_SOLVE_ITERATIONS and not cold:
                stage.note("path QP iteration budget of the cycle spent")
                break
            max_iter = cfg.path_solver.max_iter if cold else budget
            res = self.path_qp.solve(data, qp_warm if i == 1 else None, max_iter=max_iter)
            stage.add(res, path=True)
            status = res.status.value
            if not (res.status.ok or res.status is QPStatus.MAX_ITER):
                if ddl0 is not None and accepted is None:
                    ddl0, iterations = None, iterations + 1
                    continue
                break
            l_new = res.x[:n]
            if (l_new < bounds.lower_m - _PATH_TOL_M).any() or (
                l_new > bounds.upper_m + _PATH_TOL_M
            ).any():
                status = "outside its bounds"
                break
            accepted = res
            step = float(np.max(np.abs(l_new - l_bar)))
            l_bar = l_new
            if step < _CONVERGED_M:
                break
        if accepted is not None:
            self._path_warm = (accepted, ref.lane_ids, float(knots[0]))
            if accepted.status is not QPStatus.OPTIMAL:
                stage.worse(
                    PlanStatus.OPTIMAL_INACCURATE,
                    f"path QP {accepted.status.value}; its solution is within the bounds",
                )
            x = accepted.x
            lat = np.clip(x[:n], bounds.lower_m, bounds.upper_m)
            return _path_plan(ref, knots, lat, x[n : 2 * n], x[2 * n :], bounds), None
        # Fallback: the reference, the ego's offset and heading error fading out: a cosine
        # blend of l0 plus a cubic x (1 - x)^2 of the slope, so the path starts where and,
        # as far as a bounded swerve allows, as the ego points. Over at least 2 s, and long
        # enough that the peak curvature, at most |l0| (pi / blend)^2 / 2 + 4 |slope| /
        # blend, keeps the comfortable lateral acceleration at the ego's speed. The cubic
        # peaks at 4 |slope| blend / 27: the slope is capped so that it stays within
        # _FALLBACK_SWERVE_M (a large heading error is turned out of, not driven on).
        v = max(ego.v_mps, 0.0)
        ddl_max = cfg.limits.a_lat_comfort_mps2 / max(v, 1e-3) ** 2
        blend = max(
            10.0, 2.0 * v, math.pi * v * math.sqrt(abs(l0) / (2.0 * cfg.limits.a_lat_comfort_mps2))
        )
        slope = 0.0
        for _ in range(2):  # a capped slope needs no longer blend: the second pass holds
            cap = 27.0 * _FALLBACK_SWERVE_M / (4.0 * blend)
            slope = float(np.clip(dl0, -cap, cap))
            quad, lin = abs(l0) * math.pi**2 / 2.0, 4.0 * abs(slope)
            if quad > 0.0:
                inv = (math.sqrt(lin**2 + 4.0 * quad * ddl_max) - lin) / (2.0 * quad)
            else:
                inv = ddl_max / lin if lin > 0.0 else math.inf
            blend = max(blend, 1.0 / inv)
        x = np.clip((knots - knots[0]) / blend, 0.0, 1.0)
        inside = x < 1.0
        lat = l0 * 0.5 * (1.0 + np.cos(np.pi * x)) + slope * blend * x * (1.0 - x) ** 2
        dl = -l0 * 0.5 * np.pi / blend * np.sin(np.pi * x) + slope * (1.0 - x) * (1.0 - 3.0 * x)
        ddl = (
            -l0 * 0.5 * (np.pi / blend) ** 2 * np.cos(np.pi * x) + slope / blend * (6.0 * x - 4.0)
        ) * inside
        bad = (lat < bounds.lower_m - _PATH_TOL_M) | (lat > bounds.upper_m + _PATH_TOL_M)
        bad[0] = False
        stop_s = float(knots[np.argmax(bad)]) if bad.any() else None
        if stop_s is None:
            stage.worse(PlanStatus.FALLBACK_REFERENCE, f"path QP {status}; following the reference")
        else:
            stage.worse(
                PlanStatus.FALLBACK_REFERENCE,
                f"path QP {status}; the reference leaves the hard lateral bounds at "
                f"s = {stop_s - knots[0]:.1f} m ahead: stopping before it",
            )
        return _path_plan(ref, knots, lat, dl, ddl, bounds), stop_s

    def _recent_previous(self, scene: Scene, t: int) -> tuple[PlanResult, float] | None:
        """The previous plan and its age, if there is a recent one.

        It must be of this scene's SDV, older than 0 and at most ``previous_plan_max_age_s``.
        """
        prev = self.previous
        if prev is None or prev.scene_id != scene.scene_id or prev.sdv_id != scene.sdv_id:
            return None
        elapsed = float(scene.timestamps_s[t]) - prev.time_s
        if not 0.0 < elapsed <= self.config.previous_plan_max_age_s:
            return None
        return prev, elapsed

    def _decision_memory(self, scene: Scene, t: int) -> tuple[RememberedDecision, ...]:
        """The recent previous plan's remembered decisions younger than their memory."""
        recent = self._recent_previous(scene, t)
        if recent is None:
            return ()
        now = float(scene.timestamps_s[t])
        keep = self.config.speed.decision_memory_s
        return tuple(r for r in recent[0].decision_memory if now - r.time_s <= keep)

    def _static_memory(self, scene: Scene, t: int) -> frozenset[str]:
        """The actors that the recent previous plan took as static."""
        recent = self._recent_previous(scene, t)
        return frozenset() if recent is None else recent[0].static_ids

    def _continued_curvature(self, scene: Scene, t: int, ego: EgoState) -> float | None:
        """The previous plan's path curvature where the ego is now, if any.

        Only a recent plan of this scene's SDV counts (:meth:`_recent_previous`), with the
        ego on its path (within 0.5 m of a knot).
        """
        recent = self._recent_previous(scene, t)
        if recent is None:
            return None
        prev, _ = recent
        d = np.linalg.norm(prev.path.xy_m - ego.xy_m, axis=1)
        k = int(np.argmin(d))
        return float(prev.path.kappa[k]) if d[k] <= 0.5 else None

    def _shifted_path_warm_start(self, ref: ReferenceLine, knots: FloatArray) -> QPResult | None:
        """The last path QP solution moved to these knots, if there is a fitting one.

        It must be on the same reference line and at most half the path back (else OSQP
        starts from its last iterate).
        """
        if self._path_warm is None:
            return None
        res, lane_ids, first_knot = self._path_warm
        steps = round((float(knots[0]) - first_knot) / self.config.path.ds_m)
        if lane_ids != ref.lane_ids or not 0 <= steps <= len(knots) // 2:
            return None
        return self.path_qp.shifted(res, steps)

    def _path_warm_start(self, ref: ReferenceLine, knots: FloatArray) -> FloatArray | None:
        """The previous plan's offsets at these knots: the first linearization point."""
        prev = self.previous
        if prev is None or prev.route_lanes != ref.lane_ids:
            return None
        p = prev.path
        if knots[0] < p.s_ref_m[0] or knots[0] > p.s_ref_m[-1]:
            return None
        return np.interp(knots, p.s_ref_m, p.l_m)

    # --- longitudinal ---------------------------------------------------------------------

    def _speed_data(
        self, sb: SpeedBounds, v0: float, a0: float, v_ref: FloatArray, v_cap: FloatArray
    ) -> SpeedQPData:
        sc, lim = self.config.speed, self.config.limits
        return SpeedQPData(
            dt_s=sc.dt_s,
            v0_mps=v0,
            a0_mps2=a0,
            s_lower_m=sb.hard_lower_m,
            s_upper_m=sb.hard_upper_m,
            s_soft_lower_m=sb.soft_lower_m,
            s_soft_upper_m=sb.soft_upper_m,
            slack_w2_upper=sb.w2_upper,
            slack_w2_lower=sb.w2_lower,
            slack_w1_upper=sb.w1_upper,
            slack_w1_lower=sb.w1_lower,
            v_upper_mps=v_cap,
            v_ref_mps=v_ref,
            a_min_mps2=lim.a_min_mps2,
            a_max_mps2=lim.a_max_mps2,
            jerk_min_mps3=lim.jerk_min_mps3,
            jerk_max_mps3=lim.jerk_max_mps3,
            headway_s=0.0,  # the following distance is in the bounds (lonplan.planning.st)
            w_v=sc.w_v,
            w_a=sc.w_a,
            w_jerk=sc.w_jerk,
            a_soft_min_mps2=lim.a_comfort_min_mps2,
            w_brake=sc.w_brake,
            w_brake_linear=sc.w_brake_linear,
        )

    def _solve_speed(
        self,
        sb: SpeedBounds,
        v0: float,
        a0: float,
        s_guess: FloatArray,
        caps: Any,
        reach: Reach,
        path_end_m: float,
        stage: _Stage,
    ) -> tuple[FloatArray, FloatArray, FloatArray] | None:
        """(s, v, a) of the speed QP (see the module docstring), or None if it failed.

        ``path_end_m``: the hard upper bound where the path ends (not a stop: the reference
        does not approach it).

        An iterate at OSQP's iteration cap is used when it passes the same checks as a
        solution (OPTIMAL_INACCURATE). OSQP starts from its last iterate: the last solution
        shifted in time was a worse start (on 482 speed QPs of closed-loop episodes, 91
        reached the iteration cap from it, 48 from the last iterate).
        """
        cfg = self.config
        n = len(s_guess)
        if v0 <= _AT_REST_MPS:
            # An ego at rest can always hold: upper bounds behind it (it came to rest past
            # a fence or inside an actor's gap) are moved onto it, and the QP plans the
            # hold, or the start once they clear, instead of a stop fallback every cycle.
            sb = sb.clamped(reach.s_min_m, np.full(n, np.inf))
            # Pinned (less than _HOLD_GAP_M of room within the next second): the hold
            # itself. Its QP has a single feasible point, ADMM's worst case (600 capped
            # iterations a cycle, for as long as the ego waits).
            ahead = slice(1, 1 + round(1.0 / cfg.speed.dt_s))
            if (sb.hard_upper_m[ahead] - reach.s_min_m[ahead] < _HOLD_GAP_M).any():
                hold = (reach.s_min_m.copy(), np.zeros(n), np.zeros(n))
                # At zero speed no cap binds: only the hard bounds and limits are checked.
                if not speed_problems(*hold, sb, np.full(n, np.inf), cfg):
                    return hold
        if (sb.hard_upper_m[1:] < reach.s_min_m[1:] - S_TOL_M).any() or (
            sb.hard_lower_m[1:] > reach.s_max_m[1:] + S_TOL_M
        ).any():
            stage.note("hard s-bounds out of reach within the limits")
            return None
        # Bounds out of reach by less than the tolerance (an actor bound at the stopped
        # ego's bumper) are moved onto it: a QP that no profile satisfies by millimetres
        # costs OSQP its whole iteration budget.
        sb = sb.clamped(reach.s_min_m, reach.s_max_m)

        # The reference approaches the hard upper bounds (stop fences too, also where one
        # is the only bound) and the soft ones of likely actors (weights of p >= p_hard:
        # hard yields' headway, relaxed hard bounds), not the path's end (not a stop).
        likely = sb.w1_upper >= cfg.speed.w_slack_linear * cfg.speed.p_hard
        upper = np.minimum(sb.hard_upper_m, np.where(likely, sb.soft_upper_m, np.inf))
        approach_upper = np.where(upper < path_end_m - 1e-6, upper, np.inf)

        def reference(s_a: FloatArray, s_b: FloatArray) -> tuple[FloatArray, FloatArray]:
            v_ref, v_cap = caps(s_a, s_b)
            decel = cfg.speed.v_ref_decel_mps2
            return approach(v_ref, approach_upper, cfg.speed.dt_s, decel), v_cap

        v_ref, v_cap = reference(s_guess, s_guess)
        for attempt in range(2):
            budget = self._qp_budget(stage)
            if budget < _MIN_SOLVE_ITERATIONS:
                stage.note("QP iteration budget of the cycle spent")
                return None
            data = self._speed_data(sb, v0, a0, v_ref, v_cap)
            max_iter = min(cfg.speed_solver.max_iter, budget)
            res = self.speed_qp.solve(data, max_iter=max_iter)
            stage.add(res, path=False)
            if not (res.status.ok or res.status is QPStatus.MAX_ITER):
                stage.note(f"speed QP {res.status.value} after {res.iterations} iterations")
                return None
            s, v, a = res.x[:n], res.x[n : 2 * n], res.x[2 * n : 3 * n]
            problems = speed_problems(s, v, a, sb, v_cap, cfg)
            if problems:
                stage.note("speed QP solution rejected: " + problems[0])
                return None
            if attempt == 1:
                break
            # The caps were read at the guessed positions: where the solution drives faster
            # than the caps at its own positions, solve again with those.
            v_ref_here, v_cap_here = reference(s, s)
            if (v <= v_cap_here + V_TOL_MPS).all():
                break
            v_ref, v_cap = v_ref_here, v_cap_here
        if res.status is QPStatus.OPTIMAL_INACCURATE:
            stage.worse(PlanStatus.OPTIMAL_INACCURATE, "speed QP solved inaccurately")
        elif res.status is QPStatus.MAX_ITER:
            stage.worse(
                PlanStatus.OPTIMAL_INACCURATE,
                f"speed QP stopped at its iteration cap ({res.iterations}); the iterate passed "
                "the checks",
            )
        return s, np.maximum(v, 0.0), a  # _compose keeps s monotone

    def _qp_budget(self, stage: _Stage) -> int:
        """ADMM iterations left to the plan's QPs."""
        return stage.qp_budget - self._budget_used(stage.path_iters, stage.speed_iters)

    def _budget_used(self, path_iters: int, speed_iters: int) -> int:
        """The iterations that count against the cycle's budget (not a cold path start's)."""
        return min(path_iters, self.config.path_iterations_per_cycle) + speed_iters

    def _previous_profile(
        self,
        scene: Scene,
        t: int,
        v0: float,
        times: FloatArray,
        sb: SpeedBounds,
        v_cap: FloatArray,
    ) -> tuple[FloatArray, FloatArray, FloatArray] | None:
        recent = self._recent_previous(scene, t)
        if recent is None:
            return None
        prev, elapsed = recent
        tr = prev.trajectory
        s, v, a = shifted_profile(
            tr.t_s, tr.s_m, tr.v_mps, tr.a_mps2, elapsed, times, self.config.limits
        )
        if abs(v[0] - v0) > _PREVIOUS_SPEED_TOL_MPS:
            return None
        v = v.copy()
        v[0] = v0
        if speed_problems(s, v, a, sb, v_cap, self.config):
            return None
        return s, v, a


# --- helpers ------------------------------------------------------------------------------


def _static_actors(
    scene: Scene, t: int, pc: PathQPConfig, was_static: frozenset[str]
) -> list[StaticActor]:
    """The actors that are static at step ``t``, with hysteresis for all but vehicles.

    Slower than ``pc.static_speed_mps``, or, a cyclist, pedestrian or other non-vehicle,
    slower than ``pc.static_release_mps`` and static in the recent previous plan
    (``was_static``); the SDV and invalid tracks never. A vehicle gets no hysteresis: one
    starting off from the lane edge is pulling out, and must be a moving actor (its
    timed paths) as soon as it moves (grid episodes 31 and 67, where it was not: a near
    miss each).
    """
    out = []
    for actor_id, track in scene.tracks.items():
        if actor_id == scene.sdv_id or not track.valid[t]:
            continue
        held = actor_id in was_static and track.kind not in VEHICLE_KINDS
        limit = pc.static_release_mps if held else pc.static_speed_mps
        if track.speed_mps[t] < limit:
            out.append(
                StaticActor(
                    actor_id,
                    track.kind,
                    track.xy_m[t].copy(),
                    float(track.heading_rad[t]),
                    track.length_m,
                    track.width_m,
                )
            )
    return out


def _occupancy_terms(
    ref: ReferenceLine,
    knots: FloatArray,
    l_bar: FloatArray,
    ego_width_m: float,
    cost_map: CostMap,
    pc: Any,
) -> tuple[FloatArray, FloatArray]:
    """(c2, c1) (n,) of the occupancy cost linearized around ``l_bar`` (with the proximal term)."""
    n = len(knots)
    if pc.w_occupancy <= 0:
        return np.full(n, pc.w_prox), -2.0 * pc.w_prox * l_bar
    d = pc.occupancy_probe_m
    offsets = np.array([-ego_width_m / 2, 0.0, ego_width_m / 2])
    probes = l_bar[None, :, None] + np.array([-d, 0.0, d])[:, None, None] + offsets[None, None, :]
    s = np.broadcast_to(knots[None, :, None], probes.shape)
    pts = ref.to_world(s.ravel(), probes.ravel())
    p = cost_map.sample(pts, "occupancy").reshape(probes.shape).mean(axis=2)
    g = (p[2] - p[0]) / (2 * d)
    h = np.maximum((p[2] - 2 * p[1] + p[0]) / d**2, 0.0)
    w = pc.w_occupancy
    c2 = w * h / 2 + pc.w_prox
    c1 = w * (g - h * l_bar) - 2.0 * pc.w_prox * l_bar
    return c2, c1


def _path_plan(
    ref: ReferenceLine,
    knots: FloatArray,
    lat: FloatArray,
    dl: FloatArray,
    ddl: FloatArray,
    bounds: LateralBounds,
) -> PathPlan:
    kappa_ref = ref.kappa_at(knots)
    xy = ref.to_world(knots, lat)
    heading = ref.heading_at(knots) + np.arctan2(dl, 1.0 - kappa_ref * lat)
    return PathPlan(
        s_ref_m=knots,
        l_m=lat,
        dl=dl,
        ddl_1pm=ddl,
        lower_m=bounds.lower_m,
        upper_m=bounds.upper_m,
        xy_m=xy,
        heading_rad=heading,
        kappa=kappa_ref + ddl,
        arc_m=arc_length(xy),
    )


def _compose(
    path: PathPlan, profile: tuple[FloatArray, FloatArray, FloatArray], times: FloatArray
) -> EgoTrajectory:
    s, v, a = profile
    s = np.clip(np.maximum.accumulate(s), 0.0, path.arc_m[-1])
    xy = np.stack([np.interp(s, path.arc_m, path.xy_m[:, k]) for k in range(2)], axis=1)
    heading = wrap_angle(np.interp(s, path.arc_m, np.unwrap(path.heading_rad)))
    jerk = np.diff(a) / np.diff(times)
    return EgoTrajectory(
        t_s=times,
        xy_m=xy,
        heading_rad=heading,
        v_mps=np.maximum(v, 0.0),
        a_mps2=a,
        jerk_mps3=np.concatenate([jerk, jerk[-1:]]),
        s_m=s,
        l_m=np.interp(s, path.arc_m, path.l_m),
        kappa=np.interp(s, path.arc_m, path.kappa),
    )


def _violations(
    traj: EgoTrajectory,
    path: PathPlan,
    sb: SpeedBounds,
    v_cap: FloatArray,
    cfg: PlanConfig,
    ego: EgoState,
) -> list[str]:
    out = speed_problems(traj.s_m, traj.v_mps, traj.a_mps2, sb, v_cap, cfg)
    # Lateral bounds at the positions the ego actually reaches (knot 0 is the ego's own).
    reached = path.arc_m <= traj.s_m[-1] + ego.length_m / 2
    reached[0] = False
    lo = path.l_m < path.lower_m - _PATH_TOL_M
    hi = path.l_m > path.upper_m + _PATH_TOL_M
    if ((lo | hi) & reached).any():
        i = int(np.argmax((lo | hi) & reached))
        out.append(f"path leaves its hard lateral bounds {path.arc_m[i]:.1f} m ahead")
    return out


def _actor_overrun_m(s_m: FloatArray, sb: SpeedBounds, fences_upper_m: FloatArray) -> float:
    """How far (m) a profile's positions s (T,) pass into the actors' hard s-bounds.

    An upper bound counts where it lies below ``fences_upper_m`` (T,; the stop fences and
    the path's end): there an actor sets it. Every hard lower bound is an actor's. 0 where
    the profile keeps clear of them (step 0, the ego's own position, excluded).
    """
    k = slice(1, None)
    upper, lower = sb.hard_upper_m[k], sb.hard_lower_m[k]
    by_actor = upper < fences_upper_m[k] - S_TOL_M
    over = np.where(by_actor, s_m[k] - upper, 0.0)
    under = np.where(np.isfinite(lower), lower - s_m[k], 0.0)
    return float(max(0.0, over.max(initial=0.0), under.max(initial=0.0)))


def _fallback_order(result: PlanResult) -> tuple[bool, int, int]:
    """Sort key of two plans that need fallbacks (lower is better).

    A plan that passes into an actor's hard bound (a planned collision, as far as the
    predictions go) is worse than any that does not, whatever its status; then the lower
    status rank; then fewer violations.
    """
    return (result.actor_overrun_m > S_TOL_M, result.status.rank, len(result.violations))


def _acceptable(result: PlanResult) -> bool:
    """A plan without a fallback: OPTIMAL or OPTIMAL_INACCURATE, with no violations."""
    return result.status.rank <= PlanStatus.OPTIMAL_INACCURATE.rank and not result.violations


def _with_total(result: PlanResult, total_s: float) -> PlanResult:
    times = dataclasses.replace(result.solve_time_s, total_s=total_s)
    return dataclasses.replace(result, solve_time_s=times)


_PLANNERS: dict[PlanConfig, Planner] = {}


def _recalled(
    memory: Sequence[RememberedDecision],
    points: Mapping[tuple[str, int], tuple[float, float]],
    radius_m: float,
) -> dict[tuple[str, int], int]:
    """Footprint (actor id, trajectory index) -> index into ``memory`` of its entry.

    A footprint's entry is its actor's whose conflict point lies nearest to the
    footprint's (``points``), within ``radius_m``; a footprint without one is new.
    """
    out: dict[tuple[str, int], int] = {}
    for key, (x, y) in points.items():
        near = [
            (math.hypot(r.conflict_xy[0] - x, r.conflict_xy[1] - y), j)
            for j, r in enumerate(memory)
            if r.actor_id == key[0]
        ]
        dist, j = min(near, default=(math.inf, -1))
        if dist <= radius_m:
            out[key] = j
    return out


def _remembered(
    memory: Sequence[RememberedDecision],
    recalled: Mapping[tuple[str, int], int],
    decided: Mapping[tuple[str, int], Decision],
    points: Mapping[tuple[str, int], tuple[float, float]],
    now_s: float,
) -> tuple[RememberedDecision, ...]:
    """``memory`` updated with a cycle's footprint decisions (keyed (actor id, path)).

    Every footprint decided YIELD or OVERTAKE this cycle is remembered at its conflict
    point; an entry that a footprint of this cycle recalled (``recalled``, from
    :func:`_recalled`) is replaced by it, or forgotten where that footprint has neither
    (it no longer conflicts). An entry that no footprint recalled stays: a path whose
    probability or timing misses the ego's path for a cycle or two must not reset the
    hysteresis.
    """
    replaced = set(recalled.values())
    kept = [r for j, r in enumerate(memory) if j not in replaced]
    new = [
        RememberedDecision(key[0], decision, now_s, points[key])
        for key, decision in decided.items()
        if decision in (Decision.YIELD, Decision.OVERTAKE)
    ]
    return (*kept, *new)


def _signal_lines(
    ref: ReferenceLine,
    stop_lanes: Mapping[str, Signal],
    ego: EgoState,
    s_ego: float,
    cfg: PlanConfig,
) -> list[float]:
    """Reference s of the stop lines (ends of ``stop_lanes``) that the ego stops before.

    ``s_ego``: the ego's center on ``ref``. A line is driven through where the ego's front
    has passed it, or where a jerk-limited stop from the ego's speed and acceleration no
    longer ends ``stop_gap_min_m`` before it (the smallest gap that a stop fence shrinks
    to: :func:`~lonplan.planning.speed_profile.fence_gap`): braking at up to
    ``signal_decel_mps2`` at a yellow, at up to the emergency deceleration at a red.
    (Judged by the speed alone, an ego accelerating into a yellow would brake too late:
    the jerk limit takes a second to turn the acceleration into braking.)
    """
    if not stop_lanes:
        return []
    front = s_ego + ego.length_m / 2
    v0 = max(ego.v_mps, 0.0)
    a0 = start_acceleration(v0, ego.a_mps2, cfg.limits)
    decel = {
        Signal.RED: cfg.limits.emergency_decel_mps2,
        Signal.YELLOW: cfg.speed.signal_decel_mps2,
    }
    needed = {state: stop_distance(v0, a0, d, cfg.limits) for state, d in decel.items()}
    return [
        float(end_s)
        for lane_id, end_s in zip(ref.lane_ids, ref.lane_end_s_m, strict=True)
        if lane_id in stop_lanes
        and end_s >= front
        and (
            v0 < 0.1
            or needed[stop_lanes[lane_id]] <= float(end_s) - front - cfg.speed.stop_gap_min_m
        )
    ]


def plan(
    scene: Scene,
    t_index: int | None = None,
    predictor: Any = None,
    config: PlanConfig | None = None,
    route_lanes: Sequence[str] | None = None,
    cost_map: CostMap | None = None,
    planner: Planner | None = None,
    stop_lanes: Mapping[str, Signal] | None = None,
    link_states: Mapping[str, str] | None = None,
) -> PlanResult:
    """Plan the SDV's next 8 s (see the module docstring for the cycle).

    Args:
        scene: the scene, with an SDV observed at ``t_index``.
        t_index: the current step; None: the SDV's last observed step.
        predictor: the cost map's predictor when ``cost_map`` is None.
        config: the planner's configuration (None: ``PLAN_DEFAULT``).
        route_lanes: the route's lane ids; None: from the SDV's recorded future.
        cost_map: the cost map; None: built with :func:`lonplan.costmap.costmap`.
        planner: a :class:`Planner` to use (its workspaces and previous plan); None: the
            process-wide planner of ``config``.
        stop_lanes: route lanes whose end is a red or yellow signal's stop line, and its
            state (see :meth:`Planner.plan`).
        link_states: junction-entry lane -> SUMO link state of every signal now (see
            :meth:`Planner.plan`).

    Returns:
        The :class:`PlanResult`.
    """
    if planner is None:
        config = PLAN_DEFAULT if config is None else config
        planner = _PLANNERS.get(config)
        if planner is None:
            planner = _PLANNERS[config] = Planner(config)
    elif config is not None and config != planner.config:
        raise ConfigError("plan(): config differs from planner.config; pass one of them")
    return planner.plan(
        scene, t_index, predictor, route_lanes, cost_map,
        stop_lanes=stop_lanes, link_states=link_states,
    )  # fmt: skip
