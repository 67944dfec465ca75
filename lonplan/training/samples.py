"""Training samples (actor-frame x path) from any source, cached in per-scene shards.

A *frame* is an actor at a time step; a *sample* is a frame and one of its candidate paths.
Every vehicle (stopped ones included, down-weighted in the loss) is sampled at ``rate_hz``
(the paper's moving-vehicle filter is for evaluation only). The scene raster is rendered
once per frame; each path is stored as a 1-bit mask (``np.packbits``) and composited in dark
green when the sample is loaded, so that a frame with P paths costs one raster, not P.

Shard layout (``<dataset>/shards/<scene_id>.npz``, written atomically; a killed build
resumes at the first missing shard):

- ``rasters`` (F, H, W, 3) uint8, ``actor_features`` (F, F_a) float32,
  ``frame_actor`` (F,) str, ``frame_t_index`` (F,) int, ``frame_speed_mps`` (F,) float32;
- ``sample_frame`` (S,) int (row in the frame arrays), ``masks`` (S, ceil(H*W/8)) uint8,
  ``path_features`` (S, F_p) float32, ``labels`` (S, R, K) int8 for the R horizons;
- ``frame_future_m`` (F, T_f, 2) float32 and ``frame_future_valid`` (F, T_f) bool: each
  frame's future centre positions in its actor frame every ``FUTURE_DT_S`` up to the
  longest horizon (the trajectory targets of MTP). Shards built before these existed get
  them from :func:`add_frame_futures`.

With ``RASTER_LITE`` a frame costs 43 KB before compression (about 5-8 KB in the shard);
``max_frames_per_step`` caps the frames per time step so that dense scenes stay bounded.

Shapes: F frames, S samples, R horizons, K cells, F_a / F_p feature counts, T_f future steps.
"""

from __future__ import annotations

import hashlib
import json
import os
import warnings
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from lonplan.config import (
    HORIZONS_S,
    PATHS_PAPER,
    RASTER_LITE,
    RASTER_PAPER,
    PathConfig,
    RasterConfig,
)
from lonplan.errors import ConfigError, DataFormatError, SceneWarning
from lonplan.features import ACTOR_FEATURES, PATH_FEATURES, actor_features, path_features
from lonplan.io import Source, find_sources
from lonplan.io.atomic import atomic_path, write_text_atomic
from lonplan.io.av2_scenario import scenario_files
from lonplan.labels import occupancy_labels_multi
from lonplan.paths import candidate_paths
from lonplan.raster import StaticMapRaster, pack_mask, path_masks, render_scene
from lonplan.scene import ActorKind, Scene

SAMPLES_MANIFEST = "samples.json"
FUTURE_DT_S = 0.1
RASTERS = {"lite": RASTER_LITE, "paper": RASTER_PAPER}
TRAINABLE_KINDS = frozenset({ActorKind.VEHICLE, ActorKind.BUS, ActorKind.MOTORCYCLIST})


@dataclass(frozen=True)
class SampleConfig:
    """What goes into a training dataset.

    Attributes:
        raster: raster preset name (``"lite"`` or ``"paper"``).
        horizons_s: label horizons (one label row per horizon).
        rate_hz: frames per second of scene time.
        max_frames_per_step: at most this many actors per time step (seeded choice).
        val_fraction: share of scenes held out for validation (by a hash of the scene id).
        moving_speed_mps: frames slower than this are "stopped" (down-weighted in training).
        paths: candidate-path parameters.
    """

    raster: str = "lite"
    horizons_s: tuple[float, ...] = HORIZONS_S
    rate_hz: float = 1.0
    max_frames_per_step: int = 16
    val_fraction: float = 0.1
    moving_speed_mps: float = 0.5
    paths: PathConfig = field(default=PATHS_PAPER)

    def __post_init__(self) -> None:
        if self.raster not in RASTERS:
            raise ConfigError(f"raster must be one of {sorted(RASTERS)}, got {self.raster!r}")
        if not (0 < self.rate_hz <= 10) or self.max_frames_per_step < 1:
            raise ConfigError("rate_hz must be in (0, 10] and max_frames_per_step >= 1")
        if not 0 <= self.val_fraction < 1:
            raise ConfigError(f"val_fraction must be in [0, 1), got {self.val_fraction}")

    @property
    def raster_config(self) -> RasterConfig:
        """The raster preset."""
        return RASTERS[self.raster]


