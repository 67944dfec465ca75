"""Hand-made lane maps and scenes with known answers, for unit tests."""

from __future__ import annotations

import numpy as np

from lonplan.map import Lane, LaneMap
from lonplan.scene import ActorKind, Scene, Track


def lane_from_centerline(
    lane_id: str, centerline: np.ndarray, width_m: float = 3.6, **kwargs: object
) -> Lane:
    """A lane whose boundaries are the centerline offset by half the width."""
    d = np.gradient(centerline, axis=0)
    n = np.stack([-d[:, 1], d[:, 0]], axis=1) / np.linalg.norm(d, axis=1, keepdims=True)
    return Lane(
        lane_id=lane_id,
        centerline_m=centerline,
        left_boundary_m=centerline + n * width_m / 2,
        right_boundary_m=centerline - n * width_m / 2,
        **kwargs,  # type: ignore[arg-type]
    )


def straight(x0: float, x1: float, y: float = 0.0, n: int = 11) -> np.ndarray:
    return np.stack([np.linspace(x0, x1, n), np.full(n, y)], axis=1)


def arc(
    center: tuple[float, float], radius: float, a0: float, a1: float, n: int = 30
) -> np.ndarray:
    a = np.linspace(a0, a1, n)
    return np.stack([center[0] + radius * np.cos(a), center[1] + radius * np.sin(a)], axis=1)


def fork_map() -> LaneMap:
    """Lane A (x 0..50) forks into B (straight on to x 300) and C (left turn, then north)."""
    lanes = [
        lane_from_centerline("A", straight(0, 50), successors=("B", "C")),
        lane_from_centerline("B", straight(50, 300, n=26), predecessors=("A",)),
        lane_from_centerline(
            "C",
            np.vstack(
                [
                    arc((50, 30), 30, -np.pi / 2, 0.0)[:-1],
                    np.stack([np.full(20, 80.0), np.linspace(30, 250, 20)], 1),
                ]
            ),
            predecessors=("A",),
            is_intersection=True,
        ),
    ]
    return LaneMap(lanes, map_id="fork")


def two_lane_road() -> LaneMap:
    """Two parallel lanes 3.6 m apart (R at y=0, L at y=3.6), 300 m long, neighbours."""
    lanes = [
        lane_from_centerline("R", straight(0, 300, 0.0, n=31), left_neighbor="L"),
        lane_from_centerline("L", straight(0, 300, 3.6, n=31), right_neighbor="R"),
    ]
    return LaneMap(lanes, map_id="two_lanes")


def roundabout_map() -> LaneMap:
    """A ring of four quarter-arc lanes (radius 20 m): a cycle in the lane graph."""
    ids = ["Q0", "Q1", "Q2", "Q3"]
    lanes = [
        lane_from_centerline(
            ids[i],
            arc((0, 0), 20, i * np.pi / 2, (i + 1) * np.pi / 2),
            successors=(ids[(i + 1) % 4],),
            predecessors=(ids[(i - 1) % 4],),
        )
        for i in range(4)
    ]
    return LaneMap(lanes, map_id="ring")


def track_along(
    track_id: str,
    xy: np.ndarray,
    kind: ActorKind = ActorKind.VEHICLE,
    size: tuple[float, float] = (4.5, 1.9),
    dt: float = 0.1,
    valid: np.ndarray | None = None,
) -> Track:
    """A track following the points xy (T,2), heading and velocity from differences."""
    vel = np.gradient(xy, dt, axis=0)
    heading = np.arctan2(vel[:, 1], vel[:, 0])
    return Track(
        track_id=track_id,
        kind=kind,
        xy_m=xy,
        heading_rad=heading,
        velocity_mps=vel,
        valid=np.ones(len(xy), bool) if valid is None else valid,
        length_m=size[0],
        width_m=size[1],
    )


def scene_with(lane_map: LaneMap, tracks: list[Track], dt: float = 0.1) -> Scene:
    t = len(tracks[0].valid)
    return Scene(
        scene_id="synthetic",
        map=lane_map,
        timestamps_s=np.arange(t) * dt,
        tracks={tr.track_id: tr for tr in tracks},
        sdv_id=None,
    )
