"""Baseline predictors of the paper's evaluation: the UKF (CTRA) and constant velocity.

Both return :class:`~lonplan.predictors.TrajectoryMixture` with M = 1 per actor, the same
type MTP returns, so that the Monte Carlo grids and the metrics serve them alike.
"""

from lonplan.baselines.constant_velocity import predict_constant_velocity
from lonplan.baselines.ukf import UKFTuning, predict_ukf, scored_actor_frames, tune_ukf, ukf_nll

__all__ = [
    "UKFTuning",
    "predict_constant_velocity",
    "predict_ukf",
    "scored_actor_frames",
    "tune_ukf",
    "ukf_nll",
]
