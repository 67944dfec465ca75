"""Path occupancy: an actor's candidate paths with a probability per cell (what LON predicts).

Shapes: P paths, K cells, R horizons.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from lonplan.geometry import FloatArray
from lonplan.paths import LanePath


@dataclass(frozen=True, eq=False)
class PathOccupancy:
    """An actor's predicted occupancy along its candidate paths at one horizon.

    Attributes:
        actor_id / t_index: the actor-frame.
        horizon_s: the horizon of ``p``.
        paths: (P,) candidate paths.
        p: (P, K) occupancy probability of each cell within the horizon, shared cells
            averaged over their paths; 0 for invalid cells.
        p_by_horizon: (P, R, K) the same for every horizon the model predicts.
        horizons_s: (R,) those horizons.
        cell_keys: (P, K) cell identities (shared between paths).
        cell_valid: (P, K) False past dead ends.
    """

    actor_id: str
    t_index: int
    horizon_s: float
    paths: tuple[LanePath, ...]
    p: FloatArray = field(repr=False)
    p_by_horizon: FloatArray = field(repr=False)
    horizons_s: tuple[float, ...]
    cell_keys: npt.NDArray[np.int64] = field(repr=False)
    cell_valid: npt.NDArray[np.bool_] = field(repr=False)

    def __post_init__(self) -> None:
        shape = (len(self.paths), self.p.shape[1] if self.p.ndim == 2 else -1)
        for name in ("p", "cell_keys", "cell_valid"):
            got = getattr(self, name).shape
            if got != shape:
                raise ValueError(f"PathOccupancy.{name} must have shape {shape}, got {got}")
        if not np.isfinite(self.p).all() or (self.p < 0).any() or (self.p > 1).any():
            raise ValueError("PathOccupancy.p must be finite probabilities in [0, 1]")

    def unique_cells(self) -> dict[int, float]:
        """cell_key -> probability, over the valid cells."""
        keys = self.cell_keys[self.cell_valid]
        return dict(zip(keys.tolist(), self.p[self.cell_valid].tolist(), strict=True))
