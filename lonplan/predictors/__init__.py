"""Predictor outputs shared by every method: trajectory mixtures (MTP, UKF, constant velocity)."""

from lonplan.predictors.mixture import TrajectoryMixture

__all__ = ["TrajectoryMixture"]
