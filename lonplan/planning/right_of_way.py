"""Right of way at junctions: actors that must give way to the ego are held at their stop lines.

A timed trajectory that follows map lanes (LON's most likely paths, ``TimedTrajectory.lane_ids``)
says through which link the actor enters its next junction. The planner expects the actor
to wait at that link's stop line, and holds its trajectory there, when

- the actor gives way there: its link's ``Lane.yields_to`` (the map's junction logic, e.g.
  SUMO's) names the link of the ego's route into that junction and its signal, if any, is
  not a priority green (``G``) now, or its signal shows red or yellow now
  (``link_states``: junction-entry lane -> SUMO link state, from the simulation);
- it can still stop: its front is short of the stop line by at least its braking distance
  at ``decel_mps2``, or at the deceleration it already brakes at where that is harder (a
  driver braking at 4.5 m/s^2 towards its line is stopping or slowing to turn, not
  committed); nearer or faster it is committed and keeps its timing;
- it is not on the ego's route before the junction: a lead car's turn is no crossing, and a
  lead car held at the line would be a stopped car ahead of the ego;
- it is not already at a give-way line (:data:`AT_LINE_M`), waiting or starting: such a
  driver goes when it judges the gap (SUMO's assertive ones take gaps of 0.5 s, and may
  ignore a slow foe: ``jmIgnoreFoeProb``); only a red or yellow signal holds it there.

Held, a trajectory (and each of its timing brackets) stays where it was at the last sample
short of the line, at speed 0. Everything else is left as it is: trajectories without lanes
(the UKF's, constant velocity's, MTP's modes), maps without right of way (Argoverse 2), and
actors already inside the junction. The hold is decided again every cycle: an actor that
keeps coming at the line is back in the plan, with its own timing, from the moment that
braking at ``decel_mps2`` would no longer stop it short of the line. Without the hold, the
ego on a priority road yields to every car on the minor one whose predicted path crosses it
in time, as if that car had the right of way.
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Mapping, Sequence

import numpy as np

from lonplan.map.lane_map import LaneMap
from lonplan.timing import TimedTrajectory

STOP_STATES = frozenset("ruyY")
"""SUMO link states at which a driver stops at the line if it still can (red, red-yellow,
yellow)."""

AT_LINE_M = 5.0
"""An actor whose front is within this of its give-way line (not a red signal's) is waiting
there, creeping or starting, and is not held: it goes when it judges the gap."""


def hold_at_stop_lines(
    trajectories: Mapping[str, Sequence[TimedTrajectory]],
    lane_map: LaneMap,
    route_lanes: Sequence[str],
    link_states: Mapping[str, str] | None = None,
    decel_mps2: float = 3.0,
) -> dict[str, tuple[TimedTrajectory, ...]]:
    """The trajectories with those of actors that must give way held at their stop lines.

    Args:
        trajectories: actor id -> its timed trajectories (``CostMap.trajectories``).
        lane_map: the map the trajectories' lanes and the route belong to.
        route_lanes: the ego's route, its current lane first.
        link_states: junction-entry lane -> SUMO link state of its signal now
            (:data:`STOP_STATES` stop); lanes without a signal are left out.
        decel_mps2: the braking at which an actor can still stop for its line (or its own,
            where it already brakes harder).

    Returns:
        actor id -> trajectories, the unchanged ones the same objects.
    """
    route_lanes = list(route_lanes)
    route = frozenset(route_lanes)
    lanes = lane_map.lanes
    ego_entries = frozenset(
        lane_id
        for prev, lane_id in itertools.pairwise(route_lanes)
        if _enters_junction(lane_map, prev, lane_id)
    )
    first = lanes.get(route_lanes[0]) if route_lanes else None
    if first is not None and first.is_intersection:
        ego_entries |= {route_lanes[0]}  # the ego is inside: its link still has its right of way
    states = link_states or {}
    out: dict[str, tuple[TimedTrajectory, ...]] = {}
    for actor_id, trajs in trajectories.items():
        out[actor_id] = tuple(
            _held(traj, lane_map, route, ego_entries, states, decel_mps2) for traj in trajs
        )
    return out


def _enters_junction(lane_map: LaneMap, prev: str, lane_id: str) -> bool:
    lanes = lane_map.lanes
    return (
        lane_id in lanes
        and prev in lanes
        and lanes[lane_id].is_intersection
        and not lanes[prev].is_intersection
    )


def _held(
    traj: TimedTrajectory,
    lane_map: LaneMap,
    route: frozenset[str],
    ego_entries: frozenset[str],
    link_states: Mapping[str, str],
    decel_mps2: float,
) -> TimedTrajectory:
    """``traj`` held at its next junction's stop line where it gives way (module docstring)."""
    ids = traj.lane_ids
    entry = next(
        (i for i in range(1, len(ids)) if _enters_junction(lane_map, ids[i - 1], ids[i])), None
    )
    if entry is None or route.intersection(ids[: entry + 1]):
        return traj
    link = lane_map.lanes[ids[entry]]
    signal = link_states.get(link.lane_id)
    # A signal's priority green gives way to no one; its other states keep the junction's
    # own logic (a green without priority, "g", yields as the file's responses say).
    gives_way = signal in STOP_STATES or (
        signal != "G" and not ego_entries.isdisjoint(link.yields_to)
    )
    # The center's arc length with the front at the line: also the front's distance to it.
    at_line_m = float(traj.lane_start_s_m[entry]) - traj.length_m / 2
    v0 = float(traj.v_mps[0])
    braking = max(decel_mps2, -float(traj.a_mps2[0]))
    if not gives_way or v0**2 / (2 * braking) > at_line_m:
        return traj
    if at_line_m < AT_LINE_M and signal not in STOP_STATES:
        return traj  # waiting there, it goes when it judges the gap: the ego cannot know when
    return _hold(traj, at_line_m)


def _hold(traj: TimedTrajectory, s_stop_m: float) -> TimedTrajectory:
    """``traj`` (and its brackets) kept at its last sample short of ``s_stop_m``, at speed 0."""
    early = None if traj.early is None else _hold(traj.early, s_stop_m)
    late = None if traj.late is None else _hold(traj.late, s_stop_m)
    past = np.flatnonzero(traj.s_m > s_stop_m)
    if len(past) == 0:
        return dataclasses.replace(traj, early=early, late=late)
    k = max(int(past[0]) - 1, 0)
    s, xy, heading = traj.s_m.copy(), traj.xy_m.copy(), traj.heading_rad.copy()
    v, a = traj.v_mps.copy(), traj.a_mps2.copy()
    s[k:], xy[k:], heading[k:] = s[k], xy[k], heading[k]
    v[k:] = 0.0
    a[k:] = 0.0
    return dataclasses.replace(
        traj, s_m=s, xy_m=xy, heading_rad=heading, v_mps=v, a_mps2=a, early=early, late=late
    )


__all__ = ["STOP_STATES", "hold_at_stop_lines"]
