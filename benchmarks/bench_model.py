"""LaneOccupancyNet on the CPU: inference paths/s and training samples/s, LITE and PAPER.

lonplan runs the network as ``predict_all`` and the trainer do: one batch, channels-last
tensors (oneDNN's fast layout for depthwise convolutions), and for inference under
``torch.inference_mode`` with the batch norms folded into the convolutions
(:func:`lonplan.models.mobilenet.fuse_batch_norms`). The reference is the straightforward
use of the same network: one forward call per path in the default (NCHW) layout under
``torch.no_grad``, batch norms as trained, for inference, and NCHW batches for training.
Both compute the same numbers (checked; for training, the weights after the same number of
steps, on fresh networks apart from the timing). Peak memory is the process's maximum
resident set size after each case (it only grows, so rows are in run order), and
``predict_all`` end to end (paths, rasters, features, network) on the real AV2 scene is
reported as a note.
"""

from __future__ import annotations

import resource
import warnings
from functools import partial

import torch

from benchmarks.common import Settings
from benchmarks.harness import Budget, Row, measure
from lonplan.config import MODEL_LITE, MODEL_PAPER, ModelConfig
from lonplan.features import ACTOR_FEATURES, PATH_FEATURES
from lonplan.models.lon import RASTER_PX, LaneOccupancyNet, masked_bce
from lonplan.models.mobilenet import fuse_batch_norms

NAME = "lon_model"
F = len(ACTOR_FEATURES) + len(PATH_FEATURES)


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _inputs(config: ModelConfig, batch: int) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(0)
    px = RASTER_PX[config.raster]
    return torch.rand(batch, 3, px, px, generator=g), torch.randn(batch, F, generator=g)


def _infer_batched(net: torch.nn.Module, x: torch.Tensor, f: torch.Tensor) -> torch.Tensor:
    with torch.inference_mode():
        return torch.sigmoid(net(x.contiguous(memory_format=torch.channels_last), f))


def _infer_one_by_one(net: torch.nn.Module, x: torch.Tensor, f: torch.Tensor) -> torch.Tensor:
    with torch.no_grad():
        return torch.cat([torch.sigmoid(net(x[i : i + 1], f[i : i + 1])) for i in range(len(x))])


def _train_step(
    net: torch.nn.Module,
    opt: torch.optim.Optimizer,
    x: torch.Tensor,
    f: torch.Tensor,
    labels: torch.Tensor,
    channels_last: bool,
) -> float:
    if channels_last:
        x = x.contiguous(memory_format=torch.channels_last)
    loss = masked_bce(net(x, f), labels)
    opt.zero_grad(set_to_none=True)
    loss.backward()
    opt.step()
    return float(loss.detach())


def _trainee(
    config: ModelConfig, channels_last: bool
) -> tuple[torch.nn.Module, torch.optim.Optimizer]:
    """A fresh network in training mode (seeded alike for both layouts) and its optimizer."""
    torch.manual_seed(1)
    net = LaneOccupancyNet(config).train()
    if channels_last:
        net = net.to(memory_format=torch.channels_last)  # type: ignore[call-overload]
    return net, torch.optim.Adam(net.parameters(), lr=1e-4)


def _same_weights_after_steps(
    config: ModelConfig, x: torch.Tensor, f: torch.Tensor, labels: torch.Tensor, steps: int = 3
) -> bool:
    """Whether both layouts give the same weights after the same number of steps.

    Checked apart from the timing, whose number of steps depends on the time budget.
    """
    nets = {layout: _trainee(config, layout) for layout in (True, False)}
    for layout, (net, opt) in nets.items():
        for _ in range(steps):
            _train_step(net, opt, x, f, labels, layout)
    a, b = (dict(net.named_parameters()) for net, _ in nets.values())
    return all(torch.allclose(a[k], b[k], atol=1e-3) for k in a)


