"""Bird's-eye-view scene rasters in the actor's frame (paper III-D-1a, DESIGN section 6).

A raster is an (H,W,3) uint8 RGB image, H = W = ``config.size_px``, centred laterally on the
actor of interest and oriented by its heading: the actor faces *up* (ahead = towards row 0),
``config.ahead_m`` of road lie above its center and ``config.behind_m`` below it, its left is
the image's left. Layers, bottom to top:

1. drivable area, dark grey (the map's drivable polygons and every lane polygon);
2. lanes, filled, coloured by their direction *relative to the actor*: the hue angle is
   ``LANE_HUE_SAME_DEG + relative heading`` (violet-blue = the actor's direction, olive =
   oncoming, rose = heading to the actor's left, teal = to its right; pure green, the path's
   hue, only at 135 degrees back to the right) on a colour wheel of constant brightness
   (:func:`lane_rgb`);
3. crosswalks, grey, semi-transparent;
4. lane boundaries, light grey lines about one pixel wide (antialiased), every lane's;
5. the candidate path, dark green (0, 100, 0), painted by :func:`composite_path` only;
6. actors as oriented boxes: other actors by kind (:data:`KIND_RGB`), the SDV and the actor of
   interest in their own colours, each with a fading history (older = dimmer) over the last
   ``config.history_s`` seconds at the scene's steps; the actor of interest on top.

**Composite rule (the path lies under the actors).** Map colours (layers 1 to 5) never have a
channel above :data:`MAP_MAX_VALUE`; actor colours, history included, always have one at 183
or more. :func:`actor_mask` recovers a raster's actor pixels as ``max channel >
ACTOR_THRESHOLD``, so :func:`composite_path` paints the path over every map pixel and under
every actor from the cached (H,W,3) raster alone; antialiased actor edges that blend below the
threshold are painted over (at most a one-pixel fringe, and only where the path is).

**Frames and pixel coordinates.** Transforms are (2,3) float64 affine matrices named
``dst_from_src`` (apply with :func:`affine_apply`). Pixel coordinates follow OpenCV: ``x`` =
column, ``y`` = row, pixel centres at integers, so a raster spans [-0.5, W - 0.5] x
[-0.5, H - 0.5]. :func:`raster_from_actor` maps actor-frame metres (origin at the actor's
center, +x along its heading, +y to its left) to ``col = (side_m - y) / res - 0.5``,
``row = (ahead_m - x) / res - 0.5``: the actor's center is the corner shared by rows
``ahead_m / res - 1`` and ``ahead_m / res`` and columns ``side_m / res - 1`` and
``side_m / res``; an object ``d`` metres ahead of it is ``d / res`` rows higher.

**Static layers once per map.** :class:`StaticMapRaster` draws the map once per resolution in
a world-aligned RGB image (row along +y, so it shows upside down) with lanes coloured by
their *world* heading. Lane colours lie on a circle around the grey axis of RGB space, and
every other map colour is grey, so turning world headings into headings relative to the
actor is one rotation of RGB space about the grey axis (by minus the actor's heading) for
the whole image, exact for antialiased blends too (:func:`hue_rotation`). Per actor-frame the
static image is cropped with one bilinear :func:`cv2.warpAffine` and recoloured with one
:func:`cv2.transform`; map polygons are never redrawn per frame. The static image is cut
into tiles of ``tile_px`` pixels that are rendered lazily, each once, so a large map costs
memory only where actors are. :func:`static_raster` keeps the last few maps' static rasters
(keyed by map object and resolution).

**Sub-pixel drawing.** Polygons and lines go to OpenCV in fixed point (``SHIFT_BITS``
fractional bits); drivable areas, crosswalks, boundaries and actors are antialiased; lane
quads (one per centerline segment, each in its own colour) are not, so that no seam shows
between consecutive quads (the antialiased boundary lines cover the lane edges). OpenCV's
fill covers every pixel whose horizontal extent touches the polygon (about half a pixel of
dilation on each side), so boxes are drawn inset by half a pixel per side and keep their
true area; path masks use an exact pixel-centre scanline fill (:func:`fill_polygons_exact`),
so their area matches the cells' area.

Choices where the paper is silent: actors are drawn only when observed at ``t_index``, with
their observed history steps; history brightness falls linearly from 1 (now) to
:data:`HISTORY_MIN_BRIGHTNESS` (``history_s`` ago); the actor of interest keeps its colour
when it is the SDV; where lanes overlap (junctions) the one later in map order shows.

Shapes: H x W raster pixels, A actors, T timesteps, S history steps, P paths, K cells per
path, V vertices per cell ring, N boxes, Q lane quads. Metres in the world frame unless named
otherwise.
"""

from __future__ import annotations

import math
import os
import weakref
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import cast

import cv2
import numpy as np
import numpy.typing as npt
import shapely

from lonplan.config import PATHS_PAPER, RASTER_LITE, RASTER_PRESETS, RasterConfig
from lonplan.errors import ConfigError, SceneError
from lonplan.geometry import FloatArray, box_corners, wrap_angle
from lonplan.io.atomic import write_png_atomic
from lonplan.io.sources import find_sources
from lonplan.map.lane_map import LaneMap
from lonplan.paths import LanePath, candidate_paths
from lonplan.scene import ActorKind, Scene

UInt8Array = npt.NDArray[np.uint8]
BoolArray = npt.NDArray[np.bool_]
IntArray = npt.NDArray[np.int64]
RGB = tuple[int, int, int]
_Polygons = Sequence[npt.NDArray[np.int32]]  # OpenCV also reads an (N,V,2) array as N polygons

SHIFT_BITS = 6
"""Fractional bits of the fixed-point coordinates given to OpenCV (1/64 pixel)."""
_ONE = float(1 << SHIFT_BITS)

# --- palette ------------------------------------------------------------------------------
MAP_MAX_VALUE = 150
"""No map colour (drivable, lanes, crosswalks, boundaries, path) has a channel above this."""
ACTOR_THRESHOLD = 160
"""A raster pixel whose largest channel exceeds this is an actor pixel (:func:`actor_mask`)."""
HISTORY_MIN_BRIGHTNESS = 0.72
"""Brightness factor of an actor's box ``history_s`` ago (now: 1); 0.72 * 255 = 183.6."""

