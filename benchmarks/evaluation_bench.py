"""Evaluation throughput: actor-frames per second of ``evaluate_scene`` per method.

For each real source and each method (LON, MTP, UKF, constant velocity), the evaluation of
the source's actor-frames (the paper's selection at a 6 s horizon, which every real sample
allows, at most ``frames`` of them evenly spread) is timed end to end as
:func:`lonplan.evaluation.runner.evaluate_scene` runs it: the method's predictions at each
step, its 150 x 150 grid (Monte Carlo with N = 1000 samples for mixtures, lane-cell
rasterization for LON), the ground truth and per-second footprints, and every metric.
A row ``scoring`` times the same with a predictor that predicts nothing, i.e. what the
selection, the ground truth and the metrics cost by themselves. The model loads in the
warm-up run, not in the timed ones. There is no reference implementation: the table's
reference column is empty and the notes give actor-frames per second.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from functools import partial
from typing import Any

from benchmarks.common import Settings, case_name, real_sources
from benchmarks.harness import Row, measure
from lonplan.errors import CheckpointError
from lonplan.evaluation.runner import EvaluationConfig, evaluate_scene, select_actor_frames
from lonplan.predictors.registry import Predictor, get_predictor
from lonplan.scene import Scene

NAME = "evaluation"
HORIZON_S = 6.0
MC_SAMPLES = 1000
METHODS = ("lon", "mtp", "ukf", "cv")


class _NoPrediction(Predictor):
    """Predicts nothing: every actor-frame is scored on an all-zero grid."""

    name = "scoring"

    def predict_all(
        self,
        scene: Scene,
        t_index: int,
        actor_ids: Sequence[str] | None = None,
        horizon_s: float = 9.0,
    ) -> dict[str, Any]:
        return {}


def _evaluate(scene: Scene, config: EvaluationConfig, predictor: Predictor) -> int:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        part = evaluate_scene(scene, config, {config.methods[0]: predictor})
    return part.scores.num_frames


def run(settings: Settings, log: list[str]) -> list[Row]:
    """One row per source and method; notes in ``log`` for methods that cannot run."""
    frames = 4 if settings.quick else 12
    sources, skipped = real_sources(settings.data_dir)
    log.extend(skipped)
    predictors: dict[str, Predictor] = {m: get_predictor(m) for m in METHODS}
    predictors["scoring"] = _NoPrediction()
    unavailable: set[str] = set()
    rows = []
    for source in sources:
        scene = source.read()
        for method, predictor in predictors.items():
            if method in unavailable:
                continue
            # The "scoring" row runs under a registered name; its predictor answers nothing.
            config = EvaluationConfig(
                horizon_s=HORIZON_S,
                methods=("cv" if method == "scoring" else method,),
                mc_samples=MC_SAMPLES,
                max_frames_per_scene=frames,
                heatmap_frames_per_scene=0,
            )
            if not select_actor_frames(scene, config):
                log.append(f"{NAME}: {case_name(source)} has no actor-frame at {HORIZON_S} s")
                break
            try:
                timing, count = measure(
                    partial(_evaluate, scene, config, predictor), settings.lonplan
                )
            except CheckpointError as exc:
                unavailable.add(method)
                log.append(f"{NAME}: {method} skipped ({exc})")
                continue
            per_s = count / timing.median_s if timing.median_s > 0 else float("nan")
            rows.append(
                Row(
                    benchmark=NAME,
                    case=f"{case_name(source)}:{method}",
                    unit="ms / actor-frame",
                    items=count,
                    scale=1e3,
                    lonplan=timing,
                    reference=None,
                    check="",
                    notes={
                        "method": method,
                        "actor_frames": count,
                        "actor_frames_per_s": per_s,
                        "horizon_s": HORIZON_S,
                        "mc_samples": MC_SAMPLES,
                        "grid": "150 x 150 cells of 1 m, actor-centred",
                    },
                )
            )
    return rows
