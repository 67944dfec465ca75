"""lonplan.grid against the shapely references in benchmarks/reference_grid.py (seeded)."""

from __future__ import annotations

import math
import warnings
from contextlib import nullcontext as does_not_raise

import numpy as np
import pytest
import shapely

from benchmarks import bench_grid
from benchmarks.reference_grid import (
    ref_ground_truth,
    ref_mixture_occupancy,
    ref_path_occupancy_grid,
    ref_rasterize,
    ref_swept,
)
from lonplan.errors import ConfigError
from lonplan.geometry import box_corners
from lonplan.grid import (
    GridSpec,
    OccupancyGrid,
    convex_hull_rings,
    footprint_at_times,
    ground_truth_grid,
    lane_cell_quads,
    mixture_occupancy,
    path_occupancy_grid,
    rasterize_convex,
    sample_trajectories,
    swept_footprint_grid,
    swept_footprint_share,
)
from lonplan.models.inference import PathOccupancy
from lonplan.paths import LanePath, candidate_paths
from lonplan.predictors.mixture import TrajectoryMixture
from lonplan.scene import ActorKind, Scene, Track
from tests.synthetic import fork_map, scene_with, two_lane_road

# A small rotated grid and a world-aligned one with exact arithmetic (integer corners).
ROTATED = GridSpec.actor_centred([3.3, -1.7], 0.7, size_m=24.0, resolution_m=1.0)
FINE = GridSpec.actor_centred([-2.0, 5.0], -2.2, size_m=12.0, resolution_m=0.5)
ALIGNED = GridSpec((14, 12), 1.0, (0.0, 0.0))


# --- GridSpec and OccupancyGrid --------------------------------------------------------------


def test_transforms_round_trip_and_invert_each_other():
    rng = np.random.default_rng(0)
    for spec in (ROTATED, FINE, ALIGNED, GridSpec.world_aligned([10, 20], (30.0, 10.0), 0.25)):
        xy = rng.uniform(-50, 50, size=(100, 2))
        np.testing.assert_allclose(spec.to_world(spec.to_grid(xy)), xy, atol=1e-9)
        a = np.vstack([spec.grid_from_world(), [0, 0, 1]])
        b = np.vstack([spec.world_from_grid(), [0, 0, 1]])
        np.testing.assert_allclose(a @ b, np.eye(3), atol=1e-12)


def test_actor_centred_grid_puts_the_actor_at_the_centre_and_ahead_along_columns():
    xy, heading = np.array([100.0, 50.0]), math.radians(30.0)
    spec = GridSpec.actor_centred(xy, heading)
    assert spec.shape == (150, 150) and spec.resolution_m == 1.0
    fwd = np.array([math.cos(heading), math.sin(heading)])
    left = np.array([-math.sin(heading), math.cos(heading)])
    # The actor sits at the corner of cells (74..75, 74..75); 10 m ahead is 10 columns on,
    # 10 m to the left 10 rows up (rows along the actor's +y, columns along its +x).
    points = xy + np.array([[0.5, 0.5], [10.5, 0.5], [0.5, 10.5], [-9.5, -20.5]]) @ np.stack(
        [fwd, left]
    )
    rc, inside = spec.cell_of(points)
    assert rc.tolist() == [[75, 75], [75, 85], [85, 75], [54, 65]] and inside.all()
    np.testing.assert_allclose(spec.cell_centers_world()[75, 85], points[1], atol=1e-9)
    np.testing.assert_allclose(spec.to_grid(xy), [75.0, 75.0], atol=1e-9)
    _, inside = spec.cell_of(xy + 75.5 * fwd)
    assert not inside


def test_world_aligned_grid_rows_run_along_y():
    spec = GridSpec.world_aligned([10.0, -4.0], (20.0, 8.0), 0.5)
    assert spec.shape == (16, 40) and spec.rotation_rad == 0.0
    centers = spec.cell_centers_world()
    np.testing.assert_allclose(centers[0, 0], [0.25, -7.75])
    np.testing.assert_allclose(centers[1, 0] - centers[0, 0], [0.0, 0.5])
    np.testing.assert_allclose(centers[0, 1] - centers[0, 0], [0.5, 0.0])


