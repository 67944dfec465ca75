"""Spatial occupancy metrics of the paper (section IV-B, DESIGN section 8), on plain arrays.

Per actor-frame, on a predicted grid ``p`` (H,W) in [0, 1] and a ground-truth grid ``z``
(H,W) bool (the cells the actor's swept footprint covers over the horizon). Every grid
function also takes a batch (..., H, W) and returns (...), so that many actor-frames are
scored in one vectorized call.

- Likelihoods (paper Table I): overall = mean over all cells of z p + (1 - z)(1 - p);
  positive = mean of p over z = 1; negative = mean of 1 - p over z = 0; so that
  overall = f positive + (1 - f) negative with f the share of positive cells. (The paper
  prints the per-cell term as p^Z + (1 - p)^(1 - Z); read literally that is 1 + p or 2 - p,
  so we take the evident intent, the Bernoulli likelihood p^Z (1 - p)^(1 - Z).)
- Positive likelihood per future second against the footprint at that second, aggregated
  over actor-frames as median and 25th / 75th percentiles (paper Fig. 5a).
- Modes (paper IV-C): peaks of prominence >= 0.03 along forward 180-degree arcs.
- PR-AUC and soft-IoU as in the Waymo occupancy-flow challenge; exact average precision.
- Calibration over pooled cells: reliability curve, Brier score, ECE (also on p >= 0.05).
- A paired bootstrap over scenes, and a split of actor-frames by a boolean (intersection).

Undefined per-frame values are NaN: the positive likelihood of a frame without positive
cells (and the negative one without negative cells), average precision without positives.
:func:`percentile_bands` skips NaN and reports how many values it used; the bootstrap
refuses them (filter first). Bad inputs raise ``ValueError`` naming the argument.

Shapes: H x W grid cells, S future seconds, R arc ranges, K arc samples, F actor-frames,
B batch (any leading shape written ``...``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
from scipy.signal import find_peaks

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]

MODE_RANGES_M: tuple[float, ...] = (10.0, 20.0, 30.0, 40.0, 50.0, 60.0, 70.0)
"""Arc ranges of the mode count (inside the evaluation grid's 75 m half-width)."""
MODE_PROMINENCE = 0.03
"""tau, the prominence a peak needs to count as a mode (paper: 0.03)."""
ARC_STEP_DEG = 1.0
"""Angular spacing of the arc samples."""


# --- input checks -------------------------------------------------------------------------------


def _as_prob(p: npt.ArrayLike, name: str = "p") -> FloatArray:
    arr = np.asarray(p, dtype=np.float64)
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} holds NaN or infinite values")
    if arr.size and (arr.min() < 0.0 or arr.max() > 1.0):
        raise ValueError(f"{name} must lie in [0, 1], got [{arr.min()}, {arr.max()}]")
    return arr


def _as_mask(z: npt.ArrayLike, name: str = "z") -> BoolArray:
    arr = np.asarray(z)
    if arr.dtype == np.bool_:
        return arr
    if not np.isin(arr, (0, 1)).all():
        raise ValueError(f"{name} must be boolean or 0/1")
    return arr.astype(bool)


def _grid_pair(p: npt.ArrayLike, z: npt.ArrayLike) -> tuple[FloatArray, BoolArray]:
    pa, za = _as_prob(p), _as_mask(z)
    if pa.ndim < 2 or pa.shape != za.shape:
        raise ValueError(f"p and z must be (..., H, W) of one shape, got {pa.shape} and {za.shape}")
    return pa, za


def _ratio(num: FloatArray, den: FloatArray) -> FloatArray:
    """The ratio num / den, NaN where den == 0."""
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(den > 0, num / np.where(den > 0, den, 1.0), np.nan)


# --- likelihoods (Table I) ---------------------------------------------------------------------