def run(settings: Settings, log: list[str]) -> list[Row]:
    """Inference and training rows for both presets."""
    torch.manual_seed(0)
    rows = []
    budget = Budget(1, 3, 2, 6.0) if settings.quick else Budget(1, 5, 3, 15.0)
    for config in (MODEL_LITE, MODEL_PAPER):
        batch = 64 if config is MODEL_LITE else 16
        net = LaneOccupancyNet(config).eval()
        x, f = _inputs(config, batch)
        net_cl = LaneOccupancyNet(config).eval().to(memory_format=torch.channels_last)  # type: ignore[call-overload]
        net_cl.load_state_dict(net.state_dict())
        net_cl = fuse_batch_norms(net_cl)
        lon_t, ours = measure(partial(_infer_batched, net_cl, x, f), budget)
        ref_t, theirs = measure(partial(_infer_one_by_one, net, x, f), budget)
        diff = float((ours - theirs).abs().max())
        assert diff < 1e-4, f"{config.name}: batched and one-by-one inference differ by {diff}"
        rows.append(
            Row(
                benchmark=f"{NAME}_inference_{config.name}",
                case=f"{RASTER_PX[config.raster]} px, batch {batch}",
                unit="ms / path",
                items=batch,
                scale=1e3,
                lonplan=lon_t,
                reference=ref_t,
                check=f"probabilities agree (max |diff| {diff:.1e})",
                notes={
                    "paths_per_s": batch / lon_t.median_s,
                    "reference_paths_per_s": batch / ref_t.median_s,
                    "parameters": sum(p.numel() for p in net.parameters()),
                    "peak_rss_mb": _peak_rss_mb(),
                },
            )
        )
        labels = torch.randint(-1, 2, (batch, len(config.horizons_s), config.num_cells))
        step_budget = Budget(1, 3, 2, 8.0) if settings.quick else Budget(1, 5, 3, 20.0)
        lon_t, _ = measure(
            partial(_train_step, *_trainee(config, True), x, f, labels, True), step_budget
        )
        ref_t, _ = measure(
            partial(_train_step, *_trainee(config, False), x, f, labels, False), step_budget
        )
        same = _same_weights_after_steps(config, x, f, labels)
        rows.append(
            Row(
                benchmark=f"{NAME}_train_{config.name}",
                case=f"{RASTER_PX[config.raster]} px, batch {batch}",
                unit="ms / sample",
                items=batch,
                scale=1e3,
                lonplan=lon_t,
                reference=ref_t,
                check="same weights after the same steps" if same else "weights differ",
                notes={
                    "samples_per_s": batch / lon_t.median_s,
                    "reference_samples_per_s": batch / ref_t.median_s,
                    "peak_rss_mb": _peak_rss_mb(),
                },
            )
        )
        assert same, f"{config.name}: channels-last and NCHW training diverged"
    rows[0].notes.update(_predict_all_note(log))
    return rows


def _predict_all_note(log: list[str]) -> dict[str, float]:
    """End-to-end predict_all paths/s on the real AV2 scene, with the shipped model if any."""
    from lonplan.io import load_scenes
    from lonplan.models.inference import load_model, predict_all, shipped_model_path

    if not shipped_model_path().exists():
        log.append(f"{NAME}: no shipped model yet; predict_all end to end not measured")
        return {}
    from benchmarks.common import DATA_DIR

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        scene = load_scenes(DATA_DIR / "av2" / "motion_forecasting")[0]
    model = load_model()
    timing, out = measure(partial(predict_all, scene, 49, model), Budget(1, 3, 2, 10.0))
    paths = sum(len(o.paths) for o in out.values())
    return {
        "predict_all_actors": len(out),
        "predict_all_paths": paths,
        "predict_all_ms": timing.median_s * 1e3,
        "predict_all_paths_per_s": paths / timing.median_s,
        "predict_all_ms_per_actor": timing.median_s * 1e3 / max(len(out), 1),
    }
