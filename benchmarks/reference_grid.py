"""Straightforward shapely references for :mod:`lonplan.grid` (tests and ``bench_grid``).

Written the way a careful engineer writes a first version: one shapely polygon per cell of
the grid (corners computed here, from the spec's origin, rotation and resolution), one
shapely geometry per polygon or sampled trajectory, ``shapely.intersects`` of that geometry
(prepared) against every cell box, and plain Python loops over samples, steps and lane
cells. Touching counts as intersecting, as in :mod:`lonplan.grid`.

- :func:`ref_rasterize`: per convex polygon (N,V,2) -> (N,H,W).
- :func:`ref_swept`: per trajectory, the union of the convex hulls of consecutive
  footprints (as :func:`lonplan.labels.swept_footprint` builds them) -> (N,H,W).
- :func:`ref_ground_truth`: :func:`lonplan.labels.swept_footprint` itself, unioned.
- :func:`ref_sample` / :func:`ref_mixture_occupancy`: the paper's Monte Carlo, one sample
  at a time (same random draws as lonplan: modes, then z), scalar 2x2 Cholesky factors.
- :func:`ref_path_occupancy_grid`: every valid lane cell's shapely polygon against every
  cell box, keeping the largest p.
"""

from __future__ import annotations

import math

import numpy as np
import shapely

from lonplan.geometry import box_corners
from lonplan.grid import GridSpec
from lonplan.labels import swept_footprint
from lonplan.predictors.mixture import TrajectoryMixture
from lonplan.predictors.path_occupancy import PathOccupancy
from lonplan.scene import Scene


def ref_cell_boxes(spec: GridSpec) -> np.ndarray:
    """(H*W,) shapely boxes of the cells in the world, row-major."""
    h, w = spec.shape
    c, s = math.cos(spec.rotation_rad), math.sin(spec.rotation_rad)
    ox, oy = spec.origin_xy_m
    r = spec.resolution_m
    rings = []
    for i in range(h):
        for j in range(w):
            ring = []
            for du, dv in ((0, 0), (1, 0), (1, 1), (0, 1)):
                u, v = (j + du) * r, (i + dv) * r
                ring.append((ox + c * u - s * v, oy + s * u + c * v))
            rings.append(ring)
    return shapely.polygons(np.asarray(rings))


def _touching(spec: GridSpec, geometry: shapely.Geometry, boxes: np.ndarray) -> np.ndarray:
    shapely.prepare(geometry)
    return shapely.intersects(geometry, boxes).reshape(spec.shape)


def ref_rasterize(spec: GridSpec, polygons_m: np.ndarray) -> np.ndarray:
    """(N,H,W) cells touched by each convex polygon (N,V,2)."""
    boxes = ref_cell_boxes(spec)
    out = np.zeros((len(polygons_m), *spec.shape), dtype=bool)
    for n, ring in enumerate(polygons_m):
        # The hull of the vertices: the polygon itself, also for degenerate rings.
        geometry = shapely.convex_hull(shapely.MultiPoint(ring))
        out[n] = _touching(spec, geometry, boxes)
    return out


def ref_swept_geometry(
    centers_m: np.ndarray, headings_rad: np.ndarray, length_m: float, width_m: float
) -> shapely.Geometry:
    """Union of the hulls of consecutive footprints of one trajectory (T,2), (T,)."""
    corners = box_corners(centers_m, headings_rad, length_m, width_m)
    if len(corners) == 1:
        return shapely.Polygon(corners[0])
    hulls = [
        shapely.convex_hull(shapely.MultiPoint(np.vstack([corners[t], corners[t + 1]])))
        for t in range(len(corners) - 1)
    ]
    return shapely.union_all(hulls)


def ref_swept(
    spec: GridSpec,
    centers_m: np.ndarray,
    headings_rad: np.ndarray,
    length_m: float,
    width_m: float,
    boxes: np.ndarray | None = None,
) -> np.ndarray:
    """(N,H,W) cells touched by each trajectory's swept footprint, (N,T,2) and (N,T)."""
    boxes = ref_cell_boxes(spec) if boxes is None else boxes
    out = np.zeros((len(centers_m), *spec.shape), dtype=bool)
    for n in range(len(centers_m)):
        geometry = ref_swept_geometry(centers_m[n], headings_rad[n], length_m, width_m)
        out[n] = _touching(spec, geometry, boxes)
    return out