@dataclass(frozen=True)
class OccupancyLikelihoods:
    """Average likelihoods of one or many actor-frames (each field has the batch shape).

    Attributes:
        overall: (...) mean over all cells of z p + (1 - z)(1 - p).
        positive: (...) mean p over cells with z = 1 (NaN where there are none).
        negative: (...) mean 1 - p over cells with z = 0 (NaN where there are none).
        positive_share: (...) f, the share of cells with z = 1; overall = f positive +
            (1 - f) negative.
    """

    overall: FloatArray
    positive: FloatArray
    negative: FloatArray
    positive_share: FloatArray


def occupancy_likelihoods(p: npt.ArrayLike, z: npt.ArrayLike) -> OccupancyLikelihoods:
    """Overall, positive and negative likelihood of predicted grids p against truth z.

    Args:
        p: (..., H, W) predicted occupancy probabilities in [0, 1].
        z: (..., H, W) ground truth (bool or 0/1).

    Returns:
        The three likelihoods and the positive share, each of shape (...).
    """
    pa, za = _grid_pair(p, z)
    n = pa.shape[-1] * pa.shape[-2]
    axes = (-2, -1)
    pos_sum = np.where(za, pa, 0.0).sum(axis=axes)
    neg_sum = np.where(za, 0.0, 1.0 - pa).sum(axis=axes)
    n_pos = za.sum(axis=axes).astype(np.float64)
    n_neg = n - n_pos
    return OccupancyLikelihoods(
        overall=(pos_sum + neg_sum) / n,
        positive=_ratio(pos_sum, n_pos),
        negative=_ratio(neg_sum, n_neg),
        positive_share=n_pos / n,
    )


def positive_likelihood_per_second(p: npt.ArrayLike, z_t: npt.ArrayLike) -> FloatArray:
    """Mean predicted p over the actor's footprint at each future second (paper Fig. 5a).

    Args:
        p: (..., H, W) predicted occupancy over the horizon.
        z_t: (..., S, H, W) the true footprint at each of S future seconds.

    Returns:
        (..., S) mean p over the cells of each footprint (NaN where a footprint is empty,
        e.g. an actor that left the grid).
    """
    pa, za = _as_prob(p), _as_mask(z_t, "z_t")
    if pa.ndim < 2 or za.shape[:-3] != pa.shape[:-2] or za.shape[-2:] != pa.shape[-2:]:
        raise ValueError(
            f"z_t must be (..., S, H, W) for p (..., H, W); got {za.shape} and {pa.shape}"
        )
    hits = np.where(za, pa[..., None, :, :], 0.0).sum(axis=(-2, -1))
    return _ratio(hits, za.sum(axis=(-2, -1)).astype(np.float64))


@dataclass(frozen=True)
class PercentileBands:
    """Median and quartiles over actor-frames of a per-second (or per-range) metric.

    Attributes:
        median / p25 / p75: (S,) 50th, 25th and 75th percentile (NaN where count is 0).
        count: (S,) number of finite values used at each second.
    """

    median: FloatArray
    p25: FloatArray
    p75: FloatArray
    count: IntArray


def percentile_bands(values: npt.ArrayLike) -> PercentileBands:
    """Aggregate (F, S) values over actor-frames (axis 0), skipping NaN."""
    v = np.asarray(values, dtype=np.float64)
    if v.ndim != 2:
        raise ValueError(f"values must be (F, S), got shape {v.shape}")
    count = np.isfinite(v).sum(axis=0)
    q = np.full((3, v.shape[1]), np.nan)
    cols = count > 0
    if cols.any():
        q[:, cols] = np.nanpercentile(v[:, cols], [50.0, 25.0, 75.0], axis=0)
    return PercentileBands(median=q[0], p25=q[1], p75=q[2], count=count.astype(np.int64))


# --- modes along arcs (paper IV-C) -------------------------------------------------------------


