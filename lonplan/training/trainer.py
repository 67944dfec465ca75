"""Training of LaneOccupancyNet, resumable and distributed.

Adam with the paper's staircase schedule, validation, logs, atomic checkpoints, exact
resume, and DistributedDataParallel under ``torchrun``.

``lonplan train --data DIR --preset lite|paper --steps N --out RUN_DIR [--resume]`` writes:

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
    TRAIN_LITE,
    TRAIN_PAPER,
    ModelConfig,
    TrainConfig,
)
from lonplan.errors import CheckpointError, ConfigError
from lonplan.features import FeatureNormalizer
from lonplan.io.atomic import atomic_path, write_text_atomic
from lonplan.models.checkpoint import load_state, read_checkpoint, save_checkpoint
from lonplan.models.lon import LaneOccupancyNet, masked_bce
from lonplan.training.loader import ShardSamples, StepBatches
from lonplan.training.samples import load_manifest, shard_paths

PRESETS: dict[str, tuple[ModelConfig, TrainConfig]] = {
    "lite": (MODEL_LITE, TRAIN_LITE),
    "paper": (MODEL_PAPER, TRAIN_PAPER),
}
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


def _validate(
    model: torch.nn.Module, loader: torch.utils.data.DataLoader, device: torch.device
) -> tuple[float, list[float]]:
    model.eval()
    loss_sum = None
    count = None
    with torch.inference_mode():
        for raster, feats, labels, weight in loader:
            logits = model(raster.to(device, memory_format=torch.channels_last), feats.to(device))
            labels = labels.to(device)
            mask = (labels >= 0).to(logits.dtype) * weight.to(device).view(-1, 1, 1)
            bce = torch.nn.functional.binary_cross_entropy_with_logits(
                logits, labels.clamp(min=0).to(logits.dtype), reduction="none"
            )
            per_h = (bce * mask).sum(dim=(0, 2)).double().cpu()
            cnt = mask.sum(dim=(0, 2)).double().cpu()
            loss_sum = per_h if loss_sum is None else loss_sum + per_h
            count = cnt if count is None else count + cnt
    model.train()
    if loss_sum is None or count is None:
        return float("nan"), []
    by_h = (loss_sum / count.clamp(min=1e-9)).tolist()
    return float(loss_sum.sum() / count.sum().clamp(min=1e-9)), by_h


def _write_curves(log_path: Path, png_path: Path) -> None:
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
    ax.set_ylabel("masked BCE")
    ax.set_title(f"LaneOccupancyNet training ({log_path.parent.name})")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    with atomic_path(png_path) as tmp:
        fig.savefig(tmp, format="png", dpi=120)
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
) -> TrainResult:
    """Train LaneOccupancyNet on a sample dataset (see the module docstring)."""
    if preset not in PRESETS:
        raise ConfigError(f"preset must be one of {sorted(PRESETS)}, got {preset!r}")
    model_cfg, default_train = PRESETS[preset]
    cfg = train_config or default_train
    if steps is not None:
        cfg = replace(cfg, steps=steps)
    manifest = load_manifest(data_dir)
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
        torch.set_num_threads(max(1, (os.cpu_count() or 1) // world.world_size))

    start_step = 0
    payload: dict[str, Any] | None = None
    if resume and latest.exists():
        payload = read_checkpoint(latest, "lon")
        normalizer = FeatureNormalizer.from_arrays(
            {k: v.numpy() for k, v in payload["normalizer"].items()}
        )
        start_step = int(payload["extra"]["step"])
    else:
        if run.exists() and latest.exists() and not resume:
            raise ConfigError(f"{run}: already holds a run; pass --resume or use a new folder")
        normalizer = fit_normalizer(data_dir)

    model = LaneOccupancyNet(model_cfg).to(world.device)
    model = model.to(memory_format=torch.channels_last)  # type: ignore[call-overload]
    optimizer = torch.optim.Adam(
        model.parameters(), lr=_lr_at(start_step, cfg), weight_decay=cfg.weight_decay
    )
    if payload is not None:
        load_state(latest, model, payload["state_dict"])
        try:
            optimizer.load_state_dict(payload["extra"]["optimizer"])
        except (KeyError, ValueError) as exc:
            raise CheckpointError(f"{latest}: bad optimizer state ({exc})") from None
        torch.set_rng_state(payload["extra"]["rng"])
        _truncate_log(log_path, start_step)
    ddp_model: torch.nn.Module = model
    if world.enabled:
        ddp_model = torch.nn.parallel.DistributedDataParallel(
            model, device_ids=[world.local_rank] if world.device.type == "cuda" else None
        )

    moving = float(manifest["config"]["moving_speed_mps"])
    train_set = ShardSamples(shard_paths(data_dir, "train"), normalizer, cfg.stopped_weight, moving)
    val_shards = shard_paths(data_dir, "val")
    val_set = (
        ShardSamples(val_shards, normalizer, cfg.stopped_weight, moving) if val_shards else None
    )
    remaining = max(0, cfg.steps - start_step)
    sampler = StepBatches(
        train_set.counts.tolist(),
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
                val_set, np.linspace(0, len(val_set) - 1, n_val).astype(int).tolist()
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
        save_checkpoint(latest, "lon", model, model_cfg, normalizer, extra)

    for raster, feats, labels, weight in loader:
        lr = _lr_at(step, cfg)
        for group in optimizer.param_groups:
            group["lr"] = lr
        logits = ddp_model(
            raster.to(world.device, memory_format=torch.channels_last), feats.to(world.device)
        )
        loss = masked_bce(logits, labels.to(world.device), weight.to(world.device))
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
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
                val_loss, by_h = _validate(model, val_loader, world.device)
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
            val_loss, _ = _validate(model, val_loader, world.device)
        _write_curves(log_path, run / "curves.png")
        card = {
            "preset": preset,
            "steps": step,
            "train_config": asdict(cfg),
            "data": str(data_dir),
            "train_scenes": len(shard_paths(data_dir, "train")),
            "val_scenes": len(val_shards),
            "val_loss": val_loss,
            "elapsed_s": round(elapsed, 1),
        }
        save_checkpoint(run / "model.pt", "lon", model, model_cfg, normalizer, {"card": card})
    world.close()
    return TrainResult(run, step, val_loss, elapsed, rate)
