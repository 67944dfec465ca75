"""Trajectory mixtures: M modes of T future steps, each a 2D Gaussian, with mode probabilities.

What MTP, the UKF (M = 1) and constant velocity (M = 1, zero covariance allowed) predict;
the Monte Carlo grid rasterizer turns it into spatial occupancy (DESIGN section 8).

Shapes: M modes, T future steps. World frame, metres, seconds after the current step.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from lonplan.geometry import FloatArray


@dataclass(frozen=True, eq=False)
class TrajectoryMixture:
    """An actor's predicted future positions as a Gaussian mixture per step.

    Attributes:
        actor_id / t_index: the actor-frame.
        times_s: (T,) strictly increasing times after the current step (> 0).
        mean_m: (M, T, 2) mean position of each mode at each step.
        cov_m2: (M, T, 2, 2) symmetric positive semi-definite covariances.
        mode_prob: (M,) mode probabilities, summing to 1.
        start_xy_m: (2,) the actor's current position.
        start_heading_rad: the actor's current heading.
        length_m / width_m: footprint size used for swept occupancy.
    """

    actor_id: str
    t_index: int
    times_s: FloatArray = field(repr=False)
    mean_m: FloatArray = field(repr=False)
    cov_m2: FloatArray = field(repr=False)
    mode_prob: FloatArray
    start_xy_m: FloatArray
    start_heading_rad: float
    length_m: float
    width_m: float

    def __post_init__(self) -> None:
        t = len(self.times_s)
        m = len(self.mode_prob)
        checks = {
            "times_s": (np.shape(self.times_s), (t,)),
            "mean_m": (np.shape(self.mean_m), (m, t, 2)),
            "cov_m2": (np.shape(self.cov_m2), (m, t, 2, 2)),
            "start_xy_m": (np.shape(self.start_xy_m), (2,)),
        }
        for name, (got, want) in checks.items():
            if got != want:
                raise ValueError(f"TrajectoryMixture.{name} must have shape {want}, got {got}")
        arrays = (self.times_s, self.mean_m, self.cov_m2, self.mode_prob, self.start_xy_m)
        if not all(np.isfinite(a).all() for a in arrays):
            raise ValueError(f"TrajectoryMixture for {self.actor_id!r} has NaN or infinite values")
        if t and ((np.diff(self.times_s) <= 0).any() or self.times_s[0] <= 0):
            raise ValueError("TrajectoryMixture.times_s must be positive and strictly increasing")
        if (self.mode_prob < 0).any() or abs(float(self.mode_prob.sum()) - 1.0) > 1e-6:
            raise ValueError(f"TrajectoryMixture.mode_prob must sum to 1, got {self.mode_prob}")
        if not np.allclose(self.cov_m2, np.swapaxes(self.cov_m2, -1, -2), atol=1e-9):
            raise ValueError("TrajectoryMixture.cov_m2 must be symmetric")
        if m and t and (np.linalg.eigvalsh(self.cov_m2).min() < -1e-9):
            raise ValueError("TrajectoryMixture.cov_m2 must be positive semi-definite")

    @property
    def num_modes(self) -> int:
        """M."""
        return len(self.mode_prob)