@dataclass(frozen=True)
class ArcGeometry:
    """Where the actor sits in a grid and which way it faces, in grid index coordinates.

    Grid index coordinates are (row, col) with the center of cell (i, j) at (i, j), so a
    value of ``p[i, j]`` is read at integer coordinates and bilinear interpolation works
    between cell centers. A 150 x 150 grid centered on the actor has it at (74.5, 74.5).

    Attributes:
        resolution_m: metres per cell (the evaluation grid: 1 m).
        center_rc: (2,) the actor's center (row, col).
        forward_rc: (2,) the actor's forward direction (d_row, d_col) in index space; it is
            normalized here. The arc spans +-90 degrees about it; which side comes first
            does not change the mode count.
    """

    resolution_m: float
    center_rc: FloatArray
    forward_rc: FloatArray

    def __post_init__(self) -> None:
        if not (math.isfinite(self.resolution_m) and self.resolution_m > 0):
            raise ValueError(f"ArcGeometry.resolution_m must be > 0, got {self.resolution_m}")
        center = np.asarray(self.center_rc, dtype=np.float64)
        forward = np.asarray(self.forward_rc, dtype=np.float64)
        if center.shape != (2,) or not np.isfinite(center).all():
            raise ValueError(f"ArcGeometry.center_rc must be 2 finite numbers, got {center}")
        norm = float(np.linalg.norm(forward)) if forward.shape == (2,) else 0.0
        if not (math.isfinite(norm) and norm > 0):
            raise ValueError(f"ArcGeometry.forward_rc must be a non-zero 2-vector, got {forward}")
        object.__setattr__(self, "center_rc", center)
        object.__setattr__(self, "forward_rc", forward / norm)

    @classmethod
    def centered(
        cls, shape_hw: tuple[int, int], resolution_m: float, forward_rc: npt.ArrayLike
    ) -> ArcGeometry:
        """The actor at the grid's center ((H - 1) / 2, (W - 1) / 2), facing ``forward_rc``."""
        h, w = shape_hw
        return cls(
            resolution_m=resolution_m,
            center_rc=np.array([(h - 1) / 2.0, (w - 1) / 2.0]),
            forward_rc=np.asarray(forward_rc, dtype=np.float64),
        )

    def arc_points_rc(self, ranges_m: FloatArray, angles_rad: FloatArray) -> FloatArray:
        """(R, K, 2) index coordinates of the arc samples at ranges (R,) and angles (K,)."""
        f = self.forward_rc
        side = np.array([-f[1], f[0]])
        direction = np.cos(angles_rad)[:, None] * f + np.sin(angles_rad)[:, None] * side
        radius = np.asarray(ranges_m, dtype=np.float64)[:, None, None] / self.resolution_m
        return self.center_rc + radius * direction[None]


def _bilinear(p: FloatArray, points_rc: FloatArray) -> FloatArray:
    """Sample grids p (B,H,W) at points (B,R,K,2) bilinearly; 0 outside the grid -> (B,R,K)."""
    b, h, w = p.shape
    r, c = points_rc[..., 0], points_rc[..., 1]
    r0, c0 = np.floor(r).astype(np.int64), np.floor(c).astype(np.int64)
    fr, fc = r - r0, c - c0
    batch = np.arange(b).reshape(b, *([1] * (points_rc.ndim - 2)))
    out = np.zeros(r.shape)
    for dr, dc, weight in (
        (0, 0, (1 - fr) * (1 - fc)),
        (0, 1, (1 - fr) * fc),
        (1, 0, fr * (1 - fc)),
        (1, 1, fr * fc),
    ):
        rr, cc = r0 + dr, c0 + dc
        inside = (rr >= 0) & (rr < h) & (cc >= 0) & (cc < w)
        vals = p[batch, np.clip(rr, 0, h - 1), np.clip(cc, 0, w - 1)]
        out += np.where(inside, vals, 0.0) * weight
    return out


def _batched(
    p: npt.ArrayLike, geometry: ArcGeometry | Sequence[ArcGeometry]
) -> tuple[FloatArray, tuple[int, ...], list[ArcGeometry]]:
    pa = _as_prob(p)
    if pa.ndim < 2:
        raise ValueError(f"p must be (..., H, W), got shape {pa.shape}")
    lead = pa.shape[:-2]
    flat = pa.reshape(-1, *pa.shape[-2:])
    geoms = [geometry] if isinstance(geometry, ArcGeometry) else list(geometry)
    if len(geoms) not in (1, len(flat)):
        raise ValueError(
            f"geometry: give one ArcGeometry or one per grid ({len(flat)}), got {len(geoms)}"
        )
    return flat, lead, geoms


