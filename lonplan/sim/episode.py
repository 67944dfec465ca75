"""One closed-loop episode: SUMO traffic, the SDV handed to a driver, per-step safety checks.

Timeline of episode ``i`` (all at SUMO's 0.1 s step):

1. Inputs: network, vehicle types (assertive drivers) and routes from ``(seed, i)``
   (:func:`lonplan.sim.sumo.build_inputs`): identical for every predictor.
2. Warm-up of ``warmup_s`` with SUMO driving everyone; then the SDV is chosen
   (:meth:`SumoWorld.choose_sdv`: a passenger car with ``min_route_m`` of route left, the most
   junctions ahead), retrying every second for up to 30 s.
3. ``history_s`` more seconds with SUMO still driving the SDV fill the history buffer
   (predictors see a full history at the first cycle). From its choice on, SUMO drives the
   SDV calmly, within the planner's limits (``sdv_accel_mps2``, ``sdv_decel_mps2``, no
   driver imperfection, speed factor 1). The handover waits, up to ``handover_wait_s``, until
   the whole SDV is on open road with ``handover_lane_left_s`` of driving left on it before
   the next junction (:meth:`SumoWorld.sdv_clear_of_junctions`; the nodes where SUMO splits
   an edge at a lane-count change are road, not junctions) and no actor is within
   ``handover_min_ttc_s`` of it by either TTC of :mod:`lonplan.sim.safety`: handed over
   inside a sharp junction turn, just before one at speed, or a second from a crossing car,
   the driver would inherit a state that no comfortable plan continues (and its near miss
   or collision would be SUMO's). Where the wait runs out, the SDV is handed over as it is,
   and the episode's result says so (``handover_safe``).
4. ``duration_s`` seconds driven by the driver: every ``plan_period_s`` (0.2 s, 5 Hz) the
   scene is built from the buffer and the SDV's route lanes from its SUMO route, the driver
   plans, and at every 0.1 s step the SDV is moved to the plan's pose 0.1 s later
   (:meth:`SumoWorld.move_sdv`). Time stands still while the driver plans: the planner's
   wall time is measured and reported, not simulated. Where the route lanes change lanes
   at once, the driver also gets the chain that keeps the SDV's lane (it may wait there
   for a gap: :meth:`lonplan.planning.Planner.plan_lane_change`).

Every step records the SDV's state, its progress along its route (projection on the whole
remaining route's lane chain, searched near the previous one), the collision and near-miss
checks of :mod:`lonplan.sim.safety`, and whether it is on the drivable area. Contacts that
the driver did not make are not collisions: one at the handover, and one with an actor that
appears in contact (:func:`_collision_events`). The episode ends early when the SDV
reaches the end of its route (SUMO removes it).
"""

from __future__ import annotations

import os
import resource
import shutil
import tempfile
import time
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from lonplan.config import REACH_LEVELS_DEFAULT, ReachLevels
from lonplan.datagen.networks import check_network, network_for_scene
from lonplan.datagen.traffic import STEP_S
from lonplan.errors import ConfigError, MapWarning, SimulationError
from lonplan.geometry import BoolArray, FloatArray
from lonplan.io.sumo_net import read_sumo_net
from lonplan.map.lane_map import LaneMap
from lonplan.scene import ActorKind
from lonplan.sim.boxes import boxes_overlap
from lonplan.sim.comfort import NUPLAN_COMFORT, ComfortBounds
from lonplan.sim.drivers import (
    DRIVER_NAMES,
    CycleRecord,
    Driver,
    PlannedMotion,
    braking_motion,
    make_driver,
)
from lonplan.sim.routes import LaneChain, RoutePositionCheck, edge_of, project_on_polyline
from lonplan.sim.safety import (
    CollisionEvent,
    DrivableArea,
    classify_collision,
    front_bumper_touches,
    is_behind_rear_axle,
    sdv_corners,
    sdv_ttc,
)
from lonplan.sim.sumo import PROFILES, build_inputs, cached_inputs, sumo_api, sumo_command
from lonplan.sim.world import (
    RED_STATES,
    HistoryBuffer,
    Snapshot,
    SumoWorld,
    collision_log_count,
)

