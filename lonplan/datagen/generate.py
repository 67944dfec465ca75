"""Simulated training data at scale: SUMO scenes written in the Argoverse 2 layout.

Per scene ``i`` (seed derived from ``(seed, i)``): ``netgenerate`` builds a random, spider
or grid network (:mod:`lonplan.datagen.networks`), ``randomTrips.py`` and ``sumo`` make and
drive the traffic (:mod:`lonplan.datagen.traffic`), and after the warm-up ``duration_s``
seconds are recorded at 10 Hz. The scene is written to ``out/scenes/<scene_id>/``:

- ``scenario_<scene_id>.parquet``: the tracks (AV2 motion-forecasting columns plus
  ``length_m``, ``width_m``); the SDV's track is ``"AV"``;
- ``log_map_archive_<scene_id>.json``: the lane map (AV2 map JSON), cropped to the lanes
  within ``map_radius_m`` of any track;
- ``scene_info.json``: how the scene was made (network and traffic parameters, counts,
  SUMO collisions);
- ``sumo.net.xml.gz`` and ``sumo.rou.xml.gz``: the SUMO network and routes, for closed-loop
  simulation of the same scene.

The SDV is the passenger car that is present during the whole recording and drives the
longest distance in it (ties: the smaller id); where no passenger car qualifies, the
longest-observed vehicle.

Resuming: each scene is built in a temporary folder under ``out/.tmp`` and moved into place
with ``os.replace``, so a killed run leaves whole scenes only; a rerun skips every scene whose
folder exists and never redoes it. ``out/lonplan_dataset.json`` (written atomically, at the
start, every few seconds and at the end) holds the settings, the SUMO version and the
scenes. A rerun with other settings (seed, duration, ...) on the same folder is refused.

Determinism: the same seed gives byte-identical parquet files, whatever ``workers``.
Do not run two generators on one output folder at once. With ``workers > 1`` scenes are
built in a spawn-safe ``multiprocessing`` pool; scripts that call this should guard their
entry point with ``if __name__ == "__main__":``.
"""

from __future__ import annotations

import dataclasses
import gzip
import json
import multiprocessing
import os
import shutil
import tempfile
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import shapely
from tqdm import tqdm

from lonplan.datagen.networks import check_network, draw_network, network_for_scene
from lonplan.datagen.sumo_tools import (
    python_tool_command,
    run_sumo_command,
    sumo_binary,
    sumo_tool,
    sumo_version,
    sumo_writes_parquet,
)
from lonplan.datagen.traffic import (
    STEP_S,
    count_collisions,
    draw_traffic,
    fcd_to_tracks,
    random_trips_args,
    read_fcd,
    sumo_args,
    vehicle_types,
    write_vehicle_types,
)
from lonplan.errors import ConfigError, MapWarning, SimulationError
from lonplan.geometry import FloatArray
from lonplan.io.atomic import write_text_atomic
from lonplan.io.av2_map import write_av2_map
from lonplan.io.av2_scenario import write_av2_scenario
from lonplan.io.sources import DATASET_MANIFEST
from lonplan.io.sumo_net import hole_free_polygons, read_sumo_net
from lonplan.map.lane_map import LaneMap
from lonplan.scene import Scene, Track

SCENES_DIR = "scenes"
TMP_DIR = ".tmp"
SCENE_INFO = "scene_info.json"
MANIFEST_FORMAT_VERSION = 1
GENERATOR_VERSION = 1
"""Bumped whenever a change to the generator changes the scenes it makes for a seed; a
resumed dataset must have been started by the same version (or by one that did not say)."""
_MANIFEST_EVERY_S = 10.0
_CROP_MARGIN_M = 5.0


