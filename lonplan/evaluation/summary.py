"""Per-actor-frame scores of every method and their aggregation into the paper's tables.

:func:`score_grids` scores the predicted 2D grids of M methods on F actor-frames with the
metrics of :mod:`lonplan.evaluation.metrics` and keeps, per actor-frame, only what the
aggregation needs (a :class:`ScoredFrames`: a few numbers per method and frame, the
calibration bins as sums), so that the scores of a whole validation set fit in memory and
in small files. :func:`summarize` aggregates them over actor-frames:

- likelihoods (overall, positive, negative), PR-AUC, soft-IoU and the Brier score: means over
  actor-frames (every frame has the same number of cells, so the mean Brier score is the
  pooled one), with 95 % intervals from the paired scene bootstrap
  (:func:`~lonplan.evaluation.metrics.scene_bootstrap`);
- positive likelihood per future second: median, 25th and 75th percentile over actor-frames
  (:func:`~lonplan.evaluation.metrics.percentile_bands`; frames whose footprint at that
  second left the grid are skipped);
- modes per range: mean over actor-frames with bootstrap intervals, and the share of
  actor-frames with two modes or more;
- calibration: the reliability curve, ECE and ECE over the cells with p >= 0.05 of all
  cells pooled over actor-frames (from the summed bins, exactly what
  :func:`~lonplan.evaluation.metrics.calibration` gives on the concatenated cells), with
  intervals from the same scene resamples as the bootstrap (same seed, same draws);
- differences between methods (``"lon - mtp"``, ...) on the same resamples, and every metric
  split by intersection / not.

A method that did not predict an actor-frame (LON: no candidate path; UKF: too short a
history) is scored on an all-zero grid there, so that all methods are compared on the same
actor-frames; ``n_missing`` counts those frames.

Shapes: M methods, F actor-frames, S future seconds, R arc ranges, B calibration bins,
H x W grid cells.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
import numpy.typing as npt

from lonplan.errors import ConfigError, DataFormatError
from lonplan.evaluation.metrics import (
    MODE_RANGES_M,
    ArcGeometry,
    BootstrapInterval,
    calibration,
    count_modes,
    occupancy_likelihoods,
    percentile_bands,
    positive_likelihood_per_second,
    pr_auc,
    scene_bootstrap,
    soft_iou,
    split_by_intersection,
)

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]
StrArray = npt.NDArray[np.str_]

CALIBRATION_BINS = 20
"""Equal-width bins of the reliability curve (0.05 wide: ``CALIBRATION_MIN_P`` is an edge)."""
CALIBRATION_MIN_P = 0.05
"""Threshold of the restricted ECE (near-zero negatives otherwise dominate it)."""
MEAN_METRICS: tuple[str, ...] = ("overall", "positive", "negative", "pr_auc", "soft_iou", "brier")
"""Per-actor-frame metrics aggregated as means with scene-bootstrap intervals."""
PAPER_TABLE_I: dict[str, tuple[float, float, float]] = {
    "ukf": (0.9873, 0.3709, 0.9911),
    "mtp": (0.9955, 0.6577, 0.9976),
    "lon": (0.9934, 0.7482, 0.9949),
}
"""The paper's Table I (ATG4D validation, 9 s): overall, positive, negative likelihood."""


