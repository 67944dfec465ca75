"""The planner's two QPs written out in cvxpy: the readable reference of :mod:`.qp`.

The same problems as :class:`lonplan.planning.qp.PathQP` and :class:`SpeedQP`, from the
same data (:class:`PathQPData`, :class:`SpeedQPData`), stated the way one writes them on
paper. Tests and the ``planning`` benchmark solve both and compare objectives (each
evaluated by the data's own ``objective``), which checks the hand-built sparse matrices.
cvxpy builds and canonicalizes the problem on every call, so this is slow; it is not used
by the planner.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import cvxpy as cp
import numpy as np

from lonplan.geometry import FloatArray
from lonplan.planning.config import SOLVER_TIGHT, SolverConfig
from lonplan.planning.qp import PathQPData, SpeedQPData


@dataclass(frozen=True, eq=False)
class ReferenceSolution:
    """A cvxpy solve.

    Attributes:
        status: cvxpy's status string (``"optimal"``, ``"infeasible"``, ...).
        x: stacked variables in the layout of the OSQP problem (NaN if unsolved).
        objective: the data's ``objective`` at ``x`` (NaN if unsolved).
        solve_time_s: wall time of building and solving the problem.
    """

    status: str
    x: FloatArray
    objective: float
    solve_time_s: float


def _finite(bound: FloatArray) -> np.ndarray:
    return np.flatnonzero(np.isfinite(bound))


def _jerk_chain(x: cp.Variable, dx: cp.Variable, ddx: cp.Variable, h: float) -> list:
    """Continuity of x' and x in the piecewise-jerk model with step h."""
    return [
        dx[1:] == dx[:-1] + h * (ddx[:-1] + ddx[1:]) / 2,
        x[1:] == x[:-1] + h * dx[:-1] + h**2 * ddx[:-1] / 3 + h**2 * ddx[1:] / 6,
    ]


def _solve(
    problem: cp.Problem, parts: list[cp.Variable], objective, solver: SolverConfig, start: float
) -> ReferenceSolution:
    problem.solve(
        solver=cp.OSQP,
        eps_abs=solver.eps_abs,
        eps_rel=solver.eps_rel,
        max_iter=solver.max_iter,
        polishing=solver.polish,
        verbose=False,
    )
    elapsed = time.perf_counter() - start
    if problem.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or any(
        p.value is None for p in parts
    ):
        n = sum(p.size for p in parts)
        return ReferenceSolution(str(problem.status), np.full(n, np.nan), float("nan"), elapsed)
    x = np.concatenate([np.asarray(p.value, dtype=np.float64) for p in parts])
    return ReferenceSolution(str(problem.status), x, objective(x), elapsed)


def solve_path_reference(
    data: PathQPData, solver: SolverConfig = SOLVER_TIGHT
) -> ReferenceSolution:
    """The lateral QP of :class:`PathQP` in cvxpy (solved with OSQP through cvxpy)."""
    start = time.perf_counter()
    n, ds = data.num_knots, data.ds_m
    lat, dl, ddl = cp.Variable(n), cp.Variable(n), cp.Variable(n)
    dddl = (ddl[1:] - ddl[:-1]) / ds
    cost = (
        data.w_l * cp.sum_squares(lat)
        + data.w_dl * cp.sum_squares(dl)
        + data.w_ddl * cp.sum_squares(ddl)
        + data.w_dddl * cp.sum_squares(dddl)
        + data.w_ref * cp.sum_squares(lat - data.l_ref_m)
        + data.c2 @ cp.square(lat)
        + data.c1 @ lat
    )
    l_lo, l_hi, _, _, ddl_lo, ddl_hi = data.bounds()
    constraints = [
        lat[0] == data.l0_m,
        dl[0] == data.dl0,
        cp.abs(dl) <= data.dl_max,
        cp.abs(dddl) <= data.dddl_max_1pm2,
        *_jerk_chain(lat, dl, ddl, ds),
    ]
    for var, lo, hi in ((lat, l_lo, l_hi), (ddl, ddl_lo, ddl_hi)):
        if len(idx := _finite(lo)):
            constraints.append(var[idx] >= lo[idx])
        if len(idx := _finite(hi)):
            constraints.append(var[idx] <= hi[idx])
    if data.ddl0_1pm is not None:
        constraints.append(ddl[0] == data.ddl0_1pm)
    problem = cp.Problem(cp.Minimize(cost), constraints)
    return _solve(problem, [lat, dl, ddl], data.objective, solver, start)


def solve_speed_reference(
    data: SpeedQPData, solver: SolverConfig = SOLVER_TIGHT
) -> ReferenceSolution:
    """The longitudinal QP of :class:`SpeedQP` in cvxpy (solved with OSQP through cvxpy)."""
    start = time.perf_counter()
    n, dt = data.num_steps, data.dt_s
    s, v, a = cp.Variable(n), cp.Variable(n), cp.Variable(n)
    sigma_u, sigma_l = cp.Variable(n, nonneg=True), cp.Variable(n, nonneg=True)
    sigma_b = cp.Variable(n, nonneg=True)
    jerk = (a[1:] - a[:-1]) / dt
    cost = (
        data.w_v * cp.sum_squares(v - data.v_ref_mps)
        + data.w_a * cp.sum_squares(a)
        + data.w_jerk * cp.sum_squares(jerk)
        + data.slack_w2_upper @ cp.square(sigma_u)
        + data.slack_w1_upper @ sigma_u
        + data.slack_w2_lower @ cp.square(sigma_l)
        + data.slack_w1_lower @ sigma_l
        + data.w_brake * cp.sum_squares(sigma_b)
        + data.w_brake_linear * cp.sum(sigma_b)
    )
    constraints = [
        s[0] == 0.0,
        v[0] == data.v0_mps,
        a[0] == data.a0_mps2,
        v >= 0,
        v[1:] <= np.maximum(data.v_upper_mps[1:], 0.0),
        a[1:] >= data.a_min_mps2,
        a[1:] <= data.a_max_mps2,
        jerk >= data.jerk_min_mps3,
        jerk <= data.jerk_max_mps3,
        s[1:] >= s[:-1],
        *_jerk_chain(s, v, a, dt),
    ]
    if np.isfinite(data.a_soft_min_mps2):
        constraints.append(a[1:] + sigma_b[1:] >= data.a_soft_min_mps2)
    later = np.arange(1, n)
    for lo, hi, expr_hi, expr_lo in (
        (data.s_lower_m, data.s_upper_m, s, s),
        (
            data.s_soft_lower_m,
            data.s_soft_upper_m,
            s + data.headway_s * v - sigma_u,
            s + sigma_l,
        ),
    ):
        if len(idx := later[np.isfinite(hi[1:])]):
            constraints.append(expr_hi[idx] <= hi[idx])
        if len(idx := later[np.isfinite(lo[1:])]):
            constraints.append(expr_lo[idx] >= lo[idx])
    problem = cp.Problem(cp.Minimize(cost), constraints)
    return _solve(problem, [s, v, a, sigma_u, sigma_l, sigma_b], data.objective, solver, start)