SETTINGS_BEFORE = {"regulate_junctions": False}
"""Settings that runs written before they existed had (read into their ``run.json``)."""

_SDV_RETRY_STEPS = 10
_SDV_RETRIES = 30
ARRIVAL_M = 1.0
"""The SDV has arrived when it is this close to its route's end."""


@dataclass(frozen=True)
class SimConfig:
    """Settings of a closed-loop run (shared by every episode).

    Attributes:
        network: ``spider``, ``random``, ``grid`` or ``mixed`` (cycles by episode index).
        predictor: ``lon``, ``mtp``, ``ukf``, ``cv``, ``oracle`` (feeding the planner) or
            ``sumo`` (SUMO drives the SDV).
        seed: run seed; episode ``i`` uses ``scene_seed(seed, i)``.
        warmup_s: SUMO-only seconds before the SDV is chosen.
        traffic_factor: multiplies the data generator's drawn insertion density.
        regulate_junctions: the junctions netgenerate leaves unregulated (a spider's centre)
            get the episode's drawn control, as its other junctions have
            (:func:`lonplan.sim.sumo.regulate_junctions`); False: netgenerate's network as
            the training data has it, where SUMO's drivers cross the centre yielding to no
            one (every run up to sim75).
        history_s: seconds of history buffered before the driver takes over.
        duration_s: seconds driven by the driver.
        plan_period_s: time between planning cycles (a multiple of 0.1 s).
        horizon_s: prediction horizon of the cost map.
        radius_m: vehicles within this distance of the SDV are read (and checked); 50 m
            beyond the scene's radius, so that a vehicle at 60 km/h enters the scene with
            the full 3 s of history that the predictors were trained on (a track starts
            when its vehicle is first read; LON's cells move a lot on a one-step history).
        scene_radius_m: vehicles within this distance of the SDV are in the planner's
            scene (predicted). At 60 m, a car oncoming at 13 m/s entered the scene under
            3 s before it crossed the path of an SDV inside a junction; at 80 m it is about
            4 s.
        min_route_m: the SDV needs this much route left when chosen.
        sdv_accel_mps2 / sdv_decel_mps2: SUMO's limits for the SDV before the handover
            (the planner's ``a_max`` and a comfortable deceleration).
        handover_lane_left_s: the handover needs the whole SDV outside junctions and this
            many seconds (at its speed, and 10 m at least) of road ahead of it before the
            next junction.
        handover_min_ttc_s: the handover also needs both TTCs (constant velocity and along
            lanes) to every actor to be at least this.
        handover_wait_s: the longest wait for such a place and moment after the history;
            then the SDV is handed over wherever it is.
        route_lookahead_m: length of the route lanes handed to the planner.
        drivers: SUMO driver profile (``assertive`` or ``datagen``).
        plan_preset: the planner's config preset.
        costmap_size_m: side of the cost map's square grid (0.5 m cells).
        costmap_ahead_m: the grid's center lies this far ahead of the SDV.
        mc_samples: Monte Carlo samples per trajectory mixture in the cost map.
        reach_levels: where LON's most likely paths' reaches are read (the cost map's).
        ttc_horizon_s: TTC look-ahead.
        near_miss_ttc_s: a near miss is a TTC below this.
        comfort: comfort bounds (nuPlan's).
    """

    network: str = "spider"
    predictor: str = "sumo"
    seed: int = 0
    warmup_s: float = 120.0
    traffic_factor: float = 1.0
    regulate_junctions: bool = True
    history_s: float = 3.0
    duration_s: float = 20.0
    plan_period_s: float = 0.2
    horizon_s: float = 9.0
    radius_m: float = 130.0
    scene_radius_m: float = 80.0
    min_route_m: float = 200.0
    sdv_accel_mps2: float = 2.0
    sdv_decel_mps2: float = 3.5
    handover_lane_left_s: float = 2.0
    handover_min_ttc_s: float = 1.5
    handover_wait_s: float = 20.0
    route_lookahead_m: float = 250.0
    drivers: str = "assertive"
    plan_preset: str = "default"
    costmap_size_m: float = 160.0
    costmap_ahead_m: float = 30.0
    mc_samples: int = 100
    reach_levels: ReachLevels = REACH_LEVELS_DEFAULT
    ttc_horizon_s: float = 3.0
    near_miss_ttc_s: float = 1.5
    comfort: ComfortBounds = field(default=NUPLAN_COMFORT)

    def __post_init__(self) -> None:
        check_network(self.network)
        if self.predictor not in (*DRIVER_NAMES, "constant_speed"):
            raise ConfigError(
                f"unknown predictor {self.predictor!r}; expected one of {list(DRIVER_NAMES)}"
            )
        if self.drivers not in PROFILES:
            raise ConfigError(f"unknown drivers {self.drivers!r}; expected one of {list(PROFILES)}")
        for name in (
            "warmup_s",
            "history_s",
            "duration_s",
            "plan_period_s",
            "ttc_horizon_s",
            "handover_wait_s",
        ):
            value = getattr(self, name)
            steps = value / STEP_S
            if not (np.isfinite(value) and value >= 0 and abs(steps - round(steps)) < 1e-6):
                raise ConfigError(f"{name} must be a multiple of {STEP_S} s and >= 0, got {value}")
        if self.plan_period_s <= 0 or self.duration_s <= 0:
            raise ConfigError("plan_period_s and duration_s must be > 0")
        for name in (
            "sdv_accel_mps2",
            "sdv_decel_mps2",
            "handover_lane_left_s",
            "handover_min_ttc_s",
        ):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ConfigError(f"{name} must be > 0, got {value}")
        if not (np.isfinite(self.traffic_factor) and self.traffic_factor > 0):
            raise ConfigError(f"traffic_factor must be > 0, got {self.traffic_factor}")
        if not (isinstance(self.seed, int) and 0 <= self.seed < 2**32):
            raise ConfigError(f"seed must be an integer in [0, 2**32), got {self.seed!r}")

    @property
    def plan_every_steps(self) -> int:
        """SUMO steps between planning cycles."""
        return round(self.plan_period_s / STEP_S)

    @property
    def num_steps(self) -> int:
        """Steps driven by the driver."""
        return round(self.duration_s / STEP_S)

    def episode_id(self, index: int) -> str:
        """``<network>-<seed>-<index:05d>``, the network being the episode's family."""
        return f"{network_for_scene(self.network, index).value}-{self.seed}-{index:05d}"

    def traffic_key(self) -> dict[str, object]:
        """The settings that make the traffic (equal across the predictors of a comparison)."""
        return {
            "network": self.network,
            "seed": self.seed,
            "warmup_s": self.warmup_s,
            "traffic_factor": self.traffic_factor,
            "regulate_junctions": self.regulate_junctions,
            "history_s": self.history_s,
            "duration_s": self.duration_s,
            "drivers": self.drivers,
            "min_route_m": self.min_route_m,
            "sdv_accel_mps2": self.sdv_accel_mps2,
            "sdv_decel_mps2": self.sdv_decel_mps2,
            "handover_lane_left_s": self.handover_lane_left_s,
            "handover_min_ttc_s": self.handover_min_ttc_s,
            "handover_wait_s": self.handover_wait_s,
        }

    def to_json(self) -> dict[str, object]:
        """Every setting, JSON-serialisable."""
        out = dict(self.traffic_key())
        out.update(
            predictor=self.predictor,
            plan_period_s=self.plan_period_s,
            horizon_s=self.horizon_s,
            radius_m=self.radius_m,
            scene_radius_m=self.scene_radius_m,
            route_lookahead_m=self.route_lookahead_m,
            plan_preset=self.plan_preset,
            costmap_size_m=self.costmap_size_m,
            costmap_ahead_m=self.costmap_ahead_m,
            mc_samples=self.mc_samples,
            reach_levels=asdict(self.reach_levels),
            ttc_horizon_s=self.ttc_horizon_s,
            near_miss_ttc_s=self.near_miss_ttc_s,
        )
        return out


