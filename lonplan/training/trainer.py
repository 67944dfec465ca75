"""Training of LaneOccupancyNet and of the MTP baseline, resumable and distributed.

Adam with the paper's staircase schedule, validation, logs, atomic checkpoints, exact
resume, and DistributedDataParallel under ``torchrun``. Both models learn from the same
sample shards with the same loop; a :class:`_Task` holds what differs (the network, the
dataset items, the loss): LON trains on actor-frame x path samples with the masked BCE,
MTP (``--model mtp``) on actor-frames with its Gaussian NLL + mode cross entropy
(:mod:`lonplan.models.mtp`). MTP's validation columns hold the loss and, in
``val_loss_by_horizon``, the minimum-over-modes final displacement (m) at each label horizon.

``lonplan train --data DIR [--model lon|mtp] --preset lite|paper --steps N --out RUN_DIR
[--resume]`` writes:

- ``RUN_DIR/checkpoints/latest.pt`` (every ``checkpoint_every`` steps; model, optimizer,
  step, random state), from which ``--resume`` continues a killed run exactly where it
  stopped: the batches of every step are a function of (seed, step) alone;
- ``RUN_DIR/log.csv`` (step, lr, train loss, validation loss and its per-horizon parts,
  samples/s, elapsed s) and ``RUN_DIR/curves.png``;
- ``RUN_DIR/model.pt``: the final inference checkpoint (no optimizer), with a model card.

Multi-GPU / multi-node: ``torchrun --nproc-per-node G -m lonplan train ...``; every rank
takes its slice of each global batch (``batch_size`` per rank), rank 0 validates and writes.
The backend is NCCL on GPUs and gloo on CPUs.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.distributed as dist
from tqdm import tqdm

from lonplan.config import (
    MODEL_LITE,
    MODEL_PAPER,
    MTP_LITE,
    MTP_PAPER,
    TRAIN_LITE,
    TRAIN_MTP_LITE,
    TRAIN_PAPER,
    ModelConfig,
    MTPConfig,
    TrainConfig,
)
from lonplan.errors import CheckpointError, ConfigError
from lonplan.features import FeatureNormalizer
from lonplan.io.atomic import write_png_atomic, write_text_atomic
from lonplan.models.checkpoint import load_state, read_checkpoint, save_checkpoint
from lonplan.models.lon import LaneOccupancyNet, masked_bce
from lonplan.models.mtp import MTPNet, decode, mtp_loss
from lonplan.training.loader import FrameSamples, ShardSamples, StepBatches
from lonplan.training.samples import FUTURE_DT_S, load_manifest, shard_paths

PRESETS: dict[str, tuple[ModelConfig, TrainConfig]] = {
    "lite": (MODEL_LITE, TRAIN_LITE),
    "paper": (MODEL_PAPER, TRAIN_PAPER),
}
MTP_PRESETS: dict[str, tuple[MTPConfig, TrainConfig]] = {
    "lite": (MTP_LITE, TRAIN_MTP_LITE),
    "paper": (MTP_PAPER, TRAIN_PAPER),
}
MODELS = ("lon", "mtp")
LOG_FIELDS = (
    "step",
    "lr",
    "train_loss",
    "val_loss",
    "val_loss_by_horizon",
    "samples_per_s",
    "elapsed_s",
)
VAL_MAX_SAMPLES = 4096


@dataclass(frozen=True)
class TrainResult:
    """Outcome of a training run."""

    run_dir: Path
    steps: int
    final_val_loss: float
    elapsed_s: float
    samples_per_s: float


def fit_normalizer(data_dir: str | os.PathLike[str]) -> FeatureNormalizer:
    """Feature statistics over the training split (each sample's actor and path features)."""
    actor, paths = [], []
    for path, _ in shard_paths(data_dir, "train"):
        with np.load(path, allow_pickle=False) as data:
            actor.append(data["actor_features"][data["sample_frame"]])
            paths.append(data["path_features"])
    if not actor:
        raise ConfigError(f"{data_dir}: the training split has no samples")
    return FeatureNormalizer.fit(np.concatenate(actor), np.concatenate(paths))


class _Dist:
    """Process-group facts, or a single process."""

    def __init__(self) -> None:
        self.world_size = int(os.environ.get("WORLD_SIZE", "1"))
        self.rank = int(os.environ.get("RANK", "0"))
        self.local_rank = int(os.environ.get("LOCAL_RANK", "0"))
        self.enabled = self.world_size > 1
        if torch.cuda.is_available():
            self.device = torch.device("cuda", self.local_rank)
            torch.cuda.set_device(self.device)
        else:
            self.device = torch.device("cpu")
        if self.enabled and not dist.is_initialized():
            dist.init_process_group("nccl" if self.device.type == "cuda" else "gloo")

    @property
    def main(self) -> bool:
        return self.rank == 0

    def barrier(self) -> None:
        if self.enabled:
            dist.barrier()

    def close(self) -> None:
        if self.enabled and dist.is_initialized():
            dist.destroy_process_group()


def _lr_at(step: int, cfg: TrainConfig) -> float:
    return cfg.learning_rate * cfg.decay_rate ** (step // cfg.decay_steps)


class _Task:
    """What one model kind trains on and how (the loop in :func:`train` is shared)."""

    kind = "lon"
    unit = "samples"

    def __init__(self, config: ModelConfig, stopped_weight: float, moving_speed_mps: float):
        self.config = config
        self.stopped_weight = stopped_weight
        self.moving_speed_mps = moving_speed_mps

    def build(self) -> torch.nn.Module:
        return LaneOccupancyNet(self.config)

    def dataset(
        self, shards: list[tuple[Path, int]], normalizer: FeatureNormalizer
    ) -> ShardSamples | FrameSamples:
        return ShardSamples(shards, normalizer, self.stopped_weight, self.moving_speed_mps)

    def loss(self, model: torch.nn.Module, batch: list[torch.Tensor]) -> torch.Tensor:
        raster, feats, labels, weight = batch
        return masked_bce(model(_channels_last(raster), feats), labels, weight)

    def validate_batch(
        self, model: torch.nn.Module, batch: list[torch.Tensor]
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Per-part sums (R,) and their weights (R,) of one validation batch."""
        raster, feats, labels, weight = batch
        logits = model(_channels_last(raster), feats)
        mask = (labels >= 0).to(logits.dtype) * weight.view(-1, 1, 1)
        bce = torch.nn.functional.binary_cross_entropy_with_logits(
            logits, labels.clamp(min=0).to(logits.dtype), reduction="none"
        )
        return (bce * mask).sum(dim=(0, 2)), mask.sum(dim=(0, 2))

    def total(self, sums: torch.Tensor, counts: torch.Tensor) -> tuple[float, list[float]]:
        by_h = (sums / counts.clamp(min=1e-9)).tolist()
        return float(sums.sum() / counts.sum().clamp(min=1e-9)), by_h


class _MTPTask(_Task):
    kind = "mtp"
    unit = "frames"
    config: MTPConfig  # type: ignore[assignment]

    def __init__(
        self,
        config: MTPConfig,
        stopped_weight: float,
        moving_speed_mps: float,
        horizons_s: tuple[float, ...],
    ):
        super().__init__(config, stopped_weight, moving_speed_mps)  # type: ignore[arg-type]
        self.horizon_steps = [round(h / config.dt_s) - 1 for h in horizons_s]

    def build(self) -> torch.nn.Module:
        return MTPNet(self.config)

    def dataset(
        self, shards: list[tuple[Path, int]], normalizer: FeatureNormalizer
    ) -> ShardSamples | FrameSamples:
        return FrameSamples(
            shards,
            normalizer,
            self.config.num_steps,
            self.stopped_weight,
            self.moving_speed_mps,
        )

    def loss(self, model: torch.nn.Module, batch: list[torch.Tensor]) -> torch.Tensor:
        raster, feats, future, valid, weight = batch
        raw, logits = model(_channels_last(raster), feats)
        return mtp_loss(raw, logits, future, valid, self.config, weight)[0]

    def validate_batch(
        self, model: torch.nn.Module, batch: list[torch.Tensor]
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Sums of [loss, minFDE at each horizon] and their counts."""
        raster, feats, future, valid, weight = batch
        raw, logits = model(_channels_last(raster), feats)
        loss = mtp_loss(raw, logits, future, valid, self.config, weight)[0]
        n = weight.sum()
        mean = decode(raw, self.config)[0]
        sums, counts = [loss * n], [n]
        for step in self.horizon_steps:
            ok = valid[:, step]
            fde = torch.linalg.norm(mean[:, :, step] - future[:, None, step], dim=-1).amin(1)
            sums.append(fde[ok].sum())
            counts.append(ok.sum().to(fde.dtype))
        return torch.stack(sums), torch.stack(counts)

    def total(self, sums: torch.Tensor, counts: torch.Tensor) -> tuple[float, list[float]]:
        parts = (sums / counts.clamp(min=1e-9)).tolist()
        return float(parts[0]), parts[1:]


def _channels_last(raster: torch.Tensor) -> torch.Tensor:
    return raster.contiguous(memory_format=torch.channels_last)


def _validate(
    task: _Task,
    model: torch.nn.Module,
    loader: torch.utils.data.DataLoader,
    device: torch.device,
) -> tuple[float, list[float]]:
    model.eval()
    sums: torch.Tensor | None = None
    counts: torch.Tensor | None = None
    with torch.inference_mode():
        for batch in loader:
            s, c = task.validate_batch(model, [b.to(device) for b in batch])
            s, c = s.double().cpu(), c.double().cpu()
            sums = s if sums is None else sums + s
            counts = c if counts is None else counts + c
    model.train()
    if sums is None or counts is None:
        return float("nan"), []
    return task.total(sums, counts)


def _write_curves(log_path: Path, png_path: Path, title: str, ylabel: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = list(csv.DictReader(log_path.open()))
    if not rows:
        return
    steps = [int(r["step"]) for r in rows]
    train = [float(r["train_loss"]) if r["train_loss"] else math.nan for r in rows]
    val_rows = [(int(r["step"]), float(r["val_loss"])) for r in rows if r["val_loss"]]
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(steps, train, label="train (running mean)", lw=1)
    if val_rows:
        ax.plot(*zip(*val_rows, strict=True), "o-", label="validation", lw=1.5)
    ax.set_xlabel("step")
    ax.set_ylabel(ylabel)
    ax.set_title(f"{title} training ({log_path.parent.name})")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    write_png_atomic(fig, png_path, dpi=120)
    plt.close(fig)


def _truncate_log(log_path: Path, step: int) -> None:
    """Drop log rows after ``step`` (written by a killed run after its last checkpoint)."""
    if not log_path.exists():
        return
    rows = [r for r in csv.DictReader(log_path.open()) if int(r["step"]) <= step]
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=LOG_FIELDS)
    writer.writeheader()
    writer.writerows(rows)
    write_text_atomic(log_path, buf.getvalue())


def train(
    data_dir: str | os.PathLike[str],
    out_dir: str | os.PathLike[str],
    preset: str = "lite",
    steps: int | None = None,
    resume: bool = False,
    workers: int = 0,
    seed: int = 0,
    train_config: TrainConfig | None = None,
    progress: bool = True,
    model: str = "lon",
) -> TrainResult:
    """Train LaneOccupancyNet (``model="lon"``) or MTP (``"mtp"``) on a sample dataset.

    See the module docstring for what the run folder holds.
    """
    if model not in MODELS:
        raise ConfigError(f"model must be one of {MODELS}, got {model!r}")
    presets: dict[str, tuple[Any, TrainConfig]] = PRESETS if model == "lon" else MTP_PRESETS
    if preset not in presets:
        raise ConfigError(f"preset must be one of {sorted(presets)}, got {preset!r}")
    model_cfg, default_train = presets[preset]
    cfg = train_config or default_train
    if steps is not None:
        cfg = replace(cfg, steps=steps)
    manifest = load_manifest(data_dir)
    moving = float(manifest["config"]["moving_speed_mps"])
    task: _Task
    if model == "lon":
        task = _Task(model_cfg, cfg.stopped_weight, moving)
    else:
        if abs(model_cfg.dt_s - FUTURE_DT_S) > 1e-9:
            raise ConfigError(f"MTP dt_s must be the shards' future step {FUTURE_DT_S}")
        if model_cfg.horizon_s > max(manifest["config"]["horizons_s"]) + 1e-9:
            raise ConfigError(f"{data_dir}: futures are shorter than MTP's horizon_s")
        task = _MTPTask(
            model_cfg, cfg.stopped_weight, moving, tuple(manifest["config"]["horizons_s"])
        )
    if manifest["config"]["raster"] != model_cfg.raster:
        raise ConfigError(
            f"{data_dir}: samples have {manifest['config']['raster']!r} rasters, the "
            f"{preset!r} preset reads {model_cfg.raster!r}"
        )
    run = Path(out_dir)
    ckpt_dir = run / "checkpoints"
    latest = ckpt_dir / "latest.pt"
    log_path = run / "log.csv"
    world = _Dist()
    torch.manual_seed(seed)
    if world.device.type == "cpu":
        # An explicit OMP_NUM_THREADS wins (a shared machine); else the cores split over ranks.
        threads = int(os.environ.get("OMP_NUM_THREADS", "0") or 0)
        torch.set_num_threads(threads or max(1, (os.cpu_count() or 1) // world.world_size))

    start_step = 0
    payload: dict[str, Any] | None = None
    if resume and latest.exists():
        payload = read_checkpoint(latest, task.kind)
        normalizer = FeatureNormalizer.from_arrays(
            {k: v.numpy() for k, v in payload["normalizer"].items()}
        )
        start_step = int(payload["extra"]["step"])
    else:
        if run.exists() and latest.exists() and not resume:
            raise ConfigError(f"{run}: already holds a run; pass --resume or use a new folder")
        normalizer = fit_normalizer(data_dir)

    net = task.build().to(world.device)
    net = net.to(memory_format=torch.channels_last)  # type: ignore[call-overload]
    optimizer = torch.optim.Adam(
        net.parameters(), lr=_lr_at(start_step, cfg), weight_decay=cfg.weight_decay
    )
    if payload is not None:
        load_state(latest, net, payload["state_dict"])
        try:
            optimizer.load_state_dict(payload["extra"]["optimizer"])
        except (KeyError, ValueError) as exc:
            raise CheckpointError(f"{latest}: bad optimizer state ({exc})") from None
        torch.set_rng_state(payload["extra"]["rng"])
        _truncate_log(log_path, start_step)
    ddp_model: torch.nn.Module = net
    if world.enabled:
        ddp_model = torch.nn.parallel.DistributedDataParallel(
            net, device_ids=[world.local_rank] if world.device.type == "cuda" else None
        )

    train_shards = list(shard_paths(data_dir, "train", task.unit))
    train_set = task.dataset(train_shards, normalizer)
    val_shards = list(shard_paths(data_dir, "val", task.unit))
    val_set = task.dataset(val_shards, normalizer) if val_shards else None
    remaining = max(0, cfg.steps - start_step)
    sampler = StepBatches(
        [n for _, n in train_shards],
        cfg.batch_size,
        seed=seed,
        start_step=start_step,
        rank=world.rank,
        world_size=world.world_size,
        num_steps=remaining,
    )
    # Own generators: a DataLoader iterator otherwise draws from the global RNG (dropout's),
    # and a resumed run would then diverge from an uninterrupted one.
    loader = torch.utils.data.DataLoader(
        train_set,
        batch_sampler=sampler,
        num_workers=workers,
        persistent_workers=workers > 0,
        pin_memory=world.device.type == "cuda",
        generator=torch.Generator().manual_seed(seed),
    )
    val_loader = None
    if val_set is not None and world.main:
        n_val = min(len(val_set), VAL_MAX_SAMPLES)
        val_loader = torch.utils.data.DataLoader(
            torch.utils.data.Subset(
                val_set,
                np.linspace(0, len(val_set) - 1, n_val).astype(int).tolist(),
            ),
            batch_size=128,
            num_workers=0,
            generator=torch.Generator().manual_seed(seed),
        )

    run.mkdir(parents=True, exist_ok=True)
    if world.main and not log_path.exists():
        write_text_atomic(log_path, ",".join(LOG_FIELDS) + "\n")
        write_text_atomic(
            run / "config.json",
            json.dumps(
                {
                    "model_kind": task.kind,
                    "preset": preset,
                    "model": asdict(model_cfg),
                    "train": asdict(cfg),
                    "data": str(data_dir),
                    "seed": seed,
                },
                indent=2,
            ),
        )
    elapsed_before = float(payload["extra"].get("elapsed_s", 0.0)) if payload else 0.0
    t_start = time.perf_counter()
    t_window = t_start
    running, window = 0.0, 0
    step = start_step
    val_loss = float("nan")
    bar = tqdm(
        total=cfg.steps,
        initial=start_step,
        desc="train",
        unit="step",
        disable=not (progress and world.main),
    )

    def save(step_now: int) -> None:
        extra = {
            "step": step_now,
            "optimizer": optimizer.state_dict(),
            "rng": torch.get_rng_state(),
            "elapsed_s": elapsed_before + time.perf_counter() - t_start,
            "preset": preset,
        }
        save_checkpoint(latest, task.kind, net, model_cfg, normalizer, extra)

    for batch in loader:
        lr = _lr_at(step, cfg)
        for group in optimizer.param_groups:
            group["lr"] = lr
        loss = task.loss(ddp_model, [b.to(world.device) for b in batch])
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(net.parameters(), cfg.grad_clip)
        optimizer.step()
        step += 1
        running += float(loss.detach())
        window += 1
        bar.update()
        log_now = step % cfg.log_every == 0 or step == cfg.steps
        val_now = val_loader is not None and (step % cfg.val_every == 0 or step == cfg.steps)
        if world.main and (log_now or val_now):
            by_h: list[float] = []
            if val_now and val_loader is not None:
                val_loss, by_h = _validate(task, net, val_loader, world.device)
            now = time.perf_counter()
            rate = window * cfg.batch_size * world.world_size / max(now - t_window, 1e-9)
            row = {
                "step": step,
                "lr": f"{lr:.3g}",
                "train_loss": f"{running / max(window, 1):.5f}",
                "val_loss": f"{val_loss:.5f}" if val_now else "",
                "val_loss_by_horizon": " ".join(f"{v:.5f}" for v in by_h),
                "samples_per_s": f"{rate:.1f}",
                "elapsed_s": f"{elapsed_before + now - t_start:.1f}",
            }
            with log_path.open("a", newline="") as f:
                csv.DictWriter(f, fieldnames=LOG_FIELDS).writerow(row)
            bar.set_postfix(loss=row["train_loss"], val=row["val_loss"] or "-")
            running, window, t_window = 0.0, 0, now
        if world.main and (step % cfg.checkpoint_every == 0 or step == cfg.steps):
            save(step)
    bar.close()
    world.barrier()
    elapsed = elapsed_before + time.perf_counter() - t_start
    done_steps = step - start_step
    rate = done_steps * cfg.batch_size * world.world_size / max(time.perf_counter() - t_start, 1e-9)
    if world.main:
        if math.isnan(val_loss) and val_loader is not None:
            val_loss, _ = _validate(task, net, val_loader, world.device)
        if task.kind == "lon":
            _write_curves(log_path, run / "curves.png", "LaneOccupancyNet", "masked BCE")
        else:
            _write_curves(log_path, run / "curves.png", "MTP", "Gaussian NLL + mode CE")
        card = {
            "model_kind": task.kind,
            "preset": preset,
            "steps": step,
            "train_config": asdict(cfg),
            "data": str(data_dir),
            "train_scenes": len(train_shards),
            "val_scenes": len(val_shards),
            "val_loss": val_loss,
            "elapsed_s": round(elapsed, 1),
        }
        save_checkpoint(run / "model.pt", task.kind, net, model_cfg, normalizer, {"card": card})
    world.close()
    return TrainResult(run, step, val_loss, elapsed, rate)