DRIVABLE_RGB: RGB = (48, 48, 48)
BOUNDARY_RGB: RGB = (150, 150, 150)
CROSSWALK_RGB: RGB = (125, 125, 125)
CROSSWALK_OPACITY = 0.55
PATH_RGB: RGB = (0, 100, 0)
LANE_GREY = 78.0
"""Centre of the lane colour wheel on RGB's grey axis."""
LANE_CHROMA = 86.0
"""Radius of the lane colour wheel; channels stay within 78 +- 0.82 * 86 = [8, 148]."""
LANE_HUE_SAME_DEG = 255.0
"""Hue angle (0 = red, 120 = green, 240 = blue) of a lane pointing the actor's way."""

ACTOR_OF_INTEREST_RGB: RGB = (255, 0, 0)
SDV_RGB: RGB = (0, 200, 255)
KIND_RGB: dict[ActorKind, RGB] = {
    ActorKind.VEHICLE: (255, 220, 0),
    ActorKind.BUS: (255, 140, 0),
    ActorKind.MOTORCYCLIST: (255, 0, 255),
    ActorKind.CYCLIST: (0, 255, 120),
    ActorKind.PEDESTRIAN: (255, 255, 255),
    ActorKind.STATIC: (200, 200, 255),
    ActorKind.UNKNOWN: (200, 200, 255),
}
"""Colours of the other actors by kind; every actor colour has a channel at 255."""

_KINDS = tuple(ActorKind)
# Colour groups: 0 = actor of interest, 1 = SDV, 2 + i = kind _KINDS[i].
_GROUP_RGB = np.array([ACTOR_OF_INTEREST_RGB, SDV_RGB, *(KIND_RGB[k] for k in _KINDS)], float)
_GROUP_PRIORITY = np.array([2, 1, *([0] * len(_KINDS))])  # drawn later = higher
_AOI, _SDV = 0, 1
_MAX_SPEED_MPS = 70.0  # bounds how far an actor's history can lie from its current box

_STATIC_MARGIN_PX = 2
_TILE_PAD_PX = 8
_STATIC_CACHE_SIZE = 8
_DEFAULT_TILE_PX = 2048

# Orthonormal basis of RGB space: the grey axis and two chroma directions (red, then +90 deg).
_GREY_AXIS = np.ones(3) / math.sqrt(3.0)
_CHROMA_U = np.array([2.0, -1.0, -1.0]) / math.sqrt(6.0)
_CHROMA_V = np.array([0.0, 1.0, -1.0]) / math.sqrt(2.0)


# --- transforms ---------------------------------------------------------------------------
def affine_compose(a_from_b: FloatArray, b_from_c: FloatArray) -> FloatArray:
    """The (2,3) transform ``a_from_c`` of two (2,3) affine transforms."""
    lin = a_from_b[:, :2] @ b_from_c[:, :2]
    off = a_from_b[:, :2] @ b_from_c[:, 2] + a_from_b[:, 2]
    return np.column_stack([lin, off])


def affine_invert(a_from_b: FloatArray) -> FloatArray:
    """The (2,3) inverse ``b_from_a`` of an invertible (2,3) affine transform."""
    inv = np.linalg.inv(a_from_b[:, :2])
    return np.column_stack([inv, -inv @ a_from_b[:, 2]])


def affine_apply(a_from_b: FloatArray, points_b: npt.ArrayLike) -> FloatArray:
    """Apply a (2,3) transform to points (...,2) -> (...,2), float64."""
    p = np.asarray(points_b, dtype=np.float64)
    return p @ a_from_b[:, :2].T + a_from_b[:, 2]


def actor_from_world(xy_m: npt.ArrayLike, heading_rad: float) -> FloatArray:
    """(2,3) transform from the world frame to the actor frame (origin at its center, +x ahead).

    Args:
        xy_m: (2,) actor center in the world frame.
        heading_rad: actor heading, counter-clockwise from the world's +x.
    """
    cx, cy = (float(v) for v in np.asarray(xy_m, dtype=np.float64))
    c, s = math.cos(heading_rad), math.sin(heading_rad)
    return np.array([[c, s, -(c * cx + s * cy)], [-s, c, s * cx - c * cy]])


def raster_from_actor(config: RasterConfig = RASTER_LITE) -> FloatArray:
    """(2,3) transform from actor-frame metres to raster pixel coordinates (x = col, y = row).

    ``col = (side_m - y) / res - 0.5``, ``row = (ahead_m - x) / res - 0.5``: the actor faces
    up, its left is the image's left (a reflection of the actor frame, determinant < 0).
    """
    inv = 1.0 / config.resolution_m
    return np.array(
        [
            [0.0, -inv, config.side_m * inv - 0.5],
            [-inv, 0.0, config.ahead_m * inv - 0.5],
        ]
    )


def raster_from_world(
    xy_m: npt.ArrayLike, heading_rad: float, config: RasterConfig = RASTER_LITE
) -> FloatArray:
    """(2,3) transform from world metres to the raster pixels of an actor at (xy, heading)."""
    return affine_compose(raster_from_actor(config), actor_from_world(xy_m, heading_rad))


def world_from_raster(
    xy_m: npt.ArrayLike, heading_rad: float, config: RasterConfig = RASTER_LITE
) -> FloatArray:
    """(2,3) inverse of :func:`raster_from_world`: raster pixel coordinates to world metres."""
    return affine_invert(raster_from_world(xy_m, heading_rad, config))


def _fixed(points_px: FloatArray) -> npt.NDArray[np.int32]:
    """Pixel coordinates (...,2) -> OpenCV fixed point with ``SHIFT_BITS`` fractional bits."""
    return np.round(points_px * _ONE).astype(np.int32)


# --- lane colours -------------------------------------------------------------------------
def lane_rgb(heading_rad: npt.ArrayLike) -> FloatArray:
    """Lane colours (...,3) in [0, 255] of headings (...,) relative to the viewer (radians).

    The colour wheel is the circle of radius :data:`LANE_CHROMA` around grey
    :data:`LANE_GREY`, perpendicular to RGB's grey axis; hue angle
    ``LANE_HUE_SAME_DEG + degrees(heading)`` (0 = red, 120 = green, 240 = blue).
    """
    a = np.asarray(heading_rad, dtype=np.float64)[..., None] + math.radians(LANE_HUE_SAME_DEG)
    return LANE_GREY + LANE_CHROMA * (np.cos(a) * _CHROMA_U + np.sin(a) * _CHROMA_V)


