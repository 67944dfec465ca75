"""Inference with LaneOccupancyNet: ``load_model``, ``predict``, ``predict_all``.

``predict`` returns a :class:`PathOccupancy`: the actor's candidate paths and, for each cell,
the probability that the actor occupies it at some time within the horizon. Shared cells
(the same ``cell_key`` on several paths) get one value, the mean over the paths that contain
them (the paper's post-processing, section IV-B). Inference runs under
``torch.inference_mode`` in eval mode, so it is deterministic.

Two savings that leave the function unchanged (checked against one plain forward per
path): the network runs with its batch norms folded into the convolutions, and an actor's
paths that part beyond the raster's view (50 m ahead) paint the same raster, which the
backbone encodes once; their path features, and so their outputs, still differ.

Shapes: P paths, K cells, R horizons, A actors.
"""

from __future__ import annotations

import functools
import os
import warnings
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import torch

from lonplan.config import PATHS_PAPER, RASTER_PRESETS, ModelConfig, PathConfig, RasterConfig
from lonplan.errors import CheckpointError, ConfigError, SceneWarning
from lonplan.features import FeatureNormalizer, actor_features, path_features
from lonplan.geometry import FloatArray
from lonplan.models.checkpoint import config_from_dict, load_state, normalizer_from, read_checkpoint
from lonplan.models.lon import LaneOccupancyNet
from lonplan.models.mobilenet import fuse_batch_norms
from lonplan.paths import LanePath, candidate_paths
from lonplan.predictors.path_occupancy import ActorState, PathOccupancy, actor_state
from lonplan.raster import composite_path, pack_mask, path_masks, render_scene, static_raster
from lonplan.scene import ActorKind, Scene

SHIPPED_MODEL = "lon_lite.pt"
SERVED_KINDS = frozenset({ActorKind.VEHICLE, ActorKind.BUS, ActorKind.MOTORCYCLIST})


@dataclass(frozen=True, eq=False)
class LoadedModel:
    """A LaneOccupancyNet ready for inference, with what it was trained with.

    ``net`` is the checkpoint's network (eval mode); ``inference_net`` the same function with
    its batch norms folded into the convolutions (:func:`fuse_batch_norms`), which the
    predictions run.
    """

    net: LaneOccupancyNet
    config: ModelConfig
    normalizer: FeatureNormalizer
    raster: RasterConfig
    card: dict[str, Any]
    source: str
    inference_net: LaneOccupancyNet

    @property
    def horizons_s(self) -> tuple[float, ...]:
        """Horizons the model predicts."""
        return self.config.horizons_s


def shipped_model_path() -> Path:
    """The LITE checkpoint bundled with the package."""
    return Path(str(resources.files("lonplan") / "data" / "models" / SHIPPED_MODEL))


def load_model(path: str | os.PathLike[str] | None = None) -> LoadedModel:
    """Load a LON checkpoint (``None``: the shipped LITE model); :class:`CheckpointError` if bad."""
    if path is None:
        return _shipped()
    return _load(Path(path))


@functools.lru_cache(maxsize=1)
def _shipped() -> LoadedModel:
    return _load(shipped_model_path())


def _load(path: Path) -> LoadedModel:
    payload = read_checkpoint(path, "lon")
    config = config_from_dict(payload["model_config"])
    net = LaneOccupancyNet(config)
    load_state(path, net, payload["state_dict"])
    net.eval()
    if config.raster not in RASTER_PRESETS:
        raise CheckpointError(f"{path}: unknown raster preset {config.raster!r}")
    extra = payload.get("extra", {})
    return LoadedModel(
        net=net,
        config=config,
        normalizer=normalizer_from(payload, path),
        raster=RASTER_PRESETS[config.raster],
        card=dict(extra.get("card", {})),
        source=str(path),
        inference_net=fuse_batch_norms(net),
    )


def _horizon_index(model: LoadedModel, horizon_s: float) -> int:
    for i, h in enumerate(model.horizons_s):
        if abs(h - horizon_s) < 1e-6:
            return i
    raise ConfigError(f"horizon_s {horizon_s} is not one the model predicts {model.horizons_s}")


