"""A running SUMO simulation seen from the SDV: snapshots, control, and scenes for planning.

- :class:`SumoWorld` starts SUMO through libsumo or TraCI, steps it, picks the SDV, reads
  the vehicles within ``radius_m`` of it with one context subscription per step, and moves
  the SDV along a planned trajectory.
- SDV control: ``vehicle.moveToXY(..., keepRoute=1)`` puts the SDV's front bumper exactly
  where the plan says at the next step (SUMO keeps mapping it onto its route lanes, lateral
  offset included, so the other drivers see it in the right lane and at its junction
  approach), and ``vehicle.setSpeed`` gives it the planned speed (followers and junction
  foes read it). Speed mode 0 and lane-change mode 0 keep SUMO from braking or steering it.
  Moving by position, not only by speed along the route, is what lets the planner's lateral
  path (lane changes, nudges) reach the simulation; it amounts to a perfect tracking
  controller, as nuPlan's "perfect tracking" option. SUMO maps onto the closest lane
  anywhere ahead on the route, by distance alone: where a route comes back through the
  junction that the SDV is crossing, it may map the SDV onto the later pass for a few
  steps, so the episode builds the SDV's route lanes from its own check of the route
  position (:class:`lonplan.sim.routes.RoutePositionCheck`), not from SUMO's alone.
- :class:`HistoryBuffer` keeps the last few seconds of snapshots and turns them into a
  :class:`~lonplan.scene.Scene` at the current step (its last step).

Positions: SUMO reports the middle of the front bumper and an angle in degrees clockwise from
north; snapshots hold the box center and radians counter-clockwise from +x, as tracks do.
Velocity = speed along the heading plus SUMO's lateral speed (sublane model) to the left.

Shapes: A vehicles in a snapshot (the SDV first), T buffered steps.
"""

from __future__ import annotations

import collections
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType

import numpy as np
import numpy.typing as npt

from lonplan.datagen.traffic import STEP_S, VehicleType
from lonplan.errors import SimulationError
from lonplan.geometry import FloatArray, wrap_angle
from lonplan.map.lane_map import LaneKind, LaneMap
from lonplan.planning.planner import Signal
from lonplan.planning.right_of_way import STOP_STATES
from lonplan.scene import ActorKind, Scene, Track
from lonplan.sim.routes import LaneChain, RouteLanes

IntArray = npt.NDArray[np.int64]


def heading_from_sumo_angle(angle_deg: npt.ArrayLike) -> FloatArray:
    """Radians counter-clockwise from +x of SUMO angles (degrees clockwise from north)."""
    return wrap_angle(np.deg2rad(90.0 - np.asarray(angle_deg, dtype=np.float64)))


def base_type_id(type_id: str) -> str:
    """The vehicle type a SUMO type id derives from.

    Setting a vehicle's own parameters (``vehicle.setAccel``...) gives it a type of its own,
    ``<type>@<vehicle>``, and the SDV's calm type is ``<type>@calm``; their size and class
    are the base type's.
    """
    return type_id.split("@", 1)[0]


def sumo_angle_from_heading(heading_rad: float) -> float:
    """SUMO angle (degrees clockwise from north, in [0, 360)) of a heading."""
    return float((90.0 - np.rad2deg(heading_rad)) % 360.0)


@dataclass(frozen=True, eq=False)
class Snapshot:
    """The SDV and the vehicles around it at one simulation step.

    Attributes:
        time_s: simulation time.
        ids: (A,) SUMO vehicle ids, the SDV first.
        type_ids: (A,) vehicle type ids.
        center_m: (A,2) box centers.
        heading_rad: (A,) headings.
        speed_mps: (A,) speeds along the heading.
        velocity_mps: (A,2) world velocities.
        length_m / width_m: (A,) box sizes.
        lane_ids: (A,) current lanes (normal or internal).
        route_index: (A,) index of the current edge in each route.
    """

    time_s: float
    ids: tuple[str, ...]
    type_ids: tuple[str, ...]
    center_m: FloatArray = field(repr=False)
    heading_rad: FloatArray = field(repr=False)
    speed_mps: FloatArray = field(repr=False)
    velocity_mps: FloatArray = field(repr=False)
    length_m: FloatArray = field(repr=False)
    width_m: FloatArray = field(repr=False)
    lane_ids: tuple[str, ...] = field(repr=False)
    route_index: IntArray = field(repr=False)

    def __post_init__(self) -> None:
        a = len(self.ids)
        for name, shape in (
            ("center_m", (a, 2)),
            ("heading_rad", (a,)),
            ("speed_mps", (a,)),
            ("velocity_mps", (a, 2)),
            ("length_m", (a,)),
            ("width_m", (a,)),
            ("route_index", (a,)),
        ):
            got = np.shape(getattr(self, name))
            if got != shape:
                raise ValueError(f"Snapshot.{name} must have shape {shape}, got {got}")
        if len(self.type_ids) != a or len(self.lane_ids) != a:
            raise ValueError("Snapshot.type_ids and lane_ids must have one entry per id")

    @property
    def num_actors(self) -> int:
        """A, the SDV included."""
        return len(self.ids)


