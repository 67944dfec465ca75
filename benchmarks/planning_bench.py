"""The ego planner's QPs and planning cycle on recorded logs (DESIGN section 10).

For each real source with an SDV (the AV2 logs under ``tests/data``), the planner replays
consecutive steps at the log's 10 Hz from step 10, planning along the route read from the
SDV's future, with cost maps from the constant-velocity predictor (built before timing,
not timed: the cost map has its own benchmark). One :class:`lonplan.planning.Planner` per
source keeps its OSQP workspaces and previous plan across the cycles, as in closed loop.

Rows:

- ``planning[path:<case>]`` / ``planning[speed:<case>]``: the wall time of every QP solve of
  the replay (kept OSQP workspace, warm started; the path QP's occupancy iterations and the
  speed QP's re-solves included), against the cvxpy formulation
  (:mod:`lonplan.planning.reference`, built and solved per instance) on an evenly spread
  subset of the same instances. Check: on that subset, a fresh OSQP workspace at tight
  tolerances (eps 1e-6, polishing) and cvxpy agree on the objective within 1e-3 (relative);
  the notes have p50 / p99 of the kept workspace, the same instances solved cold (a fresh
  workspace each), iterations, and the planner-tolerance objectives' largest gap to cvxpy.
- ``planning_cycle[<case>]``: one :meth:`Planner.plan` call (cost map given), with the
  statuses of the replay in the notes.
"""

from __future__ import annotations

import time
from collections import Counter
from typing import Any

import numpy as np

from benchmarks.common import Settings, case_name, real_sources
from benchmarks.harness import Row, Timing
from lonplan.costmap import costmap
from lonplan.planning import PLAN_DEFAULT, Planner
from lonplan.planning.config import SOLVER_TIGHT
from lonplan.planning.qp import PathQP, PathQPData, QPResult, SpeedQP, SpeedQPData
from lonplan.planning.reference import solve_path_reference, solve_speed_reference
from lonplan.scene import Scene

NAME = "planning"
FIRST_STEP = 10
PREDICTOR = "cv"
MC_SAMPLES = 20


class _Recorder:
    """Wraps a QP object: records (data, result) of every solve, delegates the rest."""

    def __init__(self, qp: PathQP | SpeedQP) -> None:
        self.qp = qp
        self.calls: list[tuple[Any, QPResult]] = []

    def solve(
        self, data: Any, warm: QPResult | None = None, max_iter: int | None = None
    ) -> QPResult:
        result = self.qp.solve(data, warm, max_iter)
        self.calls.append((data, result))
        return result

    def __getattr__(self, name: str) -> Any:
        return getattr(self.qp, name)


def replay(scene: Scene, cycles: int) -> tuple[dict[str, _Recorder], list[float], Counter, float]:
    """Plan ``cycles`` consecutive steps; the recorders, cycle times, statuses, cost map time."""
    assert scene.sdv_id is not None
    sdv = scene.track(scene.sdv_id)
    steps = [t for t in range(FIRST_STEP, scene.num_steps - 30) if sdv.valid[t]][:cycles]
    t0 = time.perf_counter()
    maps = {t: costmap(scene, t, predictor=PREDICTOR, mc_samples=MC_SAMPLES) for t in steps}
    costmap_s = (time.perf_counter() - t0) / max(1, len(steps))
    planner = Planner()
    rec = {"path": _Recorder(planner.path_qp), "speed": _Recorder(planner.speed_qp)}
    planner.path_qp = rec["path"]  # type: ignore[assignment]
    planner.speed_qp = rec["speed"]  # type: ignore[assignment]
    times, statuses = [], Counter()
    for t in steps:
        start = time.perf_counter()
        result = planner.plan(scene, t, cost_map=maps[t])
        times.append(time.perf_counter() - start)
        statuses[result.status.value] += 1
    return rec, times, statuses, costmap_s


def _fresh(kind: str, data: PathQPData | SpeedQPData, tight: bool) -> QPResult:
    """A solve in a new workspace: the planner's settings, or tight ones."""
    if isinstance(data, PathQPData):
        solver = SOLVER_TIGHT if tight else PLAN_DEFAULT.path_solver
        return PathQP(data.num_knots, data.ds_m, solver).solve(data)
    solver = SOLVER_TIGHT if tight else PLAN_DEFAULT.speed_solver
    return SpeedQP(data.num_steps, data.dt_s, data.headway_s, solver).solve(data)


def _pct(samples: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(samples), q)) * 1e3


