"""The cost map around the SDV with 30 actors, against full-grid per-actor shapely rasterization.

Case: an AV2 sensor log at its middle step, cut to the SDV and the 30 actors nearest to it
that are observed then (vehicles, pedestrians, cyclists, static objects). Predictions are
made once (LON with the shipped model, then the UKF and constant velocity for the actors LON
does not serve, as :func:`lonplan.costmap` does) and handed to both sides by a cached
predictor, so the timings cover the cost map itself: most likely paths and their timing,
Monte Carlo samples, rasterization of every layer on the 400 x 400 grid of 0.5 m, the
combination over actors and the off-road layer.

The reference (:func:`ref_costmap_layers`) builds the same geometry (the same per-actor
poses and samples, from lonplan's own geometry step) and rasterizes each actor on the whole
grid with shapely: one geometry per lane cell, footprint and swept trajectory (the union of
the hulls of consecutive footprints), the grid cells it touches from an STRtree of the
160,000 cell boxes (a stronger baseline than intersecting every box), plain loops over
actors, cells, paths, bins and samples; the off-road layer from one shapely union of the
lanes and drivable areas tested at every cell centre. Its Monte Carlo part costs seconds per
actor, so it runs on ``reference_samples`` samples per mixture and its time is scaled to
``lonplan.costmap.MC_SAMPLES`` (linear in the samples; the table's note says so). Agreement is
checked at that sample count: lonplan's layers from the same samples must equal the
reference's to 1e-9.

A second row times ``costmap(scene)`` end to end, LON inference included (no reference).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import replace
from functools import partial

import numpy as np
import shapely

from benchmarks.common import Settings, case_name, real_sources
from benchmarks.harness import Row, Timing, measure
from benchmarks.reference_grid import ref_cell_boxes, ref_swept_geometry
from lonplan.config import REACH_LEVELS_DEFAULT
from lonplan.costmap import (
    K_PATHS,
    MC_SAMPLES,
    RESOLUTION_M,
    SIZE_M,
    TIME_BIN_S,
    CostMap,
    _geometry,
    _predict,
    _rng,
    _time_edges,
    costmap,
)
from lonplan.grid import GridSpec
from lonplan.io.sources import Layout
from lonplan.predictors.path_occupancy import PathOccupancy
from lonplan.predictors.registry import LONPredictor, Prediction, Predictor
from lonplan.scene import Scene

NAME = "costmap"
NUM_ACTORS = 30
HORIZON_S = 9.0
TOLERANCE = 1e-9


class CachedPredictor(Predictor):
    """Hands out predictions made beforehand (the same input for lonplan and the reference)."""

    name = "cached"

    def __init__(self, predictions: dict[str, Prediction]) -> None:
        self.predictions = predictions

    def predict_all(
        self,
        scene: Scene,
        t_index: int,
        actor_ids: Sequence[str] | None = None,
        horizon_s: float = 9.0,
    ) -> dict[str, Prediction]:
        ids = self.predictions if actor_ids is None else actor_ids
        return {a: self.predictions[a] for a in ids if a in self.predictions}


def nearest_actors_scene(scene: Scene, t: int, num_actors: int) -> Scene:
    """The scene cut to its SDV and the ``num_actors`` actors nearest to it observed at ``t``."""
    assert scene.sdv_id is not None
    here = scene.track(scene.sdv_id).xy_m[t]
    others = [
        (float(np.hypot(*(tr.xy_m[t] - here))), a)
        for a, tr in scene.tracks.items()
        if a != scene.sdv_id and tr.valid[t]
    ]
    keep = {a for _, a in sorted(others)[:num_actors]} | {scene.sdv_id}
    return replace(scene, tracks={a: tr for a, tr in scene.tracks.items() if a in keep})


def make_case(scene: Scene, t: int) -> tuple[CachedPredictor, dict[str, str]]:
    """Predictions of every actor but the SDV (LON, then UKF and constant velocity)."""
    ids = [a for a, tr in scene.tracks.items() if a != scene.sdv_id and tr.valid[t]]
    predictions, served_by = _predict(scene, t, ids, HORIZON_S, LONPredictor())
    return CachedPredictor(predictions), served_by


def _cells(tree: shapely.STRtree, geometry: shapely.Geometry) -> np.ndarray:
    return np.asarray(tree.query(geometry, predicate="intersects"), dtype=np.int64)


def ref_costmap_layers(
    scene: Scene, t: int, spec: GridSpec, predictor: CachedPredictor, mc_samples: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """(H,W) occupancy, (B,H,W) by time, (H,W) off-road, and the seconds spent on mixtures."""
    edges = _time_edges(HORIZON_S, TIME_BIN_S)
    boxes = ref_cell_boxes(spec)
    tree = shapely.STRtree(boxes)
    h, w = spec.shape
    b = len(edges) - 1
    free = np.ones(h * w)
    free_by_time = np.ones((b, h * w))
    mixture_s = 0.0
    for actor_id, prediction in predictor.predictions.items():
        start = time.perf_counter()
        geom = _geometry(
            prediction, edges, K_PATHS, mc_samples, _rng(0, actor_id), REACH_LEVELS_DEFAULT,
            scene.tracks[actor_id].kind,
        )  # fmt: skip
        occ = np.zeros(h * w)
        by_time = np.zeros((b, h * w))
        if isinstance(prediction, PathOccupancy):
            assert geom.box_m is not None and geom.weights is not None
            assert geom.bin_centers_m is not None and geom.bin_headings_rad is not None
            for p_idx, path in enumerate(prediction.paths):
                for k in range(path.num_cells):
                    p = prediction.p[p_idx, k]
                    if prediction.cell_valid[p_idx, k] and p > 0:
                        # The lane cell as lonplan's grid reads it: the hull of each quad.
                        ring = path.cell_vertices_m[k]
                        n = len(ring) // 2
                        left, right = ring[:n], ring[n:][::-1]
                        for i in range(n - 1):
                            quad = shapely.convex_hull(
                                shapely.MultiPoint([left[i], left[i + 1], right[i + 1], right[i]])
                            )
                            hit = _cells(tree, quad)
                            occ[hit] = np.maximum(occ[hit], p)
            occ[_cells(tree, shapely.Polygon(geom.box_m))] = 1.0
            for j, weight in enumerate(geom.weights):
                for bin_ in range(b):
                    row = j * b + bin_
                    swept = ref_swept_geometry(
                        geom.bin_centers_m[row],
                        geom.bin_headings_rad[row],
                        geom.length_m,
                        geom.width_m,
                    )
                    by_time[bin_, _cells(tree, swept)] += weight
            by_time = np.minimum(by_time, 1.0)
        else:
            assert geom.centers_m is not None and geom.headings_rad is not None
            assert geom.bin_edges is not None
            n = len(geom.centers_m)
            weights = geom.sample_weights
            for s in range(n):
                weight = 1.0 / n if weights is None else float(weights[s])
                c, hd = geom.centers_m[s], geom.headings_rad[s]
                swept = ref_swept_geometry(c, hd, geom.length_m, geom.width_m)
                occ[_cells(tree, swept)] += weight
                for bin_ in range(b):
                    lo, hi = int(geom.bin_edges[bin_]), int(geom.bin_edges[bin_ + 1])
                    swept = ref_swept_geometry(
                        c[lo : hi + 1], hd[lo : hi + 1], geom.length_m, geom.width_m
                    )
                    by_time[bin_, _cells(tree, swept)] += weight
            occ, by_time = np.minimum(occ, 1.0), np.minimum(by_time, 1.0)
            if weights is None:
                mixture_s += time.perf_counter() - start
        free *= 1.0 - occ
        free_by_time *= 1.0 - by_time
    road = [lane.polygon() for lane in scene.map.lanes.values()]
    road += list(scene.map.drivable_areas)
    union = shapely.union_all(road)
    shapely.prepare(union)
    centres = shapely.points(spec.cell_centers_world().reshape(-1, 2))
    offroad = ~shapely.intersects(union, centres)
    return (
        (1.0 - free).reshape(h, w),
        (1.0 - free_by_time).reshape(b, h, w),
        offroad.reshape(h, w),
        mixture_s,
    )


def compare(ours: CostMap, theirs: tuple[np.ndarray, ...]) -> dict[str, int | float]:
    """Cells that differ between lonplan's layers and the reference's."""
    occ, by_time, offroad, _ = theirs
    return {
        "occupancy_cells_differing": int((np.abs(ours.occupancy - occ) > TOLERANCE).sum()),
        "occupancy_max_abs_diff": float(np.abs(ours.occupancy - occ).max()),
        "by_time_cells_differing": int(
            (np.abs(ours.occupancy_by_time - by_time) > TOLERANCE).sum()
        ),
        "offroad_cells_differing": int((ours.offroad != offroad).sum()),
    }


def _sensor_scene(settings: Settings, log: list[str]) -> tuple[Scene, str] | None:
    sources, skipped = real_sources(settings.data_dir)
    log.extend(skipped)
    for source in sources:
        if source.layout is Layout.AV2_SENSOR:
            return source.read(), case_name(source)
    log.append(f"{NAME}: no AV2 sensor log under {settings.data_dir}; skipped")
    return None


def run(settings: Settings, log: list[str]) -> list[Row]:
    """Two rows on the first AV2 sensor log: the cost map given predictions, and end to end."""
    ref_samples = 5 if settings.quick else 20
    found = _sensor_scene(settings, log)
    if found is None:
        return []
    full, case = found
    t = full.num_steps // 2
    scene = nearest_actors_scene(full, t, NUM_ACTORS)
    cached, served_by = make_case(scene, t)
    spec = GridSpec.world_aligned(scene.track(str(scene.sdv_id)).xy_m[t], SIZE_M, RESOLUTION_M)
    ours = partial(costmap, scene, t, HORIZON_S, cached, spec)
    lon_timing, _ = measure(ours, settings.lonplan)
    theirs = partial(ref_costmap_layers, scene, t, spec, cached, ref_samples)
    ref_timing, result = measure(theirs, settings.reference)
    # The reference's mixture part is scaled from ref_samples to MC_SAMPLES samples.
    mixture_s = result[3]
    scale = MC_SAMPLES / ref_samples
    scaled = Timing(
        tuple(s + mixture_s * (scale - 1.0) for s in ref_timing.samples_s), ref_timing.warmup
    )
    check = compare(costmap(scene, t, HORIZON_S, cached, spec, mc_samples=ref_samples), result)
    for key in ("occupancy_cells_differing", "by_time_cells_differing"):
        assert check[key] == 0, f"{NAME}: {key} = {check[key]} ({check})"
    kinds: dict[str, int] = {}
    for a in served_by:
        kind = scene.track(a).kind.value
        kinds[kind] = kinds.get(kind, 0) + 1
    served: dict[str, int] = {}
    for name in served_by.values():
        served[name] = served.get(name, 0) + 1
    notes = {
        "actors": len(served_by),
        "kinds": kinds,
        "served_by": served,
        "t_index": t,
        "grid": f"{spec.shape[0]} x {spec.shape[1]} cells of {spec.resolution_m} m",
        "mc_samples": MC_SAMPLES,
        "reference_samples": ref_samples,
        "reference_scaled": (
            f"the reference's mixture part ({mixture_s:.2f} s at {ref_samples} samples, "
            f"last run) is scaled x{scale:g} to {MC_SAMPLES} samples"
        ),
        **check,
    }
    rows = [
        Row(
            benchmark=NAME,
            case=case,
            unit="ms / scene",
            items=1,
            scale=1e3,
            lonplan=lon_timing,
            reference=scaled,
            check=(
                f"occupancy and time-bin layers equal to {TOLERANCE:g} at {ref_samples} samples; "
                f"{check['offroad_cells_differing']} off-road cells differ (edges on a centre)"
            ),
            notes=notes,
        )
    ]
    end_to_end, _ = measure(partial(costmap, scene, t, HORIZON_S, None, spec), settings.lonplan)
    rows.append(
        Row(
            benchmark=NAME,
            case=f"{case}+LON",
            unit="ms / scene",
            items=1,
            scale=1e3,
            lonplan=end_to_end,
            reference=None,
            check="end to end: LON inference, UKF / constant velocity, cost map",
            notes={"actors": len(served_by)},
        )
    )
    return rows
