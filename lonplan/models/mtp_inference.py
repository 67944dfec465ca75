"""Inference with the MTP baseline: ``load_mtp``, ``predict_mtp_all`` -> TrajectoryMixture.

MTP reads the same scene raster as LaneOccupancyNet, without a candidate path, and the
same actor features; its M modes come back in the world frame with per-step covariances
``R diag-rho(sigma) R^T`` and softmax mode probabilities, ready for the Monte Carlo occupancy
of :func:`lonplan.grid.mixture_occupancy`. Inference is deterministic (eval mode).

Shapes: A actors, M modes, T future steps.
"""

from __future__ import annotations

import functools
import os
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import torch

from lonplan.config import RASTER_PRESETS, MTPConfig, RasterConfig
from lonplan.errors import CheckpointError, ConfigError
from lonplan.features import FeatureNormalizer, actor_features
from lonplan.models.checkpoint import config_from_dict, load_state, normalizer_from, read_checkpoint
from lonplan.models.inference import SERVED_KINDS
from lonplan.models.mobilenet import fuse_batch_norms
from lonplan.models.mtp import MTPNet, decode
from lonplan.predictors.mixture import TrajectoryMixture
from lonplan.raster import render_scene, static_raster
from lonplan.scene import Scene

SHIPPED_MTP = "mtp_lite.pt"


@dataclass(frozen=True, eq=False)
class LoadedMTP:
    """An MTP network ready for inference, with what it was trained with.

    ``net`` is the checkpoint's network (eval mode); ``inference_net`` the same function with
    its batch norms folded into the convolutions (:func:`fuse_batch_norms`), which the
    predictions run.
    """

    net: MTPNet
    config: MTPConfig
    normalizer: FeatureNormalizer
    raster: RasterConfig
    card: dict[str, Any]
    source: str
    inference_net: MTPNet


def shipped_mtp_path() -> Path:
    """The LITE MTP checkpoint bundled with the package."""
    return Path(str(resources.files("lonplan") / "data" / "models" / SHIPPED_MTP))


def load_mtp(path: str | os.PathLike[str] | None = None) -> LoadedMTP:
    """Load an MTP checkpoint (None: the shipped LITE one); :class:`CheckpointError` if bad."""
    if path is None:
        return _shipped()
    return _load(Path(path))


@functools.lru_cache(maxsize=1)
def _shipped() -> LoadedMTP:
    return _load(shipped_mtp_path())


def _load(path: Path) -> LoadedMTP:
    payload = read_checkpoint(path, "mtp")
    config = config_from_dict(payload["model_config"], MTPConfig)
    if config.raster not in RASTER_PRESETS:
        raise CheckpointError(f"{path}: unknown raster preset {config.raster!r}")
    net = MTPNet(config)
    load_state(path, net, payload["state_dict"])
    net.eval()
    return LoadedMTP(
        net=net,
        config=config,
        normalizer=normalizer_from(payload, path),
        raster=RASTER_PRESETS[config.raster],
        card=dict(payload.get("extra", {}).get("card", {})),
        source=str(path),
        inference_net=fuse_batch_norms(net),
    )


def predict_mtp_all(
    scene: Scene,
    t_index: int,
    model: LoadedMTP | None = None,
    horizon_s: float = 9.0,
    actor_ids: list[str] | None = None,
    batch_size: int = 256,
) -> dict[str, TrajectoryMixture]:
    """Predict M trajectory modes for every served actor valid at ``t_index``, in one batch.

    Args:
        scene: the scene.
        t_index: the current step.
        model: a loaded MTP (None: the shipped LITE model).
        horizon_s: keep the steps up to this horizon (at most the model's).
        actor_ids: restrict to these actors (each must be valid at ``t_index``); default:
            vehicles, buses and motorcyclists valid at ``t_index`` (as LON serves).
        batch_size: rasters per forward pass.

    Returns:
        actor id -> mixture in the world frame, times ``dt_s .. horizon_s``.
    """
    model = model or load_mtp()
    cfg = model.config
    if not (0 < horizon_s <= cfg.horizon_s + 1e-9):
        raise ConfigError(f"horizon_s {horizon_s} outside the model's (0, {cfg.horizon_s}]")
    t = scene.check_t_index(t_index)
    if actor_ids is None:
        actor_ids = [
            tid for tid, tr in scene.tracks.items() if tr.kind in SERVED_KINDS and tr.valid[t]
        ]
    if not actor_ids:
        return {}
    static = static_raster(scene.map, model.raster)  # drawn tiles are kept across calls
    images = np.stack([render_scene(scene, a, t, model.raster, static=static) for a in actor_ids])
    feats = np.stack([model.normalizer.actor(actor_features(scene, a, t)) for a in actor_ids])
    means, sigmas, rhos, probs = [], [], [], []
    with torch.inference_mode():
        for lo in range(0, len(actor_ids), batch_size):
            x = torch.from_numpy(images[lo : lo + batch_size]).permute(0, 3, 1, 2).float() / 255.0
            f = torch.from_numpy(feats[lo : lo + batch_size])
            raw, logits = model.inference_net(x.contiguous(memory_format=torch.channels_last), f)
            mean, sigma, rho = decode(raw, cfg)
            means.append(mean.double().numpy())
            sigmas.append(sigma.double().numpy())
            rhos.append(rho.double().numpy())
            probs.append(torch.softmax(logits.double(), dim=1).numpy())
    steps = round(horizon_s / cfg.dt_s)
    mean_l = np.concatenate(means)[:, :, :steps]  # (A, M, T, 2) actor frame
    sig = np.concatenate(sigmas)[:, :, :steps]
    corr = np.concatenate(rhos)[:, :, :steps]
    prob = np.concatenate(probs)
    cov_l = np.empty((*corr.shape, 2, 2))
    cov_l[..., 0, 0] = sig[..., 0] ** 2
    cov_l[..., 1, 1] = sig[..., 1] ** 2
    cov_l[..., 0, 1] = cov_l[..., 1, 0] = corr * sig[..., 0] * sig[..., 1]
    times = cfg.dt_s * np.arange(1, steps + 1, dtype=np.float64)
    out: dict[str, TrajectoryMixture] = {}
    for i, actor_id in enumerate(actor_ids):
        track = scene.track(actor_id)
        heading = float(track.heading_rad[t])
        c, s = np.cos(heading), np.sin(heading)
        world_from_actor = np.array([[c, -s], [s, c]])
        mean_w = mean_l[i] @ world_from_actor.T + track.xy_m[t]
        cov_w = world_from_actor @ cov_l[i] @ world_from_actor.T
        out[actor_id] = TrajectoryMixture(
            actor_id=actor_id,
            t_index=t,
            times_s=times,
            mean_m=mean_w,
            cov_m2=0.5 * (cov_w + np.swapaxes(cov_w, -1, -2)),
            mode_prob=prob[i] / prob[i].sum(),
            start_xy_m=track.xy_m[t].copy(),
            start_heading_rad=heading,
            length_m=track.length_m,
            width_m=track.width_m,
        )
    return out