class RouteProgress:
    """Arc length of the SDV along its route's lane chain, searched near the last value.

    Args:
        chain: the whole remaining route's lane chain at the start.
        start_m: (2,) the SDV's position at the start.
    """

    def __init__(self, chain: LaneChain, start_m: FloatArray) -> None:
        self.chain = chain
        self.s_m = self._project(np.asarray(start_m), None)
        self.start_s_m = self.s_m

    def _project(self, xy_m: FloatArray, near_s_m: float | None) -> float:
        st = self.chain.stations_s_m
        if len(st) < 2:
            return 0.0
        if near_s_m is None:
            lo, hi = 0, len(st)
        else:
            lo = max(0, int(np.searchsorted(st, near_s_m - 10.0)) - 1)
            hi = min(len(st), int(np.searchsorted(st, near_s_m + 40.0)) + 1)
        s, _ = project_on_polyline(self.chain.centerline_m[lo:hi], st[lo:hi], xy_m)
        return s

    def update(self, xy_m: FloatArray) -> float:
        """Progress (m) from the start after moving to ``xy_m``; never decreases."""
        self.s_m = max(self.s_m, self._project(np.asarray(xy_m), self.s_m))
        return self.s_m - self.start_s_m

    @property
    def arrived(self) -> bool:
        """Whether the SDV has reached its route's end (within ``ARRIVAL_M``)."""
        st = self.chain.stations_s_m
        return len(st) >= 2 and self.s_m >= float(st[-1]) - ARRIVAL_M


