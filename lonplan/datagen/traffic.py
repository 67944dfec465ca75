"""Traffic for simulated scenes: vehicle types, trips, the SUMO run and its FCD as tracks.

Shapes: R FCD rows, T timesteps, A vehicles.

- Vehicle types: a ``vTypeDistribution`` of passenger cars (three sizes, jittered per
  scene), delivery vans, trucks, buses, motorcycles and a few bicycles, with assertive but
  collision-free parameters (Krauss car following, sublane lane changing with a high
  ``lcAssertive``, short minor-road time gaps).
- Trips: SUMO's ``randomTrips.py`` (routed by duarouter, which draws each vehicle's type
  from the distribution), with a fringe factor so that most trips cross the network and an
  insertion density (vehicles per hour and km of lane) that is dense but not gridlocked.
- The run: ``sumo`` with the sublane model (0.8 m), 0.1 s steps, teleports disabled,
  collisions only warned (and logged to a file that we count; SUMO's car following is
  collision-free on lanes, but its junction check reports vehicles that overlap inside an
  intersection, mostly a turning truck or van touching a car that waits in it), FCD recorded
  from the end of the warm-up.
- FCD to tracks: SUMO's ``x, y`` is the middle of the front bumper and ``angle`` is in
  degrees clockwise from north; tracks hold the vehicle center and radians counter-clockwise
  from +x. Velocity = SUMO's speed along the heading plus the lateral part of the
  finite-difference velocity of the center (sublane lane changes). A track with a gap or a
  jump is split into ``id#1``, ``id#2``, ...
"""

from __future__ import annotations

import itertools
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pyarrow.parquet as pq

from lonplan.errors import SimulationError
from lonplan.geometry import FloatArray, wrap_angle
from lonplan.scene import ActorKind, Track

STEP_S = 0.1
"""Simulation and recording step (10 Hz, as Argoverse 2)."""

LATERAL_RESOLUTION_M = 0.8
"""Sublane width of SUMO's sublane model."""

JUMP_SLACK_M = 3.0
"""A step whose center moves more than speed * dt plus this is a jump: the track is split."""


@dataclass(frozen=True)
class VehicleType:
    """One SUMO vehicle type of the distribution.

    Attributes:
        type_id: SUMO vType id.
        vclass: SUMO vehicle class.
        kind: the actor kind its tracks get.
        length_m / width_m: footprint.
        probability: share in the distribution.
        max_speed_mps: top speed.
        accel_mps2 / decel_mps2: comfortable acceleration and deceleration.
        extra: further vType attributes (name -> value), already formatted.
    """

    type_id: str
    vclass: str
    kind: ActorKind
    length_m: float
    width_m: float
    probability: float
    max_speed_mps: float
    accel_mps2: float
    decel_mps2: float
    extra: tuple[tuple[str, str], ...] = ()

    def xml_attributes(self) -> dict[str, str]:
        """Attributes of the ``<vType>`` element."""
        attrs = {
            "id": self.type_id,
            "vClass": self.vclass,
            "length": f"{self.length_m:.2f}",
            "width": f"{self.width_m:.2f}",
            "probability": f"{self.probability:.4f}",
            "maxSpeed": f"{self.max_speed_mps:.2f}",
            "accel": f"{self.accel_mps2:.2f}",
            "decel": f"{self.decel_mps2:.2f}",
        }
        attrs.update(dict(self.extra))
        return attrs


# Assertive but collision-free drivers: Krauss with some imperfection, sublane changes that
# accept smaller gaps, impatience at junctions, no red-light running or ignored foes.
_DRIVER = (
    ("carFollowModel", "Krauss"),
    ("sigma", "0.4"),
    ("tau", "0.9"),
    ("minGap", "2.0"),
    ("speedFactor", "normc(1.05,0.1,0.7,1.4)"),
    ("lcAssertive", "2.0"),
    ("lcSpeedGain", "1.5"),
    ("lcCooperative", "0.8"),
    ("lcImpatience", "0.5"),
    ("jmTimegapMinor", "0.8"),
    ("impatience", "0.3"),
    ("latAlignment", "center"),
)