def is_validation_scene(scene_id: str, val_fraction: float) -> bool:
    """Deterministic scene-level split: a hash of the id, so it never depends on order."""
    digest = hashlib.sha256(scene_id.encode()).digest()
    return int.from_bytes(digest[:4], "little") / 2**32 < val_fraction


def future_in_actor_frame(
    scene: Scene, actor_id: str, t_index: int, horizon_s: float, dt_s: float = FUTURE_DT_S
) -> tuple[np.ndarray, np.ndarray]:
    """An actor's future centres in its frame at ``dt_s, 2 dt_s, ..., horizon_s`` after ``t_index``.

    Positions are interpolated linearly between the scene's steps, so that scenes at any rate
    give targets on one time base; a time is valid where both neighbouring steps are.

    Returns:
        (T_f, 2) float32 positions (actor frame: +x along the current heading) and (T_f,)
        validity, T_f = round(horizon_s / dt_s).
    """
    track = scene.track(actor_id)
    t = scene.check_t_index(t_index)
    n = round(horizon_s / dt_s)
    times = scene.timestamps_s[t] + dt_s * np.arange(1, n + 1)
    ts = scene.timestamps_s
    hi = np.clip(np.searchsorted(ts, times - 1e-9), 1, len(ts) - 1)
    lo = hi - 1
    w = np.clip((times - ts[lo]) / (ts[hi] - ts[lo]), 0.0, 1.0)[:, None]
    xy = (1 - w) * track.xy_m[lo] + w * track.xy_m[hi]
    valid = track.valid[lo] & track.valid[hi] & (times <= ts[-1] + 1e-9)
    c, s_ = np.cos(track.heading_rad[t]), np.sin(track.heading_rad[t])
    d = xy - track.xy_m[t]
    local = np.stack([c * d[:, 0] + s_ * d[:, 1], -s_ * d[:, 0] + c * d[:, 1]], axis=1)
    return np.where(valid[:, None], local, 0.0).astype(np.float32), valid


def _frame_futures(
    scene: Scene, actors: Sequence[Any], t_indices: Sequence[Any], horizon_s: float
) -> dict[str, np.ndarray]:
    n = round(horizon_s / FUTURE_DT_S)
    pos = np.zeros((len(actors), n, 2), np.float32)
    valid = np.zeros((len(actors), n), bool)
    for i, (actor_id, t) in enumerate(zip(actors, t_indices, strict=True)):
        pos[i], valid[i] = future_in_actor_frame(scene, str(actor_id), int(t), horizon_s)
    return {"frame_future_m": pos, "frame_future_valid": valid}


def add_frame_futures(
    data_dir: str | os.PathLike[str], source_path: str | os.PathLike[str], progress: bool = True
) -> int:
    """Add the future-trajectory arrays to shards built before they existed (in place, atomic).

    Each shard is rewritten at most once: shards that hold the arrays are skipped, so a killed
    run resumes. Returns the number of shards rewritten.
    """
    manifest = load_manifest(data_dir)
    horizon_s = max(manifest["config"]["horizons_s"])
    todo = []
    for entry in manifest["shards"]:
        path = Path(data_dir) / entry["file"]
        with np.load(path, allow_pickle=False) as data:
            if "frame_future_m" not in data.files:
                todo.append((entry["scene_id"], path))
    if not todo:
        return 0
    by_id = {}
    for source in find_sources(source_path):
        files = scenario_files(source.path) if source.path.is_dir() else None
        if files:
            by_id[files[0].stem.removeprefix("scenario_")] = source
    for scene_id, path in tqdm(todo, desc="futures", unit="shard", disable=not progress):
        if scene_id not in by_id:
            raise DataFormatError(f"{source_path}: no scene {scene_id!r} for shard {path}")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            scene = by_id[scene_id].read()
        data = read_shard(path)
        actors, t_indices = data["frame_actor"].tolist(), data["frame_t_index"].tolist()
        data.update(_frame_futures(scene, actors, t_indices, horizon_s))
        write_shard(path, data)
    return len(todo)