@dataclass(frozen=True, eq=False)
class EpisodeTrace:
    """What one episode recorded, step by step (T steps, 0.1 s apart).

    Attributes:
        episode_id: the episode.
        sdv_id: the SDV's SUMO id.
        time_s: (T,) episode time (0 = the driver takes over).
        sdv_xy_m: (T,2) SDV box center.
        sdv_heading_rad: (T,) SDV heading.
        sdv_speed_mps: (T,) SDV speed.
        sdv_length_m / sdv_width_m: SDV size.
        progress_m: (T,) arc length along the route since the start.
        min_ttc_s: (T,) smallest TTC with any actor (inf: none within the horizon), the
            actors at constant velocity.
        min_ttc_lanes_s: (T,) the same with the actors along their route lanes.
        in_contact: (T,) the SDV touches some actor.
        on_drivable: (T,) every SDV corner is on the drivable area.
        collisions: the collision events.
        near_miss_events: (actor id, time) of each first near-miss step with an actor.
        near_miss_lanes_events: the same by ``min_ttc_lanes_s``'s TTC.
        red_light_events: (lane id, time) of each time the SDV entered a junction from a
            lane whose signal on its route was red (:data:`RED_STATES`) the step before
            (:meth:`SumoWorld.signal_at_end`, the planner's view of the signals too).
        cycles: one record per planning cycle.
        snapshots: the per-step snapshots (for figures).
        motions: (T,) the motion followed at each step (None under SUMO's control).
        ended: ``"duration"`` or ``"route_end"``.
        sumo_collisions: collisions SUMO logged among all vehicles (SDV included).
        handover_wait_s: how long the handover waited after the history.
        handover_safe: whether the SDV was handed over at a safe place and moment (False:
            the wait ran out, see :class:`SimConfig`).
        route_overrides: planning cycles whose route lanes were built from the last
            plausible route position instead of SUMO's (:class:`RoutePositionCheck`: SUMO
            mapped the moved SDV onto a later pass of a looping route).
        timings_s: wall time of the phases (build, warmup, loop, total) and the CPU
            seconds of the episode (``cpu``: this process and SUMO's tools, independent of
            how busy the machine is).
        lane_map: the network's map (for figures).
    """

    episode_id: str
    sdv_id: str
    time_s: FloatArray = field(repr=False)
    sdv_xy_m: FloatArray = field(repr=False)
    sdv_heading_rad: FloatArray = field(repr=False)
    sdv_speed_mps: FloatArray = field(repr=False)
    sdv_length_m: float
    sdv_width_m: float
    progress_m: FloatArray = field(repr=False)
    min_ttc_s: FloatArray = field(repr=False)
    min_ttc_lanes_s: FloatArray = field(repr=False)
    in_contact: np.ndarray = field(repr=False)
    on_drivable: np.ndarray = field(repr=False)
    collisions: tuple[CollisionEvent, ...]
    near_miss_events: tuple[tuple[str, float], ...]
    near_miss_lanes_events: tuple[tuple[str, float], ...]
    red_light_events: tuple[tuple[str, float], ...]
    cycles: tuple[CycleRecord, ...] = field(repr=False)
    snapshots: tuple[Snapshot, ...] = field(repr=False)
    motions: tuple[PlannedMotion | None, ...] = field(repr=False)
    ended: str
    sumo_collisions: int
    timings_s: dict[str, float] = field(repr=False)
    lane_map: LaneMap = field(repr=False)
    handover_wait_s: float = 0.0
    handover_safe: bool = True
    route_overrides: int = 0