@pytest.mark.parametrize(
    ("make", "expectation"),
    [
        (lambda: GridSpec((10, 10), 1.0, (0.0, 0.0)), does_not_raise()),
        (lambda: GridSpec((0, 10), 1.0, (0.0, 0.0)), pytest.raises(ConfigError, match="shape")),
        (lambda: GridSpec((10, 10), -1.0, (0.0, 0.0)), pytest.raises(ConfigError, match="res")),
        (lambda: GridSpec((10, 10), 1.0, (np.nan, 0.0)), pytest.raises(ConfigError, match="orig")),
        (lambda: GridSpec.actor_centred([0, 0], 0.0, 150.0, 0.7), pytest.raises(ConfigError)),
        (lambda: GridSpec.world_aligned([0, 0], 0.0, 1.0), pytest.raises(ConfigError)),
    ],
    ids=["ok", "no-rows", "negative-resolution", "nan-origin", "not-whole-cells", "zero-size"],
)
def test_grid_spec_validation(make, expectation):
    with expectation:
        make()


@pytest.mark.parametrize(
    ("p", "expectation"),
    [
        (np.full((14, 12), 0.5), does_not_raise()),
        (np.full((12, 14), 0.5), pytest.raises(ValueError, match="shape")),
        (np.full((14, 12), 1.5), pytest.raises(ValueError, match=r"\[0, 1\]")),
        (np.full((14, 12), np.nan), pytest.raises(ValueError, match="finite")),
    ],
    ids=["ok", "transposed", "above-one", "nan"],
)
def test_occupancy_grid_validation(p, expectation):
    with expectation:
        OccupancyGrid(ALIGNED, p)


# --- the convex-polygon rasterizer against shapely --------------------------------------------