def scene_samples(scene: Scene, config: SampleConfig) -> dict[str, np.ndarray]:
    """All frames and samples of one scene, as the arrays of one shard (module docstring)."""
    rcfg = config.raster_config
    static = StaticMapRaster(scene.map, rcfg)
    stride = max(1, round(1.0 / (config.rate_hz * scene.dt_s))) if scene.dt_s > 0 else 1
    rng = np.random.default_rng(
        int.from_bytes(hashlib.sha256(scene.scene_id.encode()).digest()[:8], "little")
    )
    frames: dict[str, list[Any]] = {
        k: []
        for k in ("rasters", "actor_features", "frame_actor", "frame_t_index", "frame_speed_mps")
    }
    samples: dict[str, list[Any]] = {
        k: [] for k in ("sample_frame", "masks", "path_features", "labels")
    }
    candidates = [tr for tr in scene.tracks.values() if tr.kind in TRAINABLE_KINDS]
    for t in range(0, scene.num_steps, stride):
        here = [tr for tr in candidates if tr.valid[t]]
        if len(here) > config.max_frames_per_step:
            pick = rng.choice(len(here), config.max_frames_per_step, replace=False)
            here = [here[i] for i in np.sort(pick)]
        for track in here:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", SceneWarning)
                paths = candidate_paths(scene, track.track_id, t, config.paths)
            if not paths:
                continue
            labels = occupancy_labels_multi(scene, track.track_id, t, paths, config.horizons_s)
            informative = (labels >= 0).any(axis=(1, 2))
            if not informative.any():
                continue
            keep = [paths[i] for i in np.flatnonzero(informative)]
            frame = len(frames["frame_actor"])
            frames["rasters"].append(render_scene(scene, track.track_id, t, rcfg, static=static))
            frames["actor_features"].append(actor_features(scene, track.track_id, t))
            frames["frame_actor"].append(track.track_id)
            frames["frame_t_index"].append(t)
            frames["frame_speed_mps"].append(track.speed_mps[t])
            samples["sample_frame"] += [frame] * len(keep)
            samples["masks"] += list(pack_mask(path_masks(keep, scene, track.track_id, t, rcfg)))
            samples["path_features"].append(path_features(scene, track.track_id, t, keep))
            samples["labels"].append(labels[informative])
    h, w = rcfg.size_px, rcfg.size_px
    k = config.paths.num_cells
    r = len(config.horizons_s)
    futures = _frame_futures(
        scene, frames["frame_actor"], frames["frame_t_index"], max(config.horizons_s)
    )
    return {
        **futures,
        "rasters": np.asarray(frames["rasters"], np.uint8).reshape(-1, h, w, 3),
        "actor_features": np.asarray(frames["actor_features"], np.float32).reshape(
            -1, len(ACTOR_FEATURES)
        ),
        "frame_actor": np.asarray(frames["frame_actor"], dtype=str),
        "frame_t_index": np.asarray(frames["frame_t_index"], np.int64),
        "frame_speed_mps": np.asarray(frames["frame_speed_mps"], np.float32),
        "sample_frame": np.asarray(samples["sample_frame"], np.int64),
        "masks": np.asarray(samples["masks"], np.uint8).reshape(-1, (h * w + 7) // 8),
        "path_features": (
            np.concatenate(samples["path_features"]).astype(np.float32)
            if samples["path_features"]
            else np.zeros((0, len(PATH_FEATURES)), np.float32)
        ),
        "labels": (
            np.concatenate(samples["labels"]).astype(np.int8)
            if samples["labels"]
            else np.zeros((0, r, k), np.int8)
        ),
    }


def write_shard(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """Write one shard atomically (compressed npz)."""
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            np.savez_compressed(f, allow_pickle=False, **arrays)


def read_shard(path: Path) -> dict[str, np.ndarray]:
    """Read one shard; :class:`DataFormatError` if it is unreadable."""
    try:
        with np.load(path, allow_pickle=False) as data:
            return {k: data[k] for k in data.files}
    except (OSError, ValueError, KeyError) as exc:
        raise DataFormatError(f"{path}: unreadable shard ({exc})") from None


def _build_one(args: tuple[Source, Path, SampleConfig]) -> tuple[str, int, int]:
    source, shard_dir, config = args
    # AV2-layout folders name their scene in the parquet file: a resumed build skips reading
    # (and re-rasterizing) scenes whose shard is already there.
    files = scenario_files(source.path) if source.path.is_dir() else None
    scene_id = files[0].stem.removeprefix("scenario_") if files else None
    if scene_id is None or not (shard_dir / f"{scene_id}.npz").exists():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            scene = source.read()
        scene_id = scene.scene_id
        if not (shard_dir / f"{scene_id}.npz").exists():
            write_shard(shard_dir / f"{scene_id}.npz", scene_samples(scene, config))
    with np.load(shard_dir / f"{scene_id}.npz", allow_pickle=False) as data:
        return scene_id, len(data["frame_actor"]), len(data["sample_frame"])


def build_samples(
    source_path: str | os.PathLike[str],
    out_dir: str | os.PathLike[str],
    config: SampleConfig = SampleConfig(),
    workers: int = 1,
    progress: bool = True,
) -> Path:
    """Build (or resume building) a sample dataset from every scene under ``source_path``.

    Returns ``out_dir``; its ``samples.json`` lists the shards with their frame and sample
    counts and split.
    """
    out = Path(out_dir)
    shard_dir = out / "shards"
    shard_dir.mkdir(parents=True, exist_ok=True)
    manifest_path = out / SAMPLES_MANIFEST
    if manifest_path.exists():
        previous = json.loads(manifest_path.read_text())
        if previous.get("config") != _config_json(config):
            raise ConfigError(f"{out}: holds samples built with other settings; use a new folder")
    sources = find_sources(source_path)
    jobs = [(s, shard_dir, config) for s in sources]
    bar = tqdm(total=len(jobs), desc="samples", unit="scene", disable=not progress)
    results: list[tuple[str, int, int]] = []
    if workers > 1:
        with get_context("spawn").Pool(workers) as pool:
            for res in pool.imap(_build_one, jobs):
                results.append(res)
                bar.update()
    else:
        for job in jobs:
            results.append(_build_one(job))
            bar.update()
    bar.close()
    val = {sid for sid, _, _ in results if is_validation_scene(sid, config.val_fraction)}
    if not val and len(results) >= 2 and config.val_fraction > 0:
        # Too few scenes for the hash to pick one: hold out the first by id, still by scene.
        val = {min(sid for sid, _, _ in results)}
    shards = [
        {
            "scene_id": sid,
            "file": f"shards/{sid}.npz",
            "frames": frames,
            "samples": n,
            "split": "val" if sid in val else "train",
        }
        for sid, frames, n in results
    ]
    manifest = {"config": _config_json(config), "shards": shards, "source": str(source_path)}
    write_text_atomic(manifest_path, json.dumps(manifest, indent=1))
    return out


def _config_json(config: SampleConfig) -> dict[str, Any]:
    return json.loads(json.dumps(asdict(config)))


def load_manifest(data_dir: str | os.PathLike[str]) -> dict[str, Any]:
    """The manifest of a sample dataset; :class:`DataFormatError` if there is none."""
    path = Path(data_dir) / SAMPLES_MANIFEST
    if not path.is_file():
        raise DataFormatError(
            f"{data_dir}: no {SAMPLES_MANIFEST}; build it with `lonplan data samples`"
        )
    try:
        return dict(json.loads(path.read_text()))
    except json.JSONDecodeError as exc:
        raise DataFormatError(f"{path}: malformed manifest ({exc})") from None


def shard_paths(
    data_dir: str | os.PathLike[str], split: str, unit: str = "samples"
) -> Sequence[tuple[Path, int]]:
    """(shard path, count) of one split (``"train"`` or ``"val"``), non-empty shards only.

    ``unit`` is what is counted: ``"samples"`` (actor-frame x path, LON) or ``"frames"``
    (actor-frames, MTP).
    """
    if unit not in ("samples", "frames"):
        raise ConfigError(f"unit must be 'samples' or 'frames', got {unit!r}")
    manifest = load_manifest(data_dir)
    return [
        (Path(data_dir) / s["file"], int(s[unit]))
        for s in manifest["shards"]
        if s["split"] == split and s["samples"] > 0
    ]
