"""Hand-made planning scenes: a two-lane road, an SDV, other actors, and their cost maps."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from lonplan.costmap import CostMap
from lonplan.geometry import box_corners
from lonplan.grid import GridSpec, rasterize_convex
from lonplan.map import LaneMap
from lonplan.scene import ActorKind, Scene, Track
from lonplan.timing import TimedTrajectory
from tests.synthetic import lane_from_centerline, straight

DT = 0.1
STEPS = 31  # 3 s of history; the planner plans from the last step
ROUTE = ("R",)


def road(length_m: float = 400.0, speed_limit_mps: float | None = None) -> LaneMap:
    """Two lanes in the same direction (R at y = 0, L at y = 3.6), 3.6 m wide, neighbours."""
    n = int(length_m / 10) + 1
    return LaneMap(
        [
            lane_from_centerline(
                "R",
                straight(0, length_m, 0.0, n=n),
                left_neighbor="L",
                speed_limit_mps=speed_limit_mps,
            ),
            lane_from_centerline(
                "L",
                straight(0, length_m, 3.6, n=n),
                right_neighbor="R",
                speed_limit_mps=speed_limit_mps,
            ),
        ],
        map_id="road",
    )


def single_lane(length_m: float = 400.0) -> LaneMap:
    n = int(length_m / 10) + 1
    return LaneMap([lane_from_centerline("R", straight(0, length_m, 0.0, n=n))], map_id="one")


def moving(
    track_id: str,
    x_now: float,
    y: float,
    v: float,
    kind: ActorKind = ActorKind.VEHICLE,
    size: tuple[float, float] = (4.5, 1.9),
    heading: float = 0.0,
) -> Track:
    """A track at constant velocity along ``heading``, at (x_now, y) at the last step."""
    t = (np.arange(STEPS) - (STEPS - 1)) * DT
    d = np.array([np.cos(heading), np.sin(heading)])
    xy = np.array([x_now, y]) + np.outer(v * t, d)
    return Track(
        track_id=track_id,
        kind=kind,
        xy_m=xy,
        heading_rad=np.full(STEPS, heading),
        velocity_mps=np.tile(v * d, (STEPS, 1)),
        valid=np.ones(STEPS, bool),
        length_m=size[0],
        width_m=size[1],
    )


def scene(lane_map: LaneMap, ego: Track, others: Sequence[Track] = ()) -> Scene:
    tracks = {ego.track_id: ego, **{t.track_id: t for t in others}}
    return Scene(
        scene_id="planning",
        map=lane_map,
        timestamps_s=np.arange(STEPS) * DT,
        tracks=tracks,
        sdv_id=ego.track_id,
    )


def timed(track: Track, probability: float = 1.0, horizon_s: float = 9.0) -> TimedTrajectory:
    """Constant-velocity timed trajectory from a track's last state (no brackets)."""
    t = np.arange(round(horizon_s / DT) + 1) * DT
    v = track.velocity_mps[-1]
    speed = float(np.linalg.norm(v))
    xy = track.xy_m[-1] + np.outer(t, v)
    return TimedTrajectory(
        actor_id=track.track_id,
        probability=probability,
        t_s=t,
        s_m=speed * t,
        xy_m=xy,
        heading_rad=np.full(len(t), track.heading_rad[-1]),
        v_mps=np.full(len(t), speed),
        a_mps2=np.zeros(len(t)),
        length_m=track.length_m,
        width_m=track.width_m,
    )


def cost_map(
    sc: Scene,
    trajectories: Mapping[str, Sequence[TimedTrajectory]] | None = None,
    occupancy_from: Sequence[TimedTrajectory] = (),
) -> CostMap:
    """A cost map around the SDV: occupancy = the swept footprints of ``occupancy_from``."""
    assert sc.sdv_id is not None
    ego = sc.track(sc.sdv_id)
    spec = GridSpec.world_aligned(ego.xy_m[-1] + np.array([80.0, 0.0]), 240.0, 0.5)
    occ = np.zeros(spec.shape)
    for traj in occupancy_from:
        rings = box_corners(traj.xy_m[::5], traj.heading_rad[::5], traj.length_m, traj.width_m)
        occ = np.maximum(occ, traj.probability * rasterize_convex(spec, rings, union=True))
    edges = np.arange(10.0)
    return CostMap(
        spec=spec,
        occupancy=occ,
        time_edges_s=edges,
        occupancy_by_time=np.broadcast_to(occ, (len(edges) - 1, *spec.shape)),
        offroad=np.zeros(spec.shape, bool),
        trajectories=dict(trajectories or {}),
        served_by={},
        sdv_id=sc.sdv_id,
        t_index=sc.num_steps - 1,
        horizon_s=9.0,
        predictor="test",
    )
