"""What a source holds: scenes, seconds, tracks by kind, moving vehicles, lanes.

Serves ``lonplan data info PATH`` for any source that :func:`lonplan.io.find_sources`
detects (AV2, CommonRoad, lonplan datasets). Definitions:

- total seconds: the sum over scenes of last minus first timestamp;
- vehicle-like tracks: kinds vehicle, bus and motorcyclist (actors that drive in vehicle
  lanes; cyclists are counted under their kind only);
- moving vehicles: vehicle-like tracks whose mean speed over their valid steps is > 0.5 m/s
  (the paper's speed threshold for evaluated actors, applied per track);
- lanes, intersection lanes and branching lanes (lanes with more than one successor) are
  counted once per distinct map (by map id), so scenes that share a map count it once.

Map repairs while reading (dangling references in cropped AV2 maps) are counted, not shown.
"""

from __future__ import annotations

import os
import warnings
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from lonplan.errors import MapWarning
from lonplan.io.sources import find_sources
from lonplan.map.lane_map import LaneMap
from lonplan.scene import ActorKind, Scene

MOVING_SPEED_MPS = 0.5
"""A vehicle-like track is moving when its mean valid speed exceeds this."""

VEHICLE_LIKE: frozenset[ActorKind] = frozenset(
    {ActorKind.VEHICLE, ActorKind.BUS, ActorKind.MOTORCYCLIST}
)


@dataclass(frozen=True)
class DatasetSummary:
    """Counts over every scene of a source.

    Attributes:
        path: the summarized path.
        layouts: source layout -> number of scenes.
        num_scenes: scenes read.
        total_s: recorded seconds over all scenes.
        num_steps: timesteps over all scenes.
        tracks_by_kind: actor kind -> number of tracks.
        vehicle_tracks: vehicle-like tracks (vehicle, bus, motorcyclist).
        moving_vehicles: vehicle-like tracks with mean valid speed > 0.5 m/s.
        scenes_with_sdv: scenes that name an SDV.
        num_maps: distinct maps (by map id).
        lanes: lanes over the distinct maps.
        intersection_lanes: of those, lanes inside junctions.
        branching_lanes: of those, lanes with more than one successor.
        map_warnings: map repairs while reading (dangling references dropped).
    """

    path: str
    layouts: dict[str, int] = field(default_factory=dict)
    num_scenes: int = 0
    total_s: float = 0.0
    num_steps: int = 0
    tracks_by_kind: dict[str, int] = field(default_factory=dict)
    vehicle_tracks: int = 0
    moving_vehicles: int = 0
    scenes_with_sdv: int = 0
    num_maps: int = 0
    lanes: int = 0
    intersection_lanes: int = 0
    branching_lanes: int = 0
    map_warnings: int = 0

    @property
    def num_tracks(self) -> int:
        """Tracks of every kind."""
        return sum(self.tracks_by_kind.values())

    def to_json(self) -> dict[str, Any]:
        """The summary as a JSON-serialisable dict (``num_tracks`` included)."""
        return {
            "path": self.path,
            "layouts": dict(self.layouts),
            "num_scenes": self.num_scenes,
            "total_s": round(self.total_s, 3),
            "num_steps": self.num_steps,
            "num_tracks": self.num_tracks,
            "tracks_by_kind": dict(self.tracks_by_kind),
            "vehicle_tracks": self.vehicle_tracks,
            "moving_vehicles": self.moving_vehicles,
            "scenes_with_sdv": self.scenes_with_sdv,
            "num_maps": self.num_maps,
            "lanes": self.lanes,
            "intersection_lanes": self.intersection_lanes,
            "branching_lanes": self.branching_lanes,
            "map_warnings": self.map_warnings,
        }

    def table(self) -> str:
        """A two-column text table of the summary."""
        per_scene = self.num_tracks / self.num_scenes if self.num_scenes else 0.0
        rows: list[tuple[str, str]] = [
            ("layout", ", ".join(f"{k} ({v})" for k, v in sorted(self.layouts.items())) or "-"),
            ("scenes", f"{self.num_scenes}"),
            ("total time", f"{self.total_s:.1f} s ({self.total_s / 3600:.2f} h)"),
            ("timesteps", f"{self.num_steps}"),
            ("tracks", f"{self.num_tracks} ({per_scene:.1f} per scene)"),
        ]
        rows += [(f"  {kind}", f"{n}") for kind, n in sorted(self.tracks_by_kind.items())]
        share = self.moving_vehicles / self.vehicle_tracks if self.vehicle_tracks else 0.0
        rows += [
            ("vehicle-like tracks", f"{self.vehicle_tracks}"),
            (
                "moving vehicles",
                f"{self.moving_vehicles} ({share:.0%}; mean speed > {MOVING_SPEED_MPS} m/s)",
            ),
            ("scenes with an SDV", f"{self.scenes_with_sdv}"),
            ("maps", f"{self.num_maps}"),
            ("lanes", f"{self.lanes}"),
            ("  intersection lanes", f"{self.intersection_lanes}"),
            ("  branching lanes", f"{self.branching_lanes} (> 1 successor)"),
        ]
        if self.map_warnings:
            rows.append(("map repairs", f"{self.map_warnings} (dangling references dropped)"))
        width = max(len(k) for k, _ in rows)
        title = f"dataset summary: {self.path}"
        lines = [title, "-" * max(len(title), width + 24)]
        lines += [f"{k.ljust(width)}  {v}" for k, v in rows]
        return "\n".join(lines)


