"""Occupancy labels of candidate-path cells from the actor's future (paper III-C, DESIGN 5).

``y[p, k] = 1`` where the actor's swept footprint over [t0, t0 + H] intersects cell k of
path p; ``0`` where it does not and the track is observed at t0 + H; ``-1`` where it does
not and the track ends (or the scene ends) before t0 + H, and for invalid cells. The
footprint is the actor's oriented rectangle at every valid step; consecutive footprints are
joined by their convex hull, which also bridges gaps in a track.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
import shapely

from lonplan.errors import ConfigError
from lonplan.geometry import box_corners
from lonplan.paths import LanePath
from lonplan.scene import Scene, Track

Int8Array = npt.NDArray[np.int8]


def swept_footprint(track: Track, t_start: int, t_end: int) -> npt.NDArray[np.object_]:
    """Convex hulls (N,) of consecutive footprints at the valid steps in [t_start, t_end].

    A single valid step gives its footprint alone; none gives an empty array.
    """
    steps = np.flatnonzero(track.valid[t_start : t_end + 1]) + t_start
    if len(steps) == 0:
        return np.empty(0, dtype=object)
    corners = box_corners(
        track.xy_m[steps], track.heading_rad[steps], track.length_m, track.width_m
    )
    if len(steps) == 1:
        return np.array([shapely.Polygon(corners[0])], dtype=object)
    pairs = np.concatenate([corners[:-1], corners[1:]], axis=1)  # (N-1, 8, 2)
    return shapely.convex_hull(shapely.multipoints(pairs))


def occupancy_labels(
    scene: Scene, actor_id: str, t_index: int, paths: list[LanePath], horizon_s: float
) -> Int8Array:
    """Labels (P,K) in {-1, 0, 1} for the actor's paths over ``horizon_s`` seconds from t_index.

    Args:
        scene: the scene.
        actor_id: the actor whose future is labelled.
        t_index: the current step t0.
        paths: the actor's candidate paths (from :func:`lonplan.paths.candidate_paths`).
        horizon_s: prediction horizon H in seconds (the paper uses 3, 6 and 9).
    """
    if not (np.isfinite(horizon_s) and horizon_s > 0):
        raise ConfigError(f"horizon_s must be > 0, got {horizon_s}")
    track = scene.track(actor_id)
    t0 = scene.check_t_index(t_index)
    if not paths:
        return np.zeros((0, 0), dtype=np.int8)
    k = paths[0].num_cells
    if any(p.num_cells != k for p in paths):
        raise ConfigError("all paths of one actor must have the same number of cells")
    t_end_wanted = t0 + scene.horizon_steps(horizon_s)
    observed = t_end_wanted < scene.num_steps and bool(track.valid[t_end_wanted])
    t_end = min(t_end_wanted, scene.num_steps - 1)
    hulls = swept_footprint(track, t0, t_end)
    cells = np.concatenate([p.cell_polygons for p in paths])
    valid = np.concatenate([p.cell_valid for p in paths])
    hit = np.zeros(len(cells), dtype=bool)
    if len(hulls):
        tree = shapely.STRtree(hulls)
        cell_idx, _ = tree.query(cells, predicate="intersects")
        hit[cell_idx] = True
    labels = np.where(hit, 1, 0 if observed else -1).astype(np.int8)
    labels[~valid] = -1
    return labels.reshape(len(paths), k)
