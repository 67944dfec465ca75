"""SUMO for the closed loop: the API module, assertive drivers, and each episode's inputs.

API: ``libsumo`` (SUMO in this process: no socket, several times faster) where it can be
imported, else TraCI (``traci`` from the package or from ``SUMO_HOME/tools``, SUMO as a
subprocess). Both have the same functions; libsumo runs one simulation per process, which is
why episodes run one at a time per worker process.

Episode inputs reuse :mod:`lonplan.datagen`: per episode ``i`` of a run with ``seed``, the
seed ``scene_seed(seed, i)`` draws the network (``netgenerate``), the vehicle types and the
traffic (``randomTrips.py``), exactly as the data generator does, so that every predictor
of a comparison meets the same network and traffic. Two things differ from the training
data: :data:`ASSERTIVE` overrides the vehicle types' driver attributes, and the junctions
that netgenerate leaves ``unregulated`` whatever control it is asked for (a spider's centre)
get the episode's drawn control (:func:`regulate_junctions`), since SUMO's drivers yield to
no one at an unregulated junction.
"""

from __future__ import annotations

import dataclasses
import importlib
import importlib.metadata
import os
import shutil
import sys
import tempfile
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType

import numpy as np

from lonplan.datagen.generate import scene_seed
from lonplan.datagen.networks import BUILD_OPTIONS, NetworkKind, NetworkSpec, draw_network
from lonplan.datagen.sumo_tools import (
    python_tool_command,
    run_sumo_command,
    sumo_binary,
    sumo_home,
    sumo_tool,
    sumo_version,
)
from lonplan.datagen.traffic import (
    LATERAL_RESOLUTION_M,
    STEP_S,
    TrafficSpec,
    VehicleType,
    draw_traffic,
    random_trips_args,
    vehicle_types,
    write_vehicle_types,
)
from lonplan.errors import SimulationError


def sumo_api_version() -> str:
    """The version of the SUMO that runs the closed loop.

    libsumo's package where it is the API (pip's libsumo can lag the ``sumo`` binary that
    builds the networks and routes: 1.28.0 beside 1.29.0 today), else the binary's, which
    TraCI starts.
    """
    _, name = sumo_api()
    if name == "libsumo":
        try:
            return importlib.metadata.version("libsumo")
        except importlib.metadata.PackageNotFoundError:
            return "unknown"
    return sumo_version()


def sumo_api() -> tuple[ModuleType, str]:
    """The SUMO control API: ``(libsumo, "libsumo")`` if importable, else ``(traci, "traci")``.

    Raises:
        SimulationError: neither can be imported.
    """
    previous = os.environ.get("LIBSUMO_AS_TRACI")
    # libsumo prints a pyarrow version note at import; the closed loop writes no parquet.
    os.environ["LIBSUMO_AS_TRACI"] = "quiet"
    try:
        return importlib.import_module("libsumo"), "libsumo"
    except ImportError:
        pass
    finally:
        if previous is None:
            os.environ.pop("LIBSUMO_AS_TRACI", None)
        else:
            os.environ["LIBSUMO_AS_TRACI"] = previous
    try:
        return importlib.import_module("traci"), "traci"
    except ImportError:
        tools = str(sumo_home() / "tools")
        if tools not in sys.path:
            sys.path.append(tools)
        try:
            return importlib.import_module("traci"), "traci"
        except ImportError as exc:
            raise SimulationError(
                f"neither libsumo nor traci can be imported ({exc}); pip install libsumo"
            ) from None


@dataclass(frozen=True)
class DriverProfile:
    """How SUMO's drivers behave: vType attributes that override the data generator's.

    Attributes:
        name: profile name, recorded with the results.
        attributes: (name, value) pairs set on every vehicle type.
        accel_factor: the types' acceleration is multiplied by this.
    """

    name: str
    attributes: tuple[tuple[str, str], ...] = ()
    accel_factor: float = 1.0

    def apply(self, types: list[VehicleType]) -> list[VehicleType]:
        """The vehicle types with this profile's attributes and acceleration."""
        out = []
        for vtype in types:
            extra = dict(vtype.extra)
            extra.update(dict(self.attributes))
            out.append(
                dataclasses.replace(
                    vtype,
                    accel_mps2=vtype.accel_mps2 * self.accel_factor,
                    extra=tuple(extra.items()),
                )
            )
        return out