def hue_rotation(angle_rad: float) -> npt.NDArray[np.float32]:
    """(3,3) rotation of RGB space about the grey axis that turns hue angles by ``angle_rad``.

    Greys are fixed; ``hue_rotation(a) @ lane_rgb(h) == lane_rgb(h + a)``. With ``a`` = minus
    the actor's heading it turns world-heading lane colours into actor-relative ones.
    """
    n = _GREY_AXIS
    cross = np.array([[0.0, -n[2], n[1]], [n[2], 0.0, -n[0]], [-n[1], n[0], 0.0]])
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    rot = c * np.eye(3) + s * cross + (1.0 - c) * np.outer(n, n)
    return rot.astype(np.float32)


# --- static layers ------------------------------------------------------------------------
def _rings_of(polygon: shapely.Geometry) -> list[list[FloatArray]]:
    """Rings (exterior, then holes) of each part of a (multi)polygon."""
    out = []
    for part in shapely.get_parts(polygon):
        if part.is_empty or not isinstance(part, shapely.Polygon):
            continue
        rings = [np.asarray(part.exterior.coords, dtype=np.float64)]
        rings += [np.asarray(r.coords, dtype=np.float64) for r in part.interiors]
        out.append(rings)
    return out


def _bounds_of(arrays: Sequence[FloatArray]) -> FloatArray:
    """(N,4) min_x, min_y, max_x, max_y of each point array (M_i,2)."""
    if not arrays:
        return np.zeros((0, 4))
    return np.array([[*a.min(axis=0), *a.max(axis=0)] for a in arrays])


@dataclass(frozen=True, eq=False)
class MapGeometry:
    """A lane map's drawing primitives in world metres, extracted once.

    Attributes:
        lane_rings: per lane, its polygon ring (2S,2): left boundary forward, right back.
        quads: (Q,4,2) one quadrilateral per centerline segment of every lane (left k,
            left k+1, right k+1, right k), lane after lane in map order.
        quad_heading_rad: (Q,) world heading of each quad's centerline segment.
        boundaries: lane boundary polylines (M_i,2), left and right of every lane.
        drivable: per drivable-area part, its rings (exterior first, then holes).
        crosswalks: per crosswalk part, its rings.
        bounds_m: (min_x, min_y, max_x, max_y) over every primitive.
    """

    lane_rings: tuple[FloatArray, ...]
    quads: FloatArray
    quad_heading_rad: FloatArray
    boundaries: tuple[FloatArray, ...]
    drivable: tuple[list[FloatArray], ...]
    crosswalks: tuple[list[FloatArray], ...]
    bounds_m: tuple[float, float, float, float]

    @classmethod
    def from_map(cls, lane_map: LaneMap) -> MapGeometry:
        """Extract the primitives of ``lane_map``."""
        lanes = list(lane_map.lanes.values())
        rings = tuple(np.vstack([ln.stations_left_m, ln.stations_right_m[::-1]]) for ln in lanes)
        quads, headings = [], []
        for ln in lanes:
            left, right = ln.stations_left_m, ln.stations_right_m
            quads.append(np.stack([left[:-1], left[1:], right[1:], right[:-1]], axis=1))
            d = np.diff(ln.stations_xy_m, axis=0)
            headings.append(np.arctan2(d[:, 1], d[:, 0]))
        boundaries = tuple(b for ln in lanes for b in (ln.left_boundary_m, ln.right_boundary_m))
        drivable = tuple(r for poly in lane_map.drivable_areas for r in _rings_of(poly))
        crosswalks = tuple(r for poly in lane_map.crosswalks for r in _rings_of(poly))
        everything = [*rings, *boundaries, *(r[0] for r in drivable), *(r[0] for r in crosswalks)]
        b = _bounds_of(everything)
        return cls(
            lane_rings=rings,
            quads=np.concatenate(quads, axis=0),
            quad_heading_rad=np.concatenate(headings),
            boundaries=boundaries,
            drivable=drivable,
            crosswalks=crosswalks,
            bounds_m=(
                float(b[:, 0].min()),
                float(b[:, 1].min()),
                float(b[:, 2].max()),
                float(b[:, 3].max()),
            ),
        )


def _overlapping(bounds: FloatArray, box: tuple[float, float, float, float]) -> IntArray:
    """Indices of the (N,4) bounds that overlap a (min_x, min_y, max_x, max_y) box."""
    if len(bounds) == 0:
        return np.zeros(0, dtype=np.int64)
    hit = (
        (bounds[:, 0] <= box[2])
        & (bounds[:, 2] >= box[0])
        & (bounds[:, 1] <= box[3])
        & (bounds[:, 3] >= box[1])
    )
    return np.flatnonzero(hit)


def _render_tile(
    geometry: MapGeometry,
    tile_from_world: FloatArray,
    shape_px: tuple[int, int],
    bounds: dict[str, FloatArray],
) -> UInt8Array:
    """Draw the static layers of one tile, lanes coloured by world heading.

    Args:
        geometry: the map's primitives.
        tile_from_world: (2,3) world metres -> tile pixel coordinates.
        shape_px: (h, w) of the tile.
        bounds: (N,4) world bounds of each kind of primitive, to skip those off the tile.

    Returns:
        (h,w,3) uint8 RGB.
    """
    # Drawn with a border that is cut off after: OpenCV clips lines and antialiased edges at
    # the image's border, which would otherwise show at the seams between tiles.
    pad = _TILE_PAD_PX
    tile_from_world = tile_from_world + np.array([[0, 0, pad], [0, 0, pad]])
    h, w = shape_px[0] + 2 * pad, shape_px[1] + 2 * pad
    corners = affine_apply(
        affine_invert(tile_from_world), [[-1, -1], [w + 1, -1], [w + 1, h + 1], [-1, h + 1]]
    )
    box = (*corners.min(axis=0), *corners.max(axis=0))

    def px(points_m: FloatArray) -> npt.NDArray[np.int32]:
        return _fixed(affine_apply(tile_from_world, points_m))

    aa, shift = cv2.LINE_AA, SHIFT_BITS
    image = np.zeros((h, w, 3), np.uint8)
    for i in _overlapping(bounds["drivable"], box):
        # One call per part: its holes are cut by the even-odd rule.
        cv2.fillPoly(image, [px(r) for r in geometry.drivable[i]], DRIVABLE_RGB, aa, shift)
    for i in _overlapping(bounds["lanes"], box):
        cv2.fillPoly(image, [px(geometry.lane_rings[i])], DRIVABLE_RGB, aa, shift)
    quad_index = _overlapping(bounds["quads"], box)
    quads_px = px(geometry.quads[quad_index])
    colours = np.round(lane_rgb(geometry.quad_heading_rad[quad_index])).tolist()
    # One call per quad (each has its own colour; one call over several polygons would
    # leave their overlaps empty, by the even-odd rule).
    for quad, colour in zip(quads_px, colours, strict=True):
        cv2.fillPoly(image, [quad], colour, cv2.LINE_8, shift)
    crossing = _overlapping(bounds["crosswalks"], box)
    if len(crossing):
        cover = np.zeros((h, w), np.uint8)
        for i in crossing:
            cv2.fillPoly(cover, [px(r) for r in geometry.crosswalks[i]], 255, aa, shift)
        a = cover.astype(np.float32)[..., None] * np.float32(CROSSWALK_OPACITY / 255.0)
        blend = image + (np.asarray(CROSSWALK_RGB, np.float32) - image) * a
        image = np.round(blend).astype(np.uint8)
    lines = [px(geometry.boundaries[i]) for i in _overlapping(bounds["boundaries"], box)]
    if lines:
        cv2.polylines(image, lines, False, BOUNDARY_RGB, 1, aa, shift)
    return np.ascontiguousarray(image[pad:-pad, pad:-pad])