def ref_ground_truth(
    scene: Scene, actor_id: str, t_index: int, horizon_s: float, spec: GridSpec
) -> np.ndarray:
    """(H,W) cells touched by the labels' swept footprint over [t0, t0 + H]."""
    track = scene.track(actor_id)
    t_end = min(t_index + scene.horizon_steps(horizon_s), scene.num_steps - 1)
    hulls = swept_footprint(track, t_index, t_end)
    if len(hulls) == 0:
        return np.zeros(spec.shape, dtype=bool)
    return _touching(spec, shapely.union_all(hulls), ref_cell_boxes(spec))


def _chol(cov: np.ndarray) -> np.ndarray:
    """Lower Cholesky factor of one PSD 2x2 matrix (zero where a direction is singular)."""
    a, b, c = max(cov[0, 0], 0.0), cov[0, 1], max(cov[1, 1], 0.0)
    l11 = math.sqrt(a)
    l21 = b / l11 if l11 > 0 else 0.0
    l21 = min(max(l21, -math.sqrt(c)), math.sqrt(c))
    l22 = math.sqrt(max(c - l21 * l21, 0.0))
    return np.array([[l11, 0.0], [l21, l22]])


def ref_sample(
    mixture: TrajectoryMixture,
    horizon_s: float,
    num_samples: int,
    rng: np.random.Generator,
    min_speed_mps: float = 0.5,
) -> tuple[np.ndarray, np.ndarray]:
    """Sampled centres (N,T+1,2) and headings (N,T+1), one sample and one step at a time."""
    steps = [t for t in range(len(mixture.times_s)) if mixture.times_s[t] <= horizon_s + 1e-9]
    modes = rng.choice(mixture.num_modes, size=num_samples, p=mixture.mode_prob)
    z = rng.standard_normal((num_samples, 2))
    chol = [[_chol(mixture.cov_m2[m, t]) for t in steps] for m in range(mixture.num_modes)]
    centers = np.zeros((num_samples, len(steps) + 1, 2))
    headings = np.zeros((num_samples, len(steps) + 1))
    for n in range(num_samples):
        m = modes[n]
        centers[n, 0] = mixture.start_xy_m
        headings[n, 0] = mixture.start_heading_rad
        prev_t = 0.0
        for k, t in enumerate(steps):
            centers[n, k + 1] = mixture.mean_m[m, t] + chol[m][k] @ z[n]
            dx, dy = centers[n, k + 1] - centers[n, k]
            dt = mixture.times_s[t] - prev_t
            prev_t = mixture.times_s[t]
            moving = math.hypot(dx, dy) >= min_speed_mps * dt
            headings[n, k + 1] = math.atan2(dy, dx) if moving else headings[n, k]
    return centers, headings


def ref_mixture_occupancy(
    spec: GridSpec,
    mixture: TrajectoryMixture,
    horizon_s: float,
    num_samples: int = 1000,
    seed: int = 0,
    min_speed_mps: float = 0.5,
) -> np.ndarray:
    """(H,W) share of sampled trajectories whose swept footprint touches each cell."""
    rng = np.random.default_rng(seed)
    centers, headings = ref_sample(mixture, horizon_s, num_samples, rng, min_speed_mps)
    boxes = ref_cell_boxes(spec)
    count = np.zeros(spec.shape)
    for n in range(num_samples):
        geometry = ref_swept_geometry(centers[n], headings[n], mixture.length_m, mixture.width_m)
        count += _touching(spec, geometry, boxes)
    return count / num_samples


def ref_path_occupancy_grid(spec: GridSpec, occupancy: PathOccupancy) -> np.ndarray:
    """(H,W) largest p of the valid lane cells touching each grid cell (0 elsewhere)."""
    boxes = ref_cell_boxes(spec)
    out = np.zeros(spec.shape)
    for p_idx, path in enumerate(occupancy.paths):
        for k in range(path.num_cells):
            if not occupancy.cell_valid[p_idx, k]:
                continue
            hit = _touching(spec, path.cell_polygons[k], boxes)
            out = np.where(hit, np.maximum(out, occupancy.p[p_idx, k]), out)
    return out
