"""Oriented boxes: overlap by the separating-axis test, time to collision.

Boxes are oriented rectangles given by their center (..., 2), heading (...), length (...)
and width (...); every function broadcasts over the leading shape, so that one call checks
the SDV against A actors at N times. Shapes: A actors, N times. Metres, seconds, radians
counter-clockwise from +x.

Overlap (:func:`lonplan.geometry.boxes_overlap`, re-exported here): two rectangles overlap
when none of the four edge normals (two per box) separates their projections; boxes that
only touch (gap exactly 0) do not overlap.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from lonplan.geometry import BoolArray, FloatArray, boxes_overlap

TTC_BISECTION_STEPS = 10
"""Halvings of the sampling interval that refine the first-contact time (dt / 1024)."""


def time_to_collision(
    ego_center_m: FloatArray,
    ego_heading_rad: FloatArray,
    ego_length_m: float,
    ego_width_m: float,
    other_center_m: FloatArray,
    other_heading_rad: FloatArray,
    other_velocity_mps: FloatArray,
    other_length_m: FloatArray,
    other_width_m: FloatArray,
    dt_s: float,
) -> FloatArray:
    """First time each other box touches the ego box, the others at constant velocity.

    The ego follows a given motion sampled at times ``0, dt, ..., (N-1) dt`` (along its path
    at constant speed, or any other); each other actor moves with a constant velocity and
    keeps its heading (:func:`time_to_collision_sampled` takes other motions).

    Args:
        ego_center_m: (N,2) ego centers at the sample times.
        ego_heading_rad: (N,) ego headings.
        ego_length_m: ego length.
        ego_width_m: ego width.
        other_center_m: (A,2) current centers of the others.
        other_heading_rad: (A,) their headings.
        other_velocity_mps: (A,2) their velocities.
        other_length_m: (A,) their lengths.
        other_width_m: (A,) their widths.
        dt_s: time between the ego's samples.

    Returns:
        (A,) time to collision in seconds: 0 for boxes that overlap now, inf for those that
        do not touch within ``(N-1) dt``.
    """
    oc = np.asarray(other_center_m, np.float64)
    t = np.arange(len(ego_center_m)) * dt_s
    centers = oc[None] + np.asarray(other_velocity_mps, np.float64)[None] * t[:, None, None]
    headings = np.broadcast_to(np.asarray(other_heading_rad, np.float64), (len(t), len(oc)))
    return time_to_collision_sampled(
        ego_center_m, ego_heading_rad, ego_length_m, ego_width_m,
        centers, headings, other_length_m, other_width_m, dt_s,
    )  # fmt: skip


def time_to_collision_sampled(
    ego_center_m: FloatArray,
    ego_heading_rad: FloatArray,
    ego_length_m: float,
    ego_width_m: float,
    other_center_m: FloatArray,
    other_heading_rad: FloatArray,
    other_length_m: FloatArray,
    other_width_m: FloatArray,
    dt_s: float,
) -> FloatArray:
    """First time each other box touches the ego box, every box along sampled poses.

    The ego and the others are sampled at times ``0, dt, ..., (N-1) dt``. The first sampled
    contact is refined by bisection between the last free and the first touching sample,
    with every pose interpolated linearly between its samples (exact for straight motion).

    Args:
        ego_center_m: (N,2) ego centers at the sample times.
        ego_heading_rad: (N,) ego headings.
        ego_length_m: ego length.
        ego_width_m: ego width.
        other_center_m: (N,A,2) centers of the others at the sample times.
        other_heading_rad: (N,A) their headings.
        other_length_m: (A,) their lengths.
        other_width_m: (A,) their widths.
        dt_s: time between the samples.

    Returns:
        (A,) time to collision in seconds: 0 for boxes that overlap now, inf for those that
        do not touch within ``(N-1) dt``.
    """
    ego_c = np.asarray(ego_center_m, np.float64)
    ego_h = np.asarray(ego_heading_rad, np.float64)
    oc = np.asarray(other_center_m, np.float64)
    oh = np.asarray(other_heading_rad, np.float64)
    ol = np.asarray(other_length_m, np.float64)
    ow = np.asarray(other_width_m, np.float64)
    n = len(ego_c)
    a = oc.shape[1] if oc.ndim == 3 else 0
    ttc = np.full(a, np.inf)
    if a == 0 or n == 0:
        return ttc
    t = np.arange(n) * dt_s

    def between(
        c0: FloatArray, c1: FloatArray, h0: FloatArray, h1: FloatArray, f: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """Poses (M,2), (M,) a fraction f (M,) of the way from samples 0 to samples 1."""
        dh = (h1 - h0 + np.pi) % (2.0 * np.pi) - np.pi
        return c0 * (1.0 - f[:, None]) + c1 * f[:, None], h0 + dh * f

    def overlap_at(tq: FloatArray, idx: npt.NDArray[np.int64]) -> BoolArray:
        """Overlap at times tq (M,) of the actors idx (M,)."""
        k = np.clip(tq / dt_s, 0.0, n - 1.0)
        k0 = np.minimum(np.floor(k).astype(np.int64), n - 1)
        k1 = np.minimum(k0 + 1, n - 1)
        f = k - k0
        ec, eh = between(ego_c[k0], ego_c[k1], ego_h[k0], ego_h[k1], f)
        ac, ah = between(oc[k0, idx], oc[k1, idx], oh[k0, idx], oh[k1, idx], f)
        return boxes_overlap(ec, eh, ego_length_m, ego_width_m, ac, ah, ol[idx], ow[idx])

    hits = boxes_overlap(
        ego_c[:, None, :], ego_h[:, None], ego_length_m, ego_width_m,
        oc, oh, ol[None], ow[None],
    )  # fmt: skip  # (N, A)
    any_hit = hits.any(axis=0)
    first = np.argmax(hits, axis=0)
    ttc[any_hit & (first == 0)] = 0.0
    refine = np.flatnonzero(any_hit & (first > 0))
    if len(refine):
        lo = t[first[refine] - 1]
        hi = t[first[refine]]
        for _ in range(TTC_BISECTION_STEPS):
            mid = 0.5 * (lo + hi)
            touching = overlap_at(mid, refine)
            hi = np.where(touching, mid, hi)
            lo = np.where(touching, lo, mid)
        ttc[refine] = hi
    return ttc
