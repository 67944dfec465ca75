"""Per-step safety checks of the SDV: collisions and who is at fault, TTC, drivable area.

Collisions are counted by lonplan from the boxes (SUMO only warns): the SDV's box against
every other box at every 0.1 s step (:func:`lonplan.sim.boxes.boxes_overlap`). A collision
*event* is the first step of contact with an actor; it is classified as nuPlan's
``no_ego_at_fault_collisions`` does:

- SDV stopped (speed <= 0.05 m/s): ``stopped_ego``, not at fault;
- the other stopped: ``stopped_track``, at fault;
- the other's center behind the SDV's rear axle (taken 0.28 length behind its center, a
  Pacifica's ratio): ``active_rear`` (rear-ended), not at fault;
- the SDV's front bumper (its front 0.1 m) touches the other: ``active_front``, at fault
  (a rear-end by the SDV, or it drove into a crossing car);
- otherwise ``active_lateral``: at fault when the SDV straddles two lanes of one road (its
  corners lie on lanes of one edge with different indices) or is off the drivable area.

Time to collision (TTC): the SDV moves along its route lanes at its current speed, keeping
its lateral offset; every other actor at its constant velocity and heading (nuPlan's actor
model), or, given their route lanes, along them as the SDV does (a turning car then follows
its turn instead of its tangent). Along lanes a box starts at its own pose: its heading
joins the lanes' within ``HEADING_BLEND_S``, so the TTC is 0 only for boxes that touch now;
a box whose center lies more than ``CHAIN_OFFSET_GATE_M`` beside its lanes is not on them
(a lane that SUMO assigns while the car cuts across a junction, or the target lane of a
lane change just begun) and moves straight along its heading. The TTC with an actor is the
first touching time within ``horizon_s`` (sampled every 0.1 s, refined by bisection). As
in nuPlan, actors behind the SDV's rear axle are skipped, and so is a stopped SDV. A *near
miss* is a step whose TTC with some actor is below the threshold (1.5 s) while the two do
not touch; a near-miss event is the first such step with an actor.

Drivable area: each of the step's SDV box corners must lie within ``DRIVABLE_TOLERANCE_M``
of a lane polygon or a drivable-area polygon of the map.

Shapes: A other actors, N TTC samples.
"""

from __future__ import annotations

import enum
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import shapely

from lonplan.geometry import FloatArray, box_corners
from lonplan.map.lane_map import LaneMap
from lonplan.sim.boxes import boxes_overlap, time_to_collision_sampled
from lonplan.sim.routes import LaneChain, edge_of, lane_index_of, project_on_polyline

STOPPED_SPEED_MPS = 0.05
"""nuPlan's threshold of a stopped vehicle."""
REAR_AXLE_FRACTION = 0.28
"""Rear axle behind the box center, as a fraction of the length (Pacifica: 1.46 m / 5.18 m)."""
FRONT_BUMPER_DEPTH_M = 0.1
DRIVABLE_TOLERANCE_M = 0.1
HEADING_BLEND_S = 1.0
"""Along lanes, a box's heading goes linearly from its own to the lanes' within this time."""
CHAIN_OFFSET_GATE_M = 1.8
"""A box whose center is further than this beside its lanes (half a lane) is not on them.

The cases seen in the closed loop: a lane that SUMO assigned in a junction while the car
cut across it, 2.5-3.3 m beside the lane and 35-40 degrees off its heading; moved along
that lane, the box swung round at once and "touched" a parked bicycle it passed 0.4 m
clear (TTC 0). The heading alone does not tell: a car in a tight turn heads up to 36
degrees off the coarse polyline of its junction lane, 1.2 m from it, and follows it.
"""

BoolArray = npt.NDArray[np.bool_]


class CollisionType(str, enum.Enum):
    """nuPlan's collision classes."""

    STOPPED_EGO = "stopped_ego"
    STOPPED_TRACK = "stopped_track"
    ACTIVE_FRONT = "active_front"
    ACTIVE_REAR = "active_rear"
    ACTIVE_LATERAL = "active_lateral"


@dataclass(frozen=True)
class CollisionEvent:
    """The first step of contact between the SDV and one actor.

    Attributes:
        time_s: episode time (0 = the SDV handed to its driver).
        actor_id: the other vehicle.
        kind: its :class:`CollisionType`.
        at_fault: whether the SDV is at fault (see the module docstring).
        sdv_speed_mps / actor_speed_mps: speeds at that step.
    """

    time_s: float
    actor_id: str
    kind: CollisionType
    at_fault: bool
    sdv_speed_mps: float
    actor_speed_mps: float

    def to_json(self) -> dict[str, object]:
        """A JSON-serialisable dict."""
        return {
            "time_s": round(self.time_s, 3),
            "actor_id": self.actor_id,
            "kind": self.kind.value,
            "at_fault": self.at_fault,
            "sdv_speed_mps": round(self.sdv_speed_mps, 3),
            "actor_speed_mps": round(self.actor_speed_mps, 3),
        }


