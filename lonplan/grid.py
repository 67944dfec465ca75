"""2D occupancy grids: the common representation of every predictor's output (paper IV-B).

The paper compares path-based and trajectory-based predictions on one grid: 150 m x 150 m
of 1 m cells centred on the actor and aligned with its heading (DESIGN section 8). This
module holds that grid (:class:`GridSpec`, :class:`OccupancyGrid`), one vectorized
rasterizer of convex polygons (:func:`rasterize_convex`), and the three ways a grid is
filled:

- ground truth: the cells the actor's swept footprint over [t0, t0 + H] touches
  (:func:`ground_truth_grid`, same steps and hulls as :func:`lonplan.labels.swept_footprint`),
  and its footprint at single future times (:func:`footprint_at_times`);
- trajectory mixtures (MTP, UKF): Monte Carlo over sampled trajectories
  (:func:`mixture_occupancy`);
- path occupancy (LON): each grid cell takes the largest p of the lane cells that touch it
  (:func:`path_occupancy_grid`).

Grid layout. Cell ``(i, j)`` is row ``i``, column ``j`` of ``p[i, j]``. Grid coordinates
``(u, v)`` are in cells: ``u`` along the grid's +x axis (columns), ``v`` along its +y axis
(rows), so cell ``(i, j)`` covers ``u in [j, j + 1]`` and ``v in [i, i + 1]``; this is the
image / OpenCV convention (x = column, y = row) and ``imshow(p, origin="lower")`` shows the
grid's frame with +x to the right and +y up. The grid's +x axis points at ``rotation_rad``
in the world. For the actor-centred grid that is the actor's heading: a point 10 m ahead of
the actor lies 10 columns to the right of it, a point 10 m to its left 10 rows up, and the
actor sits at the corner shared by cells ``(H/2 - 1 .. H/2, W/2 - 1 .. W/2)``.

Overlap semantics. A polygon occupies a cell when the two closed sets intersect: positive
area overlap *or* boundary contact (as :func:`shapely.intersects`), with a tolerance of
``1e-9`` cell so that exact contacts survive floating-point rounding.

One rasterizer. Every grid here comes from one exact separating-axis test between convex
polygons and the grid's squares (axes: the square's two axes and the polygon's edge
normals). A convex polygon meets each row of cells in one run of columns, so the test is
solved per row of the polygon's bounding box for the run that no axis separates, for all
polygons at once (numpy, no loop over cells, polygons or samples; loops over the few axes
and row offsets only). Polygons reach it as their axes: a ring's edge normals
(:func:`rasterize_convex`, lane-cell quads), or for the hull of two consecutive footprints
the two boxes' axes and the 8 corner-to-corner edges that can be hull edges, so that the
hull itself is never built (swept footprints, Monte Carlo). Extra axes cannot change the
answer; a separating axis among them exists exactly when the sets are disjoint.

Monte Carlo (paper IV-B, "2D Spatial Occupancy from Trajectories"). For each of N samples:
mode ``m ~ Cat(mode_prob)``, ``z ~ N(0, I2)`` shared by all steps, ``x_t = mu_m(t) + L_m(t)
z`` with ``L`` the lower Cholesky factor of ``Sigma_m(t)``, computed in closed form for 2x2
matrices so that singular covariances (a constant-velocity mode with zero covariance, a
degenerate direction) are handled exactly, without jitter. Samples start at the actor's
current pose. The footprint at step t points along the sampled motion into t
(``atan2`` of the step's displacement); where the displacement is below ``min_speed_mps *
dt`` (default 0.5 m/s, the paper's moving threshold) the previous heading is kept, so that
stopped samples do not turn towards their noise. ``p_ij`` is the share of samples whose
swept footprint (hulls of consecutive footprints over the steps with ``times_s <= H``)
touches cell ij.

Shapes: N polygons or Monte Carlo samples, V polygon vertices, T timesteps, M modes, P
paths, K cells per path, H x W grid cells. Coordinates in metres in the world frame unless
named grid coordinates (in cells).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from lonplan.errors import ConfigError
from lonplan.geometry import FloatArray, box_corners
from lonplan.predictors.mixture import TrajectoryMixture
from lonplan.predictors.path_occupancy import PathOccupancy
from lonplan.scene import Scene

IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]

TOLERANCE_CELLS = 1e-9
"""Contact tolerance of the rasterizer, in cells (1 nm on a 1 m grid)."""

PAPER_GRID_SIZE_M = 150.0
PAPER_GRID_RESOLUTION_M = 1.0
MIN_SPEED_MPS = 0.5
"""Below this speed over a step, a sampled footprint keeps its previous heading."""

# An axis whose u-component is this small relative to its length (an edge within 1e-7 rad
# of the grid's rows) is treated as the grid's v-axis, which the row range tests exactly:
# dividing by it would cost precision. Either way the error stays below ~1e-6 cell for
# such edges (this ratio times the polygon's size, or rounding / this ratio).
_AXIS_EPS = 1e-7
# Polygons per batch of the rasterizer: its (axes x batch) arrays stay in the CPU cache.
_BATCH = 4096
# Times within this of the horizon count as inside it (times_s are floats).
_TIME_EPS_S = 1e-9


@dataclass(frozen=True)
class GridSpec:
    """A rectangular grid of square cells, placed and rotated in the world.

    Attributes:
        shape: (H, W) number of rows and columns.
        resolution_m: cell side in metres.
        origin_xy_m: world position of the grid's corner ``(u, v) = (0, 0)``, the outer
            corner of cell (0, 0).
        rotation_rad: world heading of the grid's +x axis (columns; rows run along +y,
            90 degrees counter-clockwise from it).
    """

    shape: tuple[int, int]
    resolution_m: float
    origin_xy_m: tuple[float, float]
    rotation_rad: float = 0.0

    def __post_init__(self) -> None:
        if len(self.shape) != 2 or any(int(n) != n or n < 1 for n in self.shape):
            raise ConfigError(f"GridSpec.shape must be two positive integers, got {self.shape}")
        if not (np.isfinite(self.resolution_m) and self.resolution_m > 0):
            raise ConfigError(f"GridSpec.resolution_m must be > 0, got {self.resolution_m}")
        if len(self.origin_xy_m) != 2 or not np.isfinite(self.origin_xy_m).all():
            raise ConfigError(
                f"GridSpec.origin_xy_m must be 2 finite numbers, got {self.origin_xy_m}"
            )
        if not np.isfinite(self.rotation_rad):
            raise ConfigError(f"GridSpec.rotation_rad must be finite, got {self.rotation_rad}")
        set_ = object.__setattr__  # frozen: normalized values are set once, here
        set_(self, "shape", (int(self.shape[0]), int(self.shape[1])))
        set_(self, "resolution_m", float(self.resolution_m))
        set_(self, "origin_xy_m", (float(self.origin_xy_m[0]), float(self.origin_xy_m[1])))
        set_(self, "rotation_rad", float(self.rotation_rad))

    @classmethod
    def actor_centred(
        cls,
        xy_m: npt.ArrayLike,
        heading_rad: float,
        size_m: float = PAPER_GRID_SIZE_M,
        resolution_m: float = PAPER_GRID_RESOLUTION_M,
    ) -> GridSpec:
        """The paper's evaluation grid: ``size_m`` square, centred on the actor, along its heading.

        Args:
            xy_m: (2,) the actor's position.
            heading_rad: the actor's heading; the grid's +x axis (columns) points along it.
            size_m: side of the grid (150 m in the paper); a multiple of ``resolution_m``.
            resolution_m: cell side (1 m in the paper).
        """
        n = _cells(size_m, resolution_m, "size_m")
        return cls._centred(np.asarray(xy_m, dtype=np.float64), (n, n), resolution_m, heading_rad)

    @classmethod
    def world_aligned(
        cls,
        center_xy_m: npt.ArrayLike,
        size_m: float | tuple[float, float],
        resolution_m: float,
    ) -> GridSpec:
        """A grid aligned with the world axes (columns along +x, rows along +y).

        Args:
            center_xy_m: (2,) world position of the grid's centre.
            size_m: side of a square grid, or (extent along x, extent along y); multiples of
                ``resolution_m``.
            resolution_m: cell side.
        """
        sx, sy = (size_m, size_m) if isinstance(size_m, (int, float)) else size_m
        w = _cells(float(sx), resolution_m, "size_m (x)")
        h = _cells(float(sy), resolution_m, "size_m (y)")
        return cls._centred(np.asarray(center_xy_m, dtype=np.float64), (h, w), resolution_m, 0.0)

    @classmethod
    def _centred(
        cls, center: FloatArray, shape: tuple[int, int], resolution_m: float, rotation_rad: float
    ) -> GridSpec:
        if center.shape != (2,) or not np.isfinite(center).all():
            raise ConfigError(f"grid centre must be 2 finite numbers, got {center}")
        half_uv = np.array([shape[1], shape[0]], dtype=np.float64) * (resolution_m / 2.0)
        origin = center - _rotation(rotation_rad) @ half_uv
        return cls(shape, resolution_m, (float(origin[0]), float(origin[1])), rotation_rad)

    @property
    def height(self) -> int:
        """H, the number of rows."""
        return self.shape[0]

    @property
    def width(self) -> int:
        """W, the number of columns."""
        return self.shape[1]

    def world_from_grid(self) -> FloatArray:
        """(2,3) affine: grid coordinates (u, v) in cells -> world (x, y) in metres."""
        out = np.empty((2, 3))
        out[:, :2] = _rotation(self.rotation_rad) * self.resolution_m
        out[:, 2] = self.origin_xy_m
        return out

    def grid_from_world(self) -> FloatArray:
        """(2,3) affine: world (x, y) in metres -> grid coordinates (u, v) in cells."""
        out = np.empty((2, 3))
        rot_t = _rotation(self.rotation_rad).T / self.resolution_m
        out[:, :2] = rot_t
        out[:, 2] = -rot_t @ np.asarray(self.origin_xy_m)
        return out

    def to_grid(self, xy_m: npt.ArrayLike) -> FloatArray:
        """World points (..., 2) -> grid coordinates (..., 2) as (u, v) in cells."""
        a = self.grid_from_world()
        return np.asarray(xy_m, dtype=np.float64) @ a[:, :2].T + a[:, 2]

    def to_world(self, uv: npt.ArrayLike) -> FloatArray:
        """Grid coordinates (..., 2) as (u, v) in cells -> world points (..., 2)."""
        a = self.world_from_grid()
        return np.asarray(uv, dtype=np.float64) @ a[:, :2].T + a[:, 2]

    def cell_centers_world(self) -> FloatArray:
        """(H, W, 2) world position of every cell's centre."""
        v, u = np.meshgrid(np.arange(self.height) + 0.5, np.arange(self.width) + 0.5, indexing="ij")
        return self.to_world(np.stack([u, v], axis=-1))

    def cell_of(self, xy_m: npt.ArrayLike) -> tuple[IntArray, BoolArray]:
        """Cell holding each world point (..., 2): (..., 2) ``[row, col]`` and (...,) inside.

        A point on a cell edge belongs to the cell above / to the right of it. Indices of
        points outside the grid are clipped to it; ``inside`` says which ones are in.
        """
        uv = self.to_grid(xy_m)
        rc = np.floor(uv[..., ::-1]).astype(np.int64)
        inside: BoolArray = np.asarray(
            (rc >= 0).all(axis=-1) & (rc < np.array(self.shape)).all(axis=-1)
        )
        return np.clip(rc, 0, np.array(self.shape) - 1), inside


