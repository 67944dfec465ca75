"""Scene rasters: known pixels on hand-made scenes, invariances, masks, caching, real data."""

from __future__ import annotations

import math
import warnings
from contextlib import nullcontext as does_not_raise

import numpy as np
import pytest
import shapely

import lonplan.raster as raster
from lonplan import candidate_paths
from lonplan.config import RASTER_LITE, RASTER_PAPER, RasterConfig
from lonplan.errors import ConfigError, SceneError
from lonplan.map import Lane, LaneMap
from lonplan.raster import (
    ACTOR_OF_INTEREST_RGB,
    ACTOR_THRESHOLD,
    DRIVABLE_RGB,
    HISTORY_MIN_BRIGHTNESS,
    KIND_RGB,
    MAP_MAX_VALUE,
    PATH_RGB,
    SDV_RGB,
    StaticMapRaster,
    actor_mask,
    affine_apply,
    composite_path,
    fill_polygons_exact,
    hue_rotation,
    lane_rgb,
    pack_mask,
    path_mask,
    path_masks,
    plot_raster_to_file,
    raster_from_world,
    render_scene,
    unpack_mask,
    world_from_raster,
)
from lonplan.scene import ActorKind, Scene, Track
from tests.synthetic import lane_from_centerline, straight

DT = 0.1
T_NOW = 20  # current step of the hand-made scenes (2 s of history before it)
SPEED = 10.0


def _rot(theta: float) -> np.ndarray:
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s], [s, c]])


def _moving(
    track_id: str,
    start_xy,
    heading: float,
    speed: float,
    kind=ActorKind.VEHICLE,
    size=(4.5, 1.9),
    steps: int = 30,
    valid=None,
) -> Track:
    t = np.arange(steps) * DT
    direction = np.array([math.cos(heading), math.sin(heading)])
    xy = np.asarray(start_xy, float) + (t - T_NOW * DT)[:, None] * speed * direction
    return Track(
        track_id=track_id,
        kind=kind,
        xy_m=xy,
        heading_rad=np.full(steps, heading),
        velocity_mps=np.tile(direction * speed, (steps, 1)),
        valid=np.ones(steps, bool) if valid is None else valid,
        length_m=size[0],
        width_m=size[1],
    )


def _road_scene(
    theta: float = 0.0, extra: tuple[Track, ...] = (), ego_heading: float = 0.0
) -> Scene:
    """An eastbound lane E (y = 0) and a westbound lane W (y = 3.6), a parking lot (drivable
    area) to the right and a crosswalk 40 m ahead; the actor "ego" at the origin at T_NOW
    heading east at 10 m/s, "lead" 20 m ahead, the SDV 30 m behind; all rotated by theta."""
    r = _rot(theta)

    def turn(xy):
        return np.asarray(xy, float) @ r.T

    east = straight(-100, 200, 0.0, n=31)
    west = straight(200, -100, 3.6, n=31)

    def lane(lid, center):
        base = lane_from_centerline(lid, center)
        return Lane(
            lid, turn(base.centerline_m), turn(base.left_boundary_m), turn(base.right_boundary_m)
        )

    lot = shapely.Polygon(turn([[0, -12], [40, -12], [40, -5], [0, -5]]))
    crosswalk = shapely.Polygon(turn([[40, -2], [43, -2], [43, 5.4], [40, 5.4]]))
    lane_map = LaneMap(
        [lane("E", east), lane("W", west)],
        map_id=f"road{theta}",
        drivable_areas=[lot],
        crosswalks=[crosswalk],
    )
    tracks = [
        _moving("ego", (0, 0), ego_heading, SPEED),
        _moving("lead", (20, 0), 0.0, SPEED),
        _moving("sdv", (-30, 0), 0.0, SPEED),
        *extra,
    ]
    rotated = [
        Track(
            track_id=tr.track_id,
            kind=tr.kind,
            xy_m=turn(tr.xy_m),
            heading_rad=tr.heading_rad + theta,
            velocity_mps=turn(tr.velocity_mps),
            valid=tr.valid,
            length_m=tr.length_m,
            width_m=tr.width_m,
        )
        for tr in tracks
    ]
    return Scene(
        scene_id=f"road{theta}",
        map=lane_map,
        timestamps_s=np.arange(30) * DT,
        tracks={tr.track_id: tr for tr in rotated},
        sdv_id="sdv",
    )


