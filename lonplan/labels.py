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
    return occupancy_labels_multi(scene, actor_id, t_index, paths, (horizon_s,))[:, 0]


def occupancy_labels_multi(
    scene: Scene,
    actor_id: str,
    t_index: int,
    paths: list[LanePath],
    horizons_s: tuple[float, ...],
) -> Int8Array:
    """Labels (P,R,K) for several horizons at once, from one pass over the longest one.

    Each cell gets the time step at which the swept footprint first reaches it; a horizon's
    positives are the cells reached by then.
    """
    if not horizons_s or not all(np.isfinite(h) and h > 0 for h in horizons_s):
        raise ConfigError(f"horizon_s must be > 0, got {horizons_s}")
    track = scene.track(actor_id)
    t0 = scene.check_t_index(t_index)
    if not paths:
        return np.zeros((0, len(horizons_s), 0), dtype=np.int8)
    k = paths[0].num_cells
    if any(p.num_cells != k for p in paths):
        raise ConfigError("all paths of one actor must have the same number of cells")
    ends = [t0 + scene.horizon_steps(h) for h in horizons_s]
    t_last = min(max(ends), scene.num_steps - 1)
    steps = np.flatnonzero(track.valid[t0 : t_last + 1]) + t0
    # The footprint at the first valid step, then the hulls of consecutive footprints, each
    # tagged with the step at which it is complete (its later footprint).
    first = (
        swept_footprint(track, int(steps[0]), int(steps[0])) if len(steps) else np.empty(0, object)
    )
    hulls = np.concatenate([first, swept_footprint(track, t0, t_last) if len(steps) > 1 else []])
    hull_step = np.concatenate([steps[:1], steps[1:]]).astype(np.int64)
    cells = np.concatenate([p.cell_polygons for p in paths])
    valid = np.concatenate([p.cell_valid for p in paths])
    first_hit = np.full(len(cells), np.iinfo(np.int64).max)
    if len(hulls):
        tree = shapely.STRtree(hulls)
        cell_idx, hull_idx = tree.query(cells, predicate="intersects")
        np.minimum.at(first_hit, cell_idx, hull_step[hull_idx])
    out = np.empty((len(cells), len(horizons_s)), dtype=np.int8)
    for r, end in enumerate(ends):
        observed = end < scene.num_steps and bool(track.valid[end])
        hit = first_hit <= end
        out[:, r] = np.where(hit, 1, 0 if observed else -1)
    out[~valid] = -1
    return out.reshape(len(paths), k, len(horizons_s)).transpose(0, 2, 1).copy()
