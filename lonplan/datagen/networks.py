"""Road networks for simulated scenes, built by SUMO's ``netgenerate``.

Three families (DESIGN section 3): ``random`` (irregular junctions of 3-5 arms), ``spider``
(a many-arm central intersection with rings around it) and ``grid`` (city blocks). Each
scene draws its own parameters (size, 1-3 lanes per edge, speed, junction control, turn
lanes, bike lanes, sidewalks) from its seed; junction internal lanes are always built (the
lane graph needs them) and U-turns are not (they make degenerate candidate paths).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

from lonplan.errors import ConfigError


class NetworkKind(str, enum.Enum):
    """A netgenerate network family."""

    RANDOM = "random"
    SPIDER = "spider"
    GRID = "grid"


MIXED = "mixed"
"""Network choice that cycles random, spider, grid by scene index."""

NETWORK_CHOICES: tuple[str, ...] = (MIXED, *(k.value for k in NetworkKind))


def check_network(network: str) -> str:
    """Validate a network choice (``mixed`` or a :class:`NetworkKind` value)."""
    if network not in NETWORK_CHOICES:
        raise ConfigError(
            f"unknown network type {network!r}; expected one of {list(NETWORK_CHOICES)}"
        )
    return network


def network_for_scene(network: str, index: int) -> NetworkKind:
    """The network family of scene ``index``: ``mixed`` cycles random, spider, grid."""
    check_network(network)
    if network == MIXED:
        return list(NetworkKind)[index % len(NetworkKind)]
    return NetworkKind(network)


@dataclass(frozen=True)
class NetworkSpec:
    """The drawn parameters of one scene's network.

    Attributes:
        kind: network family.
        lanes: lanes per edge (the maximum where ``random_lanes``).
        random_lanes: each edge draws its lane count from [1, lanes] (random networks).
        speed_mps: default speed limit.
        junction_type: SUMO junction control (``traffic_light``, ``priority``, ...).
        turn_lanes: extra left-turn lanes added before junctions (0 or 1).
        bike_lanes: bike lanes are guessed on slow edges.
        sidewalks: sidewalks are guessed (skipped by the map reader, no pedestrians).
        size: family-specific size: grid junctions per side, spider arms, random iterations.
        secondary_size: grid junctions along y, spider circles, random-net max edge length.
        spacing_m: grid block length, spider ring spacing, random-net min edge length.
        netgenerate_seed: seed passed to netgenerate.
    """

    kind: NetworkKind
    lanes: int
    random_lanes: bool
    speed_mps: float
    junction_type: str
    turn_lanes: int
    bike_lanes: bool
    sidewalks: bool
    size: int
    secondary_size: int
    spacing_m: float
    netgenerate_seed: int

    def netgenerate_args(self) -> list[str]:
        """Command-line options of netgenerate (without the binary and ``-o``)."""
        args = [
            "--seed", str(self.netgenerate_seed),
            *BUILD_OPTIONS,
            "--default.lanenumber", str(self.lanes),
            "--default.speed", f"{self.speed_mps:.2f}",
            "--default.junctions.type", self.junction_type,
        ]  # fmt: skip
        if self.random_lanes:
            args.append("--random-lanenumber")
        if self.turn_lanes:
            args += ["--turn-lanes", str(self.turn_lanes), "--turn-lanes.length", "30"]
        if self.bike_lanes:
            args += ["--bikelanes.guess", "true"]
        if self.sidewalks:
            args += ["--sidewalks.guess", "true"]
        if self.kind is NetworkKind.GRID:
            args += [
                "--grid",
                "--grid.x-number", str(self.size),
                "--grid.y-number", str(self.secondary_size),
                "--grid.length", f"{self.spacing_m:.1f}",
                "--grid.attach-length", "60",
            ]  # fmt: skip
        elif self.kind is NetworkKind.SPIDER:
            args += [
                "--spider",
                "--spider.arm-number", str(self.size),
                "--spider.circle-number", str(self.secondary_size),
                "--spider.space-radius", f"{self.spacing_m:.1f}",
                "--spider.attach-length", "60",
            ]  # fmt: skip
        else:
            args += [
                "--rand",
                "--rand.iterations", str(self.size),
                "--rand.min-distance", f"{self.spacing_m:.1f}",
                "--rand.max-distance", f"{self.secondary_size:d}",
                "--rand.min-angle", "45",
            ]  # fmt: skip
        return args

    def to_json(self) -> dict[str, object]:
        """The parameters as a JSON-serialisable dict."""
        return {
            "kind": self.kind.value,
            "lanes": self.lanes,
            "random_lanes": self.random_lanes,
            "speed_mps": round(self.speed_mps, 3),
            "junction_type": self.junction_type,
            "turn_lanes": self.turn_lanes,
            "bike_lanes": self.bike_lanes,
            "sidewalks": self.sidewalks,
            "size": self.size,
            "secondary_size": self.secondary_size,
            "spacing_m": round(self.spacing_m, 3),
            "netgenerate_seed": self.netgenerate_seed,
        }


BUILD_OPTIONS = ("--no-internal-links", "false", "--no-turnarounds", "true", "--tls.guess", "false")
"""Options of every network build (netgenerate, and netconvert where a network is rebuilt):
junction internal lanes, no turnarounds, no guessed traffic lights."""

_JUNCTION_TYPES = ("traffic_light", "priority", "right_before_left")
_JUNCTION_P = (0.5, 0.35, 0.15)


def draw_network(kind: NetworkKind, rng: np.random.Generator) -> NetworkSpec:
    """Draw one scene's network parameters from ``rng`` (always the same number of draws)."""
    lanes = int(rng.integers(1, 4))
    speed = float(rng.choice([11.11, 13.89, 16.67]))
    junction = str(rng.choice(_JUNCTION_TYPES, p=_JUNCTION_P))
    turn_lanes = int(rng.random() < 0.35)
    bike_lanes = bool(rng.random() < 0.2)
    sidewalks = bool(rng.random() < 0.2)
    random_lanes = bool(rng.random() < 0.5)
    seed = int(rng.integers(0, 2**31 - 1))
    u = rng.random(3)
    if kind is NetworkKind.GRID:
        size, secondary, spacing = 3 + int(u[0] * 3), 3 + int(u[1] * 3), 80.0 + 80.0 * u[2]
        random_lanes = False
    elif kind is NetworkKind.SPIDER:
        size, secondary, spacing = 4 + int(u[0] * 4), 2 + int(u[1] * 2), 60.0 + 50.0 * u[2]
        random_lanes = False
    else:
        size, secondary, spacing = 25 + int(u[0] * 25), 160 + int(u[1] * 60), 70.0 + 30.0 * u[2]
        lanes = max(lanes, 2) if random_lanes else lanes
    return NetworkSpec(
        kind=kind,
        lanes=lanes,
        random_lanes=random_lanes,
        speed_mps=speed,
        junction_type=junction,
        turn_lanes=turn_lanes,
        bike_lanes=bike_lanes,
        sidewalks=sidewalks,
        size=size,
        secondary_size=secondary,
        spacing_m=spacing,
        netgenerate_seed=seed,
    )