def _pixel(config: RasterConfig, ahead_m: float, left_m: float) -> tuple[int, int]:
    """(row, col) of the pixel containing an actor-frame point."""
    res = config.resolution_m
    return int((config.ahead_m - ahead_m) // res), int((config.side_m - left_m) // res)


@pytest.fixture(scope="module")
def road() -> Scene:
    return _road_scene()


@pytest.mark.parametrize("config", [RASTER_LITE, RASTER_PAPER], ids=["lite", "paper"])
def test_known_pixels(road: Scene, config: RasterConfig) -> None:
    image = render_scene(road, "ego", T_NOW, config)
    assert image.shape == (config.size_px, config.size_px, 3) and image.dtype == np.uint8
    # The actor's own center: row ahead_m / res from the top, column side_m / res.
    row, col = int(config.ahead_m / config.resolution_m), int(config.side_m / config.resolution_m)
    assert _pixel(config, -0.1, -0.1) == (row, col)
    assert tuple(image[row, col]) == ACTOR_OF_INTEREST_RGB
    # The lead 20 m ahead, the SDV 30 m behind is off the raster (10 m behind shown).
    assert tuple(image[_pixel(config, 20.0, 0.0)]) == KIND_RGB[ActorKind.VEHICLE]
    assert not (image == np.array(SDV_RGB, np.uint8)).all(axis=-1).any()
    # Lanes: same direction ahead, oncoming to the left; their colours, to rounding.
    same = image[_pixel(config, 30.0, -0.9)].astype(int)
    oncoming = image[_pixel(config, 30.0, 3.6 + 0.9)].astype(int)
    assert np.abs(same - lane_rgb(0.0)).max() <= 2
    assert np.abs(oncoming - lane_rgb(math.pi)).max() <= 2
    # The parking lot is drivable (dark grey); far to the side is off-road (black).
    assert tuple(image[_pixel(config, 20.0, -8.0)]) == DRIVABLE_RGB
    assert tuple(image[_pixel(config, 20.0, -25.0)]) == (0, 0, 0)
    assert tuple(image[_pixel(config, 20.0, 25.0)]) == (0, 0, 0)
    # The crosswalk greys the lane it crosses; the lane boundary between E and W is light.
    crossing = image[_pixel(config, 41.5, -0.9)].astype(int)
    assert np.ptp(crossing) < np.ptp(same)
    boundary = image[_pixel(config, 30.0, 1.8)].astype(int)
    assert boundary.min() > min(same.min(), oncoming.min()) + 20


@pytest.mark.parametrize("config", [RASTER_LITE, RASTER_PAPER], ids=["lite", "paper"])
def test_an_actor_20_m_ahead_is_20_over_res_rows_higher(road: Scene, config) -> None:
    image = render_scene(road, "ego", T_NOW, config)
    red = (image == np.array(ACTOR_OF_INTEREST_RGB, np.uint8)).all(axis=-1)
    yellow = (image == np.array(KIND_RGB[ActorKind.VEHICLE], np.uint8)).all(axis=-1)
    # Current boxes only (full brightness); the history trails behind are dimmer.
    ego_rows, ego_cols = np.nonzero(red)
    lead_rows, lead_cols = np.nonzero(yellow)
    assert ego_cols.mean() == pytest.approx(lead_cols.mean(), abs=0.5)
    # The ego's brightest pixels include the overlap with its newest history box: compare
    # the front edges instead of the centroids.
    assert ego_rows.min() - lead_rows.min() == pytest.approx(20.0 / config.resolution_m, abs=1)
    # Box width on the raster: 1.9 m (antialiased edge pixels count where they pass as actor).
    row = actor_mask(image)[_pixel(config, 20.0, 0.0)[0]]
    assert row.sum() * config.resolution_m == pytest.approx(1.9, abs=config.resolution_m)


def test_history_fades_behind_a_moving_actor(road: Scene) -> None:
    config = RASTER_PAPER
    image = render_scene(road, "ego", T_NOW, config)
    col = int(config.side_m / config.resolution_m)
    # Down the lead's column (20 m ahead): its box now, then ever dimmer boxes to 1 s back.
    red = image[:, col, 0].astype(int)
    now_row = int((config.ahead_m - 20.0) / config.resolution_m)
    assert red[now_row] == 255
    rows_1s = int(SPEED * 1.0 / config.resolution_m)
    tail = red[now_row + 15 : now_row + rows_1s : 5]
    assert (np.diff(tail) <= 0).all() and tail[-1] < 240
    assert tail.min() >= math.floor(HISTORY_MIN_BRIGHTNESS * 255)
    # Past history_s (plus the box's half length) nothing of the lead is left, up to the ego.
    beyond = now_row + int((SPEED * 1.0 + 3.0) / config.resolution_m)
    ego_front = int((config.ahead_m - 2.5) / config.resolution_m)
    assert not actor_mask(image[beyond:ego_front, col]).any()


def test_rotation_invariance() -> None:
    base = render_scene(_road_scene(0.0), "ego", T_NOW, RASTER_LITE)
    for theta in (0.7, -2.2, math.pi):
        turned = render_scene(_road_scene(theta), "ego", T_NOW, RASTER_LITE)
        diff = np.abs(base.astype(int) - turned).max(axis=-1)
        assert (diff > 40).mean() < 0.01, theta
        assert np.abs(base.astype(int) - turned).mean() < 1.5


def test_transforms_round_trip_and_orientation() -> None:
    m = raster_from_world((10.0, 5.0), math.pi / 2, RASTER_LITE)
    assert m.shape == (2, 3) and m.dtype == np.float64
    # 20 m ahead of an actor heading north (+y) is 40 rows above its center; 4 m to its
    # left (-x) is 8 columns to the left.
    center = raster.affine_apply(m, [10.0, 5.0])
    ahead = raster.affine_apply(m, [10.0, 25.0])
    left = raster.affine_apply(m, [6.0, 5.0])
    np.testing.assert_allclose(center, [59.5, 99.5])
    np.testing.assert_allclose(ahead - center, [0.0, -40.0], atol=1e-9)
    np.testing.assert_allclose(left - center, [-8.0, 0.0], atol=1e-9)
    back = raster.affine_apply(world_from_raster((10.0, 5.0), math.pi / 2, RASTER_LITE), ahead)
    np.testing.assert_allclose(back, [10.0, 25.0], atol=1e-9)


def test_hue_rotation_turns_lane_colours_and_keeps_greys() -> None:
    h = np.linspace(-math.pi, math.pi, 37)
    for a in (0.3, -1.9, math.pi):
        rotated = lane_rgb(h) @ hue_rotation(a).T.astype(np.float64)
        np.testing.assert_allclose(rotated, lane_rgb(h + a), atol=1e-4)
        np.testing.assert_allclose(hue_rotation(a) @ np.full(3, 48.0), 48.0, atol=1e-4)


def test_palette_keeps_map_and_actor_colours_apart() -> None:
    lanes = lane_rgb(np.linspace(-math.pi, math.pi, 721))
    assert lanes.max() <= MAP_MAX_VALUE and lanes.min() >= 0
    assert max(PATH_RGB) <= MAP_MAX_VALUE
    actors = [ACTOR_OF_INTEREST_RGB, SDV_RGB, *KIND_RGB.values()]
    assert min(max(c) for c in actors) * HISTORY_MIN_BRIGHTNESS > ACTOR_THRESHOLD


@pytest.mark.parametrize("config", [RASTER_LITE, RASTER_PAPER], ids=["lite", "paper"])
def test_path_mask_covers_the_cells(config: RasterConfig) -> None:
    # The actor 9 degrees off the lane's direction: cell edges cross the pixel grid at an
    # angle, so the area holds to a few percent (axis-aligned edges quantize to whole pixels).
    heading = math.radians(9.0)
    road = _road_scene(ego_heading=heading)
    (path,) = candidate_paths(road, "ego", T_NOW)
    mask = path_mask(path, road, "ego", T_NOW, config)
    assert mask.shape == config.shape_px and mask.dtype == bool
    # Cells clipped to the raster's footprint in the world.
    h, w = config.shape_px
    corners = raster.affine_apply(
        world_from_raster((0.0, 0.0), heading, config),
        [[-0.5, -0.5], [w - 0.5, -0.5], [w - 0.5, h - 0.5], [-0.5, h - 0.5]],
    )
    footprint = shapely.Polygon(corners)
    cells = shapely.union_all(path.cell_polygons[path.cell_valid])
    area_m2 = cells.intersection(footprint).area
    assert mask.sum() * config.resolution_m**2 == pytest.approx(area_m2, rel=0.05)
    # It starts at the actor (the path begins at its projection) and runs to the top.
    rows = np.flatnonzero(mask.any(axis=1))
    assert rows.max() == pytest.approx(config.ahead_m / config.resolution_m, abs=2)
    assert rows.min() == 0
    # Straight ahead of an actor aligned with the lane, the mask is the lane's width.
    aligned = path_mask(
        candidate_paths(_road_scene(), "ego", T_NOW)[0], _road_scene(), "ego", T_NOW, config
    )
    width_px = aligned[int(config.size_px / 2)].sum()
    assert width_px * config.resolution_m == pytest.approx(3.6, abs=config.resolution_m)


def test_exact_fill_matches_polygon_areas() -> None:
    rng = np.random.default_rng(3)
    for _ in range(20):
        center = rng.uniform(20, 80, 2)
        angle = rng.uniform(0, np.pi)
        half = rng.uniform(2, 12, 2)
        corners = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * half @ _rot(angle).T + center
        mask = fill_polygons_exact(corners[None], (100, 100))
        assert mask.sum() == pytest.approx(4 * half[0] * half[1], rel=0.08, abs=3)
    # Overlapping rings are a union, not an even-odd difference.
    square = np.array([[10, 10], [30, 10], [30, 30], [10, 30]], float)
    both = fill_polygons_exact(np.stack([square, square + 10]), (50, 50))
    assert both[25, 25] and both.sum() == 2 * 20 * 20 - 10 * 10


def test_composite_paints_the_path_under_the_actors(road: Scene) -> None:
    config = RASTER_LITE
    image = render_scene(road, "ego", T_NOW, config)
    (path,) = candidate_paths(road, "ego", T_NOW)
    mask = path_mask(path, road, "ego", T_NOW, config)
    out = composite_path(image, mask)
    actors = actor_mask(image)
    assert out.shape == image.shape and out.dtype == np.uint8
    assert (out[mask & ~actors] == np.array(PATH_RGB, np.uint8)).all()
    np.testing.assert_array_equal(out[actors], image[actors])
    np.testing.assert_array_equal(out[~mask], image[~mask])
    assert actors[mask].any()  # the ego and the lead stand on the path
    assert tuple(out[_pixel(config, 20.0, 0.0)]) == KIND_RGB[ActorKind.VEHICLE]
    # Several masks at once, and again (the path is a map colour: compositing is stable).
    stacked = composite_path(image, np.stack([mask, ~mask]))
    assert stacked.shape == (2, *image.shape)
    np.testing.assert_array_equal(stacked[0], out)
    np.testing.assert_array_equal(composite_path(out, mask), out)
    with pytest.raises(ValueError, match="mask"):
        composite_path(image, mask[:-1])


@pytest.mark.parametrize("shape", [(120, 120), (7, 13), (3, 300, 300)])
def test_pack_unpack_round_trip(shape) -> None:
    mask = np.random.default_rng(0).random(shape) < 0.3
    packed = pack_mask(mask)
    assert packed.dtype == np.uint8
    assert packed.shape == (*shape[:-2], math.ceil(shape[-2] * shape[-1] / 8))
    np.testing.assert_array_equal(unpack_mask(packed, shape[-2:]), mask)
    with pytest.raises(ValueError, match="packed mask"):
        unpack_mask(packed[..., :-1], shape[-2:])


def test_overlapping_boxes_of_one_kind_are_both_filled() -> None:
    # Two parked cars 2 m apart, overlapping: one fillPoly call would leave the overlap empty.
    parked = (
        _moving("p1", (10, -1.0), 0.0, 0.0),
        _moving("p2", (12, -1.0), 0.0, 0.0),
        _moving("p3", (13, -1.5), 0.3, 0.0),
    )
    image = render_scene(_road_scene(extra=parked), "ego", T_NOW, RASTER_PAPER)
    yellow = np.array(KIND_RGB[ActorKind.VEHICLE], np.uint8)
    for ahead in np.arange(8.0, 15.0, 0.5):
        assert (image[_pixel(RASTER_PAPER, ahead, -1.0)] == yellow).all(), ahead


def test_bad_actor_or_time_raises(road: Scene) -> None:
    gone = np.ones(30, bool)
    gone[T_NOW] = False
    scene = _road_scene(extra=(_moving("gone", (5, 3.6), math.pi, SPEED, valid=gone),))
    with pytest.raises(SceneError, match="no track 'nobody'"):
        render_scene(road, "nobody", T_NOW)
    with pytest.raises(SceneError, match="not observed"):
        render_scene(scene, "gone", T_NOW)
    with pytest.raises(SceneError, match="t_index"):
        render_scene(road, "ego", 30)
    (path,) = candidate_paths(road, "ego", T_NOW)
    with pytest.raises(SceneError, match="not observed"):
        path_mask(path, scene, "gone", T_NOW)
    # An actor leaving the scene is not drawn (not observed now), the others are.
    image = render_scene(scene, "ego", T_NOW, RASTER_PAPER)
    assert tuple(image[_pixel(RASTER_PAPER, 5.0, 3.6)]) != KIND_RGB[ActorKind.VEHICLE]
    with pytest.raises(ConfigError, match="m/px"):
        render_scene(road, "ego", T_NOW, RASTER_PAPER, static=StaticMapRaster(road.map))


def test_static_layers_are_drawn_once_per_map(monkeypatch) -> None:
    calls = []
    draw = raster._render_tile

    def counting(*args, **kwargs):
        calls.append(args[2])
        return draw(*args, **kwargs)

    monkeypatch.setattr(raster, "_render_tile", counting)
    raster.clear_static_cache()
    scene = _road_scene()
    for t in range(T_NOW, T_NOW + 5):
        for actor in ("ego", "lead", "sdv"):
            render_scene(scene, actor, t, RASTER_LITE)
    assert len(calls) == 1
    render_scene(scene, "ego", T_NOW, RASTER_PAPER)  # another resolution: its own layers
    assert len(calls) == 2
    assert raster.static_raster(scene.map, RASTER_LITE).tiles_rendered == 1
    raster.clear_static_cache()


def test_tiles_assemble_to_the_same_raster() -> None:
    scene = _road_scene(0.4)
    whole = StaticMapRaster(scene.map, RASTER_PAPER)
    tiled = StaticMapRaster(scene.map, RASTER_PAPER, tile_px=64)
    for actor in ("ego", "lead"):
        a = render_scene(scene, actor, T_NOW, RASTER_PAPER, static=whole)
        b = render_scene(scene, actor, T_NOW, RASTER_PAPER, static=tiled)
        # Tiles are drawn separately; only antialiased edges at tile seams may differ a bit.
        assert np.abs(a.astype(int) - b).max() <= 8
    assert tiled.tiles_rendered > 1 and whole.tiles_rendered == 1
    everything = ((0, whole.shape_px[0]), (0, whole.shape_px[1]))
    assert np.abs(whole.window(*everything).astype(int) - tiled.window(*everything)).max() <= 8


@pytest.mark.parametrize(
    ("kwargs", "expectation"),
    [
        ({}, does_not_raise()),
        ({"resolution_m": 0.5, "size_px": 120}, does_not_raise()),
        ({"resolution_m": 0.25, "size_px": 240}, does_not_raise()),
        ({"resolution_m": 0.5, "size_px": 100}, pytest.raises(ConfigError, match="ahead_m")),
        ({"side_m": 25.0}, pytest.raises(ConfigError, match="side_m")),
        ({"resolution_m": 0.0}, pytest.raises(ConfigError, match="resolution_m")),
        ({"history_s": -1.0}, pytest.raises(ConfigError, match="history_s")),
        ({"behind_m": 0.0, "ahead_m": 60.0}, does_not_raise()),
    ],
    ids=["paper", "lite", "quarter", "extent", "side", "res", "history", "no-behind"],
)
def test_raster_config_validation(kwargs, expectation) -> None:
    with expectation:
        RasterConfig(**kwargs)


def test_real_av2_scene(real_scene) -> None:
    (scene,), _ = real_scene("av2/motion_forecasting")
    for actor, t in (("139400", 49), ("AV", 49), ("139544", 60)):
        for config in (RASTER_LITE, RASTER_PAPER):
            image = render_scene(scene, actor, t, config)
            assert image.shape == (*config.shape_px, 3)
            col = int(config.side_m / config.resolution_m)
            assert tuple(image[int(config.ahead_m / config.resolution_m), col]) == (
                ACTOR_OF_INTEREST_RGB
            )
            assert (image.max(axis=-1) > 0).mean() > 0.1  # some map is in view
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        paths = candidate_paths(scene, "139400", 49)
    image = render_scene(scene, "139400", 49)
    masks = path_masks(paths, scene, "139400", 49)
    assert len(paths) > 1 and masks.any(axis=(1, 2)).all()
    track = scene.track("139400")
    to_px = raster_from_world(track.xy_m[49], track.heading_rad[49], RASTER_LITE)
    for p, mask in zip(paths, masks, strict=True):  # the one pass = each path filled alone
        rings = affine_apply(to_px, p.cell_vertices_m[p.cell_valid])
        assert (fill_polygons_exact(rings, RASTER_LITE.shape_px) == mask).all()
    out = composite_path(image, masks)
    assert (
        (out == np.array(PATH_RGB, np.uint8)).all(axis=-1) == (masks & ~actor_mask(image))
    ).all()


@pytest.mark.filterwarnings("ignore::lonplan.errors.MapWarning")  # the cropped AV2 map
def test_plot_raster_to_file(data_dir, tmp_path) -> None:
    source = data_dir / "av2" / "motion_forecasting"
    png = plot_raster_to_file(source, "139400", 4.9, tmp_path / "r.png", preset="paper")
    assert png.stat().st_size > 10_000 and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(ConfigError, match="preset"):
        plot_raster_to_file(source, "139400", 4.9, tmp_path / "x.png", preset="huge")
    with pytest.raises(SceneError, match="path_index"):
        plot_raster_to_file(source, "139400", 4.9, tmp_path / "x.png", path_index=99)
    with pytest.raises(SceneError, match="outside the scene"):
        plot_raster_to_file(source, "139400", 99.0, tmp_path / "x.png")
    assert not (tmp_path / "x.png").exists()