def _random_polygons(spec: GridSpec, kind: str, rng: np.random.Generator, n: int = 120):
    """Seeded convex rings (n, V, 2) in world coordinates, of one family."""
    extent = np.array([spec.width, spec.height], dtype=float)
    at = spec.to_world(rng.uniform(-0.2, 1.2, size=(n, 1, 2)) * extent)  # some outside
    r = spec.resolution_m
    if kind == "rectangles":
        return box_corners(
            at[:, 0], rng.uniform(-np.pi, np.pi, n), rng.uniform(0.2, 6.0) * r, 1.9 * r
        )
    if kind == "triangles":
        return at + rng.normal(size=(n, 3, 2)) * rng.uniform(0.1, 4.0, size=(n, 1, 1)) * r
    if kind == "slivers":
        return box_corners(at[:, 0], rng.uniform(-np.pi, np.pi, n), 8.0 * r, 1e-3 * r)
    if kind == "hulls":
        return convex_hull_rings(at + rng.normal(size=(n, 8, 2)) * 2.0 * r)
    if kind == "near_edges":  # corners 1e-6 cell from grid lines and corners, both sides
        corner = np.floor(spec.to_grid(at)) + rng.choice([-1e-6, 1e-6], size=(n, 1, 2))
        tri = corner + rng.uniform(0.0, 3.0, size=(n, 3, 2)) * rng.choice([-1, 1], (n, 3, 1))
        tri[:, 0] = corner[:, 0]
        return spec.to_world(tri)
    if kind == "degenerate":  # segments and points
        seg = at + rng.normal(size=(n, 2, 2)) * 3.0 * r
        seg[: n // 4, 1] = seg[: n // 4, 0]
        return np.concatenate([seg, seg[:, :1]], axis=1)
    raise ValueError(kind)


KINDS = ["rectangles", "triangles", "slivers", "hulls", "near_edges", "degenerate"]


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("spec", [ROTATED, FINE], ids=["rotated", "fine"])
def test_rasterizer_equals_shapely_on_random_convex_polygons(kind, spec):
    polygons = _random_polygons(spec, kind, np.random.default_rng(KINDS.index(kind)))
    ours = rasterize_convex(spec, polygons)
    assert ours.shape == (len(polygons), *spec.shape) and ours.dtype == bool
    ref = ref_rasterize(spec, polygons)
    assert np.array_equal(ours, ref), f"{int((ours != ref).sum())} cells differ"
    assert ours.any() and not ours.all()
    assert np.array_equal(rasterize_convex(spec, polygons, union=True), ours.any(axis=0))


def test_exact_contact_counts_as_overlap_on_integer_polygons():
    # Integer vertices on an aligned unit grid: every contact (edge on a grid line, vertex
    # on a cell corner, an edge through a lattice point) is exact in floating point.
    rng = np.random.default_rng(7)
    tri = rng.integers(-2, 16, size=(1500, 3, 2)).astype(float)
    ours = rasterize_convex(ALIGNED, tri)
    assert np.array_equal(ours, ref_rasterize(ALIGNED, tri))
    # A unit square exactly on cell (3, 2) touches its 8 neighbours as well.
    square = np.array([[[2.0, 3.0], [3.0, 3.0], [3.0, 4.0], [2.0, 4.0]]])
    hit = np.argwhere(rasterize_convex(ALIGNED, square)[0])
    assert sorted(map(tuple, hit.tolist())) == [(i, j) for i in (2, 3, 4) for j in (1, 2, 3)]
    # ... and one shifted by 1e-6 into it touches only that cell.
    inner = square + np.array([[1e-6, 1e-6], [-1e-6, 1e-6], [-1e-6, -1e-6], [1e-6, -1e-6]])
    assert np.argwhere(rasterize_convex(ALIGNED, inner)[0]).tolist() == [[3, 2]]


def test_rasterizer_rejects_bad_input():
    with pytest.raises(ValueError, match="NaN"):
        rasterize_convex(ALIGNED, np.full((1, 4, 2), np.nan))
    with pytest.raises(ValueError, match=r"\(N, V, 2\)"):
        rasterize_convex(ALIGNED, np.zeros((4, 2)))
    assert rasterize_convex(ALIGNED, np.zeros((0, 4, 2))).shape == (0, 14, 12)


def test_convex_hull_rings_match_shapely():
    rng = np.random.default_rng(3)
    points = rng.normal(size=(200, 8, 2))
    points[:20, 4:] = points[:20, :4]  # repeated points
    points[20:40, :, 1] = 2.0 * points[20:40, :, 0]  # collinear: a segment
    rings = convex_hull_rings(points)
    for ring, pts in zip(rings, points, strict=True):
        ref = shapely.convex_hull(shapely.MultiPoint(pts))
        ours = shapely.convex_hull(shapely.MultiPoint(ring))
        assert ours.equals(ref)
    area = 0.5 * np.sum(
        rings[..., 0] * np.roll(rings[..., 1], -1, 1)
        - np.roll(rings[..., 0], -1, 1) * rings[..., 1],
        axis=1,
    )
    assert (area >= -1e-12).all()  # counter-clockwise


# --- swept footprints and ground truth ---------------------------------------------------------


def _random_trajectories(spec: GridSpec, rng: np.random.Generator, n: int = 60, t: int = 6):
    """Trajectories (n,t,2), (n,t): random walks, constant headings, right-angle turns,
    straight motion exactly along the heading, and standing still."""
    start = spec.to_world(rng.uniform(-3, spec.width + 3, size=(n, 1, 2)))
    centers = start + np.cumsum(rng.normal(size=(n, t, 2)) * rng.uniform(0, 3, (n, 1, 1)), 1)
    headings = rng.uniform(-np.pi, np.pi, size=(n, t))
    family = np.arange(n) % 5
    headings[family == 1] = headings[family == 1][:, :1]
    headings[family == 2] = headings[family == 2][:, :1] + np.arange(t) * np.pi / 2
    along = family == 3
    h0 = np.repeat(headings[along][:, :1], t, axis=1)
    headings[along] = h0
    step = np.stack([np.cos(h0), np.sin(h0)], -1) * rng.uniform(0, 2, size=(along.sum(), t, 1))
    centers[along] = centers[along][:, :1] + np.cumsum(step, axis=1)
    centers[family == 4] = centers[family == 4][:, :1]
    return centers, headings


@pytest.mark.parametrize("steps", [1, 2, 6])
@pytest.mark.parametrize("spec", [ROTATED, FINE], ids=["rotated", "fine"])
def test_swept_footprints_equal_shapely(spec, steps):
    rng = np.random.default_rng(steps)
    centers, headings = _random_trajectories(spec, rng)
    centers, headings = centers[:, :steps], headings[:, :steps]
    ours = swept_footprint_grid(spec, centers, headings, 4.5, 1.9)
    ref = ref_swept(spec, centers, headings, 4.5, 1.9)
    assert np.array_equal(ours, ref), f"{int((ours != ref).sum())} cells differ"
    share = swept_footprint_share(spec, centers, headings, 4.5, 1.9)
    assert np.array_equal(share, ref.mean(axis=0))


def test_swept_hulls_of_crossing_squares_equal_shapely():
    # Squares rotated by 45 degrees about one centre: an octagon of 8 corner-to-corner edges.
    rng = np.random.default_rng(11)
    c0 = ROTATED.to_world(rng.uniform(0, 24, size=(300, 1, 2)))
    centers = np.concatenate([c0, c0 + rng.normal(size=(300, 1, 2)) * 0.3], axis=1)
    h0 = rng.uniform(-np.pi, np.pi, size=(300, 1))
    turn = rng.choice([np.pi / 4, np.pi / 2, np.pi, 1e-12, -3.0], size=(300, 1))
    headings = np.concatenate([h0, h0 + turn], axis=1)
    ours = swept_footprint_grid(ROTATED, centers, headings, 2.0, 2.0)
    assert np.array_equal(ours, ref_swept(ROTATED, centers, headings, 2.0, 2.0))


def _scene_on(xy: np.ndarray, heading: np.ndarray, valid: np.ndarray, dt: float = 0.1) -> Scene:
    track = Track(
        track_id="a",
        kind=ActorKind.VEHICLE,
        xy_m=xy,
        heading_rad=heading,
        velocity_mps=np.gradient(xy, dt, axis=0),
        valid=valid,
        length_m=4.5,
        width_m=1.9,
    )
    return scene_with(two_lane_road(), [track], dt)


def test_ground_truth_equals_the_labels_swept_footprint():
    t = np.arange(80) * 0.1
    xy = np.stack([10.0 + 8.0 * t, 3.0 * np.sin(0.5 * t)], axis=1)
    heading = np.arctan2(1.5 * np.cos(0.5 * t), 8.0)
    valid = np.ones(80, dtype=bool)
    valid[20:35] = False  # a gap, bridged by one hull
    valid[70:] = False  # ends before the horizon
    scene = _scene_on(xy, heading, valid)
    for t0, horizon in ((0, 3.0), (5, 9.0), (72, 3.0)):
        spec = GridSpec.actor_centred(xy[t0], heading[t0], size_m=60.0, resolution_m=0.5)
        gt = ground_truth_grid(scene, "a", t0, horizon, spec)
        ref = ref_ground_truth(scene, "a", t0, horizon, spec)
        assert np.array_equal(gt.p > 0, ref) and set(np.unique(gt.p)) <= {0.0, 1.0}
        assert gt.p.any() == bool(valid[t0 : t0 + round(horizon / 0.1) + 1].any())


def test_ground_truth_equals_the_labels_on_real_av2_actors(real_scene):
    scene = real_scene("av2/motion_forecasting")[0][0]
    for actor_id, t0 in (("139400", 49), ("139544", 60), ("AV", 50)):
        track = scene.track(actor_id)
        spec = GridSpec.actor_centred(track.xy_m[t0], float(track.heading_rad[t0]))
        gt = ground_truth_grid(scene, actor_id, t0, 6.0, spec)
        assert np.array_equal(gt.p > 0, ref_ground_truth(scene, actor_id, t0, 6.0, spec))
        assert gt.p.sum() > 20


def test_footprint_at_times_is_the_box_at_that_step():
    t = np.arange(40) * 0.1
    xy = np.stack([10.0 + 8.0 * t, np.zeros_like(t)], axis=1)
    scene = _scene_on(xy, np.zeros(40), np.arange(40) != 20)
    spec = GridSpec.actor_centred(xy[0], 0.0, size_m=60.0)
    masks, valid = footprint_at_times(scene, "a", 0, [1.0, 2.0, 3.0, 4.0], spec)
    assert valid.tolist() == [True, False, True, False]  # step 20 unobserved, 40 past the end
    box = box_corners(xy[[10, 30]], np.zeros(2), 4.5, 1.9)
    assert np.array_equal(masks[[0, 2]], ref_rasterize(spec, box))
    assert not masks[[1, 3]].any()


# --- Monte Carlo from trajectory mixtures -------------------------------------------------------


def _mixture(mean: np.ndarray, cov: np.ndarray, prob, start, heading=0.0, size=(4.5, 1.9)):
    t = mean.shape[1]
    return TrajectoryMixture(
        actor_id="a",
        t_index=0,
        times_s=np.arange(1, t + 1) * 0.1,
        mean_m=mean,
        cov_m2=cov,
        mode_prob=np.asarray(prob, dtype=float),
        start_xy_m=np.asarray(start, dtype=float),
        start_heading_rad=heading,
        length_m=size[0],
        width_m=size[1],
    )


def _three_modes(t: int = 30) -> TrajectoryMixture:
    time = np.arange(1, t + 1) * 0.1
    means, covs = [], []
    for yaw_rate in (0.0, 0.3, -0.25):
        th = yaw_rate * time
        if yaw_rate == 0:
            x, y = 10.0 * time, 0.0 * time
        else:
            x, y = 10.0 / yaw_rate * np.sin(th), 10.0 / yaw_rate * (1 - np.cos(th))
        means.append(np.stack([x + 1.0, y + 2.0], axis=1))
        s1, s2 = 0.2 + 0.5 * time, 0.1 + 0.2 * time
        cov = np.zeros((t, 2, 2))
        cov[:, 0, 0], cov[:, 1, 1] = s1**2, s2**2
        cov[:, 0, 1] = cov[:, 1, 0] = 0.4 * s1 * s2
        covs.append(cov)
    return _mixture(np.array(means), np.array(covs), [0.5, 0.3, 0.2], [1.0, 2.0])


def test_monte_carlo_equals_the_shapely_reference():
    mix = _three_modes()
    spec = GridSpec.actor_centred([1.0, 2.0], 0.0, size_m=50.0)
    for horizon in (1.0, 3.0):
        ours = mixture_occupancy(spec, mix, horizon, num_samples=40, rng=5)
        ref = ref_mixture_occupancy(spec, mix, horizon, num_samples=40, seed=5)
        assert np.array_equal(ours.p, ref)
        assert ((ours.p >= 0) & (ours.p <= 1)).all() and 0 < ours.p.max() <= 1
        assert np.array_equal(ours.p * 40, np.round(ours.p * 40))  # shares of 40 samples
    again = mixture_occupancy(spec, mix, 3.0, num_samples=40, rng=np.random.default_rng(5))
    assert np.array_equal(again.p, mixture_occupancy(spec, mix, 3.0, 40, rng=5).p)


def test_monte_carlo_without_covariance_is_the_ground_truth_of_its_mean():
    # One mode along an arc, zero covariance: every sample is the mean trajectory, and its
    # footprints point along the chords, as in a track whose headings are those chords.
    t = np.arange(0, 31) * 0.1
    xy = np.stack([5.0 + 20.0 * np.sin(0.4 * t), -3.0 + 20.0 * (1 - np.cos(0.4 * t))], axis=1)
    chord = np.diff(xy, axis=0)
    heading = np.concatenate([[0.0], np.arctan2(chord[:, 1], chord[:, 0])])
    mix = _mixture(xy[None, 1:], np.zeros((1, 30, 2, 2)), [1.0], xy[0])
    scene = _scene_on(xy, heading, np.ones(31, dtype=bool))
    spec = GridSpec.actor_centred(xy[0], 0.0, size_m=60.0)
    mc = mixture_occupancy(spec, mix, 3.0, num_samples=20)
    assert set(np.unique(mc.p)) == {0.0, 1.0}
    assert np.array_equal(mc.p, ground_truth_grid(scene, "a", 0, 3.0, spec).p)


def test_stopped_samples_keep_their_heading():
    mean = np.full((1, 20, 2), 0.0) + np.array([[0.0, 0.0]])
    cov = np.broadcast_to(np.eye(2) * 1e-4, (1, 20, 2, 2)).copy()
    mix = _mixture(mean, cov, [1.0], [0.0, 0.0], heading=0.7)
    _, headings = sample_trajectories(mix, 2.0, num_samples=50, rng=1)
    assert headings.shape == (50, 21) and np.all(headings == 0.7)


def test_monte_carlo_converges_to_the_normal_cdf():
    # A 1 m x 1 m footprint that moves along x (20 .. 30 m) with a Gaussian lateral offset
    # y ~ N(0, sigma^2): the cell x in [25, 26], y in [y0, y0 + 1] is touched iff
    # y in [y0 - 0.5, y0 + 1.5].
    sigma, n = 1.3, 4000
    mean = np.stack([20.0 + np.arange(11), np.zeros(11)], axis=1)[None]
    cov = np.zeros((1, 11, 2, 2))
    cov[..., 1, 1] = sigma**2
    mix = _mixture(mean, cov, [1.0], [0.0, 0.0], size=(1.0, 1.0))
    spec = GridSpec.world_aligned([20.0, 0.0], (40.0, 20.0), 1.0)  # row i: y in [i-10, i-9]
    p = mixture_occupancy(spec, mix, 1.1, num_samples=n, rng=2).p

    def phi(x: float) -> float:
        return 0.5 * (1.0 + math.erf(x / math.sqrt(2.0)))

    for y0 in (-3, -2, -1, 0, 1, 2):
        want = phi((y0 + 1.5) / sigma) - phi((y0 - 0.5) / sigma)
        se = math.sqrt(want * (1 - want) / n)
        assert abs(p[y0 + 10, 25] - want) <= 3 * se, (y0, p[y0 + 10, 25], want)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [({"horizon_s": 0.0}, "horizon_s"), ({"num_samples": 0}, "num_samples")],
    ids=["zero-horizon", "no-samples"],
)
def test_monte_carlo_rejects_bad_settings(kwargs, match):
    args = {"horizon_s": 3.0, "num_samples": 10} | kwargs
    with pytest.raises(ConfigError, match=match):
        mixture_occupancy(ALIGNED, _three_modes(), **args)