def run_episode(
    config: SimConfig,
    index: int,
    work_dir: Path | None = None,
    driver: Driver | None = None,
    inputs_cache: str | os.PathLike[str] | None = None,
) -> EpisodeTrace:
    """Run episode ``index`` of ``config`` (see the module docstring).

    Args:
        config: the run's settings.
        index: the episode index (its seed is ``scene_seed(config.seed, index)``).
        work_dir: folder for SUMO's files (a temporary one, removed, when None).
        driver: the SDV's driver; None: the one ``config.predictor`` names.
        inputs_cache: a folder where the episode's network and routes are built once and
            reused by every run (predictor) of a comparison
            (:func:`lonplan.sim.sumo.cached_inputs`); None: built in ``work_dir``.

    Returns:
        The episode's trace.

    Raises:
        SimulationError: SUMO failed, or no car qualified as the SDV.
    """
    started = time.perf_counter()
    cpu_started = _cpu_s()
    own_work = work_dir is None
    work = Path(tempfile.mkdtemp(prefix="lonplan_sim_")) if work_dir is None else Path(work_dir)
    try:
        trace = _run(config, index, work, driver, started, inputs_cache)
        timings = {**trace.timings_s, "cpu": round(_cpu_s() - cpu_started, 3)}
        return _with(trace, timings_s=timings)
    finally:
        if own_work:
            shutil.rmtree(work, ignore_errors=True)


def _cpu_s() -> float:
    """CPU seconds of this process and its finished children (SUMO's tools)."""
    own = resource.getrusage(resource.RUSAGE_SELF)
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def _run(
    config: SimConfig,
    index: int,
    work: Path,
    driver: Driver | None,
    started: float,
    inputs_cache: str | os.PathLike[str] | None,
) -> EpisodeTrace:
    episode_id = config.episode_id(index)
    kind = network_for_scene(config.network, index)
    settle_s = config.warmup_s + _SDV_RETRIES * _SDV_RETRY_STEPS * STEP_S
    end_s = settle_s + config.history_s + config.handover_wait_s + config.duration_s + 1.0
    profile = PROFILES[config.drivers]
    if inputs_cache is None:
        inputs = build_inputs(
            config.seed,
            index,
            kind,
            end_s,
            profile,
            work,
            config.traffic_factor,
            config.regulate_junctions,
        )
    else:
        key = f"{episode_id}-{config.drivers}-x{config.traffic_factor:g}-{end_s:g}s"
        if config.regulate_junctions:
            key += "-regulated"
        inputs = cached_inputs(
            Path(inputs_cache),
            key,
            config.seed,
            index,
            kind,
            end_s,
            profile,
            config.traffic_factor,
            config.regulate_junctions,
        )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MapWarning)
        lane_map = read_sumo_net(inputs.net_path, map_id=episode_id)
    drivable = DrivableArea(lane_map)
    if driver is None:
        driver = make_driver(
            config.predictor,
            config.plan_preset,
            config.costmap_size_m,
            config.costmap_ahead_m,
            config.mc_samples,
            config.reach_levels,
        )
    kinds = {t.type_id: t.kind for t in inputs.types}
    api, _ = sumo_api()
    built = time.perf_counter()
    collision_log = work / "collisions.xml"
    with SumoWorld(
        api, sumo_command(inputs, end_s, collision_log), lane_map, inputs.types, config.radius_m
    ) as world:
        world.step(round(config.warmup_s / STEP_S))
        sdv_id = world.choose_sdv(config.min_route_m)
        tries = 0
        while sdv_id is None and tries < _SDV_RETRIES:
            world.step(_SDV_RETRY_STEPS)
            sdv_id = world.choose_sdv(config.min_route_m)
            tries += 1
        if sdv_id is None:
            raise SimulationError(
                f"episode {episode_id}: no passenger car with {config.min_route_m} m of route "
                f"left after {settle_s:.0f} s"
            )
        world.set_sdv(sdv_id, controlled=False, calm=(config.sdv_accel_mps2, config.sdv_decel_mps2))
        world.step()
        history = HistoryBuffer(config.history_s)
        for _ in range(history.max_steps - 1):
            history.push(world.snapshot())
            world.step()
        waited, safe = 0, False
        while True:
            if not world.sdv_present():
                raise SimulationError(f"episode {episode_id}: the SDV left before the handover")
            snap = world.snapshot()
            safe = _safe_to_hand_over(world, snap, config)
            if safe or waited == round(config.handover_wait_s / STEP_S):
                break
            history.push(snap)
            world.step()
            waited += 1
        warmed = time.perf_counter()
        trace = _drive(config, world, history, driver, drivable, episode_id, kinds)
        world.close()
    done = time.perf_counter()
    return _with(
        trace,
        handover_wait_s=round(waited * STEP_S, 1),
        handover_safe=safe,
        sumo_collisions=collision_log_count(collision_log),
        timings_s={
            "build": round(built - started, 3),
            "warmup": round(warmed - built, 3),
            "loop": round(done - warmed, 3),
            "total": round(done - started, 3),
        },
    )


