"""HD lane maps."""

from lonplan.map.lane_map import Lane, LaneKind, LaneMap

__all__ = ["Lane", "LaneKind", "LaneMap"]
