"""Closed-loop metrics (nuPlan style) per episode, over a run, and compared across predictors.

Per episode (:func:`episode_metrics`, from an :class:`~lonplan.sim.episode.EpisodeTrace`):

- ``at_fault_collisions`` / ``collisions``: collision events (first contact per actor) with
  the SDV at fault / in all (:mod:`lonplan.sim.safety`);
- ``distance_km``: distance the SDV drove; ``progress_m``: arc length along its route;
- ``near_misses``: near-miss events (TTC < 1.5 s with an actor it does not touch);
  ``near_miss_events``: each one's time and actor; ``near_miss_steps``: steps with one;
  ``min_ttc_s``: the smallest TTC, capped at the TTC horizon (3 s: "no conflict within
  3 s"). The TTC moves the SDV along its route lanes and the actors at constant velocity
  (nuPlan's actor model); ``near_misses_lanes`` / ``near_miss_lanes_events`` /
  ``near_miss_lanes_steps`` / ``min_ttc_lanes_s`` are the same with the actors along their
  route lanes too (a turning car follows its turn, instead of a tangent through the SDV);
  derived from the two event lists, not stored: :func:`near_misses_both`, the
  constant-velocity events that the lane model confirms (the same actor within 1 s), the
  near misses that do not hang on the actor model;
- ``comfort_step_share``: share of steps within every nuPlan comfort bound
  (:mod:`lonplan.sim.comfort`), ``comfortable``: all of them; ``comfort_within``: share per
  channel;
- ``drivable_violation_steps``: steps with an SDV corner off the drivable area;
- ``red_lights``: times the SDV entered a junction at a red signal;
  ``red_light_events``: each one's time and lane;
- planning: ``plan_cycles``, ``fallback_cycles``, ``cycles_with_trajectory``,
  ``solve_time_s`` (each cycle's QP time, wall clock; p50 / p99 over the run),
  ``solve_cpu_s`` (the same solves' CPU time: their cost, which SUMO and parallel episodes
  on the same cores do not inflate) and ``cycle_time_s`` (whole cycle: prediction, cost
  map, plan);
- ``handover_wait_s`` / ``handover_safe``: how long the handover waited for a safe place and
  moment, and whether it found one (:class:`~lonplan.sim.episode.SimConfig`);
- ``route_overrides``: planning cycles whose route lanes did not take SUMO's route position
  of the SDV (a later pass of a looping route, :class:`~lonplan.sim.routes.RoutePositionCheck`;
  results written before it lack the key);
- ``trace``: the SDV's executed states at 10 Hz (time, x, y, heading, speed, longitudinal
  acceleration, smallest TTC) and each cycle's status, for figures and checks.

Over a run (:func:`aggregate`): sums and rates per km pooled over episodes (sum of events /
sum of km), means of the per-episode values, pooled comfort and drivable shares, pooled
percentiles of the solve and cycle times, and the wall time per episode.

Across predictors (:func:`compare`): episodes paired by id (same seed, same traffic; an
episode whose runs did not hand the SDV over alike is left out and listed); for
each metric the mean per predictor and the difference to a baseline predictor, with a
percentile bootstrap interval over episodes (the same resamples for every predictor, so the
differences are paired; ratio metrics such as collisions per km are resampled as ratios of
sums).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from lonplan.datagen.traffic import STEP_S
from lonplan.errors import ConfigError
from lonplan.sim.comfort import CHANNELS, comfort_signals
from lonplan.sim.episode import EpisodeTrace, SimConfig

METRICS_FORMAT_VERSION = 5
"""2: the lane-following TTC's near misses (``near_misses_lanes`` ...) added; 3: along
lanes, the TTC starts each box at its own heading and moves a box far beside its lanes
straight (:mod:`lonplan.sim.safety`); every episode result carries ``format_version``;
4: the handover also waits for both TTCs to clear (``handover_wait_s``, ``handover_safe``);
5: red lights run (``red_lights``, ``red_light_events``)."""

EPISODE_KEYS: tuple[str, ...] = (
    "episode_id",
    "sdv_id",
    "steps",
    "ended",
    "at_fault_collisions",
    "collisions",
    "collision_events",
    "distance_km",
    "progress_m",
    "near_misses",
    "near_miss_steps",
    "near_miss_events",
    "min_ttc_s",
    "near_misses_lanes",
    "near_miss_lanes_steps",
    "near_miss_lanes_events",
    "min_ttc_lanes_s",
    "comfort_step_share",
    "comfortable",
    "comfort_within",
    "drivable_violation_steps",
    "red_lights",
    "red_light_events",
    "plan_cycles",
    "fallback_cycles",
    "cycles_with_trajectory",
    "statuses",
    "solve_time_s",
    "solve_cpu_s",
    "cycle_time_s",
    "sumo_collisions",
    "handover_wait_s",
    "handover_safe",
    "route_overrides",
    "timings_s",
    "trace",
)
"""Keys of an episode's result (see the module docstring)."""