def _safe_to_hand_over(world: SumoWorld, snap: Snapshot, config: SimConfig) -> bool:
    """Whether the SDV may be handed over now (``snap``): clear of junctions, no actor close.

    Both TTCs (constant velocity and along lanes), on the route lanes that the first
    planning cycle would get, must be at least ``handover_min_ttc_s`` for every actor.
    """
    if not world.sdv_clear_of_junctions(config.handover_lane_left_s):
        return False
    route = world.lane_chain(
        snap.ids[0], snap.lane_ids[0], int(snap.route_index[0]), config.route_lookahead_m
    )
    return all(
        float(ttc.min(initial=np.inf)) >= config.handover_min_ttc_s
        for ttc in _step_ttcs(world, snap, route, config)
    )


def _step_ttcs(
    world: SumoWorld, snap: Snapshot, route: LaneChain | None, config: SimConfig
) -> tuple[FloatArray, FloatArray]:
    """The SDV's TTCs (A,) with each other actor of ``snap``: (constant velocity, lanes).

    The actors at constant velocity, then along their route lanes; the SDV along ``route``
    in both.
    """
    o = slice(1, None)
    args = (
        route, snap.center_m[0], float(snap.heading_rad[0]), float(snap.speed_mps[0]),
        float(snap.length_m[0]), float(snap.width_m[0]),
        snap.center_m[o], snap.heading_rad[o], snap.velocity_mps[o],
        snap.length_m[o], snap.width_m[o], config.ttc_horizon_s,
    )  # fmt: skip
    lanes = _actor_chains(world, snap, config.ttc_horizon_s)
    return sdv_ttc(*args), sdv_ttc(*args, other_chains=lanes)


def _with(trace: EpisodeTrace, **changes: object) -> EpisodeTrace:
    import dataclasses

    return dataclasses.replace(trace, **changes)  # type: ignore[arg-type]


class _NearMisses:
    """Near-miss events from per-step TTCs: the first step below the threshold with an actor."""

    def __init__(self, threshold_s: float) -> None:
        self.threshold_s = threshold_s
        self.events: list[tuple[str, float]] = []
        self.min_ttc_s: list[float] = []
        self._close: set[str] = set()

    def update(self, ids: tuple[str, ...], ttc_s: FloatArray, now_s: float) -> None:
        """One step's TTCs (A,) with the actors ``ids`` that the SDV does not touch."""
        close = {ids[j] for j in np.flatnonzero(ttc_s < self.threshold_s)}
        self.events.extend((vid, now_s) for vid in sorted(close - self._close))
        self._close = close
        self.min_ttc_s.append(float(ttc_s.min()) if len(ttc_s) else np.inf)


