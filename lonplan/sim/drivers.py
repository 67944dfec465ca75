"""Who drives the SDV in the closed loop: SUMO itself, a constant-speed lane keeper, or the planner.

Every planning cycle (every ``plan_period_s``) a driver gets the scene at now (its last
step), the SDV's route lanes and the world, and returns the motion to follow until the next
cycle together with a :class:`CycleRecord`. Drivers:

- :class:`SumoDriver` (``--predictor sumo``): SUMO's own driver model drives the SDV; no
  control, the reference of the harness (and of progress).
- :class:`ConstantSpeedDriver`: follows the route lanes' centerline at a constant speed;
  a check of the control path that needs no planner.
- :class:`PlannerDriver`: :func:`lonplan.planning.plan` with a predictor (``lon``, ``mtp``,
  ``ukf``, ``cv``, or ``oracle``: :class:`~lonplan.sim.oracle.OraclePredictor`), and the
  route's red and yellow signals as stop lines
  (:meth:`~lonplan.sim.world.SumoWorld.signal_stops`).

When the planner raises a :class:`~lonplan.errors.SceneError` or
:class:`~lonplan.errors.MapError` (this scene, this route) or returns a trajectory that
cannot be followed (non-finite, or shorter than the next cycle), the harness brakes along
the current heading at ``HARNESS_BRAKE_MPS2`` and records the cycle as one without a
trajectory: the goal "every step returns a trajectory" is counted, not assumed. Other
errors (a missing checkpoint, a bad configuration) fail the episode.

Shapes: T trajectory samples.
"""

from __future__ import annotations

import abc
import dataclasses
import math
import time
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from lonplan.config import REACH_LEVELS_DEFAULT, ReachLevels
from lonplan.errors import ConfigError, MapError, SceneError
from lonplan.geometry import FloatArray
from lonplan.scene import Scene
from lonplan.sim.routes import LaneChain, project_on_polyline
from lonplan.sim.safety import along_chain
from lonplan.sim.world import SumoWorld

HARNESS_BRAKE_MPS2 = 4.0
"""Deceleration of the harness's own stop when a cycle has no usable trajectory."""

_OK_STATUSES = frozenset({"OPTIMAL", "OPTIMAL_INACCURATE"})


@dataclass(frozen=True, eq=False)
class PlannedMotion:
    """A motion for the SDV, times from the planning cycle's start (now = 0).

    Attributes:
        t_s: (T,) strictly increasing times, the first <= 0.
        xy_m: (T,2) box center.
        heading_rad: (T,) heading (unwrapped).
        v_mps: (T,) speed.
        a_mps2: (T,) acceleration.
    """

    t_s: FloatArray = field(repr=False)
    xy_m: FloatArray = field(repr=False)
    heading_rad: FloatArray = field(repr=False)
    v_mps: FloatArray = field(repr=False)
    a_mps2: FloatArray = field(repr=False)

    def __post_init__(self) -> None:
        n = len(self.t_s)
        for name, shape in (
            ("xy_m", (n, 2)),
            ("heading_rad", (n,)),
            ("v_mps", (n,)),
            ("a_mps2", (n,)),
        ):
            if np.shape(getattr(self, name)) != shape:
                raise ValueError(f"PlannedMotion.{name} must have shape {shape}")
        if n < 2 or (np.diff(self.t_s) <= 0).any():
            raise ValueError("PlannedMotion.t_s must hold >= 2 strictly increasing times")

    def at(self, t_s: float) -> tuple[FloatArray, float, float, float]:
        """(center (2,), heading, speed, acceleration) at ``t_s`` (linear interpolation)."""
        t = self.t_s
        xy = np.array([np.interp(t_s, t, self.xy_m[:, 0]), np.interp(t_s, t, self.xy_m[:, 1])])
        return (
            xy,
            float(np.interp(t_s, t, self.heading_rad)),
            float(np.interp(t_s, t, self.v_mps)),
            float(np.interp(t_s, t, self.a_mps2)),
        )

    @classmethod
    def checked(
        cls,
        t_s: Any,
        xy_m: Any,
        heading_rad: Any,
        v_mps: Any,
        a_mps2: Any,
        min_horizon_s: float,
    ) -> PlannedMotion | None:
        """The motion if it is finite and reaches ``min_horizon_s``, else None."""
        arrays = [np.asarray(x, dtype=np.float64) for x in (t_s, xy_m, heading_rad, v_mps, a_mps2)]
        if any(not np.isfinite(a).all() for a in arrays):
            return None
        t, xy, h, v, a = arrays
        if t.ndim != 1 or len(t) < 2 or t[-1] < min_horizon_s - 1e-9 or t[0] > 1e-9:
            return None
        if xy.shape != (len(t), 2) or (np.diff(t) <= 0).any():
            return None
        return cls(t, xy, np.unwrap(h), v, a)