@dataclass(frozen=True, eq=False)
class ScoredFrames:
    """Scores of M methods on F actor-frames (what a part file holds, and what is aggregated).

    Attributes:
        methods: (M,) method names.
        scene_ids / actor_ids: (F,) the actor-frames' scene and actor.
        t_index: (F,) their step.
        in_intersection: (F,) whether the actor drives through an intersection within the
            horizon (see :func:`lonplan.evaluation.runner.in_intersection`).
        missing: (M, F) the method made no prediction (scored on an all-zero grid).
        overall / positive / negative / positive_share: (M, F) likelihoods and the share of
            positive cells.
        pr_auc / soft_iou / brier: (M, F) per-frame PR-AUC, soft-IoU and Brier score.
        sq_err_above / count_above: (M, F) sum of (p - z)^2 over the cells with p >= the
            calibration threshold, and their number.
        positive_by_time: (M, F, S) positive likelihood against the footprint at each second
            (NaN where the footprint left the grid).
        modes: (M, F, R) number of modes on the arc at each range.
        cal_count / cal_sum_p / cal_sum_z: (M, F, B) calibration bins: cells, sum of p and
            number of occupied cells per bin.
        times_s: (S,) the seconds of ``positive_by_time``.
        ranges_m: (R,) the arc ranges of ``modes``.
        bin_edges: (B+1,) calibration bin edges.
        min_p: calibration threshold of the restricted scores (a bin edge).
    """

    methods: tuple[str, ...]
    scene_ids: StrArray
    actor_ids: StrArray
    t_index: IntArray
    in_intersection: BoolArray
    missing: BoolArray
    overall: FloatArray
    positive: FloatArray
    negative: FloatArray
    positive_share: FloatArray
    pr_auc: FloatArray
    soft_iou: FloatArray
    brier: FloatArray
    sq_err_above: FloatArray
    count_above: FloatArray
    positive_by_time: FloatArray
    modes: IntArray
    cal_count: FloatArray
    cal_sum_p: FloatArray
    cal_sum_z: FloatArray
    times_s: FloatArray
    ranges_m: FloatArray
    bin_edges: FloatArray
    min_p: float

    def __post_init__(self) -> None:
        m, f = len(self.methods), len(self.scene_ids)
        s, r, b = len(self.times_s), len(self.ranges_m), len(self.bin_edges) - 1
        want = {
            "actor_ids": (f,),
            "t_index": (f,),
            "in_intersection": (f,),
            "positive_by_time": (m, f, s),
            "modes": (m, f, r),
            "cal_count": (m, f, b),
            "cal_sum_p": (m, f, b),
            "cal_sum_z": (m, f, b),
        }
        for name in _PER_METHOD:
            want[name] = (m, f)
        for name, shape in want.items():
            got = np.shape(getattr(self, name))
            if got != shape:
                raise ValueError(f"ScoredFrames.{name} must have shape {shape}, got {got}")
        if len(set(self.methods)) != m:
            raise ValueError(f"ScoredFrames.methods must be unique, got {self.methods}")

    @property
    def num_frames(self) -> int:
        """F."""
        return len(self.scene_ids)

    def method_index(self, name: str) -> int:
        """Position of a method in :attr:`methods`."""
        try:
            return self.methods.index(name)
        except ValueError:
            raise ConfigError(f"no method {name!r} among {list(self.methods)}") from None

    def to_arrays(self) -> dict[str, np.ndarray]:
        """Plain arrays for ``np.savez`` (no pickled objects)."""
        out = {f.name: np.asarray(getattr(self, f.name)) for f in fields(self)}
        out["methods"] = np.asarray(self.methods, dtype=np.str_)
        out["min_p"] = np.asarray(self.min_p)
        return out

    @classmethod
    def from_arrays(cls, arrays: Any, where: str = "") -> ScoredFrames:
        """Inverse of :meth:`to_arrays` (``arrays``: a mapping or an ``NpzFile``)."""
        names = [f.name for f in fields(cls)]
        missing = [n for n in names if n not in arrays]
        if missing:
            raise DataFormatError(f"{where}: scored frames lack {missing}")
        values: dict[str, Any] = {n: np.asarray(arrays[n]) for n in names}
        values["methods"] = tuple(str(x) for x in values["methods"].tolist())
        values["min_p"] = float(values["min_p"])
        return cls(**values)

    @classmethod
    def concatenate(cls, parts: Sequence[ScoredFrames]) -> ScoredFrames:
        """All actor-frames of ``parts`` (same methods, seconds, ranges and bins) in order."""
        if not parts:
            raise ValueError("concatenate needs at least one ScoredFrames")
        first = parts[0]
        for p in parts[1:]:
            same = (
                p.methods == first.methods
                and np.array_equal(p.times_s, first.times_s)
                and np.array_equal(p.ranges_m, first.ranges_m)
                and np.array_equal(p.bin_edges, first.bin_edges)
                and p.min_p == first.min_p
            )
            if not same:
                raise ValueError(
                    f"cannot concatenate scores of methods {p.methods} with {first.methods} "
                    "(or of other seconds, ranges or bins)"
                )
        values: dict[str, Any] = {}
        for f in fields(cls):
            if f.name in _SHARED:
                values[f.name] = getattr(first, f.name)
            elif f.name in _PER_FRAME:
                values[f.name] = np.concatenate([getattr(p, f.name) for p in parts])
            else:
                values[f.name] = np.concatenate([getattr(p, f.name) for p in parts], axis=1)
        return cls(**values)

    def select(self, index: npt.ArrayLike) -> ScoredFrames:
        """The actor-frames at ``index`` (F',)."""
        idx = np.asarray(index, dtype=np.int64)
        values: dict[str, Any] = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name in _SHARED:
                values[f.name] = v
            elif f.name in _PER_FRAME:
                values[f.name] = v[idx]
            else:
                values[f.name] = v[:, idx]
        return ScoredFrames(**values)