# --- path occupancy ------------------------------------------------------------------------------


def _one_cell_path(ring: np.ndarray, key: int) -> LanePath:
    n = len(ring) // 2
    left, right = ring[:n], ring[n:][::-1]
    return LanePath(
        lane_ids=(f"lane{key}",),
        start_s_m=0.0,
        stations_s_m=np.array([0.0, 4.8]),
        centerline_m=0.5 * (left[[0, -1]] + right[[0, -1]]),
        left_boundary_m=left[[0, -1]],
        right_boundary_m=right[[0, -1]],
        station_lane_index=np.zeros(2, dtype=np.int64),
        cell_vertices_m=ring[None],
        cell_polygons=np.array([shapely.Polygon(ring)], dtype=object),
        cell_valid=np.array([True]),
        cell_keys=np.array([key]),
        length_m=4.8,
        cell_length_m=4.8,
    )


def _occupancy(paths: list[LanePath], p: np.ndarray) -> PathOccupancy:
    return PathOccupancy(
        actor_id="a",
        t_index=0,
        horizon_s=9.0,
        paths=tuple(paths),
        p=p,
        p_by_horizon=p[:, None, :],
        horizons_s=(9.0,),
        cell_keys=np.stack([path.cell_keys for path in paths]),
        cell_valid=np.stack([path.cell_valid for path in paths]),
    )