def braking_motion(
    xy_m: FloatArray, heading_rad: float, speed_mps: float, horizon_s: float
) -> PlannedMotion:
    """Straight braking at :data:`HARNESS_BRAKE_MPS2` from the current pose to a stop."""
    t = np.arange(0.0, horizon_s + 1e-9, 0.1)
    t_stop = speed_mps / HARNESS_BRAKE_MPS2
    tt = np.minimum(t, t_stop)
    s = speed_mps * tt - 0.5 * HARNESS_BRAKE_MPS2 * tt * tt
    v = np.maximum(speed_mps - HARNESS_BRAKE_MPS2 * t, 0.0)
    forward = np.array([math.cos(heading_rad), math.sin(heading_rad)])
    a = np.where(t < t_stop, -HARNESS_BRAKE_MPS2, 0.0)
    return PlannedMotion(t, xy_m + s[:, None] * forward, np.full_like(t, heading_rad), v, a)


@dataclass(frozen=True)
class CycleRecord:
    """What one planning cycle did.

    Attributes:
        time_s: simulation time of the cycle.
        status: the planner's status name (``"sumo"`` for the SUMO driver, ``"error"`` where
            it raised).
        has_trajectory: the planner returned a trajectory that could be followed.
        fallback: the planner used a fallback (status not OPTIMAL / OPTIMAL_INACCURATE).
        solve_time_s: the QPs' solve time (path + speed, wall clock), None without a QP.
        cycle_time_s: wall time of the whole cycle (prediction, cost map, plan).
        reason: fallback reason or error message (and the violations), empty otherwise.
        violations: hard constraints or limits the planned trajectory does not respect.
        solve_cpu_s: the same solves' CPU time (None without a QP): what they cost, where
            the wall time also counts SUMO and the other episodes sharing the cores.
    """

    time_s: float
    status: str
    has_trajectory: bool
    fallback: bool
    solve_time_s: float | None
    cycle_time_s: float
    reason: str = ""
    violations: int = 0
    solve_cpu_s: float | None = None


class Driver(abc.ABC):
    """Base class of SDV drivers; see the module docstring."""

    name: ClassVar[str] = ""
    controls: ClassVar[bool] = True

    def start(self, world: SumoWorld) -> None:  # noqa: B027 (an optional hook)
        """Called once when the episode hands the SDV to this driver."""

    @abc.abstractmethod
    def plan(
        self,
        scene: Scene,
        route: LaneChain,
        world: SumoWorld,
        time_s: float,
        horizon_s: float,
        keep_route: LaneChain | None = None,
    ) -> tuple[PlannedMotion | None, CycleRecord]:
        """The motion to follow from now, and the cycle's record.

        ``keep_route``: where ``route`` changes lanes at once (the SDV's lane does not lead
        as far along the route), the chain that keeps the SDV's lane; a driver may wait on
        it for a gap. None where no lane change is due.
        """


class SumoDriver(Driver):
    """SUMO's driver model drives the SDV (no control)."""

    name = "sumo"
    controls = False

    def plan(
        self,
        scene: Scene,
        route: LaneChain,
        world: SumoWorld,
        time_s: float,
        horizon_s: float,
        keep_route: LaneChain | None = None,
    ) -> tuple[PlannedMotion | None, CycleRecord]:
        """No motion: SUMO moves the SDV."""
        return None, CycleRecord(time_s, "sumo", True, False, None, 0.0)