def is_behind_rear_axle(
    ego_center_m: FloatArray,
    ego_heading_rad: float,
    ego_length_m: float,
    other_center_m: FloatArray,
) -> BoolArray:
    """(A,) whether each other center (A,2) lies behind the ego's rear axle."""
    rel = np.asarray(other_center_m, np.float64) - np.asarray(ego_center_m, np.float64)
    forward = np.array([np.cos(ego_heading_rad), np.sin(ego_heading_rad)])
    return np.asarray(rel @ forward < -REAR_AXLE_FRACTION * ego_length_m)


def front_bumper_touches(
    ego_center_m: FloatArray,
    ego_heading_rad: float,
    ego_length_m: float,
    ego_width_m: float,
    other_center_m: FloatArray,
    other_heading_rad: FloatArray,
    other_length_m: FloatArray,
    other_width_m: FloatArray,
) -> BoolArray:
    """(A,) whether the SDV's front bumper strip overlaps each other box."""
    forward = np.array([np.cos(ego_heading_rad), np.sin(ego_heading_rad)])
    strip = np.asarray(ego_center_m) + forward * (0.5 * ego_length_m - 0.5 * FRONT_BUMPER_DEPTH_M)
    return boxes_overlap(
        strip, ego_heading_rad, FRONT_BUMPER_DEPTH_M, ego_width_m,
        other_center_m, other_heading_rad, other_length_m, other_width_m,
    )  # fmt: skip


def classify_collision(
    sdv_speed_mps: float,
    other_speed_mps: float,
    behind: bool,
    front: bool,
    straddling_or_offroad: bool,
) -> tuple[CollisionType, bool]:
    """(type, at fault) of a collision, by nuPlan's rule (see the module docstring)."""
    if sdv_speed_mps <= STOPPED_SPEED_MPS:
        return CollisionType.STOPPED_EGO, False
    if other_speed_mps <= STOPPED_SPEED_MPS:
        return CollisionType.STOPPED_TRACK, True
    if behind:
        return CollisionType.ACTIVE_REAR, False
    if front:
        return CollisionType.ACTIVE_FRONT, True
    return CollisionType.ACTIVE_LATERAL, bool(straddling_or_offroad)


class DrivableArea:
    """The map's drivable area (lanes and drivable polygons), for point-in-area tests.

    Args:
        lane_map: the map.
        tolerance_m: the area is grown by this much.
    """

    def __init__(self, lane_map: LaneMap, tolerance_m: float = DRIVABLE_TOLERANCE_M) -> None:
        parts = np.asarray(
            [*lane_map.lane_polygons.tolist(), *lane_map.drivable_areas], dtype=object
        )
        self.tree = shapely.STRtree(parts)
        self.tolerance_m = float(tolerance_m)
        self.lane_map = lane_map

    def contains(self, points_m: FloatArray) -> BoolArray:
        """(N,) whether each point (N,2) is on the drivable area (within the tolerance)."""
        p = np.asarray(points_m, dtype=np.float64)
        hits = self.tree.query(shapely.points(p), predicate="dwithin", distance=self.tolerance_m)
        inside = np.zeros(len(p), dtype=bool)
        inside[hits[0]] = True
        return inside

    def straddles_lanes(self, corners_m: FloatArray) -> bool:
        """Whether box corners (4,2) lie on lanes of one edge with different lane indices."""
        points = shapely.points(np.asarray(corners_m, dtype=np.float64))
        hits = self.lane_map.tree.query(points, predicate="intersects")
        by_edge: dict[str, set[int]] = {}
        for lane_idx in np.unique(hits[1]):
            lid = self.lane_map.lane_ids[int(lane_idx)]
            if self.lane_map.lanes[lid].is_intersection:
                continue
            by_edge.setdefault(edge_of(lid), set()).add(lane_index_of(lid))
        return any(len(v) > 1 for v in by_edge.values())


def along_chain(
    chain: LaneChain, s_m: FloatArray, offset_m: float
) -> tuple[FloatArray, FloatArray]:
    """Points (N,2) and headings (N,) at arc lengths (N,) along a chain, offset to the left.

    Past the chain's end the last segment is extended straight.
    """
    line, st = chain.centerline_m, chain.stations_s_m
    seg = np.diff(line, axis=0)
    seg_len = np.maximum(np.linalg.norm(seg, axis=1), 1e-9)
    seg_heading = np.unwrap(np.arctan2(seg[:, 1], seg[:, 0]))
    i = np.clip(np.searchsorted(st, s_m, side="right") - 1, 0, len(seg) - 1)
    u = (s_m - st[i]) / seg_len[i]
    pts = line[i] + seg[i] * u[:, None]
    heading = seg_heading[i]
    left = np.stack([-np.sin(heading), np.cos(heading)], axis=1)
    return pts + left * offset_m, heading