@dataclass(frozen=True)
class GeneratorSettings:
    """What every scene of a dataset shares.

    Attributes:
        duration_s: recorded seconds per scene (T = duration_s / 0.1 + 1 steps).
        warmup_s: simulated seconds before the recording starts.
        seed: dataset seed; scene ``i`` derives its own seed from ``(seed, i)``.
        network: ``mixed`` (random, spider, grid by scene index) or one family.
        map_radius_m: the map keeps the lanes within this distance of any track position.
    """

    duration_s: float = 30.0
    warmup_s: float = 120.0
    seed: int = 0
    network: str = "mixed"
    map_radius_m: float = 100.0

    def __post_init__(self) -> None:
        steps = self.duration_s / STEP_S
        if not (np.isfinite(self.duration_s) and self.duration_s > 0):
            raise ConfigError(f"duration_s must be > 0, got {self.duration_s}")
        if abs(steps - round(steps)) > 1e-6:
            raise ConfigError(f"duration_s must be a multiple of {STEP_S} s, got {self.duration_s}")
        if not (np.isfinite(self.warmup_s) and self.warmup_s >= 0):
            raise ConfigError(f"warmup_s must be >= 0, got {self.warmup_s}")
        if not (isinstance(self.seed, int) and 0 <= self.seed < 2**32):
            raise ConfigError(f"seed must be an integer in [0, 2**32), got {self.seed!r}")
        if not self.map_radius_m > 0:
            raise ConfigError(f"map_radius_m must be > 0, got {self.map_radius_m}")
        check_network(self.network)

    @property
    def num_steps(self) -> int:
        """T, the number of recorded steps (both ends included)."""
        return round(self.duration_s / STEP_S) + 1

    def to_json(self) -> dict[str, Any]:
        """The settings as a JSON-serialisable dict."""
        return dataclasses.asdict(self)


def scene_seed(seed: int, index: int) -> int:
    """Seed of scene ``index`` of a dataset with ``seed`` (a 31-bit integer)."""
    state = np.random.SeedSequence([seed, index]).generate_state(1, dtype=np.uint32)
    return int(state[0]) & 0x7FFFFFFF


def scene_id_for(settings: GeneratorSettings, index: int) -> str:
    """``<network>-<seed>-<index:05d>``, the network being the scene's family."""
    return f"{network_for_scene(settings.network, index).value}-{settings.seed}-{index:05d}"


def generate_dataset(
    out_dir: str | os.PathLike[str],
    num_scenes: int,
    duration_s: float = 30.0,
    warmup_s: float = 120.0,
    seed: int = 0,
    workers: int = 1,
    network: str = "mixed",
    progress: bool = True,
) -> Path:
    """Simulate ``num_scenes`` scenes with SUMO into ``out_dir`` (resumes a killed run).

    Args:
        out_dir: dataset folder (created); read back with ``lonplan.io.load_scenes``.
        num_scenes: scenes 0 .. num_scenes - 1; existing ones are kept as they are.
        duration_s: recorded seconds per scene.
        warmup_s: simulated seconds before the recording.
        seed: dataset seed.
        workers: processes building scenes in parallel (results do not depend on it).
        network: ``mixed``, ``random``, ``spider`` or ``grid``.
        progress: show a progress bar over the scenes.

    Returns:
        ``out_dir`` as a path.

    Raises:
        ConfigError: a bad argument, or ``out_dir`` holds a dataset made with other settings.
        SimulationError: SUMO is missing or one of its runs failed.
    """
    settings = GeneratorSettings(
        duration_s=float(duration_s), warmup_s=float(warmup_s), seed=int(seed), network=network
    )
    if num_scenes < 0:
        raise ConfigError(f"num_scenes must be >= 0, got {num_scenes}")
    if workers < 1:
        raise ConfigError(f"workers must be >= 1, got {workers}")
    out = Path(out_dir).resolve()  # SUMO tools run in other working directories
    (out / SCENES_DIR).mkdir(parents=True, exist_ok=True)
    _check_manifest(out, settings)
    shutil.rmtree(out / TMP_DIR, ignore_errors=True)  # leftovers of a killed run
    sumo_binary("sumo")  # fail early, with a clear message, when SUMO is missing

    records = {i: _existing_record(out, settings, i) for i in range(num_scenes)}
    todo = [i for i, rec in records.items() if rec is None]
    done = {i: rec for i, rec in records.items() if rec is not None}
    _write_manifest(out, settings, done)
    bar = tqdm(
        total=num_scenes, initial=len(done), disable=not progress, desc="scenes", unit="scene"
    )
    last_write = time.monotonic()
    try:
        for index, record in _run_jobs(settings, out, todo, workers):
            done[index] = record
            bar.update(1)
            if time.monotonic() - last_write > _MANIFEST_EVERY_S:
                _write_manifest(out, settings, done)
                last_write = time.monotonic()
    finally:
        bar.close()
        _write_manifest(out, settings, done)
        shutil.rmtree(out / TMP_DIR, ignore_errors=True)
    return out