class ConstantSpeedDriver(Driver):
    """Drives along the route lanes at a constant speed, keeping its lateral offset.

    A check of the control path that needs no planner (it ignores every other vehicle).

    Args:
        speed_mps: the speed.
    """

    name = "constant_speed"

    def __init__(self, speed_mps: float = 8.0) -> None:
        if not speed_mps >= 0:
            raise ConfigError(f"ConstantSpeedDriver: speed_mps must be >= 0, got {speed_mps}")
        self.speed_mps = float(speed_mps)

    def plan(
        self,
        scene: Scene,
        route: LaneChain,
        world: SumoWorld,
        time_s: float,
        horizon_s: float,
        keep_route: LaneChain | None = None,
    ) -> tuple[PlannedMotion | None, CycleRecord]:
        """Constant speed along the route's centerline from the SDV's projection."""
        started = time.perf_counter()
        assert scene.sdv_id is not None
        sdv = scene.tracks[scene.sdv_id]
        xy = sdv.xy_m[-1]
        if len(route.stations_s_m) < 2:
            motion = braking_motion(xy, float(sdv.heading_rad[-1]), 0.0, horizon_s)
            return motion, CycleRecord(time_s, "no_route", False, True, None, 0.0)
        s0, l0 = project_on_polyline(route.centerline_m, route.stations_s_m, xy)
        t = np.arange(0.0, horizon_s + 1e-9, 0.1)
        s = s0 + self.speed_mps * t
        points, heading = along_chain(route, s, l0)
        v = np.gradient(s, t)
        motion = PlannedMotion(t, points, heading, v, np.gradient(v, t))
        record = CycleRecord(time_s, "OPTIMAL", True, False, None, time.perf_counter() - started)
        return motion, record


