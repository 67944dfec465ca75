"""The planner's speed QP on closed-loop instances, and its termination test (DESIGN section 10).

The planning benchmark replays AV2 logs, whose speed QPs are mostly easy. The closed loop's
are not: braking towards hard bounds on every step, with soft headway bounds and the soft
braking limit under exact-penalty weights, is where ADMM needs hundreds to thousands of
iterations and the per-cycle budget ends solves unsolved.
This benchmark records every speed-QP solve of closed-loop SUMO episodes (spider network,
seed 7, the constant-velocity predictor: the cheapest planner-fed driver) and replays them
in order, each with the iteration cap the planner gave it, in one kept workspace per
episode: with the planner's settings (:data:`lonplan.planning.config.SOLVER_SPEED`: OSQP's
full test, residuals and duality gap, at 1e-3), and with the alternative measured against
it, the residuals alone at 3e-4 (OSQP 0.6's test). Row: wall time per solve. Notes, per
settings: iterations p50 / p99, the solves that end unsolved at their cap (the planner then
checks the iterate, or falls back), and on every 4th instance the largest position
difference from a tight solve (eps 1e-7, polished), the exact optimum's s-profile.
"""

from __future__ import annotations

import dataclasses
import tempfile
from typing import Any

import numpy as np

from benchmarks.common import Settings
from benchmarks.harness import Row, Timing
from benchmarks.planning_bench import _Recorder
from lonplan.planning.config import SOLVER_SPEED, SOLVER_TIGHT, SolverConfig
from lonplan.planning.qp import QPStatus, SpeedQP, SpeedQPData

NAME = "speed_qp"
RESIDUALS_ONLY = dataclasses.replace(
    SOLVER_SPEED, eps_abs=3e-4, eps_rel=3e-4, check_duality_gap=False
)
"""The alternative: termination on the primal and dual residuals alone, at 3e-4."""
TIGHT_EVERY = 4
_SOLVED = (QPStatus.OPTIMAL, QPStatus.OPTIMAL_INACCURATE)

Solves = list[tuple[SpeedQPData, int | None]]


class _CapRecorder(_Recorder):
    """A recorder that also keeps each solve's iteration cap."""

    def __init__(self, qp: SpeedQP) -> None:
        super().__init__(qp)
        self.caps: list[int | None] = []

    def solve(self, data: Any, warm: Any = None, max_iter: int | None = None) -> Any:
        self.caps.append(max_iter)
        return super().solve(data, warm, max_iter)


def record(episodes: int) -> list[Solves]:
    """Every speed-QP solve (instance, iteration cap) of closed-loop episodes 0..episodes-1."""
    from lonplan.sim.drivers import PlannerDriver
    from lonplan.sim.episode import SimConfig, run_episode

    config = SimConfig(network="spider", seed=7, predictor="cv")
    out: list[Solves] = []
    with tempfile.TemporaryDirectory() as inputs:
        for index in range(episodes):
            driver = PlannerDriver("cv")
            rec = _CapRecorder(driver.planner.speed_qp)
            driver.planner.speed_qp = rec  # type: ignore[assignment]
            run_episode(config, index, driver=driver, inputs_cache=inputs)
            out.append([(d, cap) for (d, _), cap in zip(rec.calls, rec.caps, strict=True)])
    return out


def replay(episodes: list[Solves], solver: SolverConfig) -> dict[str, Any]:
    """The recorded solves again, in order, in one kept workspace per episode."""
    times, iters, unsolved, ds = [], [], 0, []
    for solves in episodes:
        qp: SpeedQP | None = None
        for k, (data, cap) in enumerate(solves):
            if qp is None:
                qp = SpeedQP(data.num_steps, data.dt_s, data.headway_s, solver)
            res = qp.solve(data, max_iter=cap)
            times.append(res.solve_time_s)
            iters.append(res.iterations)
            if res.status not in _SOLVED:
                unsolved += 1
            elif k % TIGHT_EVERY == 0:
                exact = SpeedQP(data.num_steps, data.dt_s, data.headway_s, SOLVER_TIGHT)
                tight = exact.solve(data)
                if tight.status is QPStatus.OPTIMAL:
                    n = data.num_steps
                    ds.append(float(np.abs(res.x[:n] - tight.x[:n]).max()))
    gaps = np.asarray(ds) if ds else np.full(1, np.nan)  # none solved: NaN, not a crash
    return {
        "times": times,
        "iterations_p50": float(np.percentile(iters, 50)),
        "iterations_p99": float(np.percentile(iters, 99)),
        "unsolved": unsolved,
        "ds_p90_m": float(np.percentile(gaps, 90)),
        "ds_p99_m": float(np.percentile(gaps, 99)),
        "ds_max_m": float(np.max(gaps)),
        "ds_instances": len(ds),
    }


def run(settings: Settings, log: list[str]) -> list[Row]:
    """One row: the planner's settings against the residual-only test on the same solves."""
    try:
        from lonplan.sim.sumo import sumo_api

        sumo_api()
    except Exception as exc:  # SUMO missing: the closed loop cannot run here
        log.append(f"{NAME}: skipped, SUMO unavailable ({exc})")
        return []
    count = 1 if settings.quick else 8
    episodes = record(count)
    ours = replay(episodes, SOLVER_SPEED)
    ref = replay(episodes, RESIDUALS_ONLY)
    solves = sum(len(e) for e in episodes)
    for label, r in (("planner", ours), ("residuals only, 3e-4", ref)):
        log.append(
            f"{NAME}[{label}]: {solves} solves of {count} episodes; iterations p50 "
            f"{r['iterations_p50']:.0f} / p99 {r['iterations_p99']:.0f}; unsolved at the cap "
            f"{r['unsolved']}; |s - s_tight| p90 {r['ds_p90_m']:.3f} m, p99 "
            f"{r['ds_p99_m']:.3f} m, max {r['ds_max_m']:.3f} m ({r['ds_instances']} instances)"
        )
    notes = {
        "episodes": count,
        "solves": solves,
        **{k: v for k, v in ours.items() if k != "times"},
        **{f"reference_{k}": v for k, v in ref.items() if k != "times"},
    }
    return [
        Row(
            benchmark=NAME,
            case=f"closed-loop spider cv x{count}",
            unit="ms / solve",
            items=1,
            scale=1e3,
            lonplan=Timing(tuple(ours["times"]), 0),
            reference=Timing(tuple(ref["times"]), 0),
            check="same instances and iteration caps; distance to a tight solve in the notes",
            notes=notes,
        )
    ]
