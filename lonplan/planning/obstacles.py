"""Hard lateral bounds of the path QP: corridor edges and static (or slow) actors.

The ego's center must stay ``w/2 + margin`` inside the corridor edges of the reference line
(:class:`ReferenceLine`); where the corridor is narrower than that, the bound collapses to
its middle (never an empty interval because of a narrow lane). Near the ego (the first
``RAMP_M``, or ``RECOVER_S`` of driving at the ego's speed where that is longer) the
bounds are widened so that they hold the ego's current offset, shrinking back to the
corridor's in a cosine fade: an ego outside its corridor (logs, a lane change, a SUMO lane
that is not on the route) does not make the QP infeasible at once; at speed, a lateral
correction within the curvature limits needs tens of metres.

Static actors (slower than ``PathQPConfig.static_speed_mps``; non-vehicles that the last
plan took as static, slower than ``static_release_mps``), nearest first. Each box is
projected into the Frenet frame (its corners' s and l; a box whose corners fall on two
passes of a route that comes back near itself, on the knots' stretch alone); it constrains
the knots within half the ego's length plus the margin of its s-range. The rule:

- it does not reach into the ego's band (the bounds already keep the ego clear): IGNORE;
- a vehicle (car, bus, motorcycle) straddling the reference line (its l-range holds 0) is
  a queue or a stopped lead car in the ego's lane: STOP (a stop fence for the speed QP, no
  lateral bound), as is any actor that leaves no room to pass on either side;
- otherwise it is passed on the side away from its center (NUDGE_RIGHT when its center is
  left of the reference, else NUDGE_LEFT), or on the other side when that one has no room:
  ``l >= l_hi + w/2 + margin`` (left) or ``l <= l_lo - w/2 - margin`` (right) at those
  knots. The reference pull there targets a further ``extra_clearance_m`` from the obstacle
  where the corridor has it.

The Frenet boxes are exact on a straight reference; where it turns sharply (a junction's
internal lane can bend at a radius of a few metres), the ego's box swings out beyond its
center's offset. :func:`first_contact` is the check in the world frame: the ego's box at
each knot of the planned path against the actors' boxes; the planner puts a stop fence
before the first contact (Decision.STOP).

Shapes: n knots, A actors.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from lonplan.geometry import FloatArray, box_corners, boxes_overlap
from lonplan.planning.config import PathQPConfig
from lonplan.planning.reference_line import ReferenceLine
from lonplan.planning.result import Decision
from lonplan.scene import ActorKind

VEHICLE_KINDS = frozenset({ActorKind.VEHICLE, ActorKind.BUS, ActorKind.MOTORCYCLIST})
"""Kinds that stop rather than pass in the ego's lane, and start off quickly."""
EXTRA_CLEARANCE_M = 0.5
RAMP_M = 10.0
RECOVER_S = 3.0
SPLIT_TOLERANCE_M = 1.0
"""How much more than its diagonal a box's corners may span in s before it counts as split
between two passes of the route."""


@dataclass(frozen=True)
class StaticActor:
    """A static or slow actor's box now.

    Attributes:
        actor_id: its track id.
        kind: its kind.
        xy_m: (2,) center.
        heading_rad: heading.
        length_m / width_m: size.
    """

    actor_id: str
    kind: ActorKind
    xy_m: FloatArray = field(repr=False)
    heading_rad: float
    length_m: float
    width_m: float


@dataclass(frozen=True, eq=False)
class LateralBounds:
    """The path QP's hard bounds and reference pull, and what static actors became.

    Attributes:
        lower_m / upper_m: (n,) bounds of the ego's center offset.
        l_ref_m: (n,) target of the reference pull.
        decisions: static actor id -> IGNORE / NUDGE_LEFT / NUDGE_RIGHT / STOP.
        fences_s_ref_m: actor id -> s (reference line) of a STOP actor's nearest point.
    """

    lower_m: FloatArray = field(repr=False)
    upper_m: FloatArray = field(repr=False)
    l_ref_m: FloatArray = field(repr=False)
    decisions: dict[str, Decision]
    fences_s_ref_m: dict[str, float]


def corridor_bounds(
    ref: ReferenceLine,
    knots_s_m: FloatArray,
    l0_m: float,
    ego_width_m: float,
    margin_m: float,
    ego_speed_mps: float = 0.0,
) -> tuple[FloatArray, FloatArray]:
    """(lower, upper) (n,) bounds of the ego's center from the corridor edges alone."""
    left, right = ref.corridor_at(knots_s_m)
    half = ego_width_m / 2 + margin_m
    lower, upper = right + half, left - half
    narrow = lower > upper
    mid = (left + right) / 2
    lower[narrow] = upper[narrow] = mid[narrow]
    # Near the ego, widen to hold its current offset, shrinking back over RAMP_M.
    ramp = max(RAMP_M, RECOVER_S * ego_speed_mps)
    # A cosine fade: flat at the ego, whose heading may be along the corridor (a linear
    # fade would demand an immediate lateral slope, beyond the curvature limits).
    x = np.clip((knots_s_m - knots_s_m[0]) / ramp, 0.0, 1.0)
    fade = 0.5 * (1.0 + np.cos(np.pi * x))
    lower = np.minimum(lower, lower + (l0_m - lower) * fade)
    upper = np.maximum(upper, upper + (l0_m - upper) * fade)
    return lower, upper