def test_path_occupancy_takes_the_largest_p_where_cells_overlap():
    # Cell A spans x 1..5.8, y 1..4; cell B x 4..8.8, y 2.5..5.5 (rings: left forward,
    # right back, 3 vertices a side).
    def ring(x0, y0, y1):
        xs = np.array([x0, x0 + 2.4, x0 + 4.8])
        return np.concatenate(
            [np.stack([xs, np.full(3, y1)], 1), np.stack([xs, np.full(3, y0)], 1)[::-1]]
        )

    paths = [_one_cell_path(ring(1.0, 1.0, 4.0), 0), _one_cell_path(ring(4.0, 2.5, 5.5), 1)]
    occ = _occupancy(paths, np.array([[0.3], [0.7]]))
    grid = path_occupancy_grid(ALIGNED, occ)
    assert grid.p[2, 2] == 0.3  # inside A only (x 2..3, y 2..3)
    assert grid.p[3, 4] == 0.7  # inside both (x 4..5, y 3..4): the larger
    assert grid.p[5, 7] == 0.7  # inside B only
    assert grid.p[0, 0] == 0.3  # touching A's corner (1, 1) counts
    assert grid.p[10, 10] == 0.0 and grid.p[13, 0] == 0.0  # outside both
    assert np.array_equal(grid.p, ref_path_occupancy_grid(ALIGNED, occ))