def arc_profiles(
    p: npt.ArrayLike,
    geometry: ArcGeometry | Sequence[ArcGeometry],
    ranges_m: Sequence[float] = MODE_RANGES_M,
    step_deg: float = ARC_STEP_DEG,
) -> tuple[FloatArray, FloatArray]:
    """1D likelihoods along forward 180-degree arcs (the curves of paper Fig. 4, right).

    Args:
        p: (..., H, W) predicted occupancy grids.
        geometry: the actor's place and heading in the grids: one for all, or one per grid
            (in the flattened order of ``...``).
        ranges_m: (R,) arc radii.
        step_deg: angular spacing; the arc runs from -90 to +90 degrees inclusive.

    Returns:
        Profiles (..., R, K) of bilinearly interpolated p (0 outside the grid) and the
        angles (K,) in radians, relative to the forward direction.
    """
    flat, lead, geoms = _batched(p, geometry)
    num = round(180.0 / step_deg)
    if num < 2 or not math.isclose(num * step_deg, 180.0, rel_tol=1e-9):
        raise ValueError(f"step_deg must divide 180 into at least 2 steps, got {step_deg}")
    angles = np.deg2rad(np.linspace(-90.0, 90.0, num + 1))
    ranges = np.asarray(ranges_m, dtype=np.float64)
    points = np.stack([g.arc_points_rc(ranges, angles) for g in geoms])  # (1|B, R, K, 2)
    points = np.broadcast_to(points, (len(flat), *points.shape[1:]))
    profiles = _bilinear(flat, points)
    return profiles.reshape(*lead, len(ranges), len(angles)), angles


def count_modes(
    p: npt.ArrayLike,
    geometry: ArcGeometry | Sequence[ArcGeometry],
    ranges_m: Sequence[float] = MODE_RANGES_M,
    prominence: float = MODE_PROMINENCE,
    step_deg: float = ARC_STEP_DEG,
    pad_ends: bool = True,
) -> IntArray:
    """Number of spatial modes at each range (paper IV-C): peaks along forward arcs.

    Each arc profile of :func:`arc_profiles` is padded with one 0 at each end (so that a
    maximum at the arc's end is a peak, with the pad as its outer base) and its peaks with
    prominence >= ``prominence`` are counted with ``scipy.signal.find_peaks``. Flat-topped
    peaks count once (profiles are rounded to 1e-12 first, so that rounding ripples on a
    plateau do not make two peaks of it).

    Args:
        p: (..., H, W) predicted occupancy grids.
        geometry: as for :func:`arc_profiles`.
        ranges_m: (R,) arc radii (paper: 10..70 m).
        prominence: tau (paper: 0.03).
        step_deg: angular spacing of the samples (paper: 1 degree).
        pad_ends: pad the profiles (False only to show what the padding is for).

    Returns:
        (..., R) mode counts.
    """
    profiles, _ = arc_profiles(p, geometry, ranges_m, step_deg)
    # Rounding makes plateaus exactly flat: bilinear interpolation between two equal cells
    # leaves 1e-16 ripples, which would split one flat-topped peak into two of full prominence.
    flat = np.round(profiles.reshape(-1, profiles.shape[-1]), 12)
    if pad_ends:
        flat = np.pad(flat, ((0, 0), (1, 1)))
    counts = np.fromiter(
        (len(find_peaks(row, prominence=prominence)[0]) for row in flat),
        dtype=np.int64,
        count=len(flat),
    )
    return counts.reshape(profiles.shape[:-1])


# --- ranking and overlap (Waymo occupancy-flow definitions) -------------------------------------