FORMAT_2_KEYS: tuple[str, ...] = ("near_misses_lanes", "near_miss_lanes_steps", "min_ttc_lanes_s")
"""Episode keys that results of format 1 lack."""


def result_format_version(result: Mapping[str, Any]) -> int:
    """The metrics format an episode result was written in (1 and 2 did not record it)."""
    if "format_version" in result:
        return int(result["format_version"])
    return 2 if all(k in result for k in FORMAT_2_KEYS) else 1


AGGREGATE_KEYS: tuple[str, ...] = (
    "episodes",
    "steps",
    "distance_km",
    "at_fault_collisions",
    "at_fault_collisions_per_km",
    "at_fault_collisions_per_episode",
    "collisions",
    "collisions_per_km",
    "near_misses",
    "near_misses_per_km",
    "near_miss_step_share",
    "min_ttc_s_median",
    "min_ttc_s_min",
    "near_misses_lanes",
    "near_misses_lanes_per_km",
    "min_ttc_lanes_s_median",
    "near_misses_both",
    "near_misses_both_per_km",
    "unsafe_handovers",
    "route_overrides",
    "progress_m_mean",
    "comfort_step_share",
    "comfortable_episode_share",
    "drivable_violation_step_share",
    "red_lights",
    "red_lights_per_km",
    "plan_cycles",
    "fallback_rate",
    "trajectory_share",
    "solve_time_s_p50",
    "solve_time_s_p99",
    "solve_cpu_s_p50",
    "solve_cpu_s_p99",
    "cycle_time_s_p50",
    "cycle_time_s_p99",
    "episode_wall_s_mean",
    "episode_cpu_s_mean",
)
"""Keys of a run's aggregate."""


CONFIRM_WINDOW_S = 1.0
"""How close in time a lane-model event must be to confirm a constant-velocity one."""


def near_misses_both(result: Mapping[str, Any], window_s: float = CONFIRM_WINDOW_S) -> int:
    """An episode result's constant-velocity near misses that the lane model confirms.

    A constant-velocity event counts when the lane-following TTC has an event with the same
    actor within ``window_s`` of it. Such a near miss is there whichever way the actor is
    read; one the lane model does not see is, typically, a turning or curving actor whose
    heading points at the SDV while its lanes pass clear of it.
    """
    lane_times: dict[str, list[float]] = {}
    for event in result["near_miss_lanes_events"]:
        lane_times.setdefault(str(event["actor_id"]), []).append(float(event["time_s"]))
    return sum(
        any(
            abs(t - float(event["time_s"])) <= window_s + 1e-9
            for t in lane_times.get(str(event["actor_id"]), ())
        )
        for event in result["near_miss_events"]
    )


DERIVED: dict[str, Callable[[Mapping[str, Any]], float]] = {"near_misses_both": near_misses_both}
"""Per-episode values computed from a result's stored keys (name -> function of the result)."""


def episode_value(result: Mapping[str, Any], key: str) -> float:
    """An episode result's value of ``key``: stored, or derived (:data:`DERIVED`)."""
    return float(DERIVED[key](result) if key in DERIVED else result[key])


def _r(x: float, nd: int = 4) -> float | None:
    return None if not math.isfinite(x) else round(float(x), nd)