def _moving(scene: Scene) -> tuple[int, int]:
    """(vehicle-like tracks, moving ones) of a scene."""
    vehicles = moving = 0
    for track in scene.tracks.values():
        if track.kind not in VEHICLE_LIKE:
            continue
        vehicles += 1
        moving += bool(float(np.mean(track.speed_mps[track.valid])) > MOVING_SPEED_MPS)
    return vehicles, moving


def _lane_counts(lane_map: LaneMap) -> tuple[int, int, int]:
    lanes = lane_map.lanes.values()
    return (
        len(lane_map),
        sum(lane.is_intersection for lane in lanes),
        sum(len(lane.successors) > 1 for lane in lanes),
    )


def dataset_summary(path: str | os.PathLike[str]) -> DatasetSummary:
    """Summarize every scene under ``path``, whatever its layout (see the module docstring).

    Raises:
        DataFormatError: nothing readable under ``path``.
    """
    path = Path(path)
    layouts: Counter[str] = Counter()
    kinds: Counter[str] = Counter()
    totals = Counter[str]()
    maps: dict[str, tuple[int, int, int]] = {}
    map_warnings = 0
    for source in find_sources(path):
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", MapWarning)
            scene = source.read()
        map_warnings += sum(issubclass(w.category, MapWarning) for w in caught)
        for w in caught:
            if not issubclass(w.category, MapWarning):
                warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
        layouts[source.layout.value] += 1
        totals["scenes"] += 1
        totals["steps"] += scene.num_steps
        totals["sdv"] += scene.sdv_id is not None
        kinds.update(track.kind.value for track in scene.tracks.values())
        vehicles, moving = _moving(scene)
        totals["vehicles"] += vehicles
        totals["moving"] += moving
        totals["duration_ms"] += round(scene.duration_s * 1000)
        if scene.map.map_id not in maps:
            maps[scene.map.map_id] = _lane_counts(scene.map)
    lane_totals = np.sum(list(maps.values()), axis=0) if maps else np.zeros(3, dtype=int)
    return DatasetSummary(
        path=str(path),
        layouts=dict(layouts),
        num_scenes=totals["scenes"],
        total_s=totals["duration_ms"] / 1000.0,
        num_steps=totals["steps"],
        tracks_by_kind=dict(sorted(kinds.items())),
        vehicle_tracks=totals["vehicles"],
        moving_vehicles=totals["moving"],
        scenes_with_sdv=totals["sdv"],
        num_maps=len(maps),
        lanes=int(lane_totals[0]),
        intersection_lanes=int(lane_totals[1]),
        branching_lanes=int(lane_totals[2]),
        map_warnings=map_warnings,
    )