def _run_jobs(settings: GeneratorSettings, out: Path, todo: list[int], workers: int) -> Any:
    """Yield (index, record) for each scene in ``todo``, in a pool where ``workers`` > 1."""
    jobs = [(settings, i, str(out)) for i in todo]
    if workers == 1 or len(jobs) <= 1:
        for job in jobs:
            yield _scene_job(job)
        return
    context = multiprocessing.get_context("spawn")
    with context.Pool(min(workers, len(jobs))) as pool:
        yield from pool.imap_unordered(_scene_job, jobs)


def _scene_job(job: tuple[GeneratorSettings, int, str]) -> tuple[int, dict[str, Any]]:
    settings, index, out = job
    return index, generate_scene(settings, index, Path(out))


def _existing_record(out: Path, settings: GeneratorSettings, index: int) -> dict[str, Any] | None:
    """The record of a scene already on disk, or None when it has to be made."""
    scene_id = scene_id_for(settings, index)
    folder = out / SCENES_DIR / scene_id
    if not folder.is_dir():
        return None
    info = folder / SCENE_INFO
    try:
        record = json.loads(info.read_text())
    except (OSError, json.JSONDecodeError):
        record = {"scene_id": scene_id, "index": index}
    return dict(record)


def generate_scene(settings: GeneratorSettings, index: int, out: Path) -> dict[str, Any]:
    """Build scene ``index`` into ``out/scenes/<scene_id>`` and return its record.

    A scene whose folder exists is not redone (its record is read back).
    """
    existing = _existing_record(out, settings, index)
    if existing is not None:
        return existing
    started = time.perf_counter()
    kind = network_for_scene(settings.network, index)
    scene_id = scene_id_for(settings, index)
    seed_i = scene_seed(settings.seed, index)
    rng = np.random.default_rng(seed_i)
    net_spec = draw_network(kind, rng)
    types = vehicle_types(rng)
    traffic = draw_traffic(rng)
    tmp_root = out / TMP_DIR
    tmp_root.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix=f"{scene_id}.", dir=tmp_root))
    try:
        net = work / "sumo.net.xml"
        run_sumo_command(
            [sumo_binary("netgenerate"), *net_spec.netgenerate_args(), "-o", net],
            f"scene {scene_id}: netgenerate",
            work,
        )
        types_file = work / "vtypes.add.xml"
        write_vehicle_types(types, types_file)
        end_s = settings.warmup_s + settings.duration_s
        run_sumo_command(
            [
                *python_tool_command(sumo_tool("randomTrips.py")),
                *random_trips_args(traffic, net, types_file, end_s),
            ],
            f"scene {scene_id}: randomTrips.py",
            work,
        )
        routes = work / "routes.rou.xml"
        if not routes.is_file():
            raise SimulationError(f"scene {scene_id}: randomTrips.py wrote no routes")
        fcd = work / ("fcd.parquet" if sumo_writes_parquet() else "fcd.xml")
        run_sumo_command(
            [
                sumo_binary("sumo"),
                *sumo_args(traffic, net, routes, settings.warmup_s, settings.duration_s, fcd),
            ],
            f"scene {scene_id}: sumo",
            work,
        )
        tracks, vclass = fcd_to_tracks(
            read_fcd(fcd), {t.type_id: t for t in types}, settings.warmup_s, settings.num_steps
        )
        if not tracks:
            raise SimulationError(
                f"scene {scene_id}: no vehicle on the road during the recording "
                f"({settings.warmup_s} s to {end_s} s)"
            )
        sdv_id = choose_sdv(tracks, vclass)
        full_map = read_sumo_net(net, map_id=scene_id)
        lane_map = crop_lane_map(full_map, tracks, settings.map_radius_m)
        scene = Scene(
            scene_id=scene_id,
            map=lane_map,
            timestamps_s=np.arange(settings.num_steps, dtype=np.float64) * STEP_S,
            tracks={t.track_id: t for t in tracks},
            sdv_id=sdv_id,
        )
        collisions = count_collisions(work / "collisions.xml", settings.warmup_s)
        stage = work / "scene"
        stage.mkdir()
        parquet = write_av2_scenario(scene, stage)
        map_json = stage / f"log_map_archive_{scene_id}.json"
        write_av2_map(lane_map, map_json)
        _gzip(net, stage / "sumo.net.xml.gz")
        _gzip(routes, stage / "sumo.rou.xml.gz")
        record: dict[str, Any] = {
            "scene_id": scene_id,
            "index": index,
            "scene_seed": seed_i,
            "network": net_spec.to_json(),
            "traffic": traffic.to_json(),
            "vehicle_types": {
                t.type_id: {"vclass": t.vclass, "length_m": t.length_m, "width_m": t.width_m}
                for t in types
            },
            "num_steps": scene.num_steps,
            "num_tracks": len(tracks),
            "num_rows": int(sum(t.valid.sum() for t in tracks)),
            "split_tracks": sum("#" in t.track_id for t in tracks),
            "sdv_sumo_id": sdv_id,
            "num_lanes": len(lane_map),
            "num_lanes_before_crop": len(full_map),
            "collisions_total": collisions.total,
            "collisions_recorded": collisions.recorded,
            "collisions_recorded_junction": collisions.recorded_junction,
            "parquet_bytes": parquet.stat().st_size,
            "map_bytes": map_json.stat().st_size,
            "elapsed_s": round(time.perf_counter() - started, 3),
        }
        (stage / SCENE_INFO).write_text(json.dumps(record, indent=1))
        final = out / SCENES_DIR / scene_id
        final.parent.mkdir(parents=True, exist_ok=True)
        try:
            os.replace(stage, final)
        except OSError:
            if not (final / SCENE_INFO).is_file():
                raise
            # Another process finished this scene first (a worker left over from a killed
            # run); scenes are deterministic, so its copy is as good as ours.
        return record
    finally:
        shutil.rmtree(work, ignore_errors=True)