def _events_json(events: Sequence[tuple[str, float]]) -> list[dict[str, Any]]:
    """Near-miss events (actor id, time) as JSON records."""
    return [{"time_s": round(t, 3), "actor_id": vid} for vid, t in events]


def episode_metrics(trace: EpisodeTrace, config: SimConfig) -> dict[str, Any]:
    """The metrics of one episode as a JSON-serialisable dict (keys :data:`EPISODE_KEYS`)."""
    steps = len(trace.time_s)
    signals = comfort_signals(trace.sdv_speed_mps, trace.sdv_heading_rad, STEP_S, config.comfort)
    moved = np.linalg.norm(np.diff(trace.sdv_xy_m, axis=0), axis=1) if steps > 1 else np.zeros(0)
    cycles = trace.cycles
    solve = [c.solve_time_s for c in cycles if c.solve_time_s is not None]
    statuses: dict[str, int] = {}
    for c in cycles:
        statuses[c.status] = statuses.get(c.status, 0) + 1
    min_ttc = float(np.min(trace.min_ttc_s)) if steps else math.inf
    min_ttc_lanes = float(np.min(trace.min_ttc_lanes_s)) if steps else math.inf
    return {
        "episode_id": trace.episode_id,
        "sdv_id": trace.sdv_id,
        "steps": steps,
        "ended": trace.ended,
        "at_fault_collisions": sum(e.at_fault for e in trace.collisions),
        "collisions": len(trace.collisions),
        "collision_events": [e.to_json() for e in trace.collisions],
        "distance_km": round(float(moved.sum()) / 1000.0, 6),
        "progress_m": round(float(trace.progress_m[-1]) if steps else 0.0, 3),
        "near_misses": len(trace.near_miss_events),
        "near_miss_steps": int(np.sum(trace.min_ttc_s < config.near_miss_ttc_s)),
        "near_miss_events": _events_json(trace.near_miss_events),
        "min_ttc_s": round(min(min_ttc, config.ttc_horizon_s), 4),
        "near_misses_lanes": len(trace.near_miss_lanes_events),
        "near_miss_lanes_steps": int(np.sum(trace.min_ttc_lanes_s < config.near_miss_ttc_s)),
        "near_miss_lanes_events": _events_json(trace.near_miss_lanes_events),
        "min_ttc_lanes_s": round(min(min_ttc_lanes, config.ttc_horizon_s), 4),
        "comfort_step_share": round(float(signals.comfortable.mean()) if steps else 1.0, 6),
        "comfortable": bool(signals.comfortable.all()),
        "comfort_within": {ch: round(float(signals.within[ch].mean()), 6) for ch in CHANNELS},
        "drivable_violation_steps": int((~trace.on_drivable).sum()),
        "red_lights": len(trace.red_light_events),
        "red_light_events": [
            {"time_s": round(t, 3), "lane_id": lane} for lane, t in trace.red_light_events
        ],
        "plan_cycles": len(cycles),
        "fallback_cycles": sum(c.fallback for c in cycles),
        "cycles_with_trajectory": sum(c.has_trajectory for c in cycles),
        "statuses": statuses,
        "solve_time_s": [round(s, 6) for s in solve],
        "solve_cpu_s": [round(c.solve_cpu_s, 6) for c in cycles if c.solve_cpu_s is not None],
        "cycle_time_s": [round(c.cycle_time_s, 6) for c in cycles],
        "sumo_collisions": trace.sumo_collisions,
        "handover_wait_s": trace.handover_wait_s,
        "handover_safe": trace.handover_safe,
        "route_overrides": trace.route_overrides,
        "timings_s": dict(trace.timings_s),
        "trace": {
            "time_s": np.round(trace.time_s, 2).tolist(),
            "x_m": np.round(trace.sdv_xy_m[:, 0], 3).tolist(),
            "y_m": np.round(trace.sdv_xy_m[:, 1], 3).tolist(),
            "heading_rad": np.round(trace.sdv_heading_rad, 5).tolist(),
            "speed_mps": np.round(trace.sdv_speed_mps, 4).tolist(),
            "lon_accel_mps2": np.round(signals.lon_accel_mps2, 3).tolist(),
            "min_ttc_s": [
                None if not math.isfinite(x) else round(float(x), 3) for x in trace.min_ttc_s
            ],
            "cycle_status": [c.status for c in cycles],
        },
    }


