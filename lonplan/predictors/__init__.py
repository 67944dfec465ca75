"""Predictor outputs: path occupancy (LON) and trajectory mixtures (MTP, UKF, constant velocity)."""

from lonplan.predictors.mixture import TrajectoryMixture
from lonplan.predictors.path_occupancy import PathOccupancy

__all__ = ["PathOccupancy", "TrajectoryMixture"]