ASSERTIVE = DriverProfile(
    name="assertive",
    attributes=(
        ("tau", "0.6"),  # shorter time gaps than the data's 0.9 s
        ("sigma", "0.5"),  # more driver imperfection
        ("minGap", "1.5"),
        ("impatience", "0.8"),  # waiting drivers soon accept gaps that force foes to brake
        ("jmTimegapMinor", "0.5"),  # smaller gaps accepted from a minor road
        ("jmIgnoreFoeProb", "0.15"),  # sometimes ignore a slow foe (<= jmIgnoreFoeSpeed)...
        ("jmIgnoreFoeSpeed", "4.0"),  # ... that is at most this fast (m/s): pushing in
        ("jmDriveAfterRedTime", "1.0"),  # run a red light up to 1 s after it turned red
        ("jmDriveAfterYellowTime", "1.0"),
        ("jmSigmaMinor", "0.5"),
        ("lcAssertive", "3.0"),  # accept small gaps when changing lanes
        ("lcCooperative", "0.3"),
        ("lcImpatience", "1.0"),
        ("lcSpeedGain", "2.0"),
    ),
    accel_factor=1.3,
)
"""Assertive drivers: short time gaps, impatience, pushing in at junctions, late reds."""

DATAGEN = DriverProfile(name="datagen")
"""The data generator's drivers (assertive but collision-free), unchanged."""

PROFILES = {p.name: p for p in (ASSERTIVE, DATAGEN)}


@dataclass(frozen=True)
class EpisodeInputs:
    """The SUMO inputs of one episode, built into a work folder.

    Attributes:
        episode_seed: ``scene_seed(seed, index)``.
        network: the drawn network parameters.
        traffic: the drawn traffic parameters.
        types: the vehicle types, the driver profile applied.
        net_path / routes_path: the SUMO network and routes.
    """

    episode_seed: int
    network: NetworkSpec
    traffic: TrafficSpec
    types: tuple[VehicleType, ...]
    net_path: Path
    routes_path: Path


def build_inputs(
    seed: int,
    index: int,
    network: NetworkKind,
    end_s: float,
    profile: DriverProfile,
    work: Path,
    traffic_factor: float = 1.0,
    regulate: bool = True,
) -> EpisodeInputs:
    """Build episode ``index``'s network, vehicle types and routes into ``work``.

    ``traffic_factor`` multiplies the drawn insertion density (vehicles per hour and km of
    lane); the draws themselves are the data generator's. ``regulate``: the junctions that
    netgenerate left unregulated get the drawn control (:func:`regulate_junctions`); False
    keeps netgenerate's network as the training data has it.

    Raises:
        SimulationError: a SUMO tool failed or wrote no routes.
    """
    episode_seed = scene_seed(seed, index)
    rng = np.random.default_rng(episode_seed)
    net_spec = draw_network(network, rng)
    types = profile.apply(vehicle_types(rng))
    traffic = draw_traffic(rng)
    traffic = dataclasses.replace(
        traffic, insertion_density=traffic.insertion_density * float(traffic_factor)
    )
    work.mkdir(parents=True, exist_ok=True)
    net = work / "sumo.net.xml"
    what = f"episode {index} (seed {seed})"
    run_sumo_command(
        [sumo_binary("netgenerate"), *net_spec.netgenerate_args(), "-o", net],
        f"{what}: netgenerate",
        work,
    )
    if regulate:
        regulate_junctions(net, net_spec.junction_type, work, what)
    types_file = work / "vtypes.add.xml"
    write_vehicle_types(types, types_file)
    run_sumo_command(
        [
            *python_tool_command(sumo_tool("randomTrips.py")),
            *random_trips_args(traffic, net, types_file, end_s),
        ],
        f"{what}: randomTrips.py",
        work,
    )
    routes = work / "routes.rou.xml"
    if not routes.is_file():
        raise SimulationError(f"{what}: randomTrips.py wrote no routes")
    return EpisodeInputs(episode_seed, net_spec, traffic, tuple(types), net, routes)