def vehicle_types(rng: np.random.Generator) -> list[VehicleType]:
    """The scene's vehicle types, sizes jittered by ``rng`` (always the same number of draws)."""
    jitter = rng.uniform(-1.0, 1.0, size=(8, 2))

    def size(base: tuple[float, float], spread: tuple[float, float], i: int) -> tuple[float, float]:
        # Rounded as SUMO reads them, so that the center offset matches SUMO's length.
        return (
            round(base[0] + spread[0] * jitter[i, 0], 2),
            round(base[1] + spread[1] * jitter[i, 1], 2),
        )

    def make(
        type_id: str, vclass: str, kind: ActorKind, lw: tuple[float, float], p: float,
        vmax: float, accel: float, decel: float, *extra: tuple[str, str],
    ) -> VehicleType:  # fmt: skip
        merged = dict(_DRIVER)
        merged.update(dict(extra))
        return VehicleType(
            type_id, vclass, kind, lw[0], lw[1], p, vmax, accel, decel, tuple(merged.items())
        )

    sedan, compact, suv = (
        size((4.6, 1.8), (0.3, 0.08), 0),
        size((3.9, 1.7), (0.3, 0.08), 1),
        size((5.0, 1.95), (0.3, 0.08), 2),
    )
    return [
        make("car_sedan", "passenger", ActorKind.VEHICLE, sedan, 0.36, 50.0, 2.8, 4.5),
        make("car_compact", "passenger", ActorKind.VEHICLE, compact, 0.18, 45.0, 2.6, 4.5),
        make("car_suv", "passenger", ActorKind.VEHICLE, suv, 0.14, 45.0, 2.5, 4.5),
        make("van", "delivery", ActorKind.VEHICLE, size((6.0, 2.05), (0.5, 0.05), 3), 0.1,
             36.0, 2.0, 4.0),
        make("truck", "truck", ActorKind.VEHICLE, size((9.0, 2.5), (1.5, 0.05), 4), 0.07,
             30.0, 1.3, 4.0, ("sigma", "0.3")),
        make("bus", "bus", ActorKind.BUS, size((12.0, 2.55), (0.5, 0.0), 5), 0.04,
             25.0, 1.2, 4.0, ("sigma", "0.2")),
        make("motorcycle", "motorcycle", ActorKind.MOTORCYCLIST, size((2.2, 0.8), (0.15, 0.05), 6),
             0.08, 50.0, 4.0, 7.0, ("latAlignment", "arbitrary"), ("lcAssertive", "3.0")),
        make("bicycle", "bicycle", ActorKind.CYCLIST, size((1.75, 0.65), (0.1, 0.03), 7), 0.03,
             7.0, 1.2, 3.0, ("latAlignment", "right"), ("speedFactor", "normc(1,0.15,0.6,1.4)")),
    ]  # fmt: skip


DISTRIBUTION_ID = "lonplan_mix"


def write_vehicle_types(types: list[VehicleType], path: Path) -> None:
    """Write the types as one ``vTypeDistribution`` in a SUMO additional file."""
    root = ET.Element("additional")
    dist = ET.SubElement(root, "vTypeDistribution", id=DISTRIBUTION_ID)
    for vtype in types:
        ET.SubElement(dist, "vType", vtype.xml_attributes())
    ET.indent(root)
    ET.ElementTree(root).write(path, encoding="unicode", xml_declaration=False)


@dataclass(frozen=True)
class FcdColumns:
    """FCD rows (R) after the warm-up, in SUMO's output order.

    Attributes:
        time_s: (R,) simulation time.
        vehicle_id: (R,) vehicle ids.
        type_id: (R,) vType ids.
        front_xy_m: (R,2) front-bumper middle.
        angle_deg: (R,) SUMO angle (clockwise from north).
        speed_mps: (R,) longitudinal speed.
    """

    time_s: FloatArray
    vehicle_id: npt.NDArray[np.str_]
    type_id: npt.NDArray[np.str_]
    front_xy_m: FloatArray
    angle_deg: FloatArray
    speed_mps: FloatArray


_FCD_FIELDS = ("time", "id", "type", "x", "y", "angle", "speed")


def read_fcd(path: Path) -> FcdColumns:
    """Read SUMO FCD output, parquet (any column-header style) or XML."""
    if not path.is_file():
        raise SimulationError(f"{path}: SUMO wrote no FCD output")
    if path.suffix == ".parquet":
        table = pq.read_table(path)
        names = table.column_names
        col: dict[str, np.ndarray] = {}
        for key in _FCD_FIELDS:
            match = [n for n in names if n == key or n.endswith("_" + key)]
            if not match and table.num_rows:
                raise SimulationError(f"{path}: FCD has no {key!r} column (columns {names})")
            col[key] = (
                table.column(match[0]).to_numpy(zero_copy_only=False) if match else np.array([])
            )
    else:
        rows: dict[str, list[str]] = {k: [] for k in _FCD_FIELDS}
        for _, elem in ET.iterparse(path, events=("end",)):
            if elem.tag == "timestep":
                time = elem.get("time", "0")
                for veh in elem.iter("vehicle"):
                    rows["time"].append(time)
                    for key in _FCD_FIELDS[1:]:
                        rows[key].append(veh.get(key, "0"))
                elem.clear()
        col = {k: np.asarray(v) for k, v in rows.items()}
    return FcdColumns(
        time_s=col["time"].astype(np.float64),
        vehicle_id=col["id"].astype(str),
        type_id=col["type"].astype(str),
        front_xy_m=np.stack([col["x"].astype(np.float64), col["y"].astype(np.float64)], axis=1)
        if len(col["x"])
        else np.zeros((0, 2)),
        angle_deg=col["angle"].astype(np.float64),
        speed_mps=col["speed"].astype(np.float64),
    )