def sdv_ttc(
    chain: LaneChain | None,
    sdv_center_m: FloatArray,
    sdv_heading_rad: float,
    sdv_speed_mps: float,
    sdv_length_m: float,
    sdv_width_m: float,
    other_center_m: FloatArray,
    other_heading_rad: FloatArray,
    other_velocity_mps: FloatArray,
    other_length_m: FloatArray,
    other_width_m: FloatArray,
    horizon_s: float = 3.0,
    dt_s: float = 0.1,
    other_chains: Sequence[LaneChain | None] | None = None,
) -> FloatArray:
    """(A,) TTC of the SDV with each other actor (inf: none within the horizon, or skipped).

    The SDV moves along ``chain`` (straight along its heading where there is none, or it
    is not on it) at its current speed; so does each other actor along its entry of
    ``other_chains`` (at its speed, keeping its offset), and at its constant velocity where
    it has none or is not on it. Along a chain a box starts at its own heading (see the
    module docstring). Actors behind its rear axle, and all actors while the SDV is
    stopped, get inf.
    """
    a = len(other_center_m)
    out = np.full(a, np.inf)
    if a == 0 or sdv_speed_mps <= STOPPED_SPEED_MPS:
        return out
    t = np.arange(round(horizon_s / dt_s) + 1, dtype=np.float64) * dt_s
    along = _along_lanes(chain, sdv_center_m, sdv_heading_rad, sdv_speed_mps, t)
    if along is not None:
        centers, headings = along
    else:
        forward = np.array([np.cos(sdv_heading_rad), np.sin(sdv_heading_rad)])
        centers = sdv_center_m + (sdv_speed_mps * t)[:, None] * forward
        headings = np.full(len(t), sdv_heading_rad)
    keep = ~is_behind_rear_axle(sdv_center_m, sdv_heading_rad, sdv_length_m, other_center_m)
    if not keep.any():
        return out
    idx = np.flatnonzero(keep)
    oc = np.asarray(other_center_m, np.float64)[idx]
    ov = np.asarray(other_velocity_mps, np.float64)[idx]
    # Constant velocity for all at once (T, A', 2); the actors with lanes are then redone.
    other_c = oc[None] + ov[None] * t[:, None, None]
    other_h = np.repeat(np.asarray(other_heading_rad, np.float64)[idx][None], len(t), axis=0)
    for col, j in enumerate(idx.tolist()):
        lanes = None if other_chains is None else other_chains[j]
        along = _along_lanes(lanes, oc[col], other_h[0, col], float(np.hypot(*ov[col])), t)
        if along is not None:
            other_c[:, col], other_h[:, col] = along
    out[idx] = time_to_collision_sampled(
        centers, headings, sdv_length_m, sdv_width_m,
        other_c, other_h, other_length_m[idx], other_width_m[idx], dt_s,
    )  # fmt: skip
    return out


def _along_lanes(
    chain: LaneChain | None,
    center_m: FloatArray,
    heading_rad: float,
    speed_mps: float,
    t_s: FloatArray,
) -> tuple[FloatArray, FloatArray] | None:
    """Centers (N,2) and headings (N,) at times t (N,) along a chain; None: not on it.

    From the projection of ``center_m``, at a constant speed, keeping the lateral offset;
    the heading starts at ``heading_rad`` and joins the chain's within ``HEADING_BLEND_S``.
    None where there is no chain or the box lies more than ``CHAIN_OFFSET_GATE_M`` beside it.
    """
    if chain is None or len(chain.stations_s_m) < 2:
        return None
    s0, l0 = project_on_polyline(chain.centerline_m, chain.stations_s_m, center_m)
    if abs(l0) > CHAIN_OFFSET_GATE_M:
        return None
    centers, headings = along_chain(chain, np.asarray(s0 + speed_mps * t_s, np.float64), l0)
    off = (heading_rad - headings[0] + np.pi) % (2.0 * np.pi) - np.pi
    return centers, headings + off * np.clip(1.0 - t_s / HEADING_BLEND_S, 0.0, 1.0)


def sdv_corners(
    center_m: FloatArray, heading_rad: float, length_m: float, width_m: float
) -> FloatArray:
    """(4,2) corners of the SDV's box."""
    return box_corners(np.asarray(center_m)[None], np.array([heading_rad]), length_m, width_m)[0]
