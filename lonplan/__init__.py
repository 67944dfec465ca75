"""lonplan: lane occupancy prediction (LaneOccupancyNet, ICRA 2020) for planners.

The public face; see DESIGN.md for the data flow.
"""

from lonplan.config import HORIZONS_S, PATHS_PAPER, PathConfig

# The function shadows its module's name in the package (import lonplan.costmap's names with
# ``from lonplan.costmap import ...``); it needs no torch, so it is imported eagerly.
from lonplan.costmap import CostMap, costmap
from lonplan.errors import (
    CheckpointError,
    ConfigError,
    DataFormatError,
    LonplanError,
    MapError,
    MapWarning,
    SceneError,
    SceneWarning,
)
from lonplan.io import find_sources, iter_scenes, load_scenes
from lonplan.labels import occupancy_labels
from lonplan.map import Lane, LaneKind, LaneMap
from lonplan.paths import LanePath, candidate_paths
from lonplan.predictors import PathOccupancy, TrajectoryMixture
from lonplan.predictors.path_occupancy import ActorState
from lonplan.scene import ActorKind, Scene, Track
from lonplan.search import ActorPath, most_likely_paths
from lonplan.timing import TimedTrajectory

__version__ = "0.1.0"

_LAZY = {"load_model", "predict", "predict_all"}  # torch-backed: imported on first use


# The planner (osqp, scipy.spatial: ~0.7 s to import) on first use as well.
_LAZY_PLANNING = {"plan", "PlanConfig", "PlanResult", "PlanStatus"}


def __getattr__(name: str) -> object:
    if name in _LAZY:
        from lonplan.models import inference

        return getattr(inference, name)
    if name in _LAZY_PLANNING:
        from lonplan import planning

        return getattr(planning, name)
    raise AttributeError(f"module 'lonplan' has no attribute {name!r}")


__all__ = [
    "HORIZONS_S",
    "PATHS_PAPER",
    "ActorKind",
    "ActorPath",
    "ActorState",
    "CheckpointError",
    "ConfigError",
    "CostMap",
    "DataFormatError",
    "Lane",
    "LaneKind",
    "LaneMap",
    "LanePath",
    "LonplanError",
    "MapError",
    "MapWarning",
    "PathConfig",
    "PathOccupancy",
    "PlanConfig",
    "PlanResult",
    "PlanStatus",
    "Scene",
    "SceneError",
    "SceneWarning",
    "TimedTrajectory",
    "Track",
    "TrajectoryMixture",
    "candidate_paths",
    "costmap",
    "find_sources",
    "iter_scenes",
    "load_model",
    "load_scenes",
    "most_likely_paths",
    "occupancy_labels",
    "plan",
    "predict",
    "predict_all",
]
