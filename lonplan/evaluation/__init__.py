"""Evaluation of occupancy predictions: the paper's metrics and scene-level bootstrap intervals.

Everything here works on plain numpy arrays (predicted grids p, ground-truth grids z, values
per actor-frame), so every predictor is scored by the same code.
"""

from lonplan.evaluation.metrics import (
    ActorFrameSet,
    ArcGeometry,
    BootstrapInterval,
    Calibration,
    OccupancyLikelihoods,
    PercentileBands,
    arc_profiles,
    average_precision,
    calibration,
    count_modes,
    occupancy_likelihoods,
    percentile_bands,
    positive_likelihood_per_second,
    pr_auc,
    scene_bootstrap,
    soft_iou,
    split_actor_frames,
    split_by_intersection,
)

__all__ = [
    "ActorFrameSet",
    "ArcGeometry",
    "BootstrapInterval",
    "Calibration",
    "OccupancyLikelihoods",
    "PercentileBands",
    "arc_profiles",
    "average_precision",
    "calibration",
    "count_modes",
    "occupancy_likelihoods",
    "percentile_bands",
    "positive_likelihood_per_second",
    "pr_auc",
    "scene_bootstrap",
    "soft_iou",
    "split_actor_frames",
    "split_by_intersection",
]