def choose_sdv(tracks: list[Track], vclass: dict[str, str]) -> str:
    """The SDV: the passenger car observed at every step that drives the farthest.

    Ties go to the smaller id; where no passenger car is observed throughout, the vehicle
    observed longest (then farthest) is taken.
    """

    def distance_m(track: Track) -> float:
        xy = track.xy_m[track.valid]
        return float(np.linalg.norm(np.diff(xy, axis=0), axis=1).sum()) if len(xy) > 1 else 0.0

    full = [t for t in tracks if vclass.get(t.track_id) == "passenger" and t.valid.all()]
    if full:
        return min(full, key=lambda t: (-round(distance_m(t), 6), t.track_id)).track_id
    return min(
        tracks, key=lambda t: (-int(t.valid.sum()), -round(distance_m(t), 6), t.track_id)
    ).track_id


def crop_lane_map(lane_map: LaneMap, tracks: list[Track], radius_m: float) -> LaneMap:
    """The lanes within ``radius_m`` of any track position (every 1 s), refs kept consistent.

    References to dropped lanes are removed by :class:`LaneMap` (its MapWarning is expected
    here and silenced); drivable areas are clipped to the kept lanes' bounds (plus 5 m).
    """
    points: list[FloatArray] = [t.xy_m[t.valid][::10] for t in tracks]
    xy = np.vstack(points) if points else np.zeros((0, 2))
    if not len(xy):
        return lane_map
    # Nearest track point of each lane polygon, within the radius (lanes are far fewer).
    point_tree = shapely.STRtree(shapely.points(xy))
    hits = point_tree.query_nearest(
        lane_map.lane_polygons, max_distance=radius_m, all_matches=False
    )
    keep = np.unique(hits[0])
    if len(keep) == len(lane_map):
        return lane_map
    lanes = [lane_map.lanes[lane_map.lane_ids[i]] for i in keep]
    bounds = shapely.total_bounds(lane_map.lane_polygons[keep])
    region = shapely.box(*bounds).buffer(_CROP_MARGIN_M, join_style="mitre")
    # Each piece is hole-free and the region convex, so the clipped parts are hole-free too.
    clipped = shapely.intersection(np.asarray(lane_map.drivable_areas, dtype=object), region)
    drivable = hole_free_polygons(shapely.GeometryCollection(list(clipped)))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MapWarning)
        return LaneMap(lanes, map_id=lane_map.map_id, drivable_areas=drivable)


