"""Planar geometry on polylines and oriented boxes, vectorized with numpy and shapely 2.

Shapes: L polyline vertices, Q query stations, T timesteps. All coordinates in metres
(float64), angles in radians counter-clockwise from +x.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


def wrap_angle(angle_rad: npt.ArrayLike) -> FloatArray:
    """Wrap angles to [-pi, pi)."""
    a = np.asarray(angle_rad, dtype=np.float64)
    return (a + np.pi) % (2.0 * np.pi) - np.pi


def drop_repeated_points(polyline_m: FloatArray, tol_m: float = 1e-6) -> FloatArray:
    """Remove consecutive vertices closer than ``tol_m`` (L,2) -> (L',2)."""
    if len(polyline_m) < 2:
        return polyline_m
    step = np.linalg.norm(np.diff(polyline_m, axis=0), axis=1)
    keep = np.concatenate([[True], step > tol_m])
    return polyline_m[keep]


def arc_length(polyline_m: FloatArray) -> FloatArray:
    """Cumulative arc length (L,) of a polyline (L,2), starting at 0."""
    step = np.linalg.norm(np.diff(polyline_m, axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(step)])


def interpolate(stations_s_m: FloatArray, values: FloatArray, s_query_m: FloatArray) -> FloatArray:
    """Linearly interpolate per-station values (L,D) at arc lengths (Q,) -> (Q,D), clamped."""
    return np.stack(
        [np.interp(s_query_m, stations_s_m, values[:, d]) for d in range(values.shape[1])], axis=1
    )


def densify(polyline_m: FloatArray, max_spacing_m: float) -> FloatArray:
    """Insert vertices so that no segment is longer than ``max_spacing_m`` (L,2) -> (L',2).

    Original vertices are kept, so corners stay exact.
    """
    seg = np.linalg.norm(np.diff(polyline_m, axis=0), axis=1)
    pieces = np.maximum(1, np.ceil(seg / max_spacing_m).astype(np.int64))
    # Fractions 0, 1/n, ..., (n-1)/n for each segment, then the last vertex.
    seg_index = np.repeat(np.arange(len(seg)), pieces)
    offsets = np.arange(pieces.sum()) - np.repeat(np.cumsum(pieces) - pieces, pieces)
    frac = offsets / pieces[seg_index]
    start = polyline_m[seg_index]
    end = polyline_m[seg_index + 1]
    dense = start + (end - start) * frac[:, None]
    return np.vstack([dense, polyline_m[-1:]])


def tangent_heading(polyline_m: FloatArray) -> FloatArray:
    """Heading (L,) of a polyline at each vertex (central differences, one-sided at the ends)."""
    d = np.gradient(polyline_m, axis=0)
    return np.arctan2(d[:, 1], d[:, 0])


def box_corners(
    center_m: FloatArray,
    heading_rad: FloatArray,
    length_m: float | FloatArray,
    width_m: float | FloatArray,
) -> FloatArray:
    """Corners (T,4,2) of oriented rectangles centred at (T,2) with headings (T,).

    Sizes are scalars, or per box with a trailing axis of 1 ((T,1)), so that they
    broadcast against the (T,2) offsets.

    Corner order: front-left, rear-left, rear-right, front-right (counter-clockwise).
    """
    c, s = np.cos(heading_rad), np.sin(heading_rad)
    forward = np.stack([c, s], axis=-1) * (length_m / 2.0)
    left = np.stack([-s, c], axis=-1) * (width_m / 2.0)
    return np.stack(
        [
            center_m + forward + left,
            center_m - forward + left,
            center_m - forward - left,
            center_m + forward - left,
        ],
        axis=-2,
    )


def polyline_normals(polyline_m: FloatArray) -> FloatArray:
    """Unit left normals (L,2) of a polyline at each vertex."""
    h = tangent_heading(polyline_m)
    return np.stack([-np.sin(h), np.cos(h)], axis=1)


def boxes_overlap(
    center_a_m: npt.ArrayLike,
    heading_a_rad: npt.ArrayLike,
    length_a_m: npt.ArrayLike,
    width_a_m: npt.ArrayLike,
    center_b_m: npt.ArrayLike,
    heading_b_rad: npt.ArrayLike,
    length_b_m: npt.ArrayLike,
    width_b_m: npt.ArrayLike,
) -> BoolArray:
    """Whether box a overlaps box b, broadcast over the leading shape (...).

    Args:
        center_a_m: (..., 2) centers of the first boxes.
        heading_a_rad: (...) their headings.
        length_a_m: (...) their lengths (scalars broadcast).
        width_a_m: (...) their widths.
        center_b_m: (..., 2) centers of the second boxes.
        heading_b_rad: (...) their headings.
        length_b_m: (...) their lengths.
        width_b_m: (...) their widths.

    Returns:
        (...) True where the interiors intersect.
    """
    ca = np.asarray(center_a_m, dtype=np.float64)
    cb = np.asarray(center_b_m, dtype=np.float64)
    ha = np.asarray(heading_a_rad, dtype=np.float64)
    hb = np.asarray(heading_b_rad, dtype=np.float64)
    la, wa = 0.5 * np.asarray(length_a_m, np.float64), 0.5 * np.asarray(width_a_m, np.float64)
    lb, wb = 0.5 * np.asarray(length_b_m, np.float64), 0.5 * np.asarray(width_b_m, np.float64)
    d = cb - ca
    fa = np.stack([np.cos(ha), np.sin(ha)], axis=-1)
    fb = np.stack([np.cos(hb), np.sin(hb)], axis=-1)
    # Edge normals of a: fa and its left normal; of b: fb and its left normal. In a's frame
    # the relative rotation has cosine c and sine s; |projections| follow from them.
    c = np.sum(fa * fb, axis=-1)
    s = fa[..., 0] * fb[..., 1] - fa[..., 1] * fb[..., 0]
    ac, as_ = np.abs(c), np.abs(s)
    d_fa = d[..., 0] * fa[..., 0] + d[..., 1] * fa[..., 1]
    d_la = -d[..., 0] * fa[..., 1] + d[..., 1] * fa[..., 0]
    d_fb = d[..., 0] * fb[..., 0] + d[..., 1] * fb[..., 1]
    d_lb = -d[..., 0] * fb[..., 1] + d[..., 1] * fb[..., 0]
    separated = (
        (np.abs(d_fa) >= la + lb * ac + wb * as_)
        | (np.abs(d_la) >= wa + lb * as_ + wb * ac)
        | (np.abs(d_fb) >= lb + la * ac + wa * as_)
        | (np.abs(d_lb) >= wb + la * as_ + wa * ac)
    )
    return np.asarray(~separated)
