"""Constant-velocity baseline, for planning comparisons (DESIGN sections 7 and 10).

Each actor keeps its current world-frame velocity (``Track.velocity_mps`` at ``t_index``):
mean(t) = xy(t0) + v(t0) t. The covariance is isotropic and grows linearly in standard
deviation, Sigma(t) = (sigma_growth_mps * t)^2 I, a small spread so that the Monte Carlo
grid has a footprint-wide band rather than a single line; ``sigma_growth_mps = 0`` gives a
deterministic prediction (zero covariance, which ``TrajectoryMixture`` allows).

Actors not observed at ``t_index`` are left out when ``actor_ids`` is None and raise
:class:`SceneError` when named.

Shapes: T future steps.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np

from lonplan.errors import ConfigError, SceneError
from lonplan.predictors.mixture import TrajectoryMixture
from lonplan.scene import Scene

SIGMA_GROWTH_MPS = 0.25
"""Default growth of the position standard deviation: 2.25 m at 9 s."""


def predict_constant_velocity(
    scene: Scene,
    t_index: int,
    actor_ids: Iterable[str] | None = None,
    horizon_s: float = 9.0,
    sigma_growth_mps: float = SIGMA_GROWTH_MPS,
) -> dict[str, TrajectoryMixture]:
    """Constant-velocity predictions (M = 1) of actors at ``t_index``.

    Args:
        scene: the scene.
        t_index: the current step (negative counts from the end).
        actor_ids: actors to predict; None predicts every actor observed at ``t_index``.
        horizon_s: predicted span; T = round(horizon_s / scene.dt_s) steps of ``scene.dt_s``.
        sigma_growth_mps: the position standard deviation at time t is
            ``sigma_growth_mps * t`` in every direction.

    Returns:
        Actor id -> mixture with ``mean_m`` (1,T,2), ``cov_m2`` (1,T,2,2), ``mode_prob`` [1].

    Raises:
        SceneError: a named actor is unknown or not observed at ``t_index``; the scene has a
            single step.
        ConfigError: ``horizon_s`` <= 0 or ``sigma_growth_mps`` < 0.
    """
    t = scene.check_t_index(t_index)
    if not (math.isfinite(horizon_s) and horizon_s > 0):
        raise ConfigError(f"horizon_s must be > 0, got {horizon_s}")
    if not (math.isfinite(sigma_growth_mps) and sigma_growth_mps >= 0):
        raise ConfigError(f"sigma_growth_mps must be >= 0, got {sigma_growth_mps}")
    if scene.dt_s <= 0:
        raise SceneError(f"scene {scene.scene_id!r} has a single timestep: no step to predict at")
    if actor_ids is None:
        ids = [i for i in scene.track_ids if scene.tracks[i].valid[t]]
    else:
        ids = list(actor_ids)
        for i in ids:
            if not scene.track(i).valid[t]:
                raise SceneError(
                    f"scene {scene.scene_id!r}: actor {i!r} is not observed at t_index {t}"
                )
    num_future = max(1, scene.horizon_steps(horizon_s))
    times_s = scene.dt_s * np.arange(1, num_future + 1, dtype=np.float64)
    var = (sigma_growth_mps * times_s) ** 2
    cov = var[:, None, None] * np.eye(2)  # (T,2,2), shared by all actors
    out: dict[str, TrajectoryMixture] = {}
    for i in ids:
        track = scene.tracks[i]
        xy = track.xy_m[t]
        mean = xy + times_s[:, None] * track.velocity_mps[t]
        out[i] = TrajectoryMixture(
            actor_id=i,
            t_index=t,
            times_s=times_s,
            mean_m=mean[None],
            cov_m2=cov[None],
            mode_prob=np.ones(1),
            start_xy_m=xy.copy(),
            start_heading_rad=float(track.heading_rad[t]),
            length_m=track.length_m,
            width_m=track.width_m,
        )
    return out