def _gzip(src: Path, dst: Path) -> None:
    with src.open("rb") as fin, gzip.GzipFile(dst, "wb", mtime=0) as fout:
        shutil.copyfileobj(fin, fout)


def _check_manifest(out: Path, settings: GeneratorSettings) -> None:
    path = out / DATASET_MANIFEST
    if not path.is_file():
        return
    try:
        manifest = json.loads(path.read_text())
        old = dict(manifest.get("settings", {}))
        old_version = manifest.get("generator_version", GENERATOR_VERSION)
    except (OSError, json.JSONDecodeError, AttributeError, TypeError, ValueError):
        return  # a manifest we cannot read is rewritten from the scene folders
    if old_version != GENERATOR_VERSION:
        raise ConfigError(
            f"{out}: was generated by generator version {old_version}, this is version "
            f"{GENERATOR_VERSION} (it makes other scenes for a seed); use another folder"
        )
    new = settings.to_json()
    differ = {k: (old.get(k), v) for k, v in new.items() if old.get(k) != v}
    if differ:
        shown = ", ".join(f"{k}: {a!r} there, {b!r} now" for k, (a, b) in differ.items())
        raise ConfigError(
            f"{out}: holds a dataset generated with other settings ({shown}); "
            "use another folder or the same settings"
        )


def _write_manifest(
    out: Path, settings: GeneratorSettings, done: dict[int, dict[str, Any]]
) -> None:
    scenes = [done[i] for i in sorted(done)]
    manifest = {
        "format": "lonplan_dataset",
        "format_version": MANIFEST_FORMAT_VERSION,
        "generator": "lonplan.datagen.generate_dataset",
        "generator_version": GENERATOR_VERSION,
        "settings": settings.to_json(),
        "sumo_version": sumo_version(),
        "num_scenes": len(scenes),
        "collisions_total": sum(int(s.get("collisions_total", 0)) for s in scenes),
        "collisions_recorded": sum(int(s.get("collisions_recorded", 0)) for s in scenes),
        "scenes": [
            {
                k: s.get(k)
                for k in (
                    "scene_id",
                    "index",
                    "scene_seed",
                    "num_tracks",
                    "num_rows",
                    "collisions_recorded",
                )
            }
            for s in scenes
        ],
    }
    write_text_atomic(out / DATASET_MANIFEST, json.dumps(manifest, indent=1))
