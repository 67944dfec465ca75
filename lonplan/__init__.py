"""lonplan: lane occupancy prediction (LaneOccupancyNet, ICRA 2020) for planners.

The public face; see DESIGN.md for the data flow.
"""

from lonplan.config import HORIZONS_S, PATHS_PAPER, PathConfig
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
from lonplan.scene import ActorKind, Scene, Track

__version__ = "0.1.0"

__all__ = [
    "HORIZONS_S",
    "PATHS_PAPER",
    "ActorKind",
    "CheckpointError",
    "ConfigError",
    "DataFormatError",
    "Lane",
    "LaneKind",
    "LaneMap",
    "LanePath",
    "LonplanError",
    "MapError",
    "MapWarning",
    "PathConfig",
    "Scene",
    "SceneError",
    "SceneWarning",
    "Track",
    "candidate_paths",
    "find_sources",
    "iter_scenes",
    "load_scenes",
    "occupancy_labels",
]