def average_precision(p: npt.ArrayLike, z: npt.ArrayLike) -> FloatArray:
    """Exact average precision over all distinct thresholds, per grid.

    AP = sum over thresholds of (R_n - R_(n-1)) P_n with cells ranked by p, equal p values
    forming one threshold (as ``sklearn.metrics.average_precision_score``).

    Args:
        p: (..., H, W) predicted occupancy.
        z: (..., H, W) ground truth.

    Returns:
        (...) AP in [0, 1]; NaN where a grid has no positive cell.
    """
    pa, za = _grid_pair(p, z)
    lead = pa.shape[:-2]
    scores = pa.reshape(-1, pa.shape[-1] * pa.shape[-2])
    labels = za.reshape(scores.shape)
    n = scores.shape[1]
    order = np.argsort(-scores, axis=1, kind="stable")
    s = np.take_along_axis(scores, order, axis=1)
    y = np.take_along_axis(labels, order, axis=1)
    tp = np.cumsum(y, axis=1)
    # The last cell of each run of equal scores closes a threshold; every cell takes the
    # precision at the end of its run.
    is_end = np.ones_like(y)
    is_end[:, :-1] = s[:, 1:] != s[:, :-1]
    idx = np.where(is_end, np.arange(n), n - 1)
    end = np.minimum.accumulate(idx[:, ::-1], axis=1)[:, ::-1]
    precision_at_end = np.take_along_axis(tp, end, axis=1) / (end + 1.0)
    num_pos = y.sum(axis=1).astype(np.float64)
    ap = _ratio(np.where(y, precision_at_end, 0.0).sum(axis=1), num_pos)
    return ap.reshape(lead)


def _keras_thresholds(num_thresholds: int) -> FloatArray:
    eps = 1e-7
    inner = [(i + 1) / (num_thresholds - 1) for i in range(num_thresholds - 2)]
    return np.array([-eps, *inner, 1.0 + eps])


def pr_auc(p: npt.ArrayLike, z: npt.ArrayLike, num_thresholds: int = 100) -> FloatArray:
    """Area under the precision-recall curve as the Waymo occupancy-flow challenge scores it.

    Waymo's ``_compute_occupancy_auc`` uses ``tf.keras.metrics.AUC(num_thresholds=100,
    curve='PR', summation_method='interpolation')``: thresholds -eps, 1/99, ..., 98/99, 1+eps
    (a cell is predicted occupied where p > threshold) and the Davis-Goadrich interpolation
    of precision between thresholds, which is what this reproduces, per grid (Waymo pools the
    cells of a batch; pass one actor-frame per grid to get per-frame values).

    Args:
        p: (..., H, W) predicted occupancy.
        z: (..., H, W) ground truth.
        num_thresholds: number of thresholds (>= 3).

    Returns:
        (...) PR-AUC in [0, 1]; 0 where a grid has no positive cell (Keras divides no-NaN).
    """
    if num_thresholds < 3:
        raise ValueError(f"num_thresholds must be >= 3, got {num_thresholds}")
    pa, za = _grid_pair(p, z)
    lead = pa.shape[:-2]
    scores = pa.reshape(-1, pa.shape[-1] * pa.shape[-2])
    labels = za.reshape(scores.shape)
    b = len(scores)
    thr = _keras_thresholds(num_thresholds)
    # bucket j = number of thresholds strictly below the score: counted positive at t_0..t_j-1.
    bucket = np.searchsorted(thr, scores, side="left")
    offset = np.arange(b)[:, None] * (num_thresholds + 1)
    size = b * (num_thresholds + 1)
    pos_hist = np.bincount((bucket + offset)[labels], minlength=size).reshape(b, -1)
    neg_hist = np.bincount((bucket + offset)[~labels], minlength=size).reshape(b, -1)
    # tp[i] = positives with bucket > i: reverse cumulative sums from bucket T down.
    tp = np.cumsum(pos_hist[:, ::-1], axis=1)[:, ::-1][:, 1:].astype(np.float64)
    fp = np.cumsum(neg_hist[:, ::-1], axis=1)[:, ::-1][:, 1:].astype(np.float64)
    fn = labels.sum(axis=1, keepdims=True) - tp
    dtp = tp[:, :-1] - tp[:, 1:]
    pred_pos = tp + fp
    dp = pred_pos[:, :-1] - pred_pos[:, 1:]
    with np.errstate(invalid="ignore", divide="ignore"):
        slope = np.where(dp > 0, dtp / np.where(dp > 0, dp, 1.0), 0.0)
        intercept = tp[:, 1:] - slope * pred_pos[:, 1:]
        both = (pred_pos[:, :-1] > 0) & (pred_pos[:, 1:] > 0)
        ratio = np.where(both, pred_pos[:, :-1] / np.where(both, pred_pos[:, 1:], 1.0), 1.0)
        den = tp[:, 1:] + fn[:, 1:]
        inc = slope * (dtp + intercept * np.log(ratio))
        inc = np.where(den > 0, inc / np.where(den > 0, den, 1.0), 0.0)
    return inc.sum(axis=1).reshape(lead)