def _changes_lanes(route: LaneChain, lane_id: str) -> bool:
    """Whether ``route`` leaves the SDV's (normal) lane for another lane of its edge now."""
    if lane_id.startswith(":"):
        return False
    edge = edge_of(lane_id)
    return any(edge_of(lid) == edge for lid in route.lane_ids) and lane_id not in route.lane_ids


def _collision_events(
    ids: Sequence[str], hits: BoolArray, touching: set[str], seen: set[str]
) -> list[int]:
    """Indices of this step's contacts (``hits``, (A,)) that are collision events.

    A contact is an event at its first step (not with an actor in ``touching``, the step
    before's contacts) and where the actor was there the step before (in ``seen``): one at
    the handover is SUMO's driving, and an actor that appears in contact was put there by
    SUMO (inserted or teleported onto its lane, which near a junction may overlap the
    SDV's lane of another edge: SUMO's insertion does not check the moved SDV there).
    """
    return [j for j in map(int, np.flatnonzero(hits)) if ids[j] not in touching and ids[j] in seen]


def _actor_chains(world: SumoWorld, snap: Snapshot, horizon_s: float) -> list[LaneChain | None]:
    """Each other actor's route lane chain, long enough for the TTC horizon.

    None for actors too far to meet the SDV within it (their TTC is inf either way).
    """
    sdv, v_sdv = snap.center_m[0], float(snap.speed_mps[0])
    out: list[LaneChain | None] = []
    for j in range(1, len(snap.ids)):
        v = float(snap.speed_mps[j])
        reach = (v_sdv + abs(v)) * horizon_s + float(snap.length_m[0] + snap.length_m[j])
        if float(np.linalg.norm(snap.center_m[j] - sdv)) > reach:
            out.append(None)
            continue
        lanes = world.lane_chain(
            snap.ids[j], snap.lane_ids[j], int(snap.route_index[j]), abs(v) * horizon_s + 10.0
        )
        out.append(lanes if len(lanes.lane_ids) else None)
    return out


