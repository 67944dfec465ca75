"""Learned predictors: LaneOccupancyNet and its building blocks."""

from lonplan.models.lon import LaneOccupancyNet, masked_bce

__all__ = ["LaneOccupancyNet", "masked_bce"]