def soft_iou(p: npt.ArrayLike, z: npt.ArrayLike) -> FloatArray:
    """Soft IoU sum(p z) / sum(p + z - p z) per grid (Waymo; 0 where both are empty)."""
    pa, za = _grid_pair(p, z)
    zf = za.astype(np.float64)
    inter = (pa * zf).sum(axis=(-2, -1))
    union = (pa + zf - pa * zf).sum(axis=(-2, -1))
    return np.where(union > 0, inter / np.where(union > 0, union, 1.0), 0.0)


# --- calibration over pooled cells --------------------------------------------------------------


@dataclass(frozen=True)
class Calibration:
    """Reliability of predicted probabilities, pooled over cells of many actor-frames.

    Attributes:
        bin_edges: (N+1,) equal-width bins of p over [0, 1] (the last one includes 1).
        mean_predicted: (N,) mean p of the cells in each bin (0 where count is 0).
        observed_frequency: (N,) share of occupied cells in each bin (0 where count is 0).
        count: (N,) cells per bin; ``count > 0`` masks the curve.
        brier: mean (p - z)^2 over all cells.
        ece: expected calibration error, sum over bins of count/total |mean p - frequency|.
        min_p: the threshold of the restricted scores below.
        ece_above: ECE over the cells with p >= ``min_p`` only (same bins, weights among
            those cells), since the many near-zero negatives otherwise dominate it.
        brier_above: Brier score over the cells with p >= ``min_p``.
        count_above: number of cells with p >= ``min_p``.
    """

    bin_edges: FloatArray = field(repr=False)
    mean_predicted: FloatArray = field(repr=False)
    observed_frequency: FloatArray = field(repr=False)
    count: IntArray = field(repr=False)
    brier: float
    ece: float
    min_p: float
    ece_above: float
    brier_above: float
    count_above: int


def _bincount(idx: IntArray, weights: FloatArray | None, size: int) -> FloatArray:
    return np.asarray(np.bincount(idx, weights=weights, minlength=size), dtype=np.float64)


def _ece(sum_p: FloatArray, sum_z: FloatArray, count: FloatArray) -> float:
    total = count.sum()
    if total == 0:
        return float("nan")
    return float(np.abs(sum_p - sum_z).sum() / total)  # = sum_b n_b/N |mean p - freq|