class PlannerDriver(Driver):
    """:func:`lonplan.planning.plan` fed by a predictor (lon, mtp, ukf, cv or oracle).

    The cost map (:func:`lonplan.costmap.costmap`) is built here, on a square grid of
    ``costmap_size_m`` (0.5 m cells) centred ``costmap_ahead_m`` ahead of the SDV, with
    ``mc_samples`` Monte Carlo samples per mixture: smaller than the cost map's defaults
    (200 m centred on the SDV, 200 samples) for throughput; the planner's 160 m path reads
    the grid's fill value (0) past its edge.

    Args:
        predictor: the predictor's name.
        preset: the :class:`~lonplan.planning.config.PlanConfig` preset name.
        costmap_size_m: grid side.
        costmap_ahead_m: grid centre ahead of the SDV.
        mc_samples: Monte Carlo samples per mixture.
        reach_levels: where LON's most likely paths' reaches are read.
    """

    name = "planner"

    def __init__(
        self,
        predictor: str,
        preset: str = "default",
        costmap_size_m: float = 160.0,
        costmap_ahead_m: float = 30.0,
        mc_samples: int = 100,
        reach_levels: ReachLevels = REACH_LEVELS_DEFAULT,
    ) -> None:
        from lonplan.planning import PLAN_PRESETS, Planner

        if preset not in PLAN_PRESETS:
            raise ConfigError(
                f"unknown plan preset {preset!r}; expected one of {list(PLAN_PRESETS)}"
            )
        self.predictor_name = predictor
        self.config = PLAN_PRESETS[preset]
        self.planner = Planner(self.config)
        self.costmap_size_m = float(costmap_size_m)
        self.costmap_ahead_m = float(costmap_ahead_m)
        self.mc_samples = int(mc_samples)
        self.reach_levels = reach_levels
        self._predictor: Any = None

    def start(self, world: SumoWorld) -> None:
        """Build the predictor (a model loads once per driver) and forget the last plan."""
        if self.predictor_name == "oracle":
            from lonplan.sim.oracle import OraclePredictor

            self._predictor = OraclePredictor(world)
        elif self._predictor is None:
            self._predictor = _shared_predictor(self.predictor_name)
            # Load a model now: a missing checkpoint fails the episode, not each cycle.
            getattr(self._predictor, "model", None)
        self.planner.reset()  # no previous plan from another episode; workspaces kept

    def plan(
        self,
        scene: Scene,
        route: LaneChain,
        world: SumoWorld,
        time_s: float,
        horizon_s: float,
        keep_route: LaneChain | None = None,
    ) -> tuple[PlannedMotion | None, CycleRecord]:
        """Cost map and plan at now; see the module docstring for failures."""
        from lonplan.costmap import RESOLUTION_M, costmap
        from lonplan.grid import GridSpec
        from lonplan.planning import plan

        started = time.perf_counter()
        t = scene.num_steps - 1
        assert scene.sdv_id is not None
        sdv = scene.tracks[scene.sdv_id]
        heading = float(sdv.heading_rad[t])
        center = sdv.xy_m[t] + self.costmap_ahead_m * np.array([np.cos(heading), np.sin(heading)])
        spec = GridSpec.world_aligned(center, self.costmap_size_m, RESOLUTION_M)
        try:
            cost_map = costmap(
                scene,
                t,
                horizon_s=horizon_s,
                predictor=self._predictor,
                spec=spec,
                mc_samples=self.mc_samples,
                reach_levels=self.reach_levels,
            )
            if self.predictor_name == "oracle":
                timed = self._predictor.timed(scene, t, horizon_s=horizon_s)
                trajectories = dict(cost_map.trajectories)
                trajectories.update({a: (traj,) for a, traj in timed.items()})
                cost_map = dataclasses.replace(cost_map, trajectories=trajectories)
            changes = False
            # The SDV stops at red and yellow signals on either chain while it still can.
            chains = (
                route.lane_ids if keep_route is None else (*route.lane_ids, *keep_route.lane_ids)
            )
            stops = world.signal_stops(chains)
            # Every signal's state, for the other actors' right of way, where the planner uses it.
            signals = world.link_states() if self.planner.config.speed.right_of_way else None
            if keep_route is None:
                result = plan(
                    scene, t, route_lanes=list(route.lane_ids), cost_map=cost_map,
                    planner=self.planner, stop_lanes=stops, link_states=signals,
                )  # fmt: skip
            else:
                result, changes = self.planner.plan_lane_change(
                    scene, t, list(route.lane_ids), list(keep_route.lane_ids), cost_map, stops,
                    signals,
                )  # fmt: skip
        except (SceneError, MapError) as exc:  # this scene or route: recorded, the SDV brakes
            elapsed = time.perf_counter() - started
            return None, CycleRecord(time_s, "error", False, True, None, elapsed, str(exc)[:300])
        elapsed = time.perf_counter() - started
        traj = result.trajectory
        motion = PlannedMotion.checked(
            traj.t_s, traj.xy_m, traj.heading_rad, traj.v_mps, traj.a_mps2, 0.2
        )
        status = result.status.name
        reason = result.fallback_reason or ""
        if keep_route is not None and not changes:
            reason = "lane change deferred: keeps its lane for a gap" + (
                "; " + reason if reason else ""
            )
        if result.violations:
            shown = ", ".join(result.violations)
            reason = (reason + "; " if reason else "") + "violations: " + shown
        record = CycleRecord(
            time_s=time_s,
            status=status,
            has_trajectory=motion is not None,
            fallback=status not in _OK_STATUSES,
            solve_time_s=result.solve_time_s.path_s + result.solve_time_s.speed_s,
            cycle_time_s=elapsed,
            reason=reason[:300],
            violations=len(result.violations),
            solve_cpu_s=result.solve_time_s.qp_cpu_s,
        )
        return motion, record


_PREDICTORS: dict[str, Any] = {}


def _shared_predictor(name: str) -> Any:
    """One predictor object per name and process (a model loads once per worker)."""
    if name not in _PREDICTORS:
        from lonplan.predictors.registry import get_predictor

        _PREDICTORS[name] = get_predictor(name)
    return _PREDICTORS[name]


DRIVER_NAMES: tuple[str, ...] = ("lon", "mtp", "ukf", "cv", "oracle", "sumo")
"""Values of ``--predictor``: a predictor feeding the planner, or ``sumo`` (no planner)."""


def make_driver(
    predictor: str,
    preset: str = "default",
    costmap_size_m: float = 160.0,
    costmap_ahead_m: float = 30.0,
    mc_samples: int = 100,
    reach_levels: ReachLevels = REACH_LEVELS_DEFAULT,
) -> Driver:
    """The driver for a ``--predictor`` value (the cost-map settings go to the planner)."""
    if predictor == "sumo":
        return SumoDriver()
    if predictor == "constant_speed":
        return ConstantSpeedDriver()
    if predictor not in DRIVER_NAMES:
        raise ConfigError(f"unknown predictor {predictor!r}; expected one of {list(DRIVER_NAMES)}")
    return PlannerDriver(
        predictor, preset, costmap_size_m, costmap_ahead_m, mc_samples, reach_levels
    )