def _drive(
    config: SimConfig,
    world: SumoWorld,
    history: HistoryBuffer,
    driver: Driver,
    drivable: DrivableArea,
    episode_id: str,
    kinds: Mapping[str, ActorKind],
) -> EpisodeTrace:
    assert world.sdv_id is not None
    sdv_id = world.sdv_id
    snap = world.snapshot()
    history.push(snap)
    t0 = snap.time_s
    length, width = float(snap.length_m[0]), float(snap.width_m[0])
    lane, route_index = snap.lane_ids[0], int(snap.route_index[0])
    whole = world.lane_chain(sdv_id, lane, route_index, float("inf"))
    progress = RouteProgress(whole, snap.center_m[0])
    position = RoutePositionCheck(whole, world.route_of(sdv_id), lane, route_index)
    if driver.controls:
        world.take_control()
    driver.start(world)

    times, xys, headings, speeds, prog, contact, on_area = ([] for _ in range(7))
    near_cv = _NearMisses(config.near_miss_ttc_s)
    near_lanes = _NearMisses(config.near_miss_ttc_s)
    snaps: list[Snapshot] = []
    motions: list[PlannedMotion | None] = []
    cycles: list[CycleRecord] = []
    collisions: list[CollisionEvent] = []
    touching: set[str] = set()
    seen: set[str] = set()  # the other actors of the step before (none before the handover)
    motion: PlannedMotion | None = None
    motion_t0 = t0
    route: LaneChain | None = None
    ended = "duration"
    red_lights: list[tuple[str, float]] = []
    # The SDV's normal lane and the state of its route's signal at that lane's end, a step ago.
    signal: tuple[str, str | None] | None = None
    for k in range(config.num_steps + 1):
        if k > 0:
            if not world.sdv_present():
                ended = "route_end"
                break
            snap = world.snapshot()
            history.push(snap)
        now = snap.time_s - t0
        center, heading, speed = (
            snap.center_m[0],
            float(snap.heading_rad[0]),
            float(snap.speed_mps[0]),
        )
        if k % config.plan_every_steps == 0 and k < config.num_steps:
            lane, route_index = snap.lane_ids[0], int(snap.route_index[0])
            if driver.controls:
                lane, route_index = position.check(lane, route_index, progress.s_m)
            route = world.lane_chain(sdv_id, lane, route_index, config.route_lookahead_m)
            keep = None
            if _changes_lanes(route, lane):
                keep = world.lane_chain(
                    sdv_id, lane, route_index, config.route_lookahead_m, keep_lane=True
                )
            scene = history.scene(episode_id, world.lane_map, kinds, config.scene_radius_m)
            planned, record = driver.plan(scene, route, world, now, config.horizon_s, keep)
            if driver.controls and planned is None:
                planned = braking_motion(center, heading, speed, config.horizon_s)
            motion, motion_t0 = planned, snap.time_s
            cycles.append(record)
        # --- checks of this step -----------------------------------------------------
        lane = snap.lane_ids[0]
        if lane.startswith(":"):  # inside a junction: entered it at red?
            if signal is not None and signal[1] in RED_STATES:
                red_lights.append((signal[0], now))
            signal = None
        else:
            signal = (lane, world.signal_at_end(lane))
        others = slice(1, None)
        oc, oh = snap.center_m[others], snap.heading_rad[others]
        ol, ow = snap.length_m[others], snap.width_m[others]
        hits = boxes_overlap(center, heading, length, width, oc, oh, ol, ow)
        corners = sdv_corners(center, heading, length, width)
        on = bool(drivable.contains(corners).all())
        ids = snap.ids[1:]
        for j in _collision_events(ids, hits, touching, seen):
            vid = ids[j]
            behind = bool(is_behind_rear_axle(center, heading, length, oc[j : j + 1])[0])
            front = bool(
                front_bumper_touches(center, heading, length, width, oc[j], oh[j], ol[j], ow[j])
            )
            kind, fault = classify_collision(
                speed,
                float(snap.speed_mps[j + 1]),
                behind,
                front,
                (not on) or drivable.straddles_lanes(corners),
            )
            collisions.append(
                CollisionEvent(now, vid, kind, fault, speed, float(snap.speed_mps[j + 1]))
            )
        touching = {ids[j] for j in np.flatnonzero(hits)}
        seen = set(ids)
        ttc, ttc_lanes = _step_ttcs(world, snap, route, config)
        near_cv.update(ids, np.where(hits, np.inf, ttc), now)
        near_lanes.update(ids, np.where(hits, np.inf, ttc_lanes), now)
        times.append(now)
        xys.append(center)
        headings.append(heading)
        speeds.append(speed)
        prog.append(progress.update(center))
        contact.append(bool(hits.any()))
        on_area.append(on)
        snaps.append(snap)
        motions.append(motion)
        if k == config.num_steps:
            break
        if driver.controls and progress.arrived:
            # SUMO removes a vehicle at its route's end, but not one that it no longer
            # moves itself: the moved SDV would drive on past the network's edge.
            ended = "route_end"
            break
        if driver.controls:
            assert motion is not None
            xy, h, v, _ = motion.at(snap.time_s + STEP_S - motion_t0)
            world.move_sdv(xy, h, v)
        world.step()
    return EpisodeTrace(
        episode_id=episode_id,
        sdv_id=sdv_id,
        time_s=np.asarray(times, dtype=np.float64),
        sdv_xy_m=np.asarray(xys, dtype=np.float64).reshape(-1, 2),
        sdv_heading_rad=np.asarray(headings, dtype=np.float64),
        sdv_speed_mps=np.asarray(speeds, dtype=np.float64),
        sdv_length_m=length,
        sdv_width_m=width,
        progress_m=np.asarray(prog, dtype=np.float64),
        min_ttc_s=np.asarray(near_cv.min_ttc_s, dtype=np.float64),
        min_ttc_lanes_s=np.asarray(near_lanes.min_ttc_s, dtype=np.float64),
        in_contact=np.asarray(contact, dtype=bool),
        on_drivable=np.asarray(on_area, dtype=bool),
        collisions=tuple(collisions),
        near_miss_events=tuple(near_cv.events),
        near_miss_lanes_events=tuple(near_lanes.events),
        red_light_events=tuple(red_lights),
        cycles=tuple(cycles),
        snapshots=tuple(snaps),
        motions=tuple(motions),
        ended=ended,
        route_overrides=position.overrides,
        sumo_collisions=0,
        timings_s={},
        lane_map=world.lane_map,
    )
