"""Cell-level evaluation of LaneOccupancyNet on sample shards: loss against a base rate.

The base rate is the empirical occupancy frequency of each (horizon, actor-speed bin, cell
index) on the *training* split: what a model that knows only how fast the actor goes and how
far along the path a cell lies would predict. LON's masked BCE is compared to that base
rate's BCE on held-out shards (scenes from other seeds, hence other networks, or real data);
the (p, label) pairs also feed the calibration metrics (reliability, Brier, ECE).

Shapes: R horizons, B speed bins, K cells, N evaluated cells.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from lonplan.geometry import FloatArray
from lonplan.models.inference import LoadedModel
from lonplan.training.loader import ShardSamples
from lonplan.training.samples import read_shard, shard_paths

SPEED_BINS_MPS: tuple[float, ...] = (0.5, 3.0, 6.0, 10.0, 15.0, 20.0)
"""Edges of the actor-speed bins of the base rate (B = len + 1 bins)."""
_EPS = 1e-6


def speed_bin(speed_mps: FloatArray) -> np.ndarray:
    """Bin index (B bins) of each speed."""
    return np.searchsorted(np.asarray(SPEED_BINS_MPS), speed_mps, side="right")


@dataclass(frozen=True)
class BaseRate:
    """Occupancy frequency per (horizon, speed bin, cell index), with Laplace smoothing.

    Attributes:
        rate: (R, B, K) frequency of label 1 among labels >= 0 on the training split.
        count: (R, B, K) labelled cells behind each rate.
    """

    rate: FloatArray
    count: np.ndarray

    @staticmethod
    def fit(shards: list[tuple[Path, int]]) -> BaseRate:
        """Fit on training shards."""
        if not shards:
            raise ValueError("no training shards to fit a base rate on")
        pos = cnt = np.zeros(0)
        for i, (path, _) in enumerate(shards):
            data = read_shard(path)
            labels = data["labels"]  # (S, R, K)
            b = speed_bin(data["frame_speed_mps"][data["sample_frame"]])
            r, k = labels.shape[1:]
            if i == 0:
                pos = np.zeros((r, len(SPEED_BINS_MPS) + 1, k))
                cnt = np.zeros_like(pos)
            known = labels >= 0
            for ri in range(r):
                np.add.at(pos[ri], b, (labels[:, ri] == 1).astype(float))
                np.add.at(cnt[ri], b, known[:, ri].astype(float))
        return BaseRate(rate=(pos + 0.5) / (cnt + 1.0), count=cnt.astype(np.int64))


@dataclass(frozen=True)
class CellPredictions:
    """Predicted and true occupancy of every labelled cell of a set of shards.

    Attributes:
        p_model: (N,) LON probabilities. p_base: (N,) base-rate probabilities.
        label: (N,) 0 / 1. horizon: (N,) horizon index. cell: (N,) cell index.
        speed_bin: (N,) speed bin of the actor. weight: (N,) loss weight of the sample.
        horizons_s: the horizons.
    """

    p_model: FloatArray = field(repr=False)
    p_base: FloatArray = field(repr=False)
    label: np.ndarray = field(repr=False)
    horizon: np.ndarray = field(repr=False)
    cell: np.ndarray = field(repr=False)
    speed_bin: np.ndarray = field(repr=False)
    horizons_s: tuple[float, ...]

    def bce(self, p: FloatArray, horizon: int) -> float:
        """Mean binary cross entropy of ``p`` on one horizon's cells."""
        sel = self.horizon == horizon
        q = np.clip(p[sel], _EPS, 1 - _EPS)
        y = self.label[sel]
        return float(-(y * np.log(q) + (1 - y) * np.log(1 - q)).mean())

    def loss_table(self) -> list[dict[str, float]]:
        """Per horizon: cells, positive share, LON BCE, base-rate BCE, relative reduction."""
        rows = []
        for r, h in enumerate(self.horizons_s):
            model, base = self.bce(self.p_model, r), self.bce(self.p_base, r)
            sel = self.horizon == r
            rows.append(
                {
                    "horizon_s": h,
                    "cells": int(sel.sum()),
                    "positive_share": float(self.label[sel].mean()),
                    "bce_lon": model,
                    "bce_base_rate": base,
                    "reduction": 1.0 - model / base,
                }
            )
        return rows


def _sample_speeds(path: Path) -> FloatArray:
    with np.load(path, allow_pickle=False) as data:
        return np.asarray(data["frame_speed_mps"][data["sample_frame"]], dtype=np.float64)


def predict_cells(
    model: LoadedModel,
    data_dir: str | os.PathLike[str],
    base: BaseRate,
    split: str | None = None,
    max_samples: int | None = None,
    batch_size: int = 128,
) -> CellPredictions:
    """Run LON over the samples of ``data_dir`` (one split, or all) and gather cell predictions."""
    shards = (
        list(shard_paths(data_dir, split))
        if split
        else [*shard_paths(data_dir, "train"), *shard_paths(data_dir, "val")]
    )
    dataset = ShardSamples(shards, model.normalizer, stopped_weight=1.0)
    n = len(dataset) if max_samples is None else min(len(dataset), max_samples)
    index = np.linspace(0, len(dataset) - 1, n).astype(int) if n < len(dataset) else np.arange(n)
    loader = torch.utils.data.DataLoader(
        torch.utils.data.Subset(dataset, index.tolist()), batch_size=batch_size, num_workers=0
    )
    speeds = np.concatenate([_sample_speeds(path) for path, _ in shards])[index]
    probs, labels = [], []
    with torch.inference_mode():
        for raster, feats, lab, _ in loader:
            x = raster.contiguous(memory_format=torch.channels_last)
            logits = model.inference_net(x, feats)
            probs.append(torch.sigmoid(logits).double().numpy())
            labels.append(lab.numpy())
    p = np.concatenate(probs)  # (S, R, K)
    y = np.concatenate(labels)
    _, r, k = y.shape
    b = np.broadcast_to(speed_bin(speeds)[:, None, None], y.shape)
    h = np.broadcast_to(np.arange(r)[None, :, None], y.shape)
    c = np.broadcast_to(np.arange(k)[None, None, :], y.shape)
    known = y >= 0
    return CellPredictions(
        p_model=p[known],
        p_base=base.rate[h[known], b[known], c[known]],
        label=y[known].astype(np.int8),
        horizon=h[known],
        cell=c[known],
        speed_bin=b[known],
        horizons_s=model.horizons_s,
    )