@dataclass(frozen=True, eq=False)
class OccupancyGrid:
    """Occupancy probabilities on a grid.

    Attributes:
        spec: the grid.
        p: (H, W) float64 probability that the actor occupies each cell at some time within
            the horizon; ground truth grids hold 0.0 and 1.0.
    """

    spec: GridSpec
    p: FloatArray = field(repr=False)

    def __post_init__(self) -> None:
        p = np.asarray(self.p, dtype=np.float64)
        if p.shape != self.spec.shape:
            raise ValueError(f"OccupancyGrid.p must have shape {self.spec.shape}, got {p.shape}")
        if not np.isfinite(p).all():
            raise ValueError("OccupancyGrid.p must be finite probabilities, got NaN or inf")
        if (p < 0).any() or (p > 1).any():
            raise ValueError(f"OccupancyGrid.p must be in [0, 1], got range [{p.min()}, {p.max()}]")
        object.__setattr__(self, "p", p)


# --- the rasterizer ---------------------------------------------------------------------------


def rasterize_convex(spec: GridSpec, polygons_m: npt.ArrayLike, union: bool = False) -> BoolArray:
    """Cells that each convex polygon touches (closed sets: overlap or boundary contact).

    Args:
        spec: the grid.
        polygons_m: (N, V, 2) convex rings in world coordinates, in order (either
            orientation); shorter rings are padded by repeating a vertex. Degenerate rings
            (a segment, a point) are fine. Non-convex rings are not detected: they give a
            superset of their convex hull's cells (see :func:`convex_hull_rings`).
        union: return the union over the polygons instead of one mask each.

    Returns:
        (N, H, W) bool, or (H, W) bool if ``union``.
    """
    rings = _as_rings(polygons_m)
    poly, row, lo, hi = _ring_runs(spec, rings)
    if union:
        return _paint(np.zeros_like(poly), row, lo, hi, 1, spec)[0] > 0
    return _paint(poly, row, lo, hi, len(rings), spec) > 0


