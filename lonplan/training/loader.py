"""Streaming samples from shards into batches, deterministically, for training and resume.

``ShardSamples`` (LON: one item per actor-frame x path) and ``FrameSamples`` (MTP: one item
per actor-frame) are map-style datasets over (shard, row) with a small per-worker cache of
decoded shards; ``StepBatches`` yields the sample indices of each global step from
``(seed, step)`` alone: shards are shuffled per epoch and samples shuffled within blocks of
``block_shards`` shards, so that a worker holds at most a block in memory, and a resumed run
sees exactly the batches an uninterrupted run would. Under DistributedDataParallel each rank
takes its slice of every global batch.

Shapes: B batch, H x W raster, R horizons, K cells, F features.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np
import torch

from lonplan.errors import DataFormatError
from lonplan.features import FeatureNormalizer
from lonplan.raster import composite_path, unpack_mask
from lonplan.training.samples import read_shard


class _ShardRows(torch.utils.data.Dataset):
    """Rows of a list of shards with a small per-worker cache of decoded shards."""

    def __init__(self, shards: Sequence[tuple[Path, int]], cache_shards: int = 4):
        self.paths = [Path(p) for p, _ in shards]
        self.counts = np.array([n for _, n in shards], dtype=np.int64)
        self.offsets = np.concatenate([[0], np.cumsum(self.counts)])
        self.cache_shards = cache_shards
        self._cache: OrderedDict[int, dict[str, np.ndarray]] = OrderedDict()

    def __len__(self) -> int:
        return int(self.offsets[-1])

    def _shard(self, i: int) -> dict[str, np.ndarray]:
        if i in self._cache:
            self._cache.move_to_end(i)
            return self._cache[i]
        data = read_shard(self.paths[i])
        self._cache[i] = data
        while len(self._cache) > self.cache_shards:
            self._cache.popitem(last=False)
        return data

    def _row(self, index: int) -> tuple[dict[str, np.ndarray], int]:
        shard = int(np.searchsorted(self.offsets, index, side="right") - 1)
        return self._shard(shard), int(index - self.offsets[shard])


def _image(raster: np.ndarray) -> torch.Tensor:
    """(H, W, 3) uint8 -> (3, H, W) float32 in [0, 1]."""
    return torch.from_numpy(np.ascontiguousarray(raster.transpose(2, 0, 1))).float().div_(255.0)


class ShardSamples(_ShardRows):
    """Samples of a list of shards: (raster (3,H,W) float32, features (F,), labels (R,K), weight).

    Args:
        shards: (path, sample count) per shard.
        normalizer: feature standardization fitted on the training split.
        stopped_weight: loss weight of samples whose actor is stopped.
        moving_speed_mps: speed above which an actor is moving.
        cache_shards: decoded shards kept per worker.
    """

    def __init__(
        self,
        shards: Sequence[tuple[Path, int]],
        normalizer: FeatureNormalizer,
        stopped_weight: float = 0.2,
        moving_speed_mps: float = 0.5,
        cache_shards: int = 4,
    ):
        super().__init__(shards, cache_shards)
        self.normalizer = normalizer
        self.stopped_weight = stopped_weight
        self.moving_speed_mps = moving_speed_mps

    def __getitem__(
        self, index: int
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        data, row = self._row(index)
        frame = int(data["sample_frame"][row])
        raster = data["rasters"][frame]
        mask = unpack_mask(data["masks"][row], raster.shape[:2])
        features = np.concatenate(
            [
                self.normalizer.actor(data["actor_features"][frame]),
                self.normalizer.path(data["path_features"][row]),
            ]
        )
        moving = data["frame_speed_mps"][frame] > self.moving_speed_mps
        weight = 1.0 if moving else self.stopped_weight
        return (
            _image(composite_path(raster, mask)),
            torch.from_numpy(features),
            torch.from_numpy(data["labels"][row].astype(np.int64)),
            torch.tensor(weight, dtype=torch.float32),
        )


class FrameSamples(_ShardRows):
    """Frames of a list of shards for trajectory models (MTP): the raster without a path.

    Items: (raster (3,H,W) float32, actor features (F_a,), future (T_f,2) in the actor frame,
    future validity (T_f,), weight).

    Args:
        shards: (path, frame count) per shard; each shard needs the future arrays
            (``frame_future_m``, see :mod:`lonplan.training.samples`).
        normalizer / stopped_weight / moving_speed_mps / cache_shards: as in ShardSamples.
        num_steps: T_f, the future steps the model predicts (a prefix of the stored ones).
    """

    def __init__(
        self,
        shards: Sequence[tuple[Path, int]],
        normalizer: FeatureNormalizer,
        num_steps: int,
        stopped_weight: float = 0.2,
        moving_speed_mps: float = 0.5,
        cache_shards: int = 4,
    ):
        super().__init__(shards, cache_shards)
        self.normalizer = normalizer
        self.num_steps = num_steps
        self.stopped_weight = stopped_weight
        self.moving_speed_mps = moving_speed_mps

    def __getitem__(
        self, index: int
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        data, row = self._row(index)
        if "frame_future_m" not in data:
            raise DataFormatError(
                f"{self.paths[int(np.searchsorted(self.offsets, index, side='right') - 1)]}: "
                "no future trajectories; run lonplan.training.samples.add_frame_futures"
            )
        future = data["frame_future_m"][row, : self.num_steps]
        if len(future) < self.num_steps:
            raise DataFormatError(
                f"shard futures have {len(future)} steps, the model predicts {self.num_steps}"
            )
        moving = data["frame_speed_mps"][row] > self.moving_speed_mps
        return (
            _image(data["rasters"][row]),
            torch.from_numpy(self.normalizer.actor(data["actor_features"][row])),
            torch.from_numpy(np.ascontiguousarray(future)),
            torch.from_numpy(
                np.ascontiguousarray(data["frame_future_valid"][row, : self.num_steps])
            ),
            torch.tensor(1.0 if moving else self.stopped_weight, dtype=torch.float32),
        )


class StepBatches(torch.utils.data.Sampler[list[int]]):
    """Index lists of global steps ``start_step, start_step + 1, ...`` (this rank's slice).

    Args:
        counts: samples per shard, in dataset order.
        batch_size: samples per step and rank.
        seed: shuffling seed.
        start_step: first global step to yield (resume).
        rank / world_size: this process's slice of every global batch.
        num_steps: steps to yield (None: forever).
        block_shards: shards shuffled together.
    """

    def __init__(
        self,
        counts: Sequence[int],
        batch_size: int,
        seed: int = 0,
        start_step: int = 0,
        rank: int = 0,
        world_size: int = 1,
        num_steps: int | None = None,
        block_shards: int = 4,
    ):
        self.counts = np.asarray(counts, dtype=np.int64)
        self.offsets = np.concatenate([[0], np.cumsum(self.counts)])
        if self.offsets[-1] == 0:
            raise ValueError("StepBatches needs at least one sample")
        self.batch_size = batch_size
        self.seed = seed
        self.start_step = start_step
        self.rank = rank
        self.world_size = world_size
        self.num_steps = num_steps
        self.block_shards = block_shards

    def _epoch_order(self, epoch: int) -> np.ndarray:
        rng = np.random.default_rng([self.seed, epoch])
        order = rng.permutation(len(self.counts))
        parts = []
        for b in range(0, len(order), self.block_shards):
            block = order[b : b + self.block_shards]
            idx = np.concatenate([np.arange(self.offsets[s], self.offsets[s + 1]) for s in block])
            parts.append(rng.permutation(idx))
        return np.concatenate(parts)

    def __len__(self) -> int:
        if self.num_steps is None:
            raise TypeError("an endless StepBatches has no length")
        return self.num_steps

    def __iter__(self) -> Iterator[list[int]]:
        global_batch = self.batch_size * self.world_size
        total = int(self.offsets[-1])
        position = self.start_step * global_batch  # samples consumed before start_step
        epoch, offset = divmod(position, total)
        order = self._epoch_order(epoch)
        emitted = 0
        while self.num_steps is None or emitted < self.num_steps:
            batch: list[int] = []
            while len(batch) < global_batch:
                take = min(global_batch - len(batch), total - offset)
                batch.extend(order[offset : offset + take].tolist())
                offset += take
                if offset == total:
                    epoch, offset = epoch + 1, 0
                    order = self._epoch_order(epoch)
            lo = self.rank * self.batch_size
            yield batch[lo : lo + self.batch_size]
            emitted += 1
