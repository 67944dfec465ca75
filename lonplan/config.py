"""Frozen configuration dataclasses, with the paper's values as named presets.

Every stage reads its parameters from one of these; none takes loose keyword soups or
``dict[str, Any]``. ``PATHS_PAPER`` holds the values of paper section III-A.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from lonplan.errors import ConfigError


def _require(ok: bool, message: str) -> None:
    if not ok:
        raise ConfigError(message)


@dataclass(frozen=True)
class PathConfig:
    """Candidate lane paths and their cells (paper III-A, DESIGN section 4).

    Attributes:
        search_radius_m: lanes whose polygon lies within this distance of the actor's center
            start a candidate path (paper: 2 m).
        num_cells: cells per path, K (paper: 40).
        cell_length_m: arc length of one cell along the path's centerline (paper: 4.8 m).
        max_heading_diff_rad: a start lane whose direction at the actor's projection differs
            from the actor's heading by more than this is skipped (unless that leaves none).
        max_paths: cap on the number of paths per actor, so dense lane graphs stay bounded.
        vertices_per_cell_side: polygon vertices per cell side along the arc (curved cells).
    """

    search_radius_m: float = 2.0
    num_cells: int = 40
    cell_length_m: float = 4.8
    max_heading_diff_rad: float = math.pi / 2
    max_paths: int = 64
    vertices_per_cell_side: int = 5

    def __post_init__(self) -> None:
        _require(
            self.search_radius_m > 0, f"search_radius_m must be > 0, got {self.search_radius_m}"
        )
        _require(self.num_cells >= 1, f"num_cells must be >= 1, got {self.num_cells}")
        _require(self.cell_length_m > 0, f"cell_length_m must be > 0, got {self.cell_length_m}")
        _require(
            0 < self.max_heading_diff_rad <= math.pi,
            f"max_heading_diff_rad must be in (0, pi], got {self.max_heading_diff_rad}",
        )
        _require(self.max_paths >= 1, f"max_paths must be >= 1, got {self.max_paths}")
        _require(
            self.vertices_per_cell_side >= 2,
            f"vertices_per_cell_side must be >= 2, got {self.vertices_per_cell_side}",
        )

    @property
    def path_length_m(self) -> float:
        """Arc length covered by the K cells (192 m with the paper's values)."""
        return self.num_cells * self.cell_length_m


PATHS_PAPER = PathConfig()

HORIZONS_S: tuple[float, ...] = (3.0, 6.0, 9.0)
"""Prediction horizons of the paper (one model predicts all three)."""