@dataclass(frozen=True)
class CollisionCounts:
    """Collisions that SUMO reported (it only warns; nobody is removed).

    Attributes:
        total: over the whole run, warm-up included.
        recorded: during the recording.
        recorded_junction: of those, on junctions (vehicles overlapping inside an
            intersection, mostly a turning vehicle touching one that waits in it).
    """

    total: int = 0
    recorded: int = 0
    recorded_junction: int = 0


def count_collisions(path: Path, since_s: float) -> CollisionCounts:
    """Count the collisions in a SUMO ``--collision-output`` file (none if it is missing)."""
    if not path.is_file():
        return CollisionCounts()
    events = [
        (float(e.get("time", "0")), e.get("type", ""))
        for e in ET.parse(path).getroot().iter("collision")
    ]
    recorded = [kind for t, kind in events if t >= since_s - 1e-9]
    return CollisionCounts(
        total=len(events),
        recorded=len(recorded),
        recorded_junction=sum(kind == "junction" for kind in recorded),
    )


def _segments(step: npt.NDArray[np.int64], xy_m: FloatArray, speed_mps: FloatArray) -> list[slice]:
    """Split a vehicle's time-sorted rows where a step is missing or the center jumps."""
    if len(step) < 2:
        return [slice(0, len(step))]
    moved = np.linalg.norm(np.diff(xy_m, axis=0), axis=1)
    allowed = np.maximum(speed_mps[1:], speed_mps[:-1]) * STEP_S * np.diff(step) + JUMP_SLACK_M
    breaks = np.flatnonzero((np.diff(step) != 1) | (moved > allowed)) + 1
    edges = [0, *breaks.tolist(), len(step)]
    return [slice(a, b) for a, b in itertools.pairwise(edges)]


def _velocity(xy_m: FloatArray, heading_rad: FloatArray, speed_mps: FloatArray) -> FloatArray:
    """(n,2) world velocity: speed along the heading plus the lateral finite-difference part."""
    forward = np.stack([np.cos(heading_rad), np.sin(heading_rad)], axis=1)
    velocity = forward * speed_mps[:, None]
    if len(xy_m) >= 2:
        fd = np.gradient(xy_m, STEP_S, axis=0)
        left = np.stack([-forward[:, 1], forward[:, 0]], axis=1)
        lateral = np.sum(fd * left, axis=1)
        velocity = velocity + left * lateral[:, None]
    return velocity


def fcd_to_tracks(
    fcd: FcdColumns, types: dict[str, VehicleType], start_s: float, num_steps: int
) -> tuple[list[Track], dict[str, str]]:
    """Tracks (center, heading, velocity, size, kind) on the T-step grid from ``start_s``.

    Returns the tracks in vehicle-id order and, for each track id, the SUMO vClass of its
    vehicle. Rows outside [start_s, start_s + (T-1) dt] are ignored.

    Raises:
        SimulationError: a row names a vehicle type that is not in ``types``.
    """
    step = np.rint((fcd.time_s - start_s) / STEP_S).astype(np.int64)
    keep = (step >= 0) & (step < num_steps)
    if not keep.any():
        return [], {}
    ids, inverse = np.unique(fcd.vehicle_id[keep], return_inverse=True)
    step = step[keep]
    heading = wrap_angle(np.deg2rad(90.0 - fcd.angle_deg[keep]))
    type_id = fcd.type_id[keep]
    speed = fcd.speed_mps[keep]
    front = fcd.front_xy_m[keep]
    order = np.lexsort((step, inverse))
    starts = np.searchsorted(inverse[order], np.arange(len(ids)))
    stops = np.append(starts[1:], len(order))
    tracks: list[Track] = []
    vclass: dict[str, str] = {}
    for a, vid in enumerate(ids):
        rows = order[starts[a] : stops[a]]
        tid = str(type_id[rows[0]])
        if tid not in types:
            raise SimulationError(f"vehicle {vid!r} has vehicle type {tid!r}, not one we defined")
        vtype = types[tid]
        h = heading[rows]
        forward = np.stack([np.cos(h), np.sin(h)], axis=1)
        center = front[rows] - forward * (0.5 * vtype.length_m)
        pieces = _segments(step[rows], center, speed[rows])
        for k, piece in enumerate(pieces, start=1):
            track_id = str(vid) if len(pieces) == 1 else f"{vid}#{k}"
            idx = step[rows][piece]
            xy = np.zeros((num_steps, 2))
            xy[idx] = center[piece]
            head = np.zeros(num_steps)
            head[idx] = h[piece]
            vel = np.zeros((num_steps, 2))
            vel[idx] = _velocity(center[piece], h[piece], speed[rows][piece])
            valid = np.zeros(num_steps, dtype=bool)
            valid[idx] = True
            tracks.append(
                Track(
                    track_id=track_id,
                    kind=vtype.kind,
                    xy_m=xy,
                    heading_rad=head,
                    velocity_mps=vel,
                    valid=valid,
                    length_m=vtype.length_m,
                    width_m=vtype.width_m,
                )
            )
            vclass[track_id] = vtype.vclass
    return tracks, vclass