def _percentile(values: Sequence[float], q: float) -> float | None:
    return _r(float(np.percentile(values, q)), 6) if len(values) else None


def aggregate(episodes: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """The run's aggregate over episode results (keys :data:`AGGREGATE_KEYS`)."""
    n = len(episodes)
    km = sum(float(e["distance_km"]) for e in episodes)
    steps = sum(int(e["steps"]) for e in episodes)

    def total(key: str) -> int:
        return sum(int(episode_value(e, key)) for e in episodes)

    def per_km(key: str) -> float | None:
        return _r(total(key) / km) if km > 0 else None

    solve = [s for e in episodes for s in e["solve_time_s"]]
    cpu = [s for e in episodes for s in e.get("solve_cpu_s", ())]
    cycle = [s for e in episodes for s in e["cycle_time_s"]]
    cycles = total("plan_cycles")
    ttc = [float(e["min_ttc_s"]) for e in episodes]
    ttc_lanes = [float(e["min_ttc_lanes_s"]) for e in episodes]
    return {
        "episodes": n,
        "steps": steps,
        "distance_km": round(km, 4),
        "at_fault_collisions": total("at_fault_collisions"),
        "at_fault_collisions_per_km": per_km("at_fault_collisions"),
        "at_fault_collisions_per_episode": _r(total("at_fault_collisions") / n) if n else None,
        "collisions": total("collisions"),
        "collisions_per_km": per_km("collisions"),
        "near_misses": total("near_misses"),
        "near_misses_per_km": per_km("near_misses"),
        "near_miss_step_share": _r(total("near_miss_steps") / steps, 6) if steps else None,
        "min_ttc_s_median": _r(float(np.median(ttc))) if n else None,
        "min_ttc_s_min": _r(min(ttc)) if n else None,
        "near_misses_lanes": total("near_misses_lanes"),
        "near_misses_lanes_per_km": per_km("near_misses_lanes"),
        "min_ttc_lanes_s_median": _r(float(np.median(ttc_lanes))) if n else None,
        "near_misses_both": total("near_misses_both"),
        "near_misses_both_per_km": per_km("near_misses_both"),
        "unsafe_handovers": sum(not e["handover_safe"] for e in episodes),
        # Results written before the check (same format 5) lack it: none was counted.
        "route_overrides": sum(int(e.get("route_overrides", 0)) for e in episodes),
        "progress_m_mean": _r(float(np.mean([e["progress_m"] for e in episodes])), 3)
        if n
        else None,
        "comfort_step_share": _r(
            sum(float(e["comfort_step_share"]) * int(e["steps"]) for e in episodes) / steps, 6
        )
        if steps
        else None,
        "comfortable_episode_share": _r(sum(bool(e["comfortable"]) for e in episodes) / n)
        if n
        else None,
        "drivable_violation_step_share": _r(total("drivable_violation_steps") / steps, 6)
        if steps
        else None,
        "red_lights": total("red_lights"),
        "red_lights_per_km": per_km("red_lights"),
        "plan_cycles": cycles,
        "fallback_rate": _r(total("fallback_cycles") / cycles, 6) if cycles else None,
        "trajectory_share": _r(total("cycles_with_trajectory") / cycles, 6) if cycles else None,
        "solve_time_s_p50": _percentile(solve, 50),
        "solve_time_s_p99": _percentile(solve, 99),
        "solve_cpu_s_p50": _percentile(cpu, 50),
        "solve_cpu_s_p99": _percentile(cpu, 99),
        "cycle_time_s_p50": _percentile(cycle, 50),
        "cycle_time_s_p99": _percentile(cycle, 99),
        "episode_wall_s_mean": _r(
            float(np.mean([e["timings_s"].get("total", math.nan) for e in episodes])), 3
        )
        if n
        else None,
        "episode_cpu_s_mean": _r(
            float(np.mean([e["timings_s"].get("cpu", math.nan) for e in episodes])), 3
        )
        if n
        else None,
    }


# --- comparison ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class CompareMetric:
    """A metric of the comparison table.

    Attributes:
        name: column name.
        numerator: episode key summed (or averaged), stored or in :data:`DERIVED`.
        denominator: episode key of the ratio's denominator (None: a mean over episodes).
        better: ``"lower"`` or ``"higher"``.
    """

    name: str
    numerator: str
    denominator: str | None
    better: str


COMPARE_METRICS: tuple[CompareMetric, ...] = (
    CompareMetric("at-fault coll./km", "at_fault_collisions", "distance_km", "lower"),
    CompareMetric("at-fault coll./ep", "at_fault_collisions", None, "lower"),
    CompareMetric("near misses/km", "near_misses", "distance_km", "lower"),
    CompareMetric("min TTC (s)", "min_ttc_s", None, "higher"),
    CompareMetric("near misses/km, lanes", "near_misses_lanes", "distance_km", "lower"),
    CompareMetric("near misses/km, both models", "near_misses_both", "distance_km", "lower"),
    CompareMetric("progress (m)", "progress_m", None, "higher"),
    CompareMetric("comfort steps", "comfort_step_share", None, "higher"),
    CompareMetric("off-road steps", "drivable_violation_steps", "steps", "lower"),
    CompareMetric("red lights/km", "red_lights", "distance_km", "lower"),
    CompareMetric("fallback rate", "fallback_cycles", "plan_cycles", "lower"),
)
"""Columns of :func:`compare`'s table."""


@dataclass(frozen=True)
class Interval:
    """A value with its bootstrap percentile interval."""

    value: float
    low: float
    high: float

    def text(self, nd: int = 3) -> str:
        """``value [low, high]``."""
        return f"{self.value:.{nd}f} [{self.low:.{nd}f}, {self.high:.{nd}f}]"

    def to_json(self) -> dict[str, float]:
        """A JSON-serialisable dict."""
        return {"value": self.value, "low": self.low, "high": self.high}


def paired_bootstrap(
    numerators: Mapping[str, np.ndarray],
    denominators: Mapping[str, np.ndarray] | None,
    baseline: str,
    num_resamples: int = 2000,
    seed: int = 0,
    confidence: float = 0.95,
) -> tuple[dict[str, Interval], dict[str, Interval]]:
    """Values per method and differences to ``baseline``, resampling episodes in pairs.

    Args:
        numerators: method -> (E,) per-episode values (paired: same episodes, same order).
        denominators: method -> (E,) per-episode denominators for a ratio of sums, or None
            for a mean.
        baseline: the method the differences are taken against.
        num_resamples: bootstrap resamples.
        seed: resampling seed.
        confidence: interval coverage.

    Returns:
        (method -> value interval, method -> interval of method - baseline).
    """
    names = list(numerators)
    e = len(next(iter(numerators.values()))) if names else 0
    rng = np.random.default_rng(seed)
    draws = rng.integers(0, e, size=(num_resamples, e)) if e else np.zeros((0, 0), int)
    tail = 50.0 * (1.0 - confidence)

    def stat(v: np.ndarray, d: np.ndarray | None, idx: np.ndarray | None) -> np.ndarray:
        if idx is None:
            if d is None:
                return np.asarray(v.mean() if len(v) else np.nan)
            return np.asarray(v.sum() / d.sum() if d.sum() > 0 else np.nan)
        if d is None:
            return np.asarray(v[idx].mean(axis=1))
        den = d[idx].sum(axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.asarray(np.where(den > 0, v[idx].sum(axis=1) / den, np.nan))

    values: dict[str, Interval] = {}
    samples: dict[str, np.ndarray] = {}
    for name in names:
        v = np.asarray(numerators[name], dtype=np.float64)
        d = None if denominators is None else np.asarray(denominators[name], dtype=np.float64)
        point = float(stat(v, d, None))
        boot = stat(v, d, draws) if e else np.array([np.nan])
        samples[name] = boot
        lo, hi = _nanpercentile(boot, tail), _nanpercentile(boot, 100.0 - tail)
        values[name] = Interval(point, lo, hi)
    diffs: dict[str, Interval] = {}
    for name in names:
        if name == baseline:
            continue
        boot = samples[name] - samples[baseline]
        point = values[name].value - values[baseline].value
        diffs[name] = Interval(point, _nanpercentile(boot, tail), _nanpercentile(boot, 100 - tail))
    return values, diffs


def _nanpercentile(x: np.ndarray, q: float) -> float:
    finite = x[np.isfinite(x)]
    return float(np.percentile(finite, q)) if len(finite) else math.nan


PAIRED_START_M = 0.5
PAIRED_START_MPS = 0.5
"""Runs of an episode pair when their SDV's handover positions lie within PAIRED_START_M of
each other and its speeds within PAIRED_START_MPS (SUMO's sublane positions vary by
centimetres between runs; :func:`compare`)."""


def compare(
    runs: Mapping[str, Sequence[Mapping[str, Any]]],
    baseline: str | None = None,
    num_resamples: int = 2000,
    seed: int = 0,
) -> dict[str, Any]:
    """Paired comparison of runs (predictor -> episode results) on their common episodes.

    An episode pairs only where every run handed the same SDV over at the same moment and
    in the same state (:func:`_same_start`); otherwise it compares different situations,
    and it is left out of the statistics and listed in ``"unpaired"``. Runs made before
    the SDV's calm limits moved onto a type of their own
    (:meth:`~lonplan.sim.world.SumoWorld.set_sdv`) did not always repeat a warm-up: of the
    160 episodes of the README's spider and grid comparisons, one was handed over with
    another SDV in some runs, one 2.3 s later in others; runs made since still did so
    once (grid episode 27 in the oracle's run at 875c9ba, in LON's at 8de467a), and since
    45558a2 every episode of a run has a fresh process (:mod:`lonplan.sim.runner`).

    Returns:
        ``{"baseline", "episodes" (the paired ids), "unpaired": {id: {pred: its start}},
        "totals": {pred: its :func:`aggregate` over the paired episodes},
        "metrics": {column: {"values": {pred: interval}, "differences": {pred: interval},
        "better"}}}``.
    """
    if not runs:
        return {"baseline": baseline, "episodes": [], "unpaired": {}, "totals": {}, "metrics": {}}
    names = list(runs)
    base = baseline if baseline is not None else names[0]
    if base not in runs:
        raise ConfigError(f"baseline {base!r} is none of the compared runs {names}")
    by_id = {name: {e["episode_id"]: e for e in eps} for name, eps in runs.items()}
    shared = sorted(set.intersection(*(set(v) for v in by_id.values())))
    unpaired = {
        i: {n: _describe_start(by_id[n][i]) for n in names}
        for i in shared
        if not _same_start([by_id[n][i] for n in names])
    }
    common = [i for i in shared if i not in unpaired]
    out: dict[str, Any] = {
        "baseline": base,
        "episodes": common,
        "unpaired": unpaired,
        "metrics": {},
    }
    # Event counts, cycles and solve-time percentiles of the paired episodes, for the tables.
    out["totals"] = {n: aggregate([by_id[n][i] for i in common]) for n in names}
    for metric in COMPARE_METRICS:
        num = {
            n: np.array([episode_value(by_id[n][i], metric.numerator) for i in common])
            for n in names
        }
        den = None
        if metric.denominator is not None:
            den = {
                n: np.array([float(by_id[n][i][metric.denominator]) for i in common]) for n in names
            }
        values, diffs = paired_bootstrap(num, den, base, num_resamples, seed)
        out["metrics"][metric.name] = {
            "values": {n: v.to_json() for n, v in values.items()},
            "differences": {n: v.to_json() for n, v in diffs.items()},
            "better": metric.better,
        }
    return out


def _start(result: Mapping[str, Any]) -> tuple[Any, ...]:
    """An episode's start: (SDV id, handover wait in s, SDV x, y in m, speed in m/s).

    The position and speed are the trace's first sample, the handover's (None where a
    result has no trace).
    """
    trace = result.get("trace") or {}
    first = tuple(float(trace[k][0]) if trace.get(k) else None for k in ("x_m", "y_m", "speed_mps"))
    return (result.get("sdv_id"), result.get("handover_wait_s"), *first)


def _same_start(results: Sequence[Mapping[str, Any]]) -> bool:
    """Whether runs of one episode started alike.

    The same SDV handed over at the same moment, in the same state within
    :data:`PAIRED_START_M` and :data:`PAIRED_START_MPS`.
    """
    starts = [_start(r) for r in results]
    if len({s[:2] for s in starts}) > 1:
        return False
    states = np.array([s[2:] for s in starts if None not in s[2:]], dtype=np.float64)
    if len(states) < 2:
        return True
    spread = states.max(axis=0) - states.min(axis=0)
    return bool(np.hypot(spread[0], spread[1]) <= PAIRED_START_M and spread[2] <= PAIRED_START_MPS)


def _describe_start(result: Mapping[str, Any]) -> str:
    sdv, wait, x, y, v = _start(result)
    where = "" if x is None else f" at ({x:.1f}, {y:.1f}) m, {v:.1f} m/s"
    return f"SDV {sdv} after {wait} s{where}"


def compare_table(result: Mapping[str, Any]) -> str:
    """The comparison as a text table: rows predictors, columns metrics (value [95 % CI]).

    Below each non-baseline predictor's row, its paired differences to the baseline.
    """
    metrics = result["metrics"]
    if not metrics:
        return "no runs to compare"
    names = list(next(iter(metrics.values()))["values"])
    cols = list(metrics)
    cells: dict[str, list[str]] = {"predictor": []}
    for c in cols:
        cells[c] = []
    for name in names:
        rows = [(name, "values")] + ([] if name == result["baseline"] else [("", "differences")])
        for label, kind in rows:
            cells["predictor"].append(label)
            for c in cols:
                v = metrics[c][kind].get(name)
                cells[c].append(("d " if kind == "differences" else "") + _fmt(v))
    widths = {k: max(len(k), *(len(x) for x in v)) + 2 for k, v in cells.items()}
    lines = [
        f"{len(result['episodes'])} paired episodes; baseline {result['baseline']}; "
        "value [95 % bootstrap interval]; rows 'd': paired difference to the baseline",
        "predictor".ljust(widths["predictor"]) + "".join(c.rjust(widths[c]) for c in cols),
    ]
    for i in range(len(cells["predictor"])):
        lines.append(
            cells["predictor"][i].ljust(widths["predictor"])
            + "".join(cells[c][i].rjust(widths[c]) for c in cols)
        )
    for episode_id, starts in result.get("unpaired", {}).items():
        ways = "; ".join(f"{name}: {start}" for name, start in starts.items())
        lines.append(f"left out, not started alike in every run: {episode_id} ({ways})")
    return "\n".join(lines)


LABELS = {"lon": "LON", "mtp": "MTP", "ukf": "UKF", "cv": "CV", "oracle": "oracle", "sumo": "SUMO"}
"""Display names of the predictors in tables and figures."""


def predictor_label(name: str) -> str:
    """Display name of a compared run (``lon``, or ``lon:<folder>`` for a second run)."""
    kind, _, rest = name.partition(":")
    return LABELS.get(kind, kind) + (f" ({rest})" if rest else "")


MARKDOWN_COLUMNS: tuple[tuple[str, str, str | None], ...] = (
    ("at-fault coll. / ep", "at-fault coll./ep", "at_fault_collisions"),
    ("near misses / km", "near misses/km", "near_misses"),
    ("near misses / km, actors on their lanes", "near misses/km, lanes", "near_misses_lanes"),
    ("near misses / km, both models", "near misses/km, both models", "near_misses_both"),
    ("min TTC", "min TTC (s)", None),
    ("progress", "progress (m)", None),
    ("comfort steps (pooled)", "comfort steps", None),
    ("off-road steps", "off-road steps", None),
    ("red lights / km", "red lights/km", "red_lights"),
    ("fallback", "fallback rate", None),
)
"""The markdown table's metric columns: (header, :data:`COMPARE_METRICS` name, event count
key of ``compare(...)["totals"]`` shown in parentheses, or None)."""


def compare_markdown(result: Mapping[str, Any]) -> str:
    """The comparison as a markdown table, the form of the README's closed-loop tables.

    Rows predictors; the baseline's cells ``value [95 % interval]``, the others'
    ``value (d difference [interval])``, each followed by its event count where it is a
    count; then the QP's CPU and wall time p50 / p99 pooled over the cycles, the cycles
    with the share that returned a trajectory, and the mean CPU time of an episode
    (simulation, prediction and planning: what a run costs).
    """
    metrics, totals = result["metrics"], result.get("totals", {})
    if not metrics:
        return "no runs to compare"
    names = list(next(iter(metrics.values()))["values"])
    headers = ["predictor", *(h for h, _, _ in MARKDOWN_COLUMNS)]
    headers += [
        "QP CPU p50 / p99",
        "QP wall p50 / p99",
        "cycles (with a trajectory)",
        "CPU / episode",
    ]
    lines = [
        f"{len(result['episodes'])} paired episodes, baseline "
        f"{predictor_label(result['baseline'])}: value [95 % bootstrap interval], "
        "d the paired difference to the baseline, event counts in parentheses",
        "",
        "| " + " | ".join(headers) + " |",
        "|" + "---|" * len(headers),
    ]
    for name in names:
        total = totals.get(name, {})
        cells = [predictor_label(name)]
        for _, column, count in MARKDOWN_COLUMNS:
            value = metrics[column]["values"][name]
            diff = metrics[column]["differences"].get(name)
            cell = _markdown_cell(column, value, diff)
            if count is not None and total.get(count) is not None:
                cell += f" ({total[count]})"
            cells.append(cell)
        for key in ("solve_cpu_s", "solve_time_s"):
            p50, p99 = total.get(f"{key}_p50"), total.get(f"{key}_p99")
            ms = "" if p50 is None or p99 is None else f"{1e3 * p50:.1f} / {1e3 * p99:.0f} ms"
            cells.append(ms)
        share = total.get("trajectory_share")
        cycles = total.get("plan_cycles")
        cells.append("" if share is None else f"{cycles:,} ({100 * share:.2f} %)")
        cpu = total.get("episode_cpu_s_mean")
        cells.append("" if cpu is None else f"{cpu:.0f} s")
        lines.append("| " + " | ".join(cells) + " |")
    for episode_id, starts in result.get("unpaired", {}).items():
        ways = "; ".join(f"{predictor_label(n)}: {start}" for n, start in starts.items())
        lines.append(f"\nleft out, not started alike in every run: {episode_id} ({ways})")
    return "\n".join(lines)


def _markdown_cell(
    column: str, value: Mapping[str, float], diff: Mapping[str, float] | None
) -> str:
    """One metric's cell: the value, with its interval (baseline) or its paired difference."""
    v = value["value"]
    if column == "min TTC (s)":
        return f"{v:.2f} s"
    if column == "comfort steps":
        return f"{100 * v:.2f} %"
    if column == "off-road steps":
        return f"{v:.3f}"
    if column == "fallback rate":
        return f"{v:.2f}"
    nd, unit = (1, " m") if column == "progress (m)" else (2, "")
    if diff is None:
        return f"{v:.{nd}f} [{value['low']:.{nd}f}, {value['high']:.{nd}f}]{unit}"
    d, lo, hi = diff["value"], diff["low"], diff["high"]
    return f"{v:.{nd}f} (d {d:+.{nd}f} [{lo:+.{nd}f}, {hi:+.{nd}f}]){unit}"


def _fmt(v: Mapping[str, float] | None) -> str:
    if v is None:
        return ""
    value, low, high = v["value"], v["low"], v["high"]
    nd = 2 if max(abs(value), abs(low), abs(high)) >= 10 else 3
    return f"{value:.{nd}f} [{low:.{nd}f},{high:.{nd}f}]"