def test_path_occupancy_equals_shapely_on_curved_fork_cells():
    t = np.arange(100) * 0.1
    xy = np.stack([30.0 + 10.0 * t, np.zeros_like(t)], axis=1)
    track = Track(
        "a",
        ActorKind.VEHICLE,
        xy,
        np.zeros(100),
        np.tile([10.0, 0.0], (100, 1)),
        np.ones(100, bool),
        4.5,
        1.9,
    )
    scene = scene_with(fork_map(), [track])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        paths = candidate_paths(scene, "a", 0)
    assert len(paths) == 2
    rng = np.random.default_rng(0)
    keys = np.stack([path.cell_keys for path in paths])
    uniq, inverse = np.unique(keys, return_inverse=True)
    p = rng.uniform(0, 1, len(uniq))[inverse.reshape(keys.shape)]
    p[~np.stack([path.cell_valid for path in paths])] = 0.0
    occ = _occupancy(paths, p)
    spec = GridSpec.actor_centred(xy[0], 0.0, size_m=120.0, resolution_m=1.0)
    grid = path_occupancy_grid(spec, occ)
    assert np.array_equal(grid.p, ref_path_occupancy_grid(spec, occ))
    assert grid.p.max() > 0.9 and (grid.p > 0).sum() > 500


def test_lane_cell_quads_cover_the_cell():
    t = np.linspace(0, 1, 5)
    left = np.stack([10 * np.cos(t), 10 * np.sin(t)], 1)
    right = np.stack([13 * np.cos(t), 13 * np.sin(t)], 1)
    ring = np.concatenate([left, right[::-1]])
    quads = lane_cell_quads(ring[None])
    assert quads.shape == (1, 4, 4, 2)
    union = shapely.union_all(shapely.polygons(quads[0]))
    assert abs(union.area - shapely.Polygon(ring).area) < 1e-9


