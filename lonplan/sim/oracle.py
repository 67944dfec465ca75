"""The route oracle: each actor's true SUMO route, timed by lonplan's ruckig timing.

What it knows that the learned predictors do not: *where* every vehicle will drive (its
SUMO route, as a lane chain from its current lane, :mod:`lonplan.sim.routes`). What it does
not know: *when*. The timing is :func:`lonplan.timing.time_along`, the one that times LON's
most likely paths, with the reach of a constant speed (``s0 + v0 H``) and, as the brackets,
the two kinematic extremes: the early profile accelerates at ``early_accel_mps2`` up to the
lane's speed limit (a stopped car that sets off), the late one brakes at
``late_decel_mps2`` to a stop (a car that yields). So a vehicle waiting at a junction is
still swept into it by its early profile.

For the cost map the trajectory is handed over as a one-mode
:class:`~lonplan.predictors.mixture.TrajectoryMixture` (mean = the nominal profile at
0.1 s steps; covariance along the heading from the brackets, sigma = the larger of the
early and late offsets, 0.05 m across), and :meth:`OraclePredictor.timed` gives the timed
trajectories themselves (with their early and late profiles) for the planner's speed QP.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np

from lonplan.errors import ConfigError, SceneError
from lonplan.paths import lane_starts
from lonplan.predictors.mixture import TrajectoryMixture
from lonplan.predictors.path_occupancy import actor_state
from lonplan.predictors.registry import Prediction, Predictor
from lonplan.scene import ActorKind, Scene
from lonplan.sim.routes import project_on_polyline
from lonplan.sim.world import SumoWorld
from lonplan.timing import TimedTrajectory, time_along

_LATERAL_SIGMA_M = 0.05
_MIN_SIGMA_M = 1e-3
_SERVED = frozenset({ActorKind.VEHICLE, ActorKind.BUS, ActorKind.MOTORCYCLIST, ActorKind.CYCLIST})


class OraclePredictor(Predictor):
    """Each actor's true route from the running simulation, timed (see the module docstring).

    Args:
        world: the running simulation; its newest snapshot must be the scene's last step.
        early_accel_mps2: acceleration of the early bracket.
        late_decel_mps2: deceleration of the late bracket.
    """

    name = "oracle"

    def __init__(
        self, world: SumoWorld, early_accel_mps2: float = 1.5, late_decel_mps2: float = 2.0
    ) -> None:
        if not (early_accel_mps2 > 0 and late_decel_mps2 > 0):
            raise ConfigError("OraclePredictor: early_accel_mps2 and late_decel_mps2 must be > 0")
        self.world = world
        self.early_accel_mps2 = float(early_accel_mps2)
        self.late_decel_mps2 = float(late_decel_mps2)
        limits = [lane.speed_limit_mps or 0.0 for lane in world.lane_map.lanes.values()]
        self._top_speed_mps = max([*limits, 15.0])
        self._memo: tuple[int, int, float, dict[str, TimedTrajectory]] | None = None

    def timed(
        self,
        scene: Scene,
        t_index: int,
        actor_ids: Sequence[str] | None = None,
        horizon_s: float = 9.0,
    ) -> dict[str, TimedTrajectory]:
        """Timed true routes of the served actors (vehicles on a lane of their route)."""
        t = scene.check_t_index(t_index)
        if t != scene.num_steps - 1:
            raise SceneError("OraclePredictor: only the scene's last step (now) can be predicted")
        key = (id(scene), t, float(horizon_s))
        if self._memo is not None and self._memo[:3] == key:
            cached = self._memo[3]
            return cached if actor_ids is None else {a: cached[a] for a in actor_ids if a in cached}
        snap = self.world.last_snapshot
        if snap is None:
            return {}
        where = {vid: i for i, vid in enumerate(snap.ids)}
        out: dict[str, TimedTrajectory] = {}
        for vid, track in scene.tracks.items():
            if vid == scene.sdv_id or not track.valid[t] or track.kind not in _SERVED:
                continue
            if vid not in where:
                continue
            i = where[vid]
            traj = self._time_one(
                scene, t, vid, snap.lane_ids[i], int(snap.route_index[i]), horizon_s
            )
            if traj is not None:
                out[vid] = traj
        self._memo = (*key, out)
        return out if actor_ids is None else {a: out[a] for a in actor_ids if a in out}

    def _time_one(
        self, scene: Scene, t: int, vid: str, lane_id: str, route_index: int, horizon_s: float
    ) -> TimedTrajectory | None:
        state = actor_state(scene, vid, t)
        lane_map = self.world.lane_map
        reach_m = max(state.speed_mps, self._top_speed_mps) * horizon_s + 50.0
        chain = self.world.lane_chain(vid, lane_id, route_index, reach_m)
        if len(chain.lane_ids) == 0 or chain.length_m < 1.0:
            return None
        limits = chain.station_speed_limit_mps(lane_map)
        s0 = _project_s(chain.centerline_m, chain.stations_s_m, state.xy_m)
        v0 = max(0.0, state.speed_mps)
        h = float(horizon_s)
        v_top = float(np.nanmax(limits)) if np.isfinite(limits).any() else max(v0, 13.9)
        v_top = max(v_top, v0)
        a = self.early_accel_mps2
        t_up = (v_top - v0) / a
        early = (
            v0 * h + 0.5 * a * h * h
            if t_up >= h
            else v0 * t_up + 0.5 * a * t_up**2 + v_top * (h - t_up)
        )
        late = min(v0 * v0 / (2.0 * self.late_decel_mps2), v0 * h)
        traj = time_along(
            chain.centerline_m,
            chain.stations_s_m,
            state,
            s0 + v0 * h,
            h,
            early_s_m=s0 + early,
            late_s_m=s0 + late,
            speed_limit_mps=limits,
            actor_id=vid,
        )
        starts = lane_starts(chain.station_lane_index, chain.stations_s_m, len(chain.lane_ids))
        # The lanes, for the planner's right of way, on the trajectory's s (0 now).
        return dataclasses.replace(traj, lane_ids=chain.lane_ids, lane_start_s_m=starts - s0)

    def predict_all(
        self,
        scene: Scene,
        t_index: int,
        actor_ids: Sequence[str] | None = None,
        horizon_s: float = 9.0,
    ) -> dict[str, Prediction]:
        """The timed routes as one-mode mixtures (see the module docstring)."""
        timed = self.timed(scene, t_index, actor_ids, horizon_s)
        return {vid: as_mixture(traj, scene.check_t_index(t_index)) for vid, traj in timed.items()}


def as_mixture(traj: TimedTrajectory, t_index: int) -> TrajectoryMixture:
    """A timed trajectory as a one-mode mixture at its samples after t = 0.

    The covariance spreads along the heading by the early / late brackets (sigma = the
    larger offset, at least 1 mm) and by 0.05 m across.
    """
    future = traj.t_s > 0
    times = traj.t_s[future]
    mean = traj.xy_m[future]
    sigma = np.full(len(times), _MIN_SIGMA_M)
    for other in (traj.early, traj.late):
        if other is not None and len(other.s_m) == len(traj.s_m):
            sigma = np.maximum(sigma, np.abs(other.s_m - traj.s_m)[future])
    heading = traj.heading_rad[future]
    forward = np.stack([np.cos(heading), np.sin(heading)], axis=1)
    left = np.stack([-forward[:, 1], forward[:, 0]], axis=1)
    cov = (
        np.einsum("ti,tj->tij", forward, forward) * (sigma**2)[:, None, None]
        + np.einsum("ti,tj->tij", left, left) * _LATERAL_SIGMA_M**2
    )
    cov = 0.5 * (cov + np.swapaxes(cov, -1, -2))
    return TrajectoryMixture(
        actor_id=traj.actor_id,
        t_index=t_index,
        times_s=times,
        mean_m=mean[None],
        cov_m2=cov[None],
        mode_prob=np.ones(1),
        start_xy_m=traj.xy_m[0],
        start_heading_rad=float(traj.heading_rad[0]),
        length_m=traj.length_m,
        width_m=traj.width_m,
    )


def _project_s(centerline_m: np.ndarray, stations_s_m: np.ndarray, xy_m: np.ndarray) -> float:
    s, _ = project_on_polyline(centerline_m, stations_s_m, xy_m)
    return float(s) if math.isfinite(s) else 0.0
