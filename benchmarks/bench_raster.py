"""Scene rasters per actor-frame (LITE and PAPER) against a per-primitive drawing reference.

lonplan (:func:`lonplan.raster.render_scene`) crops a static map image drawn once per map
with one ``cv2.warpAffine``, recolours it for the actor's heading with one ``cv2.transform``
and draws the actors in one ``fillPoly`` call per (step, colour) group. The reference
(:func:`ref_render_scene`) is the straightforward rasterizer: every frame it transforms and
draws, directly in the actor's frame, every drivable polygon, every lane polygon, every lane
quad (coloured by its heading relative to the actor), every crosswalk and every lane
boundary of the map, then every actor's box at every history step, one ``fillPoly`` call per
box; no static cache, no culling. Both use the same palette and drawing rules, so their
rasters agree up to resampling (the check is on the mean and the share of differing pixels).

The static image's one-off cost is timed apart (``static_ms`` in the notes); the steady
state is what a training cache or a predictor pays per actor-frame.
"""

from __future__ import annotations

import math
import time
from functools import partial

import cv2
import numpy as np

from benchmarks.common import Settings, actor_frames, case_name, evenly, real_sources
from benchmarks.harness import Row, measure
from lonplan import raster
from lonplan.config import RASTER_LITE, RASTER_PAPER, RasterConfig
from lonplan.geometry import box_corners
from lonplan.scene import Scene

NAME = "raster"
PRESETS: dict[str, RasterConfig] = {"lite": RASTER_LITE, "paper": RASTER_PAPER}
MAX_FRAMES, QUICK_FRAMES = 60, 12
# Agreement between lonplan and the reference (see agreement()): away from actors, the mean
# absolute difference (0..255) and the share of pixels that differ by more than 40 in some
# channel (edges resampled differently); the actor masks' intersection over union.
MAX_MEAN_ABS_DIFF = 4.0
MAX_DIFFERING_SHARE = 0.03
MIN_ACTOR_IOU = 0.75


def ref_render_scene(scene: Scene, actor_id: str, t: int, config: RasterConfig) -> np.ndarray:
    """The scene raster (H,W,3) uint8 drawn primitive by primitive in the actor's frame."""
    track = scene.track(actor_id)
    xy, heading = track.xy_m[t], float(track.heading_rad[t])
    m = raster.raster_from_world(xy, heading, config)
    h, w = config.shape_px
    shift = raster.SHIFT_BITS
    aa = cv2.LINE_AA

    def px(points_m: np.ndarray) -> np.ndarray:
        return np.round(raster.affine_apply(m, points_m) * (1 << shift)).astype(np.int32)

    image = np.zeros((h, w, 3), np.uint8)
    lane_map = scene.map
    for area in lane_map.drivable_areas:
        for part in getattr(area, "geoms", [area]):
            rings = [np.asarray(part.exterior.coords)] + [
                np.asarray(r.coords) for r in part.interiors
            ]
            cv2.fillPoly(image, [px(r) for r in rings], raster.DRIVABLE_RGB, aa, shift)
    lanes = list(lane_map.lanes.values())
    for lane in lanes:
        ring = np.vstack([lane.stations_left_m, lane.stations_right_m[::-1]])
        cv2.fillPoly(image, [px(ring)], raster.DRIVABLE_RGB, aa, shift)
    for lane in lanes:
        left, right, center = lane.stations_left_m, lane.stations_right_m, lane.stations_xy_m
        for k in range(len(center) - 1):
            d = center[k + 1] - center[k]
            rel = math.atan2(d[1], d[0]) - heading
            colour = np.round(raster.lane_rgb(rel)).tolist()
            quad = np.array([left[k], left[k + 1], right[k + 1], right[k]])
            cv2.fillPoly(image, [px(quad)], colour, cv2.LINE_8, shift)
    if lane_map.crosswalks:
        cover = np.zeros((h, w), np.uint8)
        for area in lane_map.crosswalks:
            for part in getattr(area, "geoms", [area]):
                cv2.fillPoly(cover, [px(np.asarray(part.exterior.coords))], 255, aa, shift)
        a = cover.astype(np.float32)[..., None] * (raster.CROSSWALK_OPACITY / 255.0)
        image = np.round(image + (np.asarray(raster.CROSSWALK_RGB) - image) * a).astype(np.uint8)
    for lane in lanes:
        for boundary in (lane.left_boundary_m, lane.right_boundary_m):
            cv2.polylines(image, [px(boundary)], False, raster.BOUNDARY_RGB, 1, aa, shift)
    _ref_draw_actors(image, scene, actor_id, t, m, config)
    return image


