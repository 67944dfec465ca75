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
  ``path_features`` (S, F_p) float32, ``labels`` (S, R, K) int8 for the R horizons.

With ``RASTER_LITE`` a frame costs 43 KB before compression (about 5-8 KB in the shard);
``max_frames_per_step`` caps the frames per time step so that dense scenes stay bounded.

Shapes: F frames, S samples, R horizons, K cells, F_a / F_p feature counts.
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
from lonplan.raster import StaticMapRaster, pack_mask, path_mask, render_scene
from lonplan.scene import ActorKind, Scene

SAMPLES_MANIFEST = "samples.json"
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
            samples["masks"] += [
                pack_mask(path_mask(p, scene, track.track_id, t, rcfg)) for p in keep
            ]
            samples["path_features"].append(path_features(scene, track.track_id, t, keep))
            samples["labels"].append(labels[informative])
    h, w = rcfg.size_px, rcfg.size_px
    k = config.paths.num_cells
    r = len(config.horizons_s)
    return {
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


def shard_paths(data_dir: str | os.PathLike[str], split: str) -> Sequence[tuple[Path, int]]:
    """(shard path, sample count) of one split (``"train"`` or ``"val"``), non-empty only."""
    manifest = load_manifest(data_dir)
    return [
        (Path(data_dir) / s["file"], int(s["samples"]))
        for s in manifest["shards"]
        if s["split"] == split and s["samples"] > 0
    ]