def calibration(
    p: npt.ArrayLike, z: npt.ArrayLike, num_bins: int = 20, min_p: float = 0.05
) -> Calibration:
    """Reliability curve, Brier score and ECE of pooled (p, z) pairs.

    Args:
        p: predicted probabilities, any shape (e.g. concatenated grids of many frames).
        z: ground truth of the same shape.
        num_bins: equal-width bins over [0, 1] (20 bins of 0.05 put ``min_p`` on an edge).
        min_p: threshold of the restricted ECE and Brier score.

    Returns:
        The curve and scores; the restricted scores are NaN where no cell has p >= min_p.
    """
    pa, za = _as_prob(p).ravel(), _as_mask(z).ravel()
    if pa.shape != za.shape or pa.size == 0:
        raise ValueError(f"p and z must be non-empty and of one size, got {pa.size} and {za.size}")
    if num_bins < 1:
        raise ValueError(f"num_bins must be >= 1, got {num_bins}")
    if not 0.0 <= min_p <= 1.0:
        raise ValueError(f"min_p must be in [0, 1], got {min_p}")
    edges = np.linspace(0.0, 1.0, num_bins + 1)
    idx = np.clip(np.searchsorted(edges, pa, side="right") - 1, 0, num_bins - 1)
    zf = za.astype(np.float64)
    count = _bincount(idx, None, num_bins)
    sum_p = _bincount(idx, pa, num_bins)
    sum_z = _bincount(idx, zf, num_bins)
    above = pa >= min_p
    count_a = _bincount(idx[above], None, num_bins)
    sum_p_a = _bincount(idx[above], pa[above], num_bins)
    sum_z_a = _bincount(idx[above], zf[above], num_bins)
    sq = (pa - zf) ** 2
    return Calibration(
        bin_edges=edges,
        mean_predicted=np.where(count > 0, sum_p / np.maximum(count, 1.0), 0.0),
        observed_frequency=np.where(count > 0, sum_z / np.maximum(count, 1.0), 0.0),
        count=count.astype(np.int64),
        brier=float(sq.mean()),
        ece=_ece(sum_p, sum_z, count),
        min_p=float(min_p),
        ece_above=_ece(sum_p_a, sum_z_a, count_a),
        brier_above=float(sq[above].mean()) if above.any() else float("nan"),
        count_above=int(above.sum()),
    )


# --- paired bootstrap over scenes, and splits ---------------------------------------------------


@dataclass(frozen=True)
class BootstrapInterval:
    """A mean over actor-frames with its bootstrap confidence interval.

    Attributes:
        mean: the mean over all actor-frames (not resampled).
        low / high: percentile interval of the resampled means.
        confidence: e.g. 0.95.
        num_scenes: scenes resampled.
        num_actor_frames: actor-frames behind the mean.
    """

    mean: float
    low: float
    high: float
    confidence: float
    num_scenes: int
    num_actor_frames: int

    @property
    def width(self) -> float:
        """The interval's width, high - low."""
        return self.high - self.low


def _method_values(
    values_by_method: Mapping[str, npt.ArrayLike], num_frames: int
) -> dict[str, FloatArray]:
    out = {}
    for name, values in values_by_method.items():
        v = np.asarray(values, dtype=np.float64)
        if v.shape != (num_frames,):
            raise ValueError(f"values of {name!r} must have shape ({num_frames},), got {v.shape}")
        if not np.isfinite(v).all():
            raise ValueError(f"values of {name!r} hold NaN or infinite entries; filter them first")
        out[name] = v
    return out