@dataclass(frozen=True)
class TrafficSpec:
    """The drawn traffic parameters of one scene.

    Attributes:
        insertion_density: vehicles inserted per hour and km of lane (randomTrips).
        fringe_factor: how much likelier trips start and end at the network's fringe.
        trips_seed: seed of randomTrips.
        sumo_seed: seed of the simulation.
    """

    insertion_density: float
    fringe_factor: float
    trips_seed: int
    sumo_seed: int

    def to_json(self) -> dict[str, object]:
        """The parameters as a JSON-serialisable dict."""
        return {
            "insertion_density": round(self.insertion_density, 3),
            "fringe_factor": round(self.fringe_factor, 3),
            "trips_seed": self.trips_seed,
            "sumo_seed": self.sumo_seed,
        }


def draw_traffic(rng: np.random.Generator) -> TrafficSpec:
    """Draw one scene's traffic parameters (always the same number of draws)."""
    density, fringe = rng.uniform(0.0, 1.0, size=2)
    seeds = rng.integers(0, 2**31 - 1, size=2)
    return TrafficSpec(
        insertion_density=150.0 + 250.0 * float(density),
        fringe_factor=5.0 + 5.0 * float(fringe),
        trips_seed=int(seeds[0]),
        sumo_seed=int(seeds[1]),
    )


def random_trips_args(spec: TrafficSpec, net: Path, types_file: Path, end_s: float) -> list[str]:
    """Options of ``randomTrips.py``: trips over [0, end_s], routed into routes.rou.xml."""
    return [
        "-n", str(net),
        "-a", str(types_file),
        "-o", "trips.xml",
        "-r", "routes.rou.xml",
        "--seed", str(spec.trips_seed),
        "-b", "0",
        "-e", f"{end_s:.1f}",
        "--insertion-density", f"{spec.insertion_density:.3f}",
        "--fringe-factor", f"{spec.fringe_factor:.3f}",
        "--min-distance", "100",
        "--trip-attributes",
        f'type="{DISTRIBUTION_ID}" departLane="best" departSpeed="max"',
    ]  # fmt: skip


def sumo_args(
    spec: TrafficSpec, net: Path, routes: Path, warmup_s: float, duration_s: float, fcd: Path
) -> list[str]:
    """Options of ``sumo``: sublane model, 0.1 s steps, no teleports, FCD from the warm-up's end."""
    return [
        "-n", str(net),
        "-r", str(routes),
        "--seed", str(spec.sumo_seed),
        "--begin", "0",
        "--end", f"{warmup_s + duration_s + 0.5 * STEP_S:.3f}",
        "--step-length", f"{STEP_S}",
        "--lateral-resolution", f"{LATERAL_RESOLUTION_M}",
        "--time-to-teleport", "-1",
        "--max-depart-delay", "30",
        "--collision.action", "warn",
        "--collision.check-junctions", "true",
        "--collision.mingap-factor", "0",
        "--collision-output", "collisions.xml",
        "--fcd-output", str(fcd),
        "--fcd-output.attributes", "x,y,angle,type,speed",
        "--device.fcd.begin", f"{warmup_s:.3f}",
        "--no-step-log", "true",
        "--duration-log.disable", "true",
    ]  # fmt: skip