_PER_METHOD = (
    "missing",
    "overall",
    "positive",
    "negative",
    "positive_share",
    "pr_auc",
    "soft_iou",
    "brier",
    "sq_err_above",
    "count_above",
)
_PER_FRAME = ("scene_ids", "actor_ids", "t_index", "in_intersection")
_SHARED = ("methods", "times_s", "ranges_m", "bin_edges", "min_p")


def check_calibration_bins(num_bins: int, min_p: float) -> None:
    """:class:`ConfigError` unless ``min_p`` is an edge of ``num_bins`` equal bins over [0, 1]."""
    if num_bins < 1 or not 0.0 <= min_p <= 1.0:
        raise ConfigError(f"need num_bins >= 1 and min_p in [0, 1], got {num_bins}, {min_p}")
    if abs(min_p * num_bins - round(min_p * num_bins)) > 1e-9:
        raise ConfigError(
            f"min_p {min_p} must be an edge of {num_bins} equal bins, so that the restricted "
            "ECE can be pooled from the bins"
        )


def score_grids(
    methods: Sequence[str],
    grids: npt.ArrayLike,
    truth: npt.ArrayLike,
    truth_by_second: npt.ArrayLike,
    geometry: ArcGeometry,
    times_s: npt.ArrayLike,
    scene_ids: Sequence[str],
    actor_ids: Sequence[str],
    t_index: npt.ArrayLike,
    in_intersection: npt.ArrayLike,
    missing: npt.ArrayLike | None = None,
    ranges_m: Sequence[float] = MODE_RANGES_M,
    num_bins: int = CALIBRATION_BINS,
    min_p: float = CALIBRATION_MIN_P,
) -> ScoredFrames:
    """Score M methods' grids on F actor-frames.

    Args:
        methods: (M,) names.
        grids: (M, F, H, W) predicted occupancy in [0, 1].
        truth: (F, H, W) ground truth (swept footprint over the horizon).
        truth_by_second: (F, S, H, W) the footprint at each second of ``times_s``.
        geometry: where the actor is in the grids and which way it faces (one for all).
        times_s: (S,) those seconds.
        scene_ids: (F,) scene of each frame.
        actor_ids: (F,) actor of each frame.
        t_index: (F,) step of each frame.
        in_intersection: (F,) whether each frame's actor drives through a junction.
        missing: (M, F) frames a method did not predict (None: none).
        ranges_m: (R,) arc ranges of the mode count.
        num_bins: calibration bins over [0, 1].
        min_p: threshold of the restricted ECE (a bin edge).

    Returns:
        The scores.
    """
    check_calibration_bins(num_bins, min_p)
    p = np.asarray(grids, dtype=np.float64)
    z = np.asarray(truth).astype(bool)
    z_t = np.asarray(truth_by_second).astype(bool)
    m = len(methods)
    if p.ndim != 4 or p.shape[0] != m or p.shape[1:] != z.shape:
        raise ValueError(
            f"grids must be (M={m}, F, H, W) matching truth (F, H, W); got {p.shape}, {z.shape}"
        )
    f = p.shape[1]
    zb = np.broadcast_to(z, p.shape)
    lik = occupancy_likelihoods(p, zb)
    pbt = positive_likelihood_per_second(p, np.broadcast_to(z_t, (m, *z_t.shape)))
    modes = count_modes(p, geometry, ranges_m) if f else np.zeros((m, 0, len(ranges_m)), np.int64)
    b = num_bins
    cal = np.zeros((3, m, f, b))
    brier = np.zeros((m, f))
    sq_above = np.zeros((m, f))
    count_above = np.zeros((m, f))
    for i in range(m):
        for j in range(f):
            c = calibration(p[i, j], z[j], num_bins=b, min_p=min_p)
            cal[0, i, j] = c.count
            cal[1, i, j] = c.mean_predicted * c.count
            cal[2, i, j] = c.observed_frequency * c.count
            brier[i, j] = c.brier
            count_above[i, j] = c.count_above
            sq_above[i, j] = c.brier_above * c.count_above if c.count_above else 0.0
    return ScoredFrames(
        methods=tuple(methods),
        scene_ids=np.asarray(scene_ids, dtype=np.str_).reshape(f),
        actor_ids=np.asarray(actor_ids, dtype=np.str_).reshape(f),
        t_index=np.asarray(t_index, dtype=np.int64).reshape(f),
        in_intersection=np.asarray(in_intersection, dtype=bool).reshape(f),
        missing=np.zeros((m, f), bool) if missing is None else np.asarray(missing, dtype=bool),
        overall=lik.overall,
        positive=lik.positive,
        negative=lik.negative,
        positive_share=lik.positive_share,
        pr_auc=pr_auc(p, zb) if f else np.zeros((m, 0)),
        soft_iou=soft_iou(p, zb),
        brier=brier,
        sq_err_above=sq_above,
        count_above=count_above,
        positive_by_time=pbt,
        modes=np.asarray(modes, dtype=np.int64),
        cal_count=cal[0],
        cal_sum_p=cal[1],
        cal_sum_z=cal[2],
        times_s=np.asarray(times_s, dtype=np.float64),
        ranges_m=np.asarray(ranges_m, dtype=np.float64),
        bin_edges=np.linspace(0.0, 1.0, b + 1),
        min_p=float(min_p),
    )


