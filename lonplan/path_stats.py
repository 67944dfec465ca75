"""How well candidate paths cover what actors really do: the foundation's acceptance numbers.

For vehicle actor-frames sampled at ``rate_hz`` (moving: speed > ``min_speed_mps``):

- ``share_with_paths``: share of moving vehicle actor-frames with at least one path;
- ``share_with_paths_on_road``: the same among actor-frames on the mapped road (inside the
  map's drivable area, or its lanes where it has none): real maps are crops, and vehicles in
  parking lots or beyond the crop have no lane to follow;
- ``share_future_in_cells``: among those with paths and an observed future, the share whose
  future centers over (t0, t0 + H] all lie inside the union of their valid cells;
- ``positive_fraction``: share of labels equal to 1 among labels >= 0;
- ``unknown_fraction``: share of labels equal to -1.
"""

from __future__ import annotations

import warnings
from collections.abc import Iterable
from dataclasses import asdict, dataclass

import numpy as np
import shapely

from lonplan.config import PATHS_PAPER, PathConfig
from lonplan.errors import SceneWarning
from lonplan.labels import occupancy_labels
from lonplan.paths import candidate_paths
from lonplan.scene import ActorKind, Scene

VEHICLE_KINDS = frozenset({ActorKind.VEHICLE, ActorKind.BUS, ActorKind.MOTORCYCLIST})


@dataclass(frozen=True)
class PathCoverage:
    """Coverage statistics of candidate paths over a set of scenes (see the module docstring)."""

    horizon_s: float
    actor_frames: int
    moving_actor_frames: int
    share_with_paths: float
    on_road_actor_frames: int
    share_with_paths_on_road: float
    frames_with_future: int
    share_future_in_cells: float
    mean_paths: float
    labels: int
    positive_fraction: float
    unknown_fraction: float

    def to_json(self) -> dict[str, float | int]:
        """Plain dict for JSON output."""
        return asdict(self)

    def table(self) -> str:
        """A two-column text table."""
        rows = [
            ("horizon (s)", f"{self.horizon_s:g}"),
            ("vehicle actor-frames", f"{self.actor_frames}"),
            ("moving (> 0.5 m/s)", f"{self.moving_actor_frames}"),
            ("moving with >= 1 path", f"{self.share_with_paths:.3f}"),
            ("moving on the mapped road", f"{self.on_road_actor_frames}"),
            ("  of which with >= 1 path", f"{self.share_with_paths_on_road:.3f}"),
            ("with observed future", f"{self.frames_with_future}"),
            ("future centers in cells", f"{self.share_future_in_cells:.3f}"),
            ("paths per actor-frame", f"{self.mean_paths:.2f}"),
            ("labels (P x K)", f"{self.labels}"),
            ("positive fraction (of >= 0)", f"{self.positive_fraction:.4f}"),
            ("unknown fraction (-1)", f"{self.unknown_fraction:.4f}"),
        ]
        width = max(len(r[0]) for r in rows)
        return "\n".join(f"{name:<{width}}  {value}" for name, value in rows)


def path_coverage(
    scenes: Iterable[Scene],
    horizon_s: float = 6.0,
    rate_hz: float = 1.0,
    min_speed_mps: float = 0.5,
    config: PathConfig = PATHS_PAPER,
) -> PathCoverage:
    """Measure candidate-path coverage and label statistics (see the module docstring)."""
    frames = moving = with_paths = with_future = inside = on_road = on_road_paths = 0
    n_paths = n_labels = n_pos = n_known = n_unknown = 0
    for scene in scenes:
        stride = max(1, round(1.0 / (rate_hz * scene.dt_s))) if scene.dt_s > 0 else 1
        h = scene.horizon_steps(horizon_s)
        road = shapely.union_all(
            np.array(scene.map.drivable_areas, dtype=object)
            if scene.map.drivable_areas
            else scene.map.lane_polygons
        )
        shapely.prepare(road)
        for track in scene.tracks.values():
            if track.kind not in VEHICLE_KINDS:
                continue
            for t in range(0, scene.num_steps, stride):
                if not track.valid[t]:
                    continue
                frames += 1
                if track.speed_mps[t] <= min_speed_mps:
                    continue
                moving += 1
                is_on_road = bool(road.covers(shapely.Point(track.xy_m[t])))
                on_road += is_on_road
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", SceneWarning)
                    paths = candidate_paths(scene, track.track_id, t, config)
                if not paths:
                    continue
                with_paths += 1
                on_road_paths += is_on_road
                n_paths += len(paths)
                y = occupancy_labels(scene, track.track_id, t, paths, horizon_s)
                n_labels += y.size
                n_pos += int((y == 1).sum())
                n_known += int((y >= 0).sum())
                n_unknown += int((y == -1).sum())
                future = np.flatnonzero(track.valid[t + 1 : t + h + 1]) + t + 1
                if len(future) == 0:
                    continue
                with_future += 1
                cells = shapely.union_all(
                    np.concatenate([p.cell_polygons[p.cell_valid] for p in paths])
                )
                points = shapely.points(track.xy_m[future])
                inside += bool(shapely.covered_by(points, cells).all())
    return PathCoverage(
        horizon_s=horizon_s,
        actor_frames=frames,
        moving_actor_frames=moving,
        share_with_paths=with_paths / moving if moving else float("nan"),
        on_road_actor_frames=on_road,
        share_with_paths_on_road=on_road_paths / on_road if on_road else float("nan"),
        frames_with_future=with_future,
        share_future_in_cells=inside / with_future if with_future else float("nan"),
        mean_paths=n_paths / with_paths if with_paths else 0.0,
        labels=n_labels,
        positive_fraction=n_pos / n_known if n_known else float("nan"),
        unknown_fraction=n_unknown / n_labels if n_labels else float("nan"),
    )