def unregulated_junctions(net: Path) -> list[str]:
    """Ids of the ``unregulated`` junctions of a SUMO network (internal ones excluded)."""
    ids = []
    for _, element in ET.iterparse(net, events=("end",)):
        if element.tag == "junction" and element.get("type") == "unregulated":
            ids.append(str(element.get("id")))
        if element.tag in ("edge", "junction", "connection"):
            element.clear()
    return ids


def regulate_junctions(net: Path, junction_type: str, work: Path, what: str) -> list[str]:
    """Give ``net``'s unregulated junctions ``junction_type`` control, in place (netconvert).

    netgenerate builds a spider's centre unregulated whatever ``--default.junctions.type``
    says; there SUMO's drivers cross without yielding to anyone. netconvert rebuilds the
    network from ``net`` with those nodes patched (their connections, internal lanes and,
    for ``traffic_light``, a program recomputed; the other junctions as they were).

    Returns:
        The ids of the junctions changed (none: ``net`` is left untouched).

    Raises:
        SimulationError: netconvert failed.
    """
    ids = unregulated_junctions(net)
    if not ids:
        return ids
    nodes = ET.Element("nodes")
    for junction_id in ids:
        ET.SubElement(nodes, "node", id=junction_id, type=junction_type)
    patch = work / "regulate.nod.xml"
    ET.ElementTree(nodes).write(patch, encoding="utf-8", xml_declaration=True)
    rebuilt = work / "sumo.regulated.net.xml"
    run_sumo_command(
        [
            sumo_binary("netconvert"),
            "-s", net,
            "-n", patch,
            *BUILD_OPTIONS,
            "-o", rebuilt,
        ],
        f"{what}: netconvert (regulating {', '.join(ids)})",
        work,
    )  # fmt: skip
    os.replace(rebuilt, net)
    return ids


def sumo_command(inputs: EpisodeInputs, end_s: float, collision_log: Path) -> list[str]:
    """The ``sumo`` command line of an episode (sublane model, 0.1 s, collisions warned)."""
    return [
        str(sumo_binary("sumo")),
        "-n", str(inputs.net_path),
        "-r", str(inputs.routes_path),
        "--seed", str(inputs.traffic.sumo_seed),
        "--begin", "0",
        "--end", f"{end_s + 1.0:.3f}",
        "--step-length", f"{STEP_S}",
        "--lateral-resolution", f"{LATERAL_RESOLUTION_M}",
        "--time-to-teleport", "-1",
        "--max-depart-delay", "30",
        "--collision.action", "warn",
        "--collision.check-junctions", "true",
        "--collision.mingap-factor", "0",
        "--collision-output", str(collision_log),
        "--no-step-log", "true",
        "--no-warnings", "true",
        "--duration-log.disable", "true",
    ]  # fmt: skip


def cached_inputs(
    cache: Path,
    key: str,
    seed: int,
    index: int,
    network: NetworkKind,
    end_s: float,
    profile: DriverProfile,
    traffic_factor: float = 1.0,
    regulate: bool = True,
) -> EpisodeInputs:
    """:func:`build_inputs` through a folder shared by the runs of a comparison.

    ``cache/key`` holds the network and routes once built (in a temporary folder, then
    moved into place); later calls with the same key reuse them (the draws are
    deterministic, so only the SUMO tools' runs are saved). ``key`` must name everything
    that changes them (episode, drivers, traffic factor, end time, ``regulate``).
    """
    folder = cache / key
    if not (folder / "sumo.net.xml").is_file() or not (folder / "routes.rou.xml").is_file():
        cache.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{key}.", dir=cache))
        try:
            build_inputs(seed, index, network, end_s, profile, tmp, traffic_factor, regulate)
            try:
                os.replace(tmp, folder)
            except OSError:
                if not (folder / "routes.rou.xml").is_file():
                    raise  # not a finished copy by another process
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    rng = np.random.default_rng(scene_seed(seed, index))
    net_spec = draw_network(network, rng)
    types = profile.apply(vehicle_types(rng))
    traffic = draw_traffic(rng)
    traffic = dataclasses.replace(
        traffic, insertion_density=traffic.insertion_density * float(traffic_factor)
    )
    return EpisodeInputs(
        scene_seed(seed, index),
        net_spec,
        traffic,
        tuple(types),
        folder / "sumo.net.xml",
        folder / "routes.rou.xml",
    )