def predict_all(
    scene: Scene,
    t_index: int,
    model: LoadedModel | None = None,
    horizon_s: float = 9.0,
    actor_ids: list[str] | None = None,
    config: PathConfig = PATHS_PAPER,
    batch_size: int = 256,
) -> dict[str, PathOccupancy]:
    """Predict every served actor (vehicles, buses, motorcyclists valid at ``t_index``) at once.

    Actors with no candidate path are left out (they are served by the UKF downstream).
    ``actor_ids`` restricts the set (each must be valid at ``t_index``); ``batch_size`` is
    the rasters (and then the paths) per forward pass.
    """
    model = model or load_model()
    r = _horizon_index(model, horizon_s)
    t = scene.check_t_index(t_index)
    if actor_ids is None:
        actor_ids = [
            tid for tid, tr in scene.tracks.items() if tr.kind in SERVED_KINDS and tr.valid[t]
        ]
    static = static_raster(scene.map, model.raster)  # drawn tiles are kept across calls
    # Per actor: its distinct path rasters (U,H,W,3) uint8 (paths that part beyond the
    # raster's view paint the same one), each path's raster index, its [actor, path]
    # features (P,F).
    images: list[np.ndarray] = []
    raster_of: list[np.ndarray] = []
    feats: list[np.ndarray] = []
    all_paths: dict[str, list[LanePath]] = {}
    num_rasters = 0
    for actor_id in actor_ids:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", SceneWarning)
            paths = candidate_paths(scene, actor_id, t, config)
        if not paths:
            continue
        all_paths[actor_id] = paths
        base = render_scene(scene, actor_id, t, model.raster, static=static)
        masks = path_masks(paths, scene, actor_id, t, model.raster)
        distinct: dict[bytes, int] = {}  # a mask's bits -> its raster's index
        inverse = [distinct.setdefault(bits.tobytes(), len(distinct)) for bits in pack_mask(masks)]
        first = np.unique(inverse, return_index=True)[1]
        images.append(composite_path(base, masks[first]))
        raster_of.append(num_rasters + np.asarray(inverse, dtype=np.int64))
        num_rasters += len(first)
        a = model.normalizer.actor(actor_features(scene, actor_id, t))
        pf = model.normalizer.path(path_features(scene, actor_id, t, paths))
        feats.append(np.concatenate([np.broadcast_to(a, (len(paths), len(a))), pf], axis=1))
    if not images:
        return {}
    image_all, feat_all = np.concatenate(images), np.concatenate(feats)
    index_all = torch.from_numpy(np.concatenate(raster_of))
    net = model.inference_net
    probs = []
    with torch.inference_mode():
        encoded = []
        for lo in range(0, len(image_all), batch_size):
            x = (
                torch.from_numpy(image_all[lo : lo + batch_size])
                .permute(0, 3, 1, 2)
                .float()
                .div_(255.0)
            )
            encoded.append(net.encode(x.contiguous(memory_format=torch.channels_last)))
        scene_features = torch.cat(encoded)
        for lo in range(0, len(feat_all), batch_size):
            f = torch.from_numpy(feat_all[lo : lo + batch_size])
            logits = net.head_logits(scene_features[index_all[lo : lo + batch_size]], f)
            probs.append(torch.sigmoid(logits).double().numpy())
    p_all = np.concatenate(probs)  # (sum P, R, K)
    out: dict[str, PathOccupancy] = {}
    row = 0
    for actor_id, paths in all_paths.items():
        p = p_all[row : row + len(paths)]
        row += len(paths)
        out[actor_id] = _occupancy(
            actor_id, t, horizon_s, paths, p, model.horizons_s, r, actor_state(scene, actor_id, t)
        )
    return out


def predict(
    scene: Scene,
    actor_id: str,
    t_index: int,
    model: LoadedModel | None = None,
    horizon_s: float = 9.0,
    config: PathConfig = PATHS_PAPER,
) -> PathOccupancy:
    """Predict one actor's occupancy along its candidate paths (none: an empty prediction)."""
    t = scene.check_t_index(t_index)
    scene.track(actor_id)
    result = predict_all(scene, t, model, horizon_s, actor_ids=[actor_id], config=config)
    if actor_id in result:
        return result[actor_id]
    model = model or load_model()
    empty = np.zeros((0, config.num_cells))
    return PathOccupancy(
        actor_id,
        t,
        horizon_s,
        (),
        empty,
        np.zeros((0, len(model.horizons_s), config.num_cells)),
        model.horizons_s,
        empty.astype(np.int64),
        empty.astype(bool),
        state=actor_state(scene, actor_id, t),
    )


def _occupancy(
    actor_id: str,
    t: int,
    horizon_s: float,
    paths: list[LanePath],
    p: FloatArray,
    horizons_s: tuple[float, ...],
    r: int,
    state: ActorState,
) -> PathOccupancy:
    keys = np.stack([path.cell_keys for path in paths])
    valid = np.stack([path.cell_valid for path in paths])
    shared = np.zeros_like(p)
    # Mean over the paths that contain each cell, per horizon (shared cells get one value).
    uniq, inverse = np.unique(keys, return_inverse=True)
    inverse = inverse.reshape(keys.shape)
    for h in range(p.shape[1]):
        sums = np.bincount(inverse[valid], weights=p[:, h][valid], minlength=len(uniq))
        counts = np.bincount(inverse[valid], minlength=len(uniq))
        shared[:, h] = np.where(valid, sums[inverse] / np.maximum(counts[inverse], 1), 0.0)
    return PathOccupancy(
        actor_id=actor_id,
        t_index=t,
        horizon_s=horizon_s,
        paths=tuple(paths),
        p=shared[:, r],
        p_by_horizon=shared,
        horizons_s=horizons_s,
        cell_keys=keys,
        cell_valid=valid,
        state=state,
    )