def qp_row(kind: str, case: str, rec: _Recorder, reference_n: int, log: list[str]) -> Row:
    """One row: the kept workspace's solves against cvxpy on an evenly spread subset."""
    calls = [(d, r) for d, r in rec.calls if r.status.ok]
    kept = [r.solve_time_s for _, r in rec.calls]
    cold = [_fresh(kind, d, tight=False).solve_time_s for d, _ in rec.calls]
    picks = np.unique(np.round(np.linspace(0, len(calls) - 1, min(reference_n, len(calls)))))
    solve_ref = solve_path_reference if kind == "path" else solve_speed_reference
    ref_times, gaps_tight, gaps_kept = [], [], []
    for i in picks.astype(int):
        data, ours = calls[i]
        ref = solve_ref(data)  # type: ignore[arg-type]
        ref_times.append(ref.solve_time_s)
        if ref.status != "optimal":
            continue
        scale = max(1.0, abs(ref.objective))
        tight = _fresh(kind, data, tight=True)
        gaps_tight.append(abs(tight.objective - ref.objective) / scale)
        gaps_kept.append(abs(ours.objective - ref.objective) / scale)
    assert gaps_tight and max(gaps_tight) <= 1e-3, (
        f"{NAME}[{kind}:{case}]: tight OSQP and cvxpy disagree by {max(gaps_tight, default=0):.2e}"
    )
    iters = [r.iterations for _, r in rec.calls]
    statuses = Counter(r.status.value for _, r in rec.calls)
    notes = {
        "solves": len(kept),
        "kept_p50_ms": _pct(kept, 50),
        "kept_p99_ms": _pct(kept, 99),
        "kept_max_ms": max(kept) * 1e3,
        "cold_p50_ms": _pct(cold, 50),
        "cold_p99_ms": _pct(cold, 99),
        "iterations_p50": float(np.percentile(iters, 50)),
        "iterations_p99": float(np.percentile(iters, 99)),
        "statuses": dict(statuses),
        "reference_instances": len(ref_times),
        "reference_p50_ms": _pct(ref_times, 50),
        "planner_tolerance_gap_max": max(gaps_kept, default=float("nan")),
    }
    log.append(
        f"{NAME}[{kind}:{case}]: kept workspace p50 {notes['kept_p50_ms']:.2f} ms, p99 "
        f"{notes['kept_p99_ms']:.2f} ms (cold p50 {notes['cold_p50_ms']:.2f}, p99 "
        f"{notes['cold_p99_ms']:.2f}; {len(kept)} solves, iterations p50 "
        f"{notes['iterations_p50']:.0f} / p99 {notes['iterations_p99']:.0f}); cvxpy p50 "
        f"{notes['reference_p50_ms']:.0f} ms"
    )
    return Row(
        benchmark=NAME,
        case=f"{kind}:{case}",
        unit="ms / solve",
        items=1,
        scale=1e3,
        lonplan=Timing(tuple(kept), 0),
        reference=Timing(tuple(ref_times), 0),
        check=(
            f"objectives agree within 1e-3 (tight OSQP vs cvxpy, max {max(gaps_tight):.1e}) "
            f"on {len(gaps_tight)} of the replay's instances"
        ),
        notes=notes,
    )


def run(settings: Settings, log: list[str]) -> list[Row]:
    """Rows per source with an SDV (see the module docstring)."""
    cycles, reference_n, max_sources = (10, 4, 1) if settings.quick else (60, 20, 3)
    sources, skipped = real_sources(settings.data_dir)
    log.extend(skipped)
    rows: list[Row] = []
    for source in sources:
        if len(rows) >= 3 * max_sources:
            break
        scene = source.read()
        case = case_name(source)
        if scene.sdv_id is None:
            log.append(f"{NAME}: {case} has no SDV; skipped")
            continue
        rec, times, statuses, costmap_s = replay(scene, cycles)
        for kind in ("path", "speed"):
            rows.append(qp_row(kind, case, rec[kind], reference_n, log))
        rows.append(
            Row(
                benchmark=f"{NAME}_cycle",
                case=case,
                unit="ms / cycle",
                items=1,
                scale=1e3,
                lonplan=Timing(tuple(times), 0),
                reference=None,
                check="",
                notes={
                    "cycles": len(times),
                    "p50_ms": _pct(times, 50),
                    "p99_ms": _pct(times, 99),
                    "statuses": dict(statuses),
                    "costmap_s_per_cycle_not_timed": costmap_s,
                    "predictor": PREDICTOR,
                },
            )
        )
        log.append(
            f"{NAME}_cycle[{case}]: p50 {_pct(times, 50):.1f} ms, p99 {_pct(times, 99):.1f} ms "
            f"over {len(times)} cycles; statuses {dict(statuses)}"
        )
    return rows