def lateral_bounds(
    ref: ReferenceLine,
    knots_s_m: FloatArray,
    l0_m: float,
    ego_length_m: float,
    ego_width_m: float,
    actors: list[StaticActor],
    config: PathQPConfig,
    ego_speed_mps: float = 0.0,
) -> LateralBounds:
    """Corridor bounds tightened by static actors (see the module docstring for the rule)."""
    margin = config.lateral_margin_m
    lower, upper = corridor_bounds(ref, knots_s_m, l0_m, ego_width_m, margin, ego_speed_mps)
    l_ref = np.zeros(len(knots_s_m))
    half_w = ego_width_m / 2 + margin
    reach = ego_length_m / 2 + margin
    decisions: dict[str, Decision] = {}
    fences: dict[str, float] = {}
    boxes = []
    if actors:
        corners = np.concatenate(
            [
                box_corners(a.xy_m[None], np.array([a.heading_rad]), a.length_m, a.width_m)
                for a in actors
            ]
        )
        s_all, l_all = ref.project(corners.reshape(-1, 2))
        s_all, l_all = s_all.reshape(-1, 4), l_all.reshape(-1, 4)
        # Where the route passes a place twice (around a block and across its own way), a
        # box near both passes can have corners nearest each: its s-range then spans the
        # loop and its l-range may hold 0, a false STOP (spider episode 41: a fence behind
        # the ego). Such a box is projected again on the knots' stretch of the route alone.
        diagonal = np.hypot([a.length_m for a in actors], [a.width_m for a in actors])
        split = np.ptp(s_all, axis=1) > diagonal + SPLIT_TOLERANCE_M
        if split.any():
            s_split, l_split = ref.project(
                corners[split].reshape(-1, 2),
                (float(knots_s_m[0]) - ego_length_m, float(knots_s_m[-1]) + ego_length_m),
            )
            s_all[split], l_all[split] = s_split.reshape(-1, 4), l_split.reshape(-1, 4)
        for actor, s, lat in zip(actors, s_all, l_all, strict=True):
            boxes.append(
                (float(s.min()), float(s.max()), float(lat.min()), float(lat.max()), actor)
            )
    for s_lo, s_hi, l_lo, l_hi, actor in sorted(boxes, key=lambda b: b[0]):
        window = (knots_s_m >= s_lo - reach) & (knots_s_m <= s_hi + reach)
        window[0] = False  # the ego's own knot is fixed
        if not window.any() or s_hi < knots_s_m[0] - ego_length_m / 2:
            decisions[actor.actor_id] = Decision.IGNORE
            continue
        need_left = l_hi + half_w  # ego center at or above this passes on the left
        need_right = l_lo - half_w  # at or below this, on the right
        lo_w, up_w = lower[window], upper[window]
        if (up_w <= need_right).all() or (lo_w >= need_left).all():
            decisions[actor.actor_id] = Decision.IGNORE
            continue
        left_ok = bool((need_left <= up_w).all())
        right_ok = bool((need_right >= lo_w).all())
        straddles = l_lo < 0.0 < l_hi
        if (actor.kind in VEHICLE_KINDS and straddles) or not (left_ok or right_ok):
            decisions[actor.actor_id] = Decision.STOP
            fences[actor.actor_id] = s_lo
            continue
        prefer_right = (l_lo + l_hi) / 2 > 0.0
        go_right = right_ok and (prefer_right or not left_ok)
        if go_right:
            upper[window] = np.minimum(up_w, need_right)
            target = np.maximum(upper[window] - EXTRA_CLEARANCE_M, lower[window])
            l_ref[window] = np.minimum(l_ref[window], target)
            decisions[actor.actor_id] = Decision.NUDGE_RIGHT
        else:
            lower[window] = np.maximum(lo_w, need_left)
            target = np.minimum(lower[window] + EXTRA_CLEARANCE_M, upper[window])
            l_ref[window] = np.maximum(l_ref[window], target)
            decisions[actor.actor_id] = Decision.NUDGE_LEFT
    l_ref = np.clip(l_ref, lower, upper)
    return LateralBounds(lower, upper, l_ref, decisions, fences)


def first_contact(
    path_xy_m: FloatArray,
    path_heading_rad: FloatArray,
    path_arc_m: FloatArray,
    ego_length_m: float,
    ego_width_m: float,
    actors: list[StaticActor],
    margin_m: float,
) -> tuple[float, str] | None:
    """Where the ego's box on a path first overlaps a static actor's box.

    Args:
        path_xy_m: (n,2) the ego's positions along the path.
        path_heading_rad: (n,) its headings there.
        path_arc_m: (n,) their arc length from the ego.
        ego_length_m: the ego's length; its box is grown by ``margin_m`` on every side.
        ego_width_m: the ego's width.
        actors: the static actors.
        margin_m: clearance counted as contact.

    Returns:
        (arc, actor id) of the first pose that overlaps, or None. Actors the ego's box
        overlaps already at the first pose are left out: the plan cannot change that.
    """
    if not actors or len(path_arc_m) < 2:
        return None
    centers = np.array([a.xy_m for a in actors])  # (A,2)
    headings = np.array([a.heading_rad for a in actors])
    lengths = np.array([a.length_m for a in actors])
    widths = np.array([a.width_m for a in actors])
    hits = boxes_overlap(
        path_xy_m[:, None],
        path_heading_rad[:, None],
        ego_length_m + 2.0 * margin_m,
        ego_width_m + 2.0 * margin_m,
        centers[None],
        headings[None],
        lengths[None],
        widths[None],
    )  # (n,A)
    hits[:, hits[0]] = False
    knots = np.flatnonzero(hits.any(axis=1))
    if not len(knots):
        return None
    k = int(knots[0])
    return float(path_arc_m[k]), actors[int(np.argmax(hits[k]))].actor_id