_KIND_BY_VCLASS = {
    "passenger": ActorKind.VEHICLE,
    "delivery": ActorKind.VEHICLE,
    "truck": ActorKind.VEHICLE,
    "bus": ActorKind.BUS,
    "motorcycle": ActorKind.MOTORCYCLIST,
    "bicycle": ActorKind.CYCLIST,
}


RED_STATES = frozenset("ru")
"""SUMO link states that forbid entering the junction (red, red-yellow)."""


class SumoWorld:
    """One SUMO simulation, stepped at 0.1 s, seen from the SDV once it is chosen.

    Args:
        api: the libsumo or traci module (:func:`lonplan.sim.sumo.sumo_api`).
        command: the ``sumo`` command line.
        lane_map: the network's lanes (:func:`lonplan.io.sumo_net.read_sumo_net`).
        types: the vehicle types (sizes and kinds by type id).
        radius_m: vehicles within this distance of the SDV are read each step.
    """

    def __init__(
        self,
        api: ModuleType,
        command: Sequence[str],
        lane_map: LaneMap,
        types: Sequence[VehicleType],
        radius_m: float = 100.0,
    ) -> None:
        self.api = api
        self.lane_map = lane_map
        self.routes = RouteLanes(lane_map)  # cars' (the SDV is one)
        self._class_routes = {
            "bus": RouteLanes(lane_map, frozenset({LaneKind.VEHICLE, LaneKind.BUS})),
            "bicycle": RouteLanes(lane_map, frozenset({LaneKind.VEHICLE, LaneKind.BIKE})),
        }
        self.types = {t.type_id: t for t in types}
        self.radius_m = float(radius_m)
        self.sdv_id: str | None = None
        self.last_snapshot: Snapshot | None = None
        # The speed lonplan gave the SDV at its last move (None while SUMO drives it).
        self._commanded_speed_mps: float | None = None
        self._route_cache: dict[str, tuple[str, ...]] = {}
        try:
            api.start(list(command))
        except Exception as exc:  # libsumo raises its own TraCIException / FatalTraCIError
            raise SimulationError(f"SUMO did not start: {exc}") from None
        self._open = True
        # Each signal's link index -> the via lane that enters the junction through it.
        self._signal_links = {
            tls_id: [
                links[0][2] if links else ""
                for links in api.trafficlight.getControlledLinks(tls_id)
            ]
            for tls_id in api.trafficlight.getIDList()
        }

    # --- lifetime -----------------------------------------------------------------------
    def close(self) -> None:
        """End the simulation (idempotent)."""
        if self._open:
            self.api.close()
            self._open = False

    def __enter__(self) -> SumoWorld:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def time_s(self) -> float:
        """Current simulation time."""
        return float(self.api.simulation.getTime())

    def step(self, steps: int = 1) -> None:
        """Advance the simulation by ``steps`` steps of 0.1 s."""
        for _ in range(steps):
            self.api.simulationStep()

    def kind_of(self, type_id: str) -> ActorKind:
        """Actor kind of a vehicle type."""
        vtype = self.types.get(type_id)
        return vtype.kind if vtype is not None else ActorKind.VEHICLE

    # --- the SDV ------------------------------------------------------------------------
    def sdv_present(self) -> bool:
        """Whether the SDV is still in the simulation (it leaves at its route's end)."""
        return self.sdv_id is not None and self.sdv_id in self.api.vehicle.getIDList()

    def choose_sdv(
        self, min_route_m: float, lookahead_m: float = 300.0, min_speed_mps: float = 3.0
    ) -> str | None:
        """Pick the SDV among the passenger cars on a normal lane; None if none qualifies.

        A candidate drives at ``min_speed_mps`` or more (not queued in a jam) and has at
        least ``min_route_m`` of route left (lane chain from its lane). The SDV is the
        candidate with the best score: the junctions its next ``lookahead_m`` cross plus a
        third of the vehicles within 50 m of it, at most 6 counted (junction-heavy and in
        traffic, not alone at the network's fringe); ties go to the longest remaining route,
        then the smallest id. Nothing is controlled yet, so every predictor of a
        comparison gets the same SDV.
        """
        veh = self.api.vehicle
        ids = sorted(veh.getIDList())
        if not ids:
            return None
        xy = np.array([veh.getPosition(v) for v in ids], dtype=np.float64).reshape(-1, 2)
        best: tuple[float, float, str] | None = None
        for n, vid in enumerate(ids):
            vtype = self.types.get(veh.getTypeID(vid))
            if vtype is None or vtype.vclass != "passenger":
                continue
            lane = veh.getLaneID(vid)
            if lane not in self.lane_map.lanes or self.lane_map.lanes[lane].is_intersection:
                continue
            if veh.getSpeed(vid) < min_speed_mps:
                continue
            chain = self.routes.chain(veh.getRoute(vid), veh.getRouteIndex(vid), lane)
            if not chain.lane_ids:
                continue
            s0 = float(veh.getLanePosition(vid))
            remaining = chain.length_m - s0
            if remaining < min_route_m:
                continue
            junctions = _junctions_within(self.lane_map, chain, s0, lookahead_m)
            near = min(6, int((np.linalg.norm(xy - xy[n], axis=1) < 50.0).sum()) - 1)
            key = (-round(junctions + near / 3.0, 6), -round(remaining, 3), vid)
            if best is None or key < best:
                best = key
        return best[2] if best is not None else None

    def set_sdv(
        self, sdv_id: str, controlled: bool, calm: tuple[float, float] | None = None
    ) -> None:
        """Make ``sdv_id`` the SDV and subscribe to the vehicles around it.

        Args:
            sdv_id: the vehicle.
            controlled: whether lonplan drives it (SUMO then neither brakes nor steers it).
            calm: (acceleration, deceleration) in m/s^2 that SUMO's driver keeps to while
                it still drives the SDV, with no driver imperfection and a speed factor of
                1; None: the vehicle's type unchanged.
        """
        veh = self.api.vehicle
        self.sdv_id = sdv_id
        self._commanded_speed_mps = None
        tc = self.api.constants
        veh.subscribeContext(
            sdv_id,
            tc.CMD_GET_VEHICLE_VARIABLE,
            self.radius_m,
            [
                tc.VAR_POSITION,
                tc.VAR_ANGLE,
                tc.VAR_SPEED,
                tc.VAR_SPEED_LAT,
                tc.VAR_TYPE,
                tc.VAR_LANE_ID,
                tc.VAR_ROUTE_INDEX,
            ],
        )
        veh.setColor(sdv_id, (230, 30, 30, 255))
        if calm is not None:
            # SUMO's assertive type would hand the SDV over speeding, dawdling or braking
            # harder than the planner may: until then it drives as the planner's limits do.
            veh.setType(sdv_id, self._calm_type(base_type_id(veh.getTypeID(sdv_id)), *calm))
            veh.setSpeedFactor(sdv_id, 1.0)
        if controlled:
            veh.setSpeedMode(sdv_id, 0)
            veh.setLaneChangeMode(sdv_id, 0)

    def _calm_type(self, base: str, accel_mps2: float, decel_mps2: float) -> str:
        """A copy of vehicle type ``base`` without driver imperfection, at these limits.

        A type of its own, not the vehicle's parameters (``vehicle.setAccel``...): libsumo
        1.28 does not repeat a simulation in which a vehicle got its own type
        (``<type>@<vehicle>``) once the process has run others (grid episode 27 of a run:
        another car in front of the SDV 0.1 s later in two of six repeats); with a copied
        type it did in six of six repeats, though not in every run since (the oracle's
        grid run at 875c9ba handed episode 27 over 2.3 s later than the others: some other
        state survives a process's episodes, which is why the runner gives every episode a
        fresh process, :mod:`lonplan.sim.runner`).
        """
        calm = f"{base}@calm"
        types = self.api.vehicletype
        if calm not in types.getIDList():
            types.copy(base, calm)
            types.setImperfection(calm, 0.0)
            types.setAccel(calm, accel_mps2)
            types.setDecel(calm, decel_mps2)
        return calm

    def take_control(self) -> None:
        """Stop SUMO from braking or steering the SDV (lonplan moves it from now on)."""
        if self.sdv_id is None:
            raise SimulationError("take_control: no SDV chosen")
        self.api.vehicle.setSpeedMode(self.sdv_id, 0)
        self.api.vehicle.setLaneChangeMode(self.sdv_id, 0)

    def move_sdv(self, center_m: FloatArray, heading_rad: float, speed_mps: float) -> None:
        """Place the SDV's box center at ``center_m`` with ``heading_rad`` at the next step."""
        assert self.sdv_id is not None
        vtype = self.types[base_type_id(self.api.vehicle.getTypeID(self.sdv_id))]
        forward = np.array([np.cos(heading_rad), np.sin(heading_rad)])
        front = np.asarray(center_m, dtype=np.float64) + forward * (0.5 * vtype.length_m)
        veh = self.api.vehicle
        veh.moveToXY(
            self.sdv_id,
            "",
            -1,
            float(front[0]),
            float(front[1]),
            sumo_angle_from_heading(heading_rad),
            1,
        )
        self._commanded_speed_mps = max(0.0, float(speed_mps))
        veh.setSpeed(self.sdv_id, self._commanded_speed_mps)

    def sdv_clear_of_junctions(self, lane_left_s: float, min_m: float = 10.0) -> bool:
        """Whether the whole SDV is on open road, with time left on it.

        Open road: outside junctions, where the nodes that SUMO puts at a lane-count change
        count as road (:meth:`RouteLanes.open_road_m`). True when the open road behind its
        front bumper is at least a vehicle length (its body is out of the junction behind) and
        the open road ahead along its route is at least ``lane_left_s`` seconds (at its
        current speed) and ``min_m`` metres long.
        """
        assert self.sdv_id is not None
        veh = self.api.vehicle
        length = self.types[base_type_id(veh.getTypeID(self.sdv_id))].length_m
        needed = max(min_m, lane_left_s * float(veh.getSpeed(self.sdv_id)))
        behind, ahead = self.routes.open_road_m(
            self.route_of(self.sdv_id),
            int(veh.getRouteIndex(self.sdv_id)),
            veh.getLaneID(self.sdv_id),
            float(veh.getLanePosition(self.sdv_id)),
            max(needed, length),
        )
        return behind >= length and ahead >= needed

    def route_of(self, vehicle_id: str) -> tuple[str, ...]:
        """A vehicle's route edges (cached: routes of the traffic do not change)."""
        if vehicle_id not in self._route_cache:
            self._route_cache[vehicle_id] = tuple(self.api.vehicle.getRoute(vehicle_id))
        return self._route_cache[vehicle_id]

    def lane_chain(
        self,
        vehicle_id: str,
        lane_id: str,
        route_index: int,
        max_length_m: float,
        keep_lane: bool = False,
    ) -> LaneChain:
        """The lane chain of a vehicle's route from its lane, ``max_length_m`` long at least.

        Only lanes of its class are used: a car's chain never runs along a bike lane.
        ``keep_lane``: see :meth:`RouteLanes.chain`.
        """
        vtype = self.types.get(base_type_id(self.api.vehicle.getTypeID(vehicle_id)))
        routes = self._class_routes.get(vtype.vclass if vtype else "", self.routes)
        route = self.route_of(vehicle_id)
        return routes.chain(route, route_index, lane_id, max_length_m, keep_lane=keep_lane)

    def signals_ahead(self) -> dict[str, str]:
        """The red and yellow signals on the SDV's route ahead: incoming edge -> state.

        SUMO's own view (``vehicle.getNextTLS``): the state of the link the SDV's route
        uses at each signal ahead, the lane it enters that link from being on the edge.
        """
        assert self.sdv_id is not None
        ahead: dict[str, str] = {}
        for tls_id, index, _, state in self.api.vehicle.getNextTLS(self.sdv_id):
            if state in STOP_STATES:
                from_lane = self.api.trafficlight.getControlledLinks(tls_id)[index][0][0]
                ahead.setdefault(self.api.lane.getEdgeID(from_lane), state)
        return ahead

    def link_states(self) -> dict[str, str]:
        """Every signal's state now, by the junction-entry (via) lane of each of its links.

        The planner reads the other actors' right of way from it
        (:mod:`lonplan.planning.right_of_way`).
        """
        out: dict[str, str] = {}
        for tls_id, vias in self._signal_links.items():
            state = self.api.trafficlight.getRedYellowGreenState(tls_id)
            out.update((via, st) for via, st in zip(vias, state, strict=False) if via)
        return out

    def signal_stops(self, lane_ids: Sequence[str]) -> dict[str, Signal]:
        """The lanes of a chain that end at a red or yellow signal on the SDV's route.

        Every chain lane on the signal's incoming edge counts: an edge's lanes end at the
        same stop line, and the SDV may still have to change onto the lane that the route's
        link leaves from.
        """
        ahead = self.signals_ahead()
        stops = {}
        for lane_id in lane_ids if ahead else ():
            state = self._signal_at_end(lane_id, ahead)
            if state is not None:
                stops[lane_id] = Signal.RED if state in RED_STATES else Signal.YELLOW
        return stops

    def signal_at_end(self, lane_id: str) -> str | None:
        """The red or yellow state of the SDV's route's signal at ``lane_id``'s end, if any."""
        return self._signal_at_end(lane_id, self.signals_ahead())

    def _signal_at_end(self, lane_id: str, ahead: Mapping[str, str]) -> str | None:
        if lane_id.startswith(":") or not ahead:  # internal lanes have no signal of their own
            return None
        return ahead.get(self.api.lane.getEdgeID(lane_id))

    # --- reading ------------------------------------------------------------------------
    def snapshot(self) -> Snapshot:
        """The SDV and the vehicles within ``radius_m`` of it, now.

        Raises:
            SimulationError: no SDV, or it has left the simulation.
        """
        if self.sdv_id is None:
            raise SimulationError("snapshot: no SDV chosen")
        tc = self.api.constants
        veh = self.api.vehicle
        results: dict[str, Mapping[int, object]] = dict(
            veh.getContextSubscriptionResults(self.sdv_id) or {}
        )
        if self.sdv_id not in results:
            # SUMO leaves the ego out of its own context on some junction lanes after a
            # moveToXY: read it directly.
            if self.sdv_id not in veh.getIDList():
                raise SimulationError(f"snapshot: the SDV {self.sdv_id!r} is not in the simulation")
            s = self.sdv_id
            results[s] = {
                tc.VAR_POSITION: veh.getPosition(s),
                tc.VAR_ANGLE: veh.getAngle(s),
                tc.VAR_SPEED: veh.getSpeed(s),
                tc.VAR_SPEED_LAT: veh.getLateralSpeed(s),
                tc.VAR_TYPE: veh.getTypeID(s),
                tc.VAR_LANE_ID: veh.getLaneID(s),
                tc.VAR_ROUTE_INDEX: veh.getRouteIndex(s),
            }
        ids = [self.sdv_id, *sorted(v for v in results if v != self.sdv_id)]
        rows = [results[v] for v in ids]
        front = np.array([r[tc.VAR_POSITION] for r in rows], dtype=np.float64).reshape(-1, 2)
        heading = heading_from_sumo_angle(
            np.array([r[tc.VAR_ANGLE] for r in rows], dtype=np.float64)
        )
        speed = np.array([r[tc.VAR_SPEED] for r in rows], dtype=np.float64)
        if self._commanded_speed_mps is not None:
            # The SDV is where lonplan put it, at the speed lonplan gave it: SUMO reports 0
            # for a step where a moveToXY-driven vehicle enters some junctions ("emergency
            # stop for unknown reasons", SUMO issue 4245), and the planner starting from
            # rest at 7 m/s stopped the SDV dead (spider episodes 15 and 47).
            speed[0] = self._commanded_speed_mps
        lat = np.array([r[tc.VAR_SPEED_LAT] for r in rows], dtype=np.float64)
        type_ids = tuple(base_type_id(str(r[tc.VAR_TYPE])) for r in rows)
        length = np.array([self._size(t)[0] for t in type_ids])
        width = np.array([self._size(t)[1] for t in type_ids])
        forward = np.stack([np.cos(heading), np.sin(heading)], axis=1)
        left = np.stack([-forward[:, 1], forward[:, 0]], axis=1)
        snap = Snapshot(
            time_s=self.time_s,
            ids=tuple(ids),
            type_ids=type_ids,
            center_m=front - forward * (0.5 * length)[:, None],
            heading_rad=heading,
            speed_mps=speed,
            velocity_mps=forward * speed[:, None] + left * lat[:, None],
            length_m=length,
            width_m=width,
            lane_ids=tuple(str(r[tc.VAR_LANE_ID]) for r in rows),
            route_index=np.array([r[tc.VAR_ROUTE_INDEX] for r in rows], dtype=np.int64),
        )
        self.last_snapshot = snap
        return snap

    def _size(self, type_id: str) -> tuple[float, float]:
        vtype = self.types.get(type_id)
        if vtype is None:
            veh_type = self.api.vehicletype
            return float(veh_type.getLength(type_id)), float(veh_type.getWidth(type_id))
        return vtype.length_m, vtype.width_m