def _ref_draw_actors(
    image: np.ndarray, scene: Scene, actor_id: str, t: int, m: np.ndarray, config: RasterConfig
) -> None:
    """Every actor observed at t, every history step, oldest first, one box per call."""
    ts = scene.timestamps_s
    res = config.resolution_m
    shift = raster.SHIFT_BITS
    boxes = []  # (step, priority, colour, corners)
    for tid, track in scene.tracks.items():
        if not track.valid[t]:
            continue
        if tid == actor_id:
            base, priority = raster.ACTOR_OF_INTEREST_RGB, 2
        elif tid == scene.sdv_id:
            base, priority = raster.SDV_RGB, 1
        else:
            base, priority = raster.KIND_RGB[track.kind], 0
        for s in range(t, -1, -1):
            age = ts[t] - ts[s]
            if age > config.history_s + 1e-9:
                break
            if not track.valid[s]:
                continue
            fade = 1.0 - (1.0 - raster.HISTORY_MIN_BRIGHTNESS) * (
                min(age / config.history_s, 1.0) if config.history_s > 0 else 0.0
            )
            corners = box_corners(
                track.xy_m[s : s + 1],
                track.heading_rad[s : s + 1],
                max(track.length_m - res, 0.2 * res),
                max(track.width_m - res, 0.2 * res),
            )[0]
            boxes.append((s, priority, [c * fade for c in base], corners))
    boxes.sort(key=lambda b: (b[0], b[1]))
    for _, _, colour, corners in boxes:
        pts = np.round(raster.affine_apply(m, corners) * (1 << shift)).astype(np.int32)
        cv2.fillPoly(image, [pts], colour, cv2.LINE_AA, shift)


def lonplan_run(scene: Scene, frames: list[tuple[str, int]], config: RasterConfig) -> list:
    """lonplan's rasters of the actor-frames (the static image cached after the first)."""
    return [raster.render_scene(scene, actor_id, t, config) for actor_id, t in frames]


def reference_run(scene: Scene, frames: list[tuple[str, int]], config: RasterConfig) -> list:
    """The reference's rasters of the actor-frames."""
    return [ref_render_scene(scene, actor_id, t, config) for actor_id, t in frames]


def agreement(ours: list[np.ndarray], theirs: list[np.ndarray]) -> dict[str, float]:
    """How far two lists of rasters (H,W,3) agree.

    Returns:
        ``map_mean_abs_diff`` and ``map_differing_share`` (pixels differing by more than 40 in
        some channel) over the pixels away from actors (actor masks dilated by two pixels),
        and ``actor_iou``, the intersection over union of the two rasters' actor masks. The
        reference draws a stopped actor's box once per history step, and every antialiased
        redraw darkens its edge further, so actor edges differ by design.
    """
    a, b = np.stack(ours), np.stack(theirs)
    actors_a, actors_b = raster.actor_mask(a), raster.actor_mask(b)
    near = np.stack(
        [
            cv2.dilate((m | n).astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
            for m, n in zip(actors_a, actors_b, strict=True)
        ]
    )
    diff = np.abs(a.astype(np.int16) - b)[~near]
    union = (actors_a | actors_b).sum()
    return {
        "map_mean_abs_diff": float(diff.mean()),
        "map_differing_share": float((diff.max(axis=-1) > 40).mean()),
        "actor_iou": float((actors_a & actors_b).sum() / union) if union else 1.0,
    }


def run(settings: Settings, log: list[str]) -> list[Row]:
    """One row per readable source and raster preset; a note in ``log`` per source skipped."""
    sources, skipped = real_sources(settings.data_dir)
    log.extend(skipped)
    rows = []
    for source in sources:
        scene = source.read()
        frames = evenly(actor_frames(scene), QUICK_FRAMES if settings.quick else MAX_FRAMES)
        if not frames:
            log.append(f"{NAME}: {case_name(source)}: skipped, no vehicle actor-frames")
            continue
        for preset, config in PRESETS.items():
            raster.clear_static_cache()
            start = time.perf_counter()
            static = raster.static_raster(scene.map, config)
            static.window((0, static.shape_px[0]), (0, static.shape_px[1]))  # every tile
            static_ms = (time.perf_counter() - start) * 1e3
            lon_timing, ours = measure(
                partial(lonplan_run, scene, frames, config), settings.lonplan
            )
            ref_timing, theirs = measure(
                partial(reference_run, scene, frames, config), settings.reference
            )
            agree = agreement(ours, theirs)
            where = f"{case_name(source)} ({preset})"
            assert agree["map_mean_abs_diff"] <= MAX_MEAN_ABS_DIFF, f"{where}: {agree}"
            assert agree["map_differing_share"] <= MAX_DIFFERING_SHARE, f"{where}: {agree}"
            assert agree["actor_iou"] >= MIN_ACTOR_IOU, f"{where}: {agree}"
            per_s = len(frames) / lon_timing.median_s
            ref_per_s = len(frames) / ref_timing.median_s
            rows.append(
                Row(
                    benchmark=f"{NAME}_{preset}",
                    case=case_name(source),
                    unit="ms / raster",
                    items=len(frames),
                    scale=1e3,
                    lonplan=lon_timing,
                    reference=ref_timing,
                    check=(
                        f"rasters agree on {len(frames)} actor-frames: map mean |diff| "
                        f"{agree['map_mean_abs_diff']:.2f}, "
                        f"{agree['map_differing_share']:.2%} map pixels differ by > 40, "
                        f"actor IoU {agree['actor_iou']:.2f}"
                    ),
                    notes={
                        "preset": preset,
                        "size_px": config.size_px,
                        "resolution_m": config.resolution_m,
                        "rasters_per_s": per_s,
                        "reference_rasters_per_s": ref_per_s,
                        "static_ms": static_ms,
                        "lanes": len(scene.map),
                        "tracks": len(scene.tracks),
                        **agree,
                    },
                )
            )
    return rows