def convex_hull_rings(points_m: npt.ArrayLike) -> FloatArray:
    """Convex hulls of small point sets, vectorized over sets (Andrew's monotone chain).

    Args:
        points_m: (N, Q, 2) Q points per set.

    Returns:
        (N, Q, 2) counter-clockwise hull rings, padded by repeating their last vertex.
        Collinear and repeated points are dropped from the hull.
    """
    pts = np.asarray(points_m, dtype=np.float64)
    if pts.ndim != 3 or pts.shape[2] != 2 or pts.shape[1] < 1:
        raise ValueError(f"points_m must be (N, Q, 2), got {pts.shape}")
    n, q = pts.shape[:2]
    order = np.lexsort((pts[..., 1], pts[..., 0]), axis=-1)
    pts = np.take_along_axis(pts, order[..., None], axis=1)
    stack = np.zeros((n, 2 * q, 2))
    k = np.zeros(n, dtype=np.int64)
    rows = np.arange(n)

    def push(point: FloatArray, floor: IntArray) -> None:
        # Pop while the last two stack points and `point` do not turn left.
        while True:
            can = k >= floor + 2
            if not can.any():
                break
            a = stack[rows, np.maximum(k - 2, 0)]
            b = stack[rows, np.maximum(k - 1, 0)]
            turn = (b[:, 0] - a[:, 0]) * (point[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (
                point[:, 0] - a[:, 0]
            )
            pop = can & (turn <= 0)
            if not pop.any():
                break
            k[pop] -= 1
        stack[rows, k] = point
        k[:] += 1

    zero = np.zeros(n, dtype=np.int64)
    for idx in range(q):
        push(pts[:, idx], zero)
    lower = k - 1  # the upper chain may not pop below the lower chain's last point
    for idx in range(q - 2, -1, -1):
        push(pts[:, idx], lower)
    size = np.maximum(k - 1, 1)  # the last point repeats the first
    take = np.minimum(np.arange(q)[None, :], size[:, None] - 1)
    return np.take_along_axis(stack, take[..., None], axis=1)


def _as_rings(polygons_m: npt.ArrayLike) -> FloatArray:
    rings = np.asarray(polygons_m, dtype=np.float64)
    if rings.ndim != 3 or rings.shape[2] != 2 or rings.shape[1] < 1:
        raise ValueError(f"polygons_m must be (N, V, 2), got {rings.shape}")
    if not np.isfinite(rings).all():
        raise ValueError("polygons_m has NaN or infinite coordinates")
    return rings


@dataclass(frozen=True)
class _Axes:
    """Separating-axis candidates of N convex polygons in grid coordinates (cells).

    ``nu, nv`` (C, N): axis directions (any length; zero disables an axis); ``pmin, pmax``
    (C, N): the polygon's extent along each axis; ``umin ... vmax`` (N,): its bounding box
    (the square's own two axes). Every edge normal of each polygon must be among its axes;
    further axes are harmless (any axis separates only disjoint sets).
    """

    nu: FloatArray
    nv: FloatArray
    pmin: FloatArray
    pmax: FloatArray
    umin: FloatArray
    umax: FloatArray
    vmin: FloatArray
    vmax: FloatArray


def _ring_axes(g: FloatArray) -> _Axes:
    """Axes of convex rings (N, V, 2) in grid coordinates: their V edge normals."""
    gu, gv = np.ascontiguousarray(g[..., 0].T), np.ascontiguousarray(g[..., 1].T)  # (V, N)
    nu = np.roll(gv, -1, axis=0) - gv
    nv = gu - np.roll(gu, -1, axis=0)
    pmin = np.full(nu.shape, np.inf)
    pmax = np.full(nu.shape, -np.inf)
    for k in range(len(gu)):  # extent over every vertex: valid for either orientation
        proj = nu * gu[k] + nv * gv[k]
        np.minimum(pmin, proj, out=pmin)
        np.maximum(pmax, proj, out=pmax)
    return _Axes(nu, nv, pmin, pmax, gu.min(0), gu.max(0), gv.min(0), gv.max(0))


def _ring_runs(
    spec: GridSpec, rings_m: FloatArray
) -> tuple[IntArray, IntArray, IntArray, IntArray]:
    g = spec.to_grid(rings_m)
    return _batched(spec, len(g), lambda s: _ring_axes(g[s]))


def _batched(
    spec: GridSpec, num_polygons: int, axes_of: Callable[[slice], _Axes]
) -> tuple[IntArray, IntArray, IntArray, IntArray]:
    """:func:`_axis_runs` over batches of polygons small enough to stay in the CPU cache."""
    parts = []
    for start in range(0, num_polygons, _BATCH):
        poly, row, lo, hi = _axis_runs(spec, axes_of(slice(start, start + _BATCH)))
        parts.append((poly + start, row, lo, hi))
    if not parts:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty, empty, empty
    poly, row, lo, hi = (np.concatenate(p) for p in zip(*parts, strict=True))
    return poly, row, lo, hi


def _axis_runs(spec: GridSpec, axes: _Axes) -> tuple[IntArray, IntArray, IntArray, IntArray]:
    """The separating-axis test of every polygon against every cell, as runs of cells.

    Cell (i, j) is the square [j, j+1] x [i, i+1]; it projects onto axis (a, b) as
    ``a (j + 1/2) + b (i + 1/2) +- (|a| + |b|) / 2``. Overlap with the polygon's extent
    [pmin, pmax] is, for a != 0, an interval of j for each row i, linear in i; the square's
    axes are the bounding box. The columns no axis separates form one run per row (the
    polygon and the squares are convex), found for all polygons at once, one row offset of
    their bounding boxes at a time. Axes with a ~ 0 are the square's v-axis, which the row
    range already tests.

    Returns:
        (R,) polygon index, row, first and last column (inclusive) of each non-empty run.
    """
    h, w = spec.shape
    eps = TOLERANCE_CELLS
    a, b = axes.nu, axes.nv
    row_lo = np.maximum(np.ceil(axes.vmin - eps) - 1, 0).astype(np.int64)
    row_hi = np.minimum(np.floor(axes.vmax + eps), h - 1).astype(np.int64)
    num_rows = np.maximum(row_hi - row_lo + 1, 0)
    half = 0.5 * (np.abs(a) + np.abs(b))
    usable = np.abs(a) > _AXIS_EPS * (np.abs(a) + np.abs(b))
    inv = np.divide(1.0, a, out=np.zeros_like(a), where=usable)
    c_lo = (axes.pmin - half - 0.5 * a) * inv
    c_hi = (axes.pmax + half - 0.5 * a) * inv
    c_lo, c_hi = np.where(a < 0, c_hi, c_lo), np.where(a < 0, c_lo, c_hi)
    slope = b * inv
    # Bounds at the first row's centre; later rows subtract slope per row.
    center = row_lo + 0.5
    lo0 = np.where(usable, c_lo - slope * center, -np.inf)
    hi0 = np.where(usable, c_hi - slope * center, np.inf)
    # Polygons by decreasing number of rows: those still active at row offset r are a prefix.
    order = np.argsort(-num_rows, kind="stable")
    rows_sorted = num_rows[order]
    max_rows = int(rows_sorted[0]) if len(rows_sorted) else 0
    active = np.searchsorted(-rows_sorted, -np.arange(max_rows), side="left")
    # np.take keeps the (C, N) arrays C-contiguous (x[:, order] would not: 4x slower below).
    lo0, hi0, slope = (np.take(x, order, axis=1) for x in (lo0, hi0, slope))
    lo = np.full((max_rows, len(order)), np.inf)
    hi = np.full((max_rows, len(order)), -np.inf)
    for r, m in enumerate(active.tolist()):
        step = slope[:, :m] * r
        lo[r, :m] = (lo0[:, :m] - step).max(axis=0)
        hi[r, :m] = (hi0[:, :m] - step).min(axis=0)
    lo = np.ceil(np.maximum(lo, np.maximum(axes.umin[order] - 1.0, 0.0)) - eps)
    hi = np.floor(np.minimum(hi, np.minimum(axes.umax[order], w - 1.0)) + eps)
    offset, k = np.nonzero(lo <= hi)
    return (
        order[k],
        row_lo[order][k] + offset,
        lo[offset, k].astype(np.int64),
        hi[offset, k].astype(np.int64),
    )


def _pair_axes(
    center_uv: FloatArray, heading_rad: FloatArray, half_length: float, half_width: float
) -> _Axes:
    """Axes of the convex hulls of two footprints, A and B, without building the hulls.

    Args:
        center_uv: (2, 2, P) centres: (u, v) x (A, B), in grid coordinates (cells).
        heading_rad: (2, P) headings of A and B relative to the grid's +u axis.
        half_length: footprint half length in cells.
        half_width: footprint half width in cells.

    A hull edge is an edge of A, an edge of B, or a bridge from a corner a_i of A to a
    corner b_j of B whose outward normal lies in the normal cones of both corners. Corner i
    (front-left, rear-left, rear-right, front-right: counter-clockwise) has the cone
    [theta + i pi/2, theta + (i+1) pi/2], so with Delta = theta_B - theta_A in [0, 2 pi) and
    q = floor(Delta / (pi/2)) the cones meet only for i - j in {q, q+1} (mod 4): 8
    candidate bridges. The axes are A's and B's two axes and the 8 candidates; the hull's
    extent along each is the larger of A's and B's, computed from their centres and sizes.
    """
    (au, bu), (av, bv) = center_uv
    ta, tb = heading_rad
    fa_u, fa_v, fb_u, fb_v = np.cos(ta), np.sin(ta), np.cos(tb), np.sin(tb)
    hl, hw = half_length, half_width
    # Corners (4, P), counter-clockwise from front-left, as lonplan.geometry.box_corners.
    sf = np.array([1.0, -1.0, -1.0, 1.0])[:, None]
    sl = np.array([1.0, 1.0, -1.0, -1.0])[:, None]
    a_u = au + sf * (hl * fa_u) - sl * (hw * fa_v)
    a_v = av + sf * (hl * fa_v) + sl * (hw * fa_u)
    b_u = bu + sf * (hl * fb_u) - sl * (hw * fb_v)
    b_v = bv + sf * (hl * fb_v) + sl * (hw * fb_u)
    cos_d = fa_u * fb_u + fa_v * fb_v
    sin_d = fa_u * fb_v - fa_v * fb_u
    # Axes (12, P): A's forward and left, B's forward and left, then the bridge candidates
    # b_j - a_{j+q} and b_j - a_{j+q+1} (their normals).
    delta = np.arctan2(sin_d, cos_d) % (2.0 * np.pi)
    q = np.minimum((delta // (0.5 * np.pi)).astype(np.int64), 3)
    roll = (np.arange(4)[:, None] + q) % 4
    ra_u = np.take_along_axis(a_u, roll, axis=0)
    ra_v = np.take_along_axis(a_v, roll, axis=0)
    nu = np.empty((12, len(ta)))
    nv = np.empty_like(nu)
    nu[0], nu[1], nu[2], nu[3] = fa_u, -fa_v, fb_u, -fb_v
    nv[0], nv[1], nv[2], nv[3] = fa_v, fa_u, fb_v, fb_u
    nu[4:8] = b_v - ra_v
    nu[8:12] = b_v - np.roll(ra_v, -1, axis=0)
    nv[4:8] = ra_u - b_u
    nv[8:12] = np.roll(ra_u, -1, axis=0) - b_u
    # The hull's extent along each axis: the larger of A's and B's (centre +- half extent).
    proj_a = au * nu + av * nv
    proj_b = bu * nu + bv * nv
    ext_a = hl * np.abs(fa_u * nu + fa_v * nv) + hw * np.abs(fa_u * nv - fa_v * nu)
    ext_b = hl * np.abs(fb_u * nu + fb_v * nv) + hw * np.abs(fb_u * nv - fb_v * nu)
    return _Axes(
        nu=nu,
        nv=nv,
        pmin=np.minimum(proj_a - ext_a, proj_b - ext_b),
        pmax=np.maximum(proj_a + ext_a, proj_b + ext_b),
        umin=np.minimum(a_u.min(0), b_u.min(0)),
        umax=np.maximum(a_u.max(0), b_u.max(0)),
        vmin=np.minimum(a_v.min(0), b_v.min(0)),
        vmax=np.maximum(a_v.max(0), b_v.max(0)),
    )


def _paint(
    owner: IntArray, row: IntArray, lo: IntArray, hi: IntArray, num_owners: int, spec: GridSpec
) -> IntArray:
    """(num_owners, H, W) number of runs covering each cell, per owner (difference arrays)."""
    h, w = spec.shape
    size = num_owners * h * (w + 1)
    start = (owner * h + row) * (w + 1) + lo
    diff = np.bincount(start, minlength=size) - np.bincount(start + (hi - lo + 1), minlength=size)
    return np.cumsum(diff.reshape(num_owners, h, w + 1), axis=2)[..., :w]


def _merge_runs(
    owner: IntArray, row: IntArray, lo: IntArray, hi: IntArray, spec: GridSpec
) -> tuple[IntArray, IntArray, IntArray]:
    """Union of the runs of each (owner, row): disjoint runs (owner*H + row, lo, hi)."""
    h, w = spec.shape
    group = owner * h + row
    if len(group) == 0:
        return group, lo, hi
    bits = max(int(w - 1).bit_length(), 1)
    if int(group.max()) < 2 ** (62 - 2 * bits):  # one int64 key: group, lo, hi
        mask = (1 << bits) - 1
        packed = np.sort((group << (2 * bits)) | (lo << bits) | hi)
        group, lo, hi = packed >> (2 * bits), (packed >> bits) & mask, packed & mask
    else:  # too many owners to pack into one int64 key
        order = np.lexsort((lo, group))
        group, lo, hi = group[order], lo[order], hi[order]
    # Running maximum of hi within each group (groups ascend, so offsetting by group * w
    # resets it at every new group).
    reach = np.maximum.accumulate(group * w + hi) - group * w
    new = np.ones(len(group), dtype=bool)
    new[1:] = (group[1:] != group[:-1]) | (lo[1:] > reach[:-1] + 1)
    starts = np.flatnonzero(new)
    ends = np.append(starts[1:], len(group)) - 1
    return group[starts], lo[starts], reach[ends]


# --- swept footprints and ground truth ----------------------------------------------------------


def _swept_runs(
    spec: GridSpec,
    centers_m: FloatArray,
    headings_rad: FloatArray,
    length_m: float,
    width_m: float,
    per_pair: bool = False,
) -> tuple[IntArray, IntArray, IntArray, IntArray]:
    """Runs of the hulls of consecutive footprints, owned by their trajectory (index into N).

    With ``per_pair`` the owner is the hull's index ``n (T - 1) + k`` (steps k, k + 1).
    """
    t = headings_rad.shape[1]
    uv = spec.to_grid(centers_m)  # (N, T, 2)
    rel = headings_rad - spec.rotation_rad
    if t == 1:
        pair_uv = np.stack([uv[:, 0].T, uv[:, 0].T], axis=1)  # (2, 2, N)
        pair_heading = np.stack([rel[:, 0], rel[:, 0]])
    else:
        pair_uv = np.stack(
            [uv[:, :-1].reshape(-1, 2).T, uv[:, 1:].reshape(-1, 2).T], axis=1
        )  # (2 coords, 2 footprints, N (T-1))
        pair_heading = np.stack([rel[:, :-1].reshape(-1), rel[:, 1:].reshape(-1)])
    half = 0.5 * length_m / spec.resolution_m, 0.5 * width_m / spec.resolution_m
    poly, row, lo, hi = _batched(
        spec,
        pair_heading.shape[1],
        lambda s: _pair_axes(pair_uv[..., s], pair_heading[:, s], *half),
    )
    return (poly if per_pair else poly // max(t - 1, 1)), row, lo, hi


def _check_trajectories(
    centers_m: npt.ArrayLike, headings_rad: npt.ArrayLike, length_m: float, width_m: float
) -> tuple[FloatArray, FloatArray]:
    c = np.asarray(centers_m, dtype=np.float64)
    hd = np.asarray(headings_rad, dtype=np.float64)
    if c.ndim != 3 or c.shape[2] != 2 or hd.shape != c.shape[:2] or c.shape[1] < 1:
        raise ValueError(
            f"centers_m must be (N, T, 2) and headings_rad (N, T) with T >= 1, got "
            f"{c.shape} and {hd.shape}"
        )
    if not (np.isfinite(c).all() and np.isfinite(hd).all()):
        raise ValueError("centers_m / headings_rad have NaN or infinite values")
    for name, value in (("length_m", length_m), ("width_m", width_m)):
        if not (np.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be > 0, got {value}")
    return c, hd


def swept_footprint_grid(
    spec: GridSpec,
    centers_m: npt.ArrayLike,
    headings_rad: npt.ArrayLike,
    length_m: float,
    width_m: float,
) -> BoolArray:
    """Cells touched by each trajectory's swept footprint.

    The footprint is the oriented rectangle at every step; consecutive footprints are
    joined by their convex hull (as in :func:`lonplan.labels.swept_footprint`).

    Args:
        spec: the grid.
        centers_m: (N, T, 2) footprint centres, T >= 1 (one step: its footprint alone).
        headings_rad: (N, T) footprint headings.
        length_m: footprint length.
        width_m: footprint width.

    Returns:
        (N, H, W) bool. Dense: for many trajectories use :func:`swept_footprint_share`.
    """
    c, hd = _check_trajectories(centers_m, headings_rad, length_m, width_m)
    owner, row, lo, hi = _swept_runs(spec, c, hd, length_m, width_m)
    return _paint(owner, row, lo, hi, len(c), spec) > 0


def swept_footprint_share(
    spec: GridSpec,
    centers_m: npt.ArrayLike,
    headings_rad: npt.ArrayLike,
    length_m: float,
    width_m: float,
) -> FloatArray:
    """(H, W) share of the N trajectories whose swept footprint touches each cell.

    Same footprints as :func:`swept_footprint_grid` (inputs (N,T,2) and (N,T)), without the
    (N, H, W) masks: each trajectory's runs per row are merged, then counted once.
    """
    c, hd = _check_trajectories(centers_m, headings_rad, length_m, width_m)
    if len(c) == 0:
        raise ValueError("swept_footprint_share needs at least one trajectory, got N = 0")
    owner, row, lo, hi = _swept_runs(spec, c, hd, length_m, width_m)
    group, lo, hi = _merge_runs(owner, row, lo, hi, spec)
    counts = _paint(np.zeros_like(group), group % spec.height, lo, hi, 1, spec)[0]
    return counts / len(c)


def swept_footprint_share_by_span(
    spec: GridSpec,
    centers_m: npt.ArrayLike,
    headings_rad: npt.ArrayLike,
    length_m: float,
    width_m: float,
    span_edges: npt.ArrayLike,
) -> tuple[FloatArray, FloatArray]:
    """Shares swept over all the steps and over consecutive spans of them, in one pass.

    The hulls of consecutive footprints are rasterized once; span s holds the hulls of the
    step pairs (k, k + 1) with ``span_edges[s] <= k < span_edges[s + 1]``, so the spans'
    sweeps partition the whole sweep. A span of one step (equal edges) holds that step's
    footprints.

    Args:
        spec: the grid.
        centers_m: (N, T, 2) footprint centres.
        headings_rad: (N, T) footprint headings.
        length_m: footprint length.
        width_m: footprint width.
        span_edges: (S+1,) non-decreasing step indices in [0, T - 1].

    Returns:
        (H, W) share of the N trajectories whose sweep over all T steps touches each cell
        (as :func:`swept_footprint_share`) and (S, H, W) the share within each span.
    """
    c, hd = _check_trajectories(centers_m, headings_rad, length_m, width_m)
    n, t = hd.shape
    edges = np.asarray(span_edges)
    if (
        n == 0
        or edges.ndim != 1
        or len(edges) < 2
        or not np.issubdtype(edges.dtype, np.integer)
        or (np.diff(edges) < 0).any()
        or edges[0] < 0
        or edges[-1] > t - 1
    ):
        raise ValueError(
            f"need N >= 1 trajectories and span_edges (S+1,) non-decreasing integers in "
            f"[0, {t - 1}], got N = {n} and {edges}"
        )
    num_spans = len(edges) - 1
    pair, row, lo, hi = _swept_runs(spec, c, hd, length_m, width_m, per_pair=True)
    steps = max(t - 1, 1)
    owner = pair // steps
    group, glo, ghi = _merge_runs(owner, row, lo, hi, spec)
    total = _paint(np.zeros_like(group), group % spec.height, glo, ghi, 1, spec)[0] / n
    span = np.searchsorted(edges.astype(np.int64), pair % steps, side="right") - 1
    keep = (span >= 0) & (span < num_spans) & (t > 1)
    group, glo, ghi = _merge_runs(span[keep] * n + owner[keep], row[keep], lo[keep], hi[keep], spec)
    by_span = _paint(group // spec.height // n, group % spec.height, glo, ghi, num_spans, spec)
    shares = by_span / n
    for s in np.flatnonzero(edges[1:] == edges[:-1]).tolist():
        k = int(edges[s])
        poly, row, lo, hi = _ring_runs(spec, box_corners(c[:, k], hd[:, k], length_m, width_m))
        group, glo, ghi = _merge_runs(poly, row, lo, hi, spec)
        shares[s] = _paint(np.zeros_like(group), group % spec.height, glo, ghi, 1, spec)[0] / n
    return total, shares


def _horizon_steps(scene: Scene, t0: int, horizon_s: float) -> int:
    if not (np.isfinite(horizon_s) and horizon_s > 0):
        raise ConfigError(f"horizon_s must be > 0, got {horizon_s}")
    return min(t0 + scene.horizon_steps(horizon_s), scene.num_steps - 1)


def ground_truth_grid(
    scene: Scene, actor_id: str, t_index: int, horizon_s: float, spec: GridSpec
) -> OccupancyGrid:
    """Ground truth Z: the cells the actor's swept footprint over [t0, t0 + H] touches.

    Same steps and footprints as the cell labels (:func:`lonplan.labels.swept_footprint`):
    the recorded box at every valid step in [t0, min(t0 + H, last step)], consecutive boxes
    joined by their convex hull (which also bridges gaps in the track); a single valid step
    gives its box alone, none an empty grid.

    Returns:
        An :class:`OccupancyGrid` whose ``p`` (H, W) is 1.0 on Z and 0.0 elsewhere.
    """
    track = scene.track(actor_id)
    t0 = scene.check_t_index(t_index)
    t_end = _horizon_steps(scene, t0, horizon_s)
    steps = np.flatnonzero(track.valid[t0 : t_end + 1]) + t0
    if len(steps) == 0:
        return OccupancyGrid(spec, np.zeros(spec.shape))
    mask = swept_footprint_grid(
        spec,
        track.xy_m[steps][None],
        track.heading_rad[steps][None],
        track.length_m,
        track.width_m,
    )[0]
    return OccupancyGrid(spec, mask.astype(np.float64))


def footprint_at_times(
    scene: Scene, actor_id: str, t_index: int, times_s: npt.ArrayLike, spec: GridSpec
) -> tuple[BoolArray, BoolArray]:
    """The actor's recorded footprint at single future times (no sweep), e.g. each second.

    For "the positive likelihood at each future second t against the footprint at t":
    time t is the step ``t0 + round(t / dt)``.

    Args:
        scene: the scene.
        actor_id: the actor.
        t_index: the current step t0.
        times_s: (S,) times after t0 (>= 0).
        spec: the grid.

    Returns:
        (S, H, W) bool footprints and (S,) valid: False where the step is past the scene's
        end or the actor is not observed there (its mask is all False).
    """
    track = scene.track(actor_id)
    t0 = scene.check_t_index(t_index)
    times = np.atleast_1d(np.asarray(times_s, dtype=np.float64))
    if times.ndim != 1 or not np.isfinite(times).all() or (times < 0).any():
        raise ConfigError(f"times_s must be finite times >= 0, got {times}")
    steps = t0 + np.array([scene.horizon_steps(float(t)) for t in times], dtype=np.int64)
    valid = steps < scene.num_steps
    valid[valid] = track.valid[steps[valid]]
    masks = np.zeros((len(times), *spec.shape), dtype=bool)
    if valid.any():
        s = steps[valid]
        corners = box_corners(track.xy_m[s], track.heading_rad[s], track.length_m, track.width_m)
        masks[valid] = rasterize_convex(spec, corners)
    return masks, valid


# --- Monte Carlo from trajectory mixtures --------------------------------------------------------


def _cholesky_2x2(cov: FloatArray) -> FloatArray:
    """Lower Cholesky factors (..., 2, 2) of symmetric PSD 2x2 matrices, singular ones too."""
    a = np.maximum(cov[..., 0, 0], 0.0)
    b = cov[..., 0, 1]
    c = np.maximum(cov[..., 1, 1], 0.0)
    l11 = np.sqrt(a)
    l21 = np.divide(b, l11, out=np.zeros_like(b), where=l11 > 0)
    l21 = np.clip(l21, -np.sqrt(c), np.sqrt(c))  # |b| <= sqrt(a c) up to rounding
    l22 = np.sqrt(np.maximum(c - l21 * l21, 0.0))
    out = np.zeros(cov.shape)
    out[..., 0, 0], out[..., 1, 0], out[..., 1, 1] = l11, l21, l22
    return out


def sample_trajectories(
    mixture: TrajectoryMixture,
    horizon_s: float,
    num_samples: int = 1000,
    rng: np.random.Generator | int | None = None,
    min_speed_mps: float = MIN_SPEED_MPS,
) -> tuple[FloatArray, FloatArray]:
    """Sampled footprint poses, starting at the current pose (paper IV-B).

    Draws, in this order: the modes ``rng.choice(M, N, p=mode_prob)``, then
    ``z = rng.standard_normal((N, 2))``; ``x_t = mean_m(t) + L_m(t) z`` for the steps with
    ``times_s <= horizon_s``. Headings follow the sampled motion (see the module docstring).

    Args:
        mixture: the prediction.
        horizon_s: horizon H in seconds.
        num_samples: N.
        rng: a generator, or a seed for one (None: seed 0, so that results repeat).
        min_speed_mps: below this speed over a step, the previous heading is kept.

    Returns:
        (N, T+1, 2) centres and (N, T+1) headings, the current pose first; T = number of
        steps within the horizon.
    """
    if not (np.isfinite(horizon_s) and horizon_s > 0):
        raise ConfigError(f"horizon_s must be > 0, got {horizon_s}")
    if int(num_samples) != num_samples or num_samples < 1:
        raise ConfigError(f"num_samples must be a positive integer, got {num_samples}")
    gen = (
        rng
        if isinstance(rng, np.random.Generator)
        else np.random.default_rng(0 if rng is None else rng)
    )
    n = int(num_samples)
    keep = mixture.times_s <= horizon_s + _TIME_EPS_S
    mean = mixture.mean_m[:, keep]
    chol = _cholesky_2x2(mixture.cov_m2[:, keep])
    prob = np.asarray(mixture.mode_prob, dtype=np.float64)
    modes = gen.choice(mixture.num_modes, size=n, p=prob / prob.sum())
    z = gen.standard_normal((n, 2))
    start = np.asarray(mixture.start_xy_m, dtype=np.float64)
    steps = mean[modes] + np.einsum("ntij,nj->nti", chol[modes], z)  # (N, T, 2)
    centers = np.concatenate([np.broadcast_to(start, (n, 1, 2)), steps], axis=1)
    times = np.concatenate([[0.0], mixture.times_s[keep]])
    d = np.diff(centers, axis=1)
    moving = np.hypot(d[..., 0], d[..., 1]) >= min_speed_mps * np.diff(times)
    heading = np.arctan2(d[..., 1], d[..., 0])
    # Forward-fill: each step takes the heading of the last moving step up to it.
    last = np.maximum.accumulate(np.where(moving, np.arange(d.shape[1]), -1), axis=1)
    filled = np.take_along_axis(heading, np.maximum(last, 0), axis=1)
    headings = np.concatenate(
        [
            np.full((n, 1), float(mixture.start_heading_rad)),
            np.where(last >= 0, filled, float(mixture.start_heading_rad)),
        ],
        axis=1,
    )
    return centers, headings


def mixture_occupancy(
    spec: GridSpec,
    mixture: TrajectoryMixture,
    horizon_s: float,
    num_samples: int = 1000,
    rng: np.random.Generator | int | None = None,
    min_speed_mps: float = MIN_SPEED_MPS,
) -> OccupancyGrid:
    """Monte Carlo occupancy of a trajectory mixture (MTP, UKF): share of swept samples.

    ``p_ij`` = share of the ``num_samples`` sampled trajectories
    (:func:`sample_trajectories`, same arguments) whose swept footprint over [t0, t0 + H]
    touches cell ij.
    """
    centers, headings = sample_trajectories(mixture, horizon_s, num_samples, rng, min_speed_mps)
    share = swept_footprint_share(spec, centers, headings, mixture.length_m, mixture.width_m)
    return OccupancyGrid(spec, share)


# --- path occupancy ------------------------------------------------------------------------------


def lane_cell_quads(cell_vertices_m: npt.ArrayLike) -> FloatArray:
    """Split cell rings (C, V, 2) (left boundary forward, right back; V = 2n) into quads.

    Returns:
        (C, n-1, 4, 2) convex hulls (as 4-vertex rings) of the quads (left[i], left[i+1],
        right[i+1], right[i]); their union is the cell where the quads are convex (thin
        cells on ordinary curves), a slight superset where one is not.
    """
    ring = np.asarray(cell_vertices_m, dtype=np.float64)
    if ring.ndim != 3 or ring.shape[2] != 2 or ring.shape[1] % 2 or ring.shape[1] < 4:
        raise ValueError(f"cell_vertices_m must be (C, 2n, 2) with n >= 2, got {ring.shape}")
    c, v = ring.shape[:2]
    n = v // 2
    left, right = ring[:, :n], ring[:, n:][:, ::-1]
    quads = np.stack([left[:, :-1], left[:, 1:], right[:, 1:], right[:, :-1]], axis=2)
    return convex_hull_rings(quads.reshape(c * (n - 1), 4, 2)).reshape(c, n - 1, 4, 2)


def path_occupancy_grid(spec: GridSpec, occupancy: PathOccupancy) -> OccupancyGrid:
    """2D occupancy from LON's path occupancy (paper IV-B, "from Path-Based Occupancy").

    Each unique lane cell (``cell_keys``) carries its p (already the mean over the paths
    containing it); a grid cell takes the largest p among the valid lane cells that touch
    it, 0 where none does. Lane cells are curved: each is rasterized as its quads
    (:func:`lane_cell_quads`).
    """
    out = np.zeros(spec.height * spec.width)
    valid = occupancy.cell_valid & (occupancy.p > 0)
    if not valid.any():
        return OccupancyGrid(spec, out.reshape(spec.shape))
    keys = occupancy.cell_keys[valid]
    uniq, first, inverse = np.unique(keys, return_index=True, return_inverse=True)
    p = np.zeros(len(uniq))
    np.maximum.at(p, inverse.reshape(-1), occupancy.p[valid])
    path_idx, cell_idx = np.nonzero(valid)
    rings = np.stack([occupancy.paths[path_idx[f]].cell_vertices_m[cell_idx[f]] for f in first])
    quads = lane_cell_quads(rings)  # (C, n-1, 4, 2)
    poly, row, lo, hi = _ring_runs(spec, quads.reshape(-1, 4, 2))
    owner = poly // quads.shape[1]
    # Expand the runs to cells (lane cells are few) and keep the largest p per grid cell.
    length = hi - lo + 1
    run = np.repeat(np.arange(len(row)), length)
    col = lo[run] + (np.arange(len(run)) - (np.cumsum(length) - length)[run])
    np.maximum.at(out, row[run] * spec.width + col, p[owner[run]])
    return OccupancyGrid(spec, out.reshape(spec.shape))


def _cells(size_m: float, resolution_m: float, name: str) -> int:
    if not (np.isfinite(resolution_m) and resolution_m > 0):
        raise ConfigError(f"resolution_m must be > 0, got {resolution_m}")
    if not (np.isfinite(size_m) and size_m > 0):
        raise ConfigError(f"{name} must be > 0, got {size_m}")
    n = round(size_m / resolution_m)
    if n < 1 or abs(n * resolution_m - size_m) > 1e-9 * max(size_m, 1.0):
        raise ConfigError(
            f"{name} {size_m} must be a whole number of cells of resolution_m {resolution_m}"
        )
    return int(n)


def _rotation(angle_rad: float) -> FloatArray:
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, -s], [s, c]])


__all__ = [
    "TOLERANCE_CELLS",
    "GridSpec",
    "OccupancyGrid",
    "convex_hull_rings",
    "footprint_at_times",
    "ground_truth_grid",
    "lane_cell_quads",
    "mixture_occupancy",
    "path_occupancy_grid",
    "rasterize_convex",
    "sample_trajectories",
    "swept_footprint_grid",
    "swept_footprint_share",
    "swept_footprint_share_by_span",
]