def _junctions_within(lane_map: LaneMap, chain: LaneChain, s0_m: float, length_m: float) -> int:
    """Junctions (runs of internal lanes) whose start lies within ``length_m`` after s0."""
    count, s, inside = 0, 0.0, False
    for lid in chain.lane_ids:
        lane = lane_map.lanes[lid]
        if lane.is_intersection and not inside and s0_m <= s <= s0_m + length_m:
            count += 1
        inside = lane.is_intersection
        s += lane.length_m
    return count


class HistoryBuffer:
    """The last ``history_s`` seconds of snapshots, turned into scenes on request.

    Args:
        history_s: seconds kept before the current step (31 steps for 3 s at 0.1 s).
    """

    def __init__(self, history_s: float = 3.0) -> None:
        self.max_steps = round(history_s / STEP_S) + 1
        self._snaps: collections.deque[Snapshot] = collections.deque(maxlen=self.max_steps)

    def __len__(self) -> int:
        return len(self._snaps)

    def push(self, snap: Snapshot) -> None:
        """Append the newest snapshot (the oldest falls out)."""
        self._snaps.append(snap)

    @property
    def latest(self) -> Snapshot:
        """The newest snapshot."""
        return self._snaps[-1]

    def scene(
        self,
        scene_id: str,
        lane_map: LaneMap,
        kinds: Mapping[str, ActorKind],
        radius_m: float = float("inf"),
    ) -> Scene:
        """A scene of the buffered steps; its last step is the newest snapshot.

        Args:
            scene_id: the scene's name.
            lane_map: the network's map.
            kinds: vehicle type id -> actor kind.
            radius_m: only the vehicles within this distance of the SDV now are tracks.

        Returns:
            The scene on SUMO's clock (consecutive scenes share it: the planner's warm
            start and previous-plan fallback need it), the SDV's SUMO id as ``sdv_id``;
            the SDV and every vehicle of the newest snapshot within ``radius_m`` are tracks,
            with their buffered history.
        """
        if not self._snaps:
            raise SimulationError("HistoryBuffer.scene: no snapshot yet")
        snaps = list(self._snaps)
        t = len(snaps)
        rows: dict[str, list[tuple[int, int]]] = {}
        for k, snap in enumerate(snaps):
            for i, vid in enumerate(snap.ids):
                rows.setdefault(vid, []).append((k, i))
        latest = snaps[-1]
        dist = np.linalg.norm(latest.center_m - latest.center_m[0], axis=1)
        keep = {vid for vid, d in zip(latest.ids, dist, strict=True) if d <= radius_m}
        tracks: dict[str, Track] = {}
        for vid, where in rows.items():
            if vid not in keep:
                continue
            xy = np.zeros((t, 2))
            heading = np.zeros(t)
            vel = np.zeros((t, 2))
            valid = np.zeros(t, dtype=bool)
            for k, i in where:
                snap = snaps[k]
                xy[k] = snap.center_m[i]
                heading[k] = snap.heading_rad[i]
                vel[k] = snap.velocity_mps[i]
                valid[k] = True
            k_last, i_last = where[-1]
            ref = snaps[k_last]
            tracks[vid] = Track(
                track_id=vid,
                kind=kinds.get(ref.type_ids[i_last], ActorKind.VEHICLE),
                xy_m=xy,
                heading_rad=heading,
                velocity_mps=vel,
                valid=valid,
                length_m=float(ref.length_m[i_last]),
                width_m=float(ref.width_m[i_last]),
            )
        return Scene(
            scene_id=scene_id,
            map=lane_map,
            timestamps_s=np.array([s.time_s for s in snaps]),
            tracks=tracks,
            sdv_id=latest.ids[0],
        )


def collision_log_count(path: Path) -> int:
    """Number of collisions SUMO logged to ``--collision-output`` (0 if there is no file)."""
    from lonplan.datagen.traffic import count_collisions

    return count_collisions(path, 0.0).total