# --- the benchmark's cases -----------------------------------------------------------------------


def test_benchmark_mixtures_agree_with_the_reference_on_a_few_samples(real_scene):
    scene = real_scene("av2/motion_forecasting")[0][0]
    cases = bench_grid.cases_for(scene, bench_grid.moving_frames(scene, 1))
    spec, mix, _ = cases[0]
    assert spec.shape == (150, 150) and mix.mean_m.shape == (3, 90, 2)
    ours = bench_grid.lonplan_run(cases, 4)
    bench_grid.assert_same(cases, ours, bench_grid.reference_run(cases, 4), "av2")
    assert ours[0].max() == 1.0


def test_run_merging_is_the_same_with_and_without_the_packed_sort_key():
    from lonplan.grid import _merge_runs

    rng = np.random.default_rng(4)
    owner, row = rng.integers(0, 3, 400), rng.integers(0, 14, 400)
    lo = rng.integers(0, 12, 400)
    hi = np.minimum(lo + rng.integers(0, 4, 400), 11)
    small = _merge_runs(owner, row, lo, hi, ALIGNED)
    big = _merge_runs(owner + 2**50, row, lo, hi, ALIGNED)  # too large to pack: lexsort
    assert np.array_equal(big[0] - (2**50) * 14, small[0])
    assert np.array_equal(big[1], small[1]) and np.array_equal(big[2], small[2])
    # The merged runs cover exactly the union of the input runs, once.
    cover = np.zeros((3 * 14, 12), dtype=int)
    for g, a, b in zip(*small, strict=True):
        cover[g, a : b + 1] += 1
    want = np.zeros((3 * 14, 12), dtype=bool)
    for o, r, a, b in zip(owner, row, lo, hi, strict=True):
        want[o * 14 + r, a : b + 1] = True
    assert np.array_equal(cover, want.astype(int))