# --- aggregation ---------------------------------------------------------------------------------


def _interval_json(iv: BootstrapInterval) -> dict[str, float]:
    return {"mean": iv.mean, "low": iv.low, "high": iv.high}


def _scene_draws(
    scene_ids: npt.ArrayLike, num_resamples: int, seed: int
) -> tuple[IntArray, FloatArray]:
    """Scene index of each frame and the resamples' scene counts (R, S_scenes).

    The same draws as :func:`~lonplan.evaluation.metrics.scene_bootstrap` with the same
    seed and scenes, so that pooled scores (ECE) are resampled together with the means.
    """
    _, scene_of = np.unique(np.asarray(scene_ids), return_inverse=True)
    num_scenes = int(scene_of.max()) + 1
    rng = np.random.default_rng(seed)
    draws = rng.multinomial(num_scenes, np.full(num_scenes, 1.0 / num_scenes), size=num_resamples)
    return scene_of.reshape(-1), draws.astype(np.float64)


def _ece(count: FloatArray, sum_p: FloatArray, sum_z: FloatArray) -> FloatArray:
    """ECE of pooled bins (..., B): sum |sum p - sum z| / cells (NaN without cells)."""
    total = count.sum(axis=-1)
    err = np.abs(sum_p - sum_z).sum(axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(total > 0, err / np.where(total > 0, total, 1.0), np.nan)


def _pooled_ece(
    frames: ScoredFrames, num_resamples: int, seed: int, confidence: float, above: bool
) -> tuple[dict[str, dict[str, float]], dict[str, FloatArray]]:
    """ECE per method (pooled cells) with intervals; also the resampled values per method."""
    first = round(frames.min_p * (len(frames.bin_edges) - 1)) if above else 0
    sel = slice(first, None)
    count = frames.cal_count[..., sel]
    sum_p = frames.cal_sum_p[..., sel]
    sum_z = frames.cal_sum_z[..., sel]
    scene_of, draws = _scene_draws(frames.scene_ids, num_resamples, seed)
    num_scenes = draws.shape[1]
    tail = 50.0 * (1.0 - confidence)
    out: dict[str, dict[str, float]] = {}
    resampled: dict[str, FloatArray] = {}
    for i, name in enumerate(frames.methods):
        per_scene = np.zeros((3, num_scenes, count.shape[-1]))
        for k, arr in enumerate((count, sum_p, sum_z)):
            np.add.at(per_scene[k], scene_of, arr[i])
        res = _ece(*(draws @ per_scene[k] for k in range(3)))
        resampled[name] = res
        point = float(_ece(count[i].sum(0), sum_p[i].sum(0), sum_z[i].sum(0)))
        finite = res[np.isfinite(res)]
        low, high = np.percentile(finite, [tail, 100 - tail]) if finite.size else (np.nan,) * 2
        out[name] = {"mean": point, "low": float(low), "high": float(high)}
    return out, resampled


def _difference_pairs(methods: Sequence[str], reference: str | None) -> list[tuple[str, str]]:
    """(reference, other) for every other method but the recorded truth."""
    ref = reference if reference in methods else (methods[0] if methods else None)
    return [(ref, m) for m in methods if ref is not None and m not in (ref, "truth")]


def _bootstrap_block(
    frames: ScoredFrames,
    pairs: list[tuple[str, str]],
    num_resamples: int,
    seed: int,
    confidence: float,
) -> tuple[dict[str, dict[str, Any]], dict[str, dict[str, Any]]]:
    """Mean metrics with intervals per method, and per difference pair."""
    per_method: dict[str, dict[str, Any]] = {m: {} for m in frames.methods}
    diffs: dict[str, dict[str, Any]] = {f"{a} - {b}": {} for a, b in pairs}
    if frames.num_frames == 0:
        return per_method, diffs
    for metric in MEAN_METRICS:
        values = getattr(frames, metric)
        ok = np.isfinite(values).all(axis=0)
        if not ok.any():
            continue
        res = scene_bootstrap(
            {m: values[i, ok] for i, m in enumerate(frames.methods)},
            frames.scene_ids[ok],
            num_resamples=num_resamples,
            seed=seed,
            differences=pairs,
            confidence=confidence,
        )
        for m in frames.methods:
            per_method[m][metric] = _interval_json(res[m])
        for a, b in pairs:
            diffs[f"{a} - {b}"][metric] = _interval_json(res[f"{a} - {b}"])
    tail = 50.0 * (1.0 - confidence)
    for key, above in (("ece", False), ("ece_above", True)):
        ece, resampled = _pooled_ece(frames, num_resamples, seed, confidence, above)
        for m in frames.methods:
            per_method[m][key] = ece[m]
        for a, b in pairs:
            d = resampled[a] - resampled[b]
            d = d[np.isfinite(d)]
            low, high = np.percentile(d, [tail, 100 - tail]) if d.size else (np.nan,) * 2
            diffs[f"{a} - {b}"][key] = {
                "mean": ece[a]["mean"] - ece[b]["mean"],
                "low": float(low),
                "high": float(high),
            }
    return per_method, diffs


def summarize(
    frames: ScoredFrames,
    num_resamples: int = 1000,
    seed: int = 0,
    confidence: float = 0.95,
    reference: str | None = "lon",
) -> dict[str, Any]:
    """Aggregate scored actor-frames into the metrics of ``metrics.json`` (JSON-ready).

    Args:
        frames: the scores of every actor-frame.
        num_resamples: scene-bootstrap resamples.
        seed: seed of the bootstrap.
        confidence: coverage of the intervals.
        reference: differences are ``reference - other`` for every other method (None, or a
            reference not evaluated: the first method).

    Returns:
        ``{"n_actor_frames", "n_scenes", "methods": {name: {...}}, "differences":
        {"a - b": {...}}, "splits": {"intersection" | "not_intersection": {...}}}``; see
        the module docstring for what each method entry holds.
    """
    pairs = _difference_pairs(frames.methods, reference)
    per_method, diffs = _bootstrap_block(frames, pairs, num_resamples, seed, confidence)
    methods: dict[str, Any] = {}
    for i, name in enumerate(frames.methods):
        entry: dict[str, Any] = {
            "n_actor_frames": frames.num_frames,
            "n_missing": int(frames.missing[i].sum()),
            **per_method[name],
        }
        entry["positive_share"] = (
            float(frames.positive_share[i].mean()) if frames.num_frames else math.nan
        )
        bands = percentile_bands(frames.positive_by_time[i])
        entry["positive_by_time"] = {
            "times_s": frames.times_s.tolist(),
            "median": bands.median.tolist(),
            "p25": bands.p25.tolist(),
            "p75": bands.p75.tolist(),
            "count": bands.count.tolist(),
        }
        entry["modes_by_range"] = _modes_json(frames, i, num_resamples, seed, confidence)
        count = frames.cal_count[i].sum(axis=0)
        sum_p = frames.cal_sum_p[i].sum(axis=0)
        sum_z = frames.cal_sum_z[i].sum(axis=0)
        n_above = float(frames.count_above[i].sum())
        entry["brier_above"] = (
            float(frames.sq_err_above[i].sum() / n_above) if n_above > 0 else math.nan
        )
        entry["calibration_min_p"] = frames.min_p
        entry["reliability"] = {
            "bin_edges": frames.bin_edges.tolist(),
            "mean_predicted": np.where(count > 0, sum_p / np.maximum(count, 1), 0.0).tolist(),
            "observed_frequency": np.where(count > 0, sum_z / np.maximum(count, 1), 0.0).tolist(),
            "count": count.astype(np.int64).tolist(),
        }
        methods[name] = entry
    splits: dict[str, Any] = {}
    if frames.num_frames:
        parts = split_by_intersection(
            {"frame": np.arange(frames.num_frames, dtype=np.float64)},
            frames.scene_ids,
            frames.in_intersection,
        )
        for split, subset in parts.items():
            sub = frames.select(subset.index)
            sub_methods, sub_diffs = _bootstrap_block(sub, pairs, num_resamples, seed, confidence)
            splits[split] = {
                "n_actor_frames": sub.num_frames,
                "n_scenes": len(np.unique(sub.scene_ids)),
                "methods": sub_methods,
                "differences": sub_diffs,
            }
    return {
        "n_actor_frames": frames.num_frames,
        "n_scenes": len(np.unique(frames.scene_ids)),
        "bootstrap": {"resamples": num_resamples, "seed": seed, "confidence": confidence},
        "methods": methods,
        "differences": diffs,
        "splits": splits,
    }


def _modes_json(
    frames: ScoredFrames, i: int, num_resamples: int, seed: int, confidence: float
) -> dict[str, Any]:
    modes = frames.modes[i].astype(np.float64)  # (F, R)
    out: dict[str, Any] = {"ranges_m": frames.ranges_m.tolist()}
    if frames.num_frames == 0:
        return out | {"mean": [], "low": [], "high": [], "share_multimodal": []}
    keys = [str(r) for r in range(modes.shape[1])]
    res = scene_bootstrap(
        {k: modes[:, r] for r, k in enumerate(keys)},
        frames.scene_ids,
        num_resamples=num_resamples,
        seed=seed,
        confidence=confidence,
    )
    out["mean"] = [res[k].mean for k in keys]
    out["low"] = [res[k].low for k in keys]
    out["high"] = [res[k].high for k in keys]
    out["share_multimodal"] = (modes >= 2).mean(axis=0).tolist()
    return out


# --- the printed table ---------------------------------------------------------------------------

TABLE_COLUMNS: tuple[tuple[str, str], ...] = (
    ("overall", "Overall"),
    ("positive", "Positive"),
    ("negative", "Negative"),
    ("pr_auc", "PR-AUC"),
    ("soft_iou", "Soft-IoU"),
    ("ece", "ECE"),
)
METHOD_LABELS = {
    "ukf": "Unscented Kalman Filter",
    "mtp": "Multiple Trajectory Prediction",
    "lon": "LaneOccupancyNet",
    "cv": "Constant velocity",
    "truth": "Recorded future",
}


def _mean(iv: dict[str, float] | None) -> str:
    if not iv or iv.get("mean") is None or not math.isfinite(iv["mean"]):
        return "-"
    return f"{iv['mean']:.4f}"


def _interval(iv: dict[str, float] | None) -> str:
    if not iv or any(iv.get(k) is None or not math.isfinite(iv[k]) for k in ("low", "high")):
        return ""
    return f"[{iv['low']:.4f}, {iv['high']:.4f}]"


def summary_table(metrics: dict[str, Any], horizon_s: float | None = None) -> str:
    """The paper's Table I, extended: one row per method, its 95 % intervals under it.

    Columns: overall, positive, negative likelihood, PR-AUC, soft-IoU, ECE and the number
    of actor-frames; then the differences (reference - other) in the same shape and, at a
    9 s horizon, the paper's own values.
    """
    header = ("Method", *(label for _, label in TABLE_COLUMNS), "frames")
    rows: list[tuple[str, ...]] = []
    for name, entry in metrics["methods"].items():
        rows.append(
            (
                METHOD_LABELS.get(name, name),
                *(_mean(entry.get(key)) for key, _ in TABLE_COLUMNS),
                str(entry["n_actor_frames"]),
            )
        )
        rows.append(("", *(_interval(entry.get(key)) for key, _ in TABLE_COLUMNS), ""))
    diffs = list(metrics.get("differences", {}).items())
    for name, entry in diffs:
        rows.append((name, *(_mean(entry.get(key)) for key, _ in TABLE_COLUMNS), ""))
        rows.append(("", *(_interval(entry.get(key)) for key, _ in TABLE_COLUMNS), ""))
    widths = [max(len(r[i]) for r in (header, *rows)) for i in range(len(header))]

    def fmt(row: tuple[str, ...]) -> str:
        cells = [
            c.ljust(w) if i == 0 else c.rjust(w)
            for i, (c, w) in enumerate(zip(row, widths, strict=True))
        ]
        return "  ".join(cells).rstrip()

    rule = "  ".join("-" * w for w in widths)
    n_methods = 2 * len(metrics["methods"])
    lines = [fmt(header), rule, *(fmt(r) for r in rows[:n_methods])]
    if diffs:
        lines += [rule, *(fmt(r) for r in rows[n_methods:])]
    title = "Mean over actor-frames [95 % scene-bootstrap interval]"
    if horizon_s is not None:
        title += f", {horizon_s:g} s horizon"
    out = [
        title,
        *lines,
        f"{metrics['n_actor_frames']} actor-frames in {metrics['n_scenes']} scenes",
    ]
    if horizon_s is not None and abs(horizon_s - 9.0) < 1e-9:
        out.append("paper, Table I (ATG4D validation, 9 s): overall / positive / negative")
        for name, (o, p, n) in PAPER_TABLE_I.items():
            out.append(f"  {METHOD_LABELS[name]:<32}{o:.4f} / {p:.4f} / {n:.4f}")
    return "\n".join(out)


__all__ = [
    "CALIBRATION_BINS",
    "CALIBRATION_MIN_P",
    "MEAN_METRICS",
    "PAPER_TABLE_I",
    "ScoredFrames",
    "check_calibration_bins",
    "score_grids",
    "summarize",
    "summary_table",
]