def scene_bootstrap(
    values_by_method: Mapping[str, npt.ArrayLike],
    scene_ids: npt.ArrayLike,
    num_resamples: int = 1000,
    seed: int = 0,
    differences: Sequence[tuple[str, str]] = (),
    confidence: float = 0.95,
) -> dict[str, BootstrapInterval]:
    """Paired bootstrap over scenes of per-actor-frame metrics (frames 0.1 s apart correlate).

    Each resample draws as many scenes as there are, with replacement; a drawn scene brings
    all its actor-frames (twice if drawn twice), and a method's resampled value is the mean
    over the actor-frames of the resample. The same resamples serve every method, so the
    differences are paired. Intervals are percentile intervals.

    Args:
        values_by_method: method name -> (F,) per-actor-frame metric (finite).
        scene_ids: (F,) the scene of each actor-frame (any hashable numpy values).
        num_resamples: bootstrap resamples.
        seed: seed of the resampling generator.
        differences: pairs (a, b) whose difference a - b gets its interval.
        confidence: coverage of the intervals.

    Returns:
        Name -> interval, for each method and for each difference under ``"a - b"``.
    """
    ids = np.asarray(scene_ids)
    if ids.ndim != 1 or len(ids) == 0:
        raise ValueError(f"scene_ids must be a non-empty (F,) array, got shape {ids.shape}")
    if num_resamples < 1 or not 0 < confidence < 1:
        raise ValueError(
            f"need num_resamples >= 1 and confidence in (0, 1), got {num_resamples}, {confidence}"
        )
    values = _method_values(values_by_method, len(ids))
    for a, b in differences:
        for name in (a, b):
            if name not in values:
                raise ValueError(f"difference ({a!r}, {b!r}): no method {name!r}")
    _, scene_of = np.unique(ids, return_inverse=True)
    num_scenes = int(scene_of.max()) + 1
    frames_per_scene = np.bincount(scene_of, minlength=num_scenes).astype(np.float64)
    rng = np.random.default_rng(seed)
    draws = rng.multinomial(num_scenes, np.full(num_scenes, 1.0 / num_scenes), size=num_resamples)
    frames_drawn = draws @ frames_per_scene  # (R,) >= 1: every scene has a frame
    tail = 50.0 * (1.0 - confidence)

    def interval(v: FloatArray) -> BootstrapInterval:
        per_scene = np.bincount(scene_of, weights=v, minlength=num_scenes)
        resampled = (draws @ per_scene) / frames_drawn
        low, high = np.percentile(resampled, [tail, 100.0 - tail])
        return BootstrapInterval(
            mean=float(v.mean()),
            low=float(low),
            high=float(high),
            confidence=confidence,
            num_scenes=num_scenes,
            num_actor_frames=len(v),
        )

    out = {name: interval(v) for name, v in values.items()}
    for a, b in differences:
        out[f"{a} - {b}"] = interval(values[a] - values[b])
    return out


@dataclass(frozen=True)
class ActorFrameSet:
    """A subset of actor-frames, ready for :func:`scene_bootstrap`.

    Attributes:
        values_by_method: method name -> (F',) metric values.
        scene_ids: (F',) scene of each actor-frame.
        index: (F',) positions of these actor-frames in the full set.
    """

    values_by_method: dict[str, FloatArray]
    scene_ids: npt.NDArray[np.generic]
    index: IntArray


def split_actor_frames(
    values_by_method: Mapping[str, npt.ArrayLike],
    scene_ids: npt.ArrayLike,
    mask: npt.ArrayLike,
    names: tuple[str, str] = ("in", "out"),
) -> dict[str, ActorFrameSet]:
    """Split actor-frames by a boolean per frame: ``names[0]`` where True, ``names[1]`` else."""
    ids = np.asarray(scene_ids)
    m = _as_mask(mask, "mask")
    if m.shape != ids.shape or ids.ndim != 1:
        raise ValueError(
            f"mask and scene_ids must be (F,) of one shape, got {m.shape}, {ids.shape}"
        )
    values = {k: np.asarray(v, dtype=np.float64) for k, v in values_by_method.items()}
    for k, v in values.items():
        if v.shape != ids.shape:
            raise ValueError(f"values of {k!r} must have shape {ids.shape}, got {v.shape}")
    out = {}
    for name, sel in ((names[0], m), (names[1], ~m)):
        index = np.flatnonzero(sel)
        out[name] = ActorFrameSet(
            values_by_method={k: v[index] for k, v in values.items()},
            scene_ids=ids[index],
            index=index,
        )
    return out


def split_by_intersection(
    values_by_method: Mapping[str, npt.ArrayLike],
    scene_ids: npt.ArrayLike,
    in_intersection: npt.ArrayLike,
) -> dict[str, ActorFrameSet]:
    """Split actor-frames into ``"intersection"`` and ``"not_intersection"``.

    ``in_intersection`` (F,) says, per actor-frame, whether the actor is in (or its
    candidate paths enter) an intersection; the caller decides which (e.g. from
    ``LanePath`` lanes with ``is_intersection``).
    """
    return split_actor_frames(
        values_by_method, scene_ids, in_intersection, names=("intersection", "not_intersection")
    )