class StaticMapRaster:
    """A map's static layers in a world-aligned RGB image at one resolution, drawn once.

    The image covers the map's extent plus a small margin, at ``config.resolution_m`` per
    pixel, with row along +y (static pixel (r, c) is centred at world
    ``(x_min + (c + 0.5) res, y_min + (r + 0.5) res)``), lanes coloured by their world
    heading (:func:`lane_rgb`). It is split into square tiles of ``tile_px`` pixels, each
    drawn on first use and kept (``tiles_rendered`` counts them).

    Attributes:
        map_id: the map's name, for messages.
        resolution_m: metres per pixel.
        static_from_world: (2,3) world metres -> static pixel coordinates.
        shape_px: (Hs, Ws) of the whole static image.
        tile_px: side of a tile in pixels.
    """

    def __init__(
        self,
        lane_map: LaneMap,
        config: RasterConfig = RASTER_LITE,
        tile_px: int = _DEFAULT_TILE_PX,
    ) -> None:
        if tile_px < 16:
            raise ConfigError(f"tile_px must be >= 16, got {tile_px}")
        self.map_id = lane_map.map_id
        self.resolution_m = config.resolution_m
        self.tile_px = int(tile_px)
        self._geometry = MapGeometry.from_map(lane_map)
        g = self._geometry
        res = self.resolution_m
        pad = _STATIC_MARGIN_PX * res
        x0, y0 = g.bounds_m[0] - pad, g.bounds_m[1] - pad
        width = math.ceil((g.bounds_m[2] + pad - x0) / res)
        height = math.ceil((g.bounds_m[3] + pad - y0) / res)
        self.shape_px = (height, width)
        self.static_from_world = np.array(
            [[1.0 / res, 0.0, -x0 / res - 0.5], [0.0, 1.0 / res, -y0 / res - 0.5]]
        )
        self._bounds = {
            "lanes": _bounds_of(g.lane_rings),
            "quads": np.concatenate([g.quads.min(axis=1), g.quads.max(axis=1)], axis=1),
            "boundaries": _bounds_of(g.boundaries),
            "drivable": _bounds_of([r[0] for r in g.drivable]),
            "crosswalks": _bounds_of([r[0] for r in g.crosswalks]),
        }
        self._tiles: dict[tuple[int, int], UInt8Array] = {}  # drawn lazily, each once

    def __repr__(self) -> str:
        h, w = self.shape_px
        return (
            f"StaticMapRaster({self.map_id!r}, {self.resolution_m} m/px, {h}x{w} px, "
            f"{self.tiles_rendered} tiles rendered)"
        )

    @property
    def tiles_rendered(self) -> int:
        """How many tiles have been drawn so far (each is drawn at most once)."""
        return len(self._tiles)

    def _tile(self, i: int, j: int) -> UInt8Array:
        tile = self._tiles.get((i, j))
        if tile is None:
            t = self.tile_px
            r0, c0 = i * t, j * t
            shape = (min(t, self.shape_px[0] - r0), min(t, self.shape_px[1] - c0))
            tile_from_world = self.static_from_world - np.array([[0, 0, c0], [0, 0, r0]])
            tile = _render_tile(self._geometry, tile_from_world, shape, self._bounds)
            self._tiles[(i, j)] = tile
        return tile

    def window(self, rows: tuple[int, int], cols: tuple[int, int]) -> UInt8Array:
        """The static image (h,w,3) over pixel rows [r0, r1) and columns [c0, c1).

        The window must lie inside the image; it is a view where it lies in one tile.
        """
        (r0, r1), (c0, c1) = rows, cols
        t = self.tile_px
        ti = range(r0 // t, (r1 - 1) // t + 1)
        tj = range(c0 // t, (c1 - 1) // t + 1)
        if len(ti) == 1 and len(tj) == 1:
            br, bc = ti[0] * t, tj[0] * t
            return self._tile(ti[0], tj[0])[r0 - br : r1 - br, c0 - bc : c1 - bc]
        out = np.empty((r1 - r0, c1 - c0, 3), np.uint8)
        for i in ti:
            for j in tj:
                ra, rb = max(r0, i * t), min(r1, (i + 1) * t)
                ca, cb = max(c0, j * t), min(c1, (j + 1) * t)
                out[ra - r0 : rb - r0, ca - c0 : cb - c0] = self._tile(i, j)[
                    ra - i * t : rb - i * t, ca - j * t : cb - j * t
                ]
        return out

    def crop(self, raster_from_world: FloatArray, shape_px: tuple[int, int]) -> UInt8Array:
        """Resample the static image into a raster's pixels (one bilinear warpAffine).

        Args:
            raster_from_world: (2,3) world metres -> raster pixel coordinates.
            shape_px: (H, W) of the raster.

        Returns:
            (H,W,3) uint8 RGB, lanes still coloured by world heading; black off the map.
        """
        h, w = shape_px
        static_from_raster = affine_compose(
            self.static_from_world, affine_invert(raster_from_world)
        )
        corners = affine_apply(
            static_from_raster, [[-0.5, -0.5], [w - 0.5, -0.5], [w - 0.5, h - 0.5], [-0.5, h - 0.5]]
        )
        lo = np.floor(corners.min(axis=0)).astype(int) - 1
        hi = np.ceil(corners.max(axis=0)).astype(int) + 2
        c0, r0 = max(int(lo[0]), 0), max(int(lo[1]), 0)
        c1, r1 = min(int(hi[0]), self.shape_px[1]), min(int(hi[1]), self.shape_px[0])
        if c1 <= c0 or r1 <= r0:
            return np.zeros((h, w, 3), np.uint8)
        window_from_raster = static_from_raster - np.array([[0, 0, c0], [0, 0, r0]])
        out = cv2.warpAffine(
            self.window((r0, r1), (c0, c1)),
            window_from_raster,
            (w, h),
            flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=0,
        )
        return np.asarray(out, np.uint8)


_STATIC_CACHE: OrderedDict[tuple[int, float], tuple[weakref.ref[LaneMap], StaticMapRaster]] = (
    OrderedDict()
)


def static_raster(lane_map: LaneMap, config: RasterConfig = RASTER_LITE) -> StaticMapRaster:
    """The :class:`StaticMapRaster` of a map at ``config.resolution_m``, from a small cache.

    The cache holds the last 8 (map, resolution) pairs, keyed by the map object (a weak
    reference guards against a recycled ``id``).
    """
    key = (id(lane_map), float(config.resolution_m))
    hit = _STATIC_CACHE.get(key)
    if hit is not None and hit[0]() is lane_map:
        _STATIC_CACHE.move_to_end(key)
        return hit[1]
    static = StaticMapRaster(lane_map, config)
    _STATIC_CACHE[key] = (weakref.ref(lane_map), static)
    while len(_STATIC_CACHE) > _STATIC_CACHE_SIZE:
        _STATIC_CACHE.popitem(last=False)
    return static


def clear_static_cache() -> None:
    """Forget every cached :class:`StaticMapRaster`."""
    _STATIC_CACHE.clear()


# --- actors -------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class _SceneActors:
    """Every track of a scene stacked for vectorized drawing (A actors, T steps)."""

    xy_m: FloatArray  # (A,T,2)
    heading_rad: FloatArray  # (A,T)
    valid: BoolArray  # (A,T)
    length_m: FloatArray  # (A,)
    width_m: FloatArray  # (A,)
    group: IntArray  # (A,) colour group of each actor as an "other" actor
    index: dict[str, int]

    @classmethod
    def of(cls, scene: Scene) -> _SceneActors:
        tracks = [scene.tracks[i] for i in scene.track_ids]
        return cls(
            xy_m=np.stack([tr.xy_m for tr in tracks]),
            heading_rad=np.stack([tr.heading_rad for tr in tracks]),
            valid=np.stack([tr.valid for tr in tracks]),
            length_m=np.array([tr.length_m for tr in tracks]),
            width_m=np.array([tr.width_m for tr in tracks]),
            group=np.array([2 + _KINDS.index(tr.kind) for tr in tracks], dtype=np.int64),
            index={tid: i for i, tid in enumerate(scene.track_ids)},
        )


_ACTORS_CACHE: weakref.WeakKeyDictionary[Scene, _SceneActors] = weakref.WeakKeyDictionary()


def _scene_actors(scene: Scene) -> _SceneActors:
    actors = _ACTORS_CACHE.get(scene)
    if actors is None:
        actors = _SceneActors.of(scene)
        _ACTORS_CACHE[scene] = actors
    return actors


def _check_actor(scene: Scene, actor_id: str, t_index: int) -> tuple[int, FloatArray, float]:
    """(t, center (2,), heading) of an actor observed at ``t_index``; SceneError otherwise."""
    track = scene.track(actor_id)
    t = scene.check_t_index(t_index)
    if not track.valid[t]:
        raise SceneError(
            f"scene {scene.scene_id!r}: actor {actor_id!r} is not observed at t_index {t}"
        )
    return t, track.xy_m[t], float(track.heading_rad[t])


def draw_actors(
    image: UInt8Array,
    scene: Scene,
    actor_id: str,
    t_index: int,
    raster_from_world: FloatArray,
    config: RasterConfig = RASTER_LITE,
) -> None:
    """Draw every actor observed at ``t_index``, with its fading history, onto ``image``.

    Boxes are grouped by (step, colour): one antialiased fillPoly call per group, oldest step
    first, and within a step other actors, then the SDV, then the actor of interest;
    overlapping boxes of one group go to separate calls (:func:`_overlap_layers`). A past box
    within a quarter pixel (and a quarter pixel of turn) of the actor's current box is hidden
    under it and skipped.

    Args:
        image: (H,W,3) uint8 raster, drawn on in place.
        scene: the scene.
        actor_id: the actor of interest (drawn in :data:`ACTOR_OF_INTEREST_RGB`).
        t_index: current step (validated, >= 0).
        raster_from_world: (2,3) world metres -> raster pixels.
        config: raster parameters (``history_s``, ``resolution_m``).
    """
    actors = _scene_actors(scene)
    ts = scene.timestamps_s
    res = config.resolution_m
    h, w = image.shape[:2]
    # Actors observed now whose boxes (current or past) can reach the raster.
    now = np.flatnonzero(actors.valid[:, t_index])
    center_px = affine_apply(raster_from_world, actors.xy_m[now, t_index])
    reach_px = (
        0.5 * np.hypot(actors.length_m[now], actors.width_m[now])
        + _MAX_SPEED_MPS * config.history_s
    ) / res + 1.0
    near = (
        (center_px[:, 0] > -reach_px)
        & (center_px[:, 0] < w + reach_px)
        & (center_px[:, 1] > -reach_px)
        & (center_px[:, 1] < h + reach_px)
    )
    who = now[near]  # (Av,)
    first = int(np.searchsorted(ts, ts[t_index] - config.history_s - 1e-9))
    steps = np.arange(first, t_index + 1)  # (S,)
    shown = actors.valid[who][:, steps]  # (Av,S)
    group = actors.group[who]
    if scene.sdv_id is not None:
        group[who == actors.index[scene.sdv_id]] = _SDV
    group[who == actors.index[actor_id]] = _AOI
    xy = actors.xy_m[who][:, steps]  # (Av,S,2)
    heading = actors.heading_rad[who][:, steps]  # (Av,S)
    length, width = actors.length_m[who], actors.width_m[who]
    # A past box within a quarter pixel of the current one is hidden under it: skip it
    # (parked cars would otherwise be drawn once per history step).
    tol_m = 0.25 * res
    turn = np.abs(wrap_angle(heading - heading[:, -1:])) * (0.5 * length[:, None])
    hidden = (np.linalg.norm(xy - xy[:, -1:], axis=-1) < tol_m) & (turn < tol_m)
    hidden[:, -1] = False
    shown &= ~hidden
    layer = _overlap_layers(xy, length + res, width + res, shown, group)
    ai, si = np.nonzero(shown)  # (N,) boxes: actor ai at step steps[si]
    if len(ai) == 0:
        return
    # Inset by half a pixel per side: OpenCV's fill dilates by about that much.
    box_length = np.maximum(length[ai] - res, 0.2 * res)
    box_width = np.maximum(width[ai] - res, 0.2 * res)
    corners = box_corners(xy[ai, si], heading[ai, si], box_length[:, None], box_width[:, None])
    pts = _fixed(affine_apply(raster_from_world, corners))  # (N,4,2)
    box_group = group[ai]
    # Draw order: step, then priority (others, SDV, actor of interest), group, layer.
    key = ((si * 4 + _GROUP_PRIORITY[box_group]) * 16 + box_group) * 64 + np.minimum(layer[ai], 63)
    order = np.argsort(key, kind="stable")
    key, pts = key[order], pts[order]
    starts = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
    ends = np.r_[starts[1:], len(key)]
    first_box = order[starts]
    age = ts[t_index] - ts[steps[si[first_box]]]
    fade = 1.0 - (1.0 - HISTORY_MIN_BRIGHTNESS) * (
        np.clip(age / config.history_s, 0.0, 1.0) if config.history_s > 0 else 0.0 * age
    )
    colours = (_GROUP_RGB[box_group[first_box]] * fade[:, None]).tolist()
    for lo, hi, colour in zip(starts.tolist(), ends.tolist(), colours, strict=True):
        cv2.fillPoly(image, cast(_Polygons, pts[lo:hi]), colour, cv2.LINE_AA, SHIFT_BITS)


def _overlap_layers(
    xy_m: FloatArray,
    length_m: FloatArray,
    width_m: FloatArray,
    shown: BoolArray,
    group: IntArray,
) -> IntArray:
    """(A,) drawing layer of each actor, so that no two boxes of one group and layer overlap.

    One fillPoly call over several polygons leaves their overlaps empty (even-odd rule), so
    actors of one colour group whose boxes may touch at some step (the bounding circles of
    their shown boxes meet) are spread over layers drawn by separate calls, greedily in
    actor order; most actors get layer 0.

    Args:
        xy_m: (A,S,2) box centres.
        length_m: (A,) box lengths.
        width_m: (A,) box widths.
        shown: (A,S) which boxes are drawn.
        group: (A,) colour group; boxes of different groups do not conflict.
    """
    layer = np.zeros(len(group), dtype=np.int64)
    if len(group) < 2:
        return layer
    lo = np.where(shown[..., None], xy_m, np.inf).min(axis=1)  # (A,2)
    hi = np.where(shown[..., None], xy_m, -np.inf).max(axis=1)
    center = (lo + hi) / 2
    reach = np.linalg.norm(hi - lo, axis=-1) / 2 + 0.5 * np.hypot(length_m, width_m)  # (A,)
    dist = np.linalg.norm(center[:, None] - center[None], axis=-1)
    conflict = (dist < reach[:, None] + reach[None]) & (group[:, None] == group[None])
    first, later = np.nonzero(np.triu(conflict, k=1))
    if len(first) == 0:
        return layer
    earlier: dict[int, list[int]] = {}
    for i, j in zip(first.tolist(), later.tolist(), strict=True):
        earlier.setdefault(j, []).append(i)
    for j in sorted(earlier):
        taken = {int(layer[i]) for i in earlier[j]}
        layer[j] = next(k for k in range(len(taken) + 1) if k not in taken)
    return layer


def render_scene(
    scene: Scene,
    actor_id: str,
    t_index: int,
    config: RasterConfig = RASTER_LITE,
    static: StaticMapRaster | None = None,
) -> UInt8Array:
    """The scene raster of an actor at a step, without any path (LON's and MTP's input).

    Args:
        scene: the scene.
        actor_id: the actor of interest; it must be observed at ``t_index``.
        t_index: index into ``scene.timestamps_s`` (negative counts from the end).
        config: raster parameters (``RASTER_LITE``, ``RASTER_PAPER``).
        static: the map's static layers; None takes them from :func:`static_raster`.

    Returns:
        (H,W,3) uint8 RGB raster, H = W = ``config.size_px`` (see the module docstring).

    Raises:
        SceneError: unknown actor, bad ``t_index``, or the actor not observed there.
        ConfigError: ``static`` was drawn at another resolution than ``config``'s.
    """
    t, xy, heading = _check_actor(scene, actor_id, t_index)
    if static is None:
        static = static_raster(scene.map, config)
    elif not math.isclose(static.resolution_m, config.resolution_m):
        raise ConfigError(
            f"static raster of map {static.map_id!r} is at {static.resolution_m} m/px, "
            f"the raster config at {config.resolution_m} m/px"
        )
    m = raster_from_world(xy, heading, config)
    image = np.asarray(
        cv2.transform(static.crop(m, config.shape_px), hue_rotation(-heading)), np.uint8
    )
    draw_actors(image, scene, actor_id, t, m, config)
    return image


def actor_mask(scene_raster: UInt8Array) -> BoolArray:
    """(...,H,W) True where a raster (...,H,W,3) shows an actor (max channel > 160)."""
    return np.asarray(scene_raster).max(axis=-1) > ACTOR_THRESHOLD


def fill_polygons_exact(
    rings_px: FloatArray,
    shape_px: tuple[int, int],
    groups: IntArray | None = None,
    num_groups: int = 1,
) -> BoolArray:
    """(H,W) True at the pixels whose centre lies inside any of the polygons ((G,H,W) by group).

    A vectorized scanline fill (even-odd within a ring, union over rings), half-open like
    the top-left rule (a centre on a left or top edge is inside, on a right or bottom edge
    outside): unlike OpenCV's fill it does not dilate, so the filled area matches the
    polygons' area and adjacent polygons share no pixel.

    Args:
        rings_px: (N,V,2) polygon rings in pixel coordinates (x = col, y = row), not closed.
        shape_px: (H, W).
        groups: optional (N,) index in ``[0, num_groups)`` of each ring's mask: then the
            result is (num_groups,H,W), the union of each group's rings, in one pass.
        num_groups: G, the number of masks when ``groups`` is given.
    """
    h, w = shape_px
    g = 1 if groups is None else num_groups
    if len(rings_px) == 0:
        empty = np.zeros((g, h, w), bool)
        return empty[0] if groups is None else empty
    a = rings_px
    b = np.roll(rings_px, -1, axis=1)
    y = np.arange(h, dtype=np.float64)[None, None, :]  # row centres
    ay, by = a[..., 1:2], b[..., 1:2]  # (N,V,1)
    crosses = (ay <= y) != (by <= y)  # (N,V,H)
    dy = np.where(by == ay, 1.0, by - ay)
    x = a[..., 0:1] + (y - ay) / dy * (b[..., 0:1] - a[..., 0:1])
    x = np.sort(np.where(crosses, x, np.inf), axis=1)
    pairs = x.shape[1] // 2
    start, end = x[:, 0 : 2 * pairs : 2], x[:, 1 : 2 * pairs : 2]  # (N,V//2,H)
    ok = np.isfinite(end)
    c0 = np.clip(np.ceil(np.where(ok, start, 0.0)), 0, w).astype(np.int64)
    c1 = np.clip(np.ceil(np.where(ok, end, 0.0)), 0, w).astype(np.int64)
    ok &= c1 > c0
    stride = w + 1
    size = h * stride
    row_start = np.broadcast_to(np.arange(h), ok.shape) * stride  # flat index of (row, 0)
    if groups is not None:  # each group's runs in its own (H, W + 1) block
        row_start = row_start + (np.asarray(groups, np.int64) * size)[:, None, None]
    row_start = row_start[ok]
    diff = np.bincount(row_start + c0[ok], minlength=g * size) - np.bincount(
        row_start + c1[ok], minlength=g * size
    )
    filled = np.cumsum(diff.reshape(g, h, stride)[:, :, :w], axis=2) > 0
    return filled[0] if groups is None else filled


def path_mask(
    path: LanePath,
    scene: Scene,
    actor_id: str,
    t_index: int,
    config: RasterConfig = RASTER_LITE,
) -> BoolArray:
    """(H,W) True on the raster pixels covered by the path's valid cells.

    Args:
        path: one of the actor's candidate paths (``cell_vertices_m`` (K,V,2), ``cell_valid``).
        scene: the scene.
        actor_id: the actor the raster is centred on; observed at ``t_index``.
        t_index: index into ``scene.timestamps_s``.
        config: raster parameters.

    Raises:
        SceneError: unknown actor, bad ``t_index``, or the actor not observed there.
    """
    return path_masks([path], scene, actor_id, t_index, config)[0]


def path_masks(
    paths: Sequence[LanePath],
    scene: Scene,
    actor_id: str,
    t_index: int,
    config: RasterConfig = RASTER_LITE,
) -> BoolArray:
    """(P,H,W) :func:`path_mask` of each of an actor's paths, filled in one pass.

    The paths must share the cell layout (K cells of V vertices), as one
    :class:`~lonplan.config.PathConfig`'s paths do.

    Raises:
        SceneError: unknown actor, bad ``t_index``, or the actor not observed there.
    """
    _, xy, heading = _check_actor(scene, actor_id, t_index)
    h, w = config.shape_px
    if not paths:
        return np.zeros((0, h, w), bool)
    vertices = np.stack([p.cell_vertices_m for p in paths])  # (P,K,V,2)
    valid = np.stack([p.cell_valid for p in paths])  # (P,K)
    rings = affine_apply(raster_from_world(xy, heading, config), vertices)
    lo, hi = rings.min(axis=2), rings.max(axis=2)
    seen = valid & (hi[..., 0] >= 0) & (lo[..., 0] < w) & (hi[..., 1] >= 0) & (lo[..., 1] < h)
    owner = np.broadcast_to(np.arange(len(paths))[:, None], seen.shape)
    return fill_polygons_exact(rings[seen], (h, w), owner[seen], len(paths))


def composite_path(scene_raster: UInt8Array, mask: BoolArray) -> UInt8Array:
    """Paint a path mask in :data:`PATH_RGB` over the map but under the actors.

    Pixels where ``mask`` is True and :func:`actor_mask` is False become dark green; actor
    pixels and pixels off the mask are kept.

    Args:
        scene_raster: (H,W,3) uint8 raster from :func:`render_scene`.
        mask: (...,H,W) bool path masks (e.g. (P,H,W) for P paths at once).

    Returns:
        (...,H,W,3) uint8: a new raster per mask.
    """
    raster = np.asarray(scene_raster)
    mask = np.asarray(mask, dtype=bool)
    if raster.ndim != 3 or raster.shape[-1] != 3 or raster.dtype != np.uint8:
        raise ValueError(f"scene_raster must be (H,W,3) uint8, got {raster.shape} {raster.dtype}")
    if mask.shape[-2:] != raster.shape[:2]:
        raise ValueError(
            f"mask must be (...,{raster.shape[0]},{raster.shape[1]}), got {mask.shape}"
        )
    paint = mask & ~actor_mask(raster)
    return np.where(paint[..., None], np.asarray(PATH_RGB, np.uint8), raster)


def pack_mask(mask: BoolArray) -> UInt8Array:
    """Pack (...,H,W) bool masks into (...,ceil(H*W/8)) uint8, one bit per pixel."""
    m = np.asarray(mask, dtype=bool)
    if m.ndim < 2:
        raise ValueError(f"mask must be (...,H,W), got shape {m.shape}")
    return np.packbits(m.reshape(*m.shape[:-2], -1), axis=-1)


def unpack_mask(packed: UInt8Array, shape_px: tuple[int, int]) -> BoolArray:
    """Inverse of :func:`pack_mask`: (...,ceil(H*W/8)) uint8 -> (...,H,W) bool."""
    p = np.asarray(packed)
    h, w = shape_px
    want = (h * w + 7) // 8
    if p.dtype != np.uint8 or p.ndim < 1 or p.shape[-1] != want:
        raise ValueError(
            f"packed mask of {h}x{w} pixels must be (...,{want}) uint8, got {p.shape} {p.dtype}"
        )
    return np.unpackbits(p, axis=-1, count=h * w).astype(bool).reshape(*p.shape[:-1], h, w)


# --- figure -------------------------------------------------------------------------------
_MAX_PATH_PANELS = 4


def _load_scene(source_path: str | os.PathLike[str], actor_id: str, scene_id: str | None) -> Scene:
    """The first scene under ``source_path`` (with ``scene_id``, if given) that has the actor."""
    seen: list[str] = []
    for source in find_sources(source_path):
        scene = source.read()
        if scene_id is not None and scene.scene_id != scene_id:
            seen.append(scene.scene_id)
            continue
        if actor_id in scene.tracks or scene_id is not None:
            return scene
        seen.append(scene.scene_id)
    shown = ", ".join(seen[:5]) + (" ..." if len(seen) > 5 else "")
    what = f"scene {scene_id!r}" if scene_id is not None else f"a scene with actor {actor_id!r}"
    raise SceneError(f"{source_path}: no {what} (scenes: {shown or 'none'})")


def plot_raster_to_file(
    source_path: str | os.PathLike[str],
    actor_id: str,
    t_s: float,
    out_png: str | os.PathLike[str],
    preset: str = "lite",
    path_index: int = 0,
    scene_id: str | None = None,
) -> Path:
    """Write a PNG of an actor's scene raster and its composites with candidate paths.

    For ``lonplan plot raster SOURCE --actor ID --t SECONDS --out FILE.png``: the raster
    without a path, then up to four candidate paths from ``path_index`` on, side by side.

    Args:
        source_path: anything :func:`lonplan.io.find_sources` reads (file or folder).
        actor_id: the actor of interest.
        t_s: time in seconds after the scene's first step (nearest step).
        out_png: the PNG to write (atomically).
        preset: ``"lite"`` or ``"paper"`` (:data:`lonplan.config.RASTER_PRESETS`).
        path_index: index of the first candidate path shown.
        scene_id: which scene of the source; None is the first one that has the actor.

    Returns:
        The path of the PNG.

    Raises:
        ConfigError: unknown preset.
        SceneError: no such scene or actor, ``t_s`` outside the scene, the actor not observed
            at ``t_s``, or ``path_index`` past the actor's paths.
        DataFormatError: the source cannot be read.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import Patch

    config = RASTER_PRESETS.get(preset)
    if config is None:
        raise ConfigError(
            f"unknown raster preset {preset!r} (choose from {sorted(RASTER_PRESETS)})"
        )
    scene = _load_scene(source_path, actor_id, scene_id)
    half_step = 0.5 * scene.dt_s
    if not (math.isfinite(t_s) and -half_step <= t_s <= scene.duration_s + half_step):
        raise SceneError(
            f"scene {scene.scene_id!r}: t = {t_s} s is outside the scene "
            f"[0, {scene.duration_s:.1f}] s"
        )
    t = scene.t_index_at(t_s)
    raster = render_scene(scene, actor_id, t, config)
    paths = candidate_paths(scene, actor_id, t, PATHS_PAPER)
    if paths and not 0 <= path_index < len(paths):
        raise SceneError(
            f"scene {scene.scene_id!r}: actor {actor_id!r} has {len(paths)} candidate paths "
            f"at t = {t_s:g} s; path_index {path_index} is out of range"
        )
    shown = list(range(path_index, min(len(paths), path_index + _MAX_PATH_PANELS)))
    panels = [(raster, "scene raster (no path)")]
    for i in shown:
        p = paths[i]
        composite = composite_path(raster, path_mask(p, scene, actor_id, t, config))
        lanes = " > ".join(p.lane_ids[:3]) + (" > ..." if len(p.lane_ids) > 3 else "")
        panels.append((composite, f"path {i} of {len(paths)}: {p.length_m:.0f} m\n{lanes}"))

    n = len(panels)
    fig = Figure(figsize=(max(3.6 * n, 9.0), 4.8), dpi=110)
    FigureCanvasAgg(fig)
    extent = (-config.side_m, config.side_m, -config.behind_m, config.ahead_m)
    for k, (image, title) in enumerate(panels):
        ax = fig.add_subplot(1, n, k + 1)
        ax.imshow(image, extent=extent, interpolation="nearest")
        ax.set_title(title, fontsize=8)
        ax.set_xlabel("right of the actor (m)", fontsize=7)
        if k == 0:
            ax.set_ylabel("ahead of the actor (m)", fontsize=7)
        ax.tick_params(labelsize=6)
    swatches: list[tuple[Sequence[float], str]] = [
        (ACTOR_OF_INTEREST_RGB, "actor of interest"),
        (SDV_RGB, "SDV"),
        (KIND_RGB[ActorKind.VEHICLE], "vehicle"),
        (KIND_RGB[ActorKind.PEDESTRIAN], "pedestrian"),
        (KIND_RGB[ActorKind.STATIC], "static / unknown"),
        (PATH_RGB, "candidate path"),
    ]
    for deg, name in (
        (0, "lane: same way"),
        (180, "oncoming"),
        (90, "to the left"),
        (-90, "to the right"),
    ):
        swatches.append((lane_rgb(math.radians(deg)).tolist(), name))
    legend = [
        Patch(
            facecolor=(rgb[0] / 255, rgb[1] / 255, rgb[2] / 255),
            edgecolor="0.4",
            linewidth=0.5,
            label=name,
        )
        for rgb, name in swatches
    ]
    fig.legend(
        handles=legend, loc="lower center", ncol=10 if n > 2 else 5, fontsize=7, frameon=False
    )
    t_shown_s = float(scene.timestamps_s[t] - scene.timestamps_s[0])
    fig.suptitle(
        f"scene {scene.scene_id} | actor {actor_id} | t = {t_shown_s:.1f} s "
        f"(index {t}) | {preset} {config.resolution_m} m/px, {config.size_px} px | "
        f"{len(paths)} candidate paths",
        fontsize=9,
    )
    fig.tight_layout(rect=(0, 0.1 if n > 2 else 0.14, 1, 0.94))
    return write_png_atomic(fig, out_png)
