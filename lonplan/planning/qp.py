"""The planner's two quadratic programs, solved with OSQP on sparse matrices.

Both are *piecewise-jerk* problems (the formulation of Apollo's piecewise-jerk path and
speed optimizers): a state (x, x', x'') at every knot of a uniform grid, the third
derivative constant between knots, so that consecutive knots are tied by the exact
integration of a constant jerk over one step h::

    x'_{i+1} = x'_i + h (x''_i + x''_{i+1}) / 2
    x_{i+1}  = x_i + h x'_i + h^2 x''_i / 3 + h^2 x''_{i+1} / 6

- :class:`PathQP`: lateral offset l(s) from the reference line over arc length (knots
  every 0.5 m). Hard bounds on l (lane / road edges, static actors), on l'' (curvature)
  and on (l''_{i+1} - l''_i) / ds (curvature rate); cost ``w_l l^2 + w_dl l'^2 + w_ddl
  l''^2 + w_dddl l'''^2 + w_ref (l - l_ref)^2`` plus a per-knot quadratic ``c2 l^2 +
  c1 l`` through which the planner adds the linearized occupancy cost.
- :class:`SpeedQP`: distance s(t) along the planned path over time (0.1 s steps). Hard
  bounds on s (actors the ego yields to or passes with p >= p_hard, stop fences), soft
  bounds with slack variables (the other actors, and the following headway), v in
  [0, v_max(t)], a and jerk ranges, s non-decreasing; cost ``w_v (v - v_ref)^2 + w_a a^2
  + w_jerk jerk^2 + slack penalties``.

Each problem's data is a frozen dataclass (:class:`PathQPData`, :class:`SpeedQPData`) with
an ``objective`` that evaluates the cost of a solution in numpy, so that the OSQP solution
and the cvxpy reference (:mod:`lonplan.planning.reference`) are compared on the same
formula. A solver object keeps its OSQP workspace: the sparsity pattern of P and A is
fixed by the problem size, so later solves only ``update`` P's values, q, l and u, and
start from the previous solution (or from a given warm start).

Variable layout. Path: x = [l (n), l' (n), l'' (n)]. Speed: x = [s (n), v (n), a (n),
sigma_upper (n), sigma_lower (n)]. OSQP minimizes ``x^T P x / 2 + q^T x`` subject to
``l <= A x <= u``, with P upper triangular (CSC).
"""

from __future__ import annotations

import enum
import time
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
import osqp
import scipy.sparse as sp

from lonplan.errors import ConfigError, SceneError
from lonplan.geometry import FloatArray
from lonplan.planning.config import SOLVER_DEFAULT, SolverConfig

IntArray = npt.NDArray[np.int64]
AnyArray = npt.NDArray[np.generic]
_INF = np.inf
# The speed QP's variable blocks: s, v, a, sigma_upper, sigma_lower, sigma_brake.
SPEED_BLOCKS = 6
# Bounds crossed by less than this are treated as equal (rounding), more as infeasible.
_BOUND_TOL = 1e-9


class QPStatus(str, enum.Enum):
    """Outcome of one QP solve."""

    OPTIMAL = "optimal"
    OPTIMAL_INACCURATE = "optimal_inaccurate"
    INFEASIBLE = "infeasible"
    MAX_ITER = "max_iter"
    FAILED = "failed"

    @property
    def ok(self) -> bool:
        """The solution can be used (after the planner's own validation)."""
        return self in (QPStatus.OPTIMAL, QPStatus.OPTIMAL_INACCURATE)


_STATUS = {
    osqp.SolverStatus.OSQP_SOLVED: QPStatus.OPTIMAL,
    osqp.SolverStatus.OSQP_SOLVED_INACCURATE: QPStatus.OPTIMAL_INACCURATE,
    osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE: QPStatus.INFEASIBLE,
    osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE_INACCURATE: QPStatus.INFEASIBLE,
    osqp.SolverStatus.OSQP_MAX_ITER_REACHED: QPStatus.MAX_ITER,
    osqp.SolverStatus.OSQP_TIME_LIMIT_REACHED: QPStatus.MAX_ITER,
}


@dataclass(frozen=True, eq=False)
class QPResult:
    """One solve.

    Attributes:
        status: outcome.
        x: (n_vars,) the solution; for MAX_ITER the last iterate (which the caller may
            check and use); zeros when the solve failed or was infeasible.
        y: (n_constraints,) its dual variables (likewise), for warm starts.
        objective: the problem's objective at ``x`` (its ``objective`` method; NaN if failed).
        iterations: ADMM iterations.
        solve_time_s: wall-clock time of the update and solve (setup included on the first).
        osqp_status: OSQP's own status string.
        solve_cpu_s: CPU time of this thread over the same span: the solver's own cost,
            which other processes on the same cores do not inflate.
    """

    status: QPStatus
    x: FloatArray = field(repr=False)
    y: FloatArray = field(repr=False)
    objective: float
    iterations: int
    solve_time_s: float
    osqp_status: str
    solve_cpu_s: float = 0.0


def _finite(name: str, value: float) -> float:
    v = float(value)
    if not np.isfinite(v):
        raise SceneError(f"{name} must be finite, got {value!r}")
    return v


def _vector(name: str, value: object, n: int, allow_inf: bool = False) -> FloatArray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise ConfigError(f"{name} must have shape ({n},), got {arr.shape}")
    bad = np.isnan(arr) if allow_inf else ~np.isfinite(arr)
    if bad.any():
        kind = "NaN" if allow_inf else "NaN or infinite"
        raise SceneError(f"{name} is {kind} at knots {np.flatnonzero(bad)[:5].tolist()}")
    return arr


class _Sparse:
    """A fixed sparsity pattern (unique (row, col) entries) and its CSC layout.

    ``values`` in the entries' order map to CSC ``data`` with ``values[order]``.
    """

    def __init__(self, rows: AnyArray, cols: AnyArray, shape: tuple[int, int]) -> None:
        rows = np.asarray(rows, dtype=np.int64)
        cols = np.asarray(cols, dtype=np.int64)
        order = np.lexsort((rows, cols))
        r, c = rows[order], cols[order]
        if len(r) > 1 and ((np.diff(c) == 0) & (np.diff(r) == 0)).any():
            raise AssertionError("sparsity pattern has duplicate entries")
        self.order = order
        self.indices = r.astype(np.int32)
        self.indptr = np.concatenate([[0], np.cumsum(np.bincount(c, minlength=shape[1]))]).astype(
            np.int32
        )
        self.shape = shape

    def matrix(self, values: FloatArray) -> sp.csc_matrix:
        """The CSC matrix with these values (entries' order)."""
        return sp.csc_matrix(
            (np.asarray(values, dtype=np.float64)[self.order], self.indices, self.indptr),
            shape=self.shape,
        )

    def data(self, values: FloatArray) -> FloatArray:
        """CSC ``data`` for these values (entries' order)."""
        return np.ascontiguousarray(np.asarray(values, dtype=np.float64)[self.order])


class _Workspace:
    """An OSQP solver kept across solves with one sparsity pattern."""

    def __init__(self, p_pattern: _Sparse, a_pattern: _Sparse, solver: SolverConfig) -> None:
        self.p_pattern = p_pattern
        self.a_pattern = a_pattern
        self.solver_config = solver
        self._osqp: osqp.OSQP | None = None
        self._a_values: FloatArray | None = None
        self._max_iter = solver.max_iter

    def solve(
        self,
        p_values: FloatArray,
        q: FloatArray,
        a_values: FloatArray,
        lower: FloatArray,
        upper: FloatArray,
        warm: tuple[FloatArray, FloatArray] | None,
        max_iter: int | None = None,
    ) -> tuple[QPStatus, FloatArray, FloatArray, int, tuple[float, float], str]:
        start, cpu_start = time.perf_counter(), time.thread_time()
        n, m = self.p_pattern.shape[0], self.a_pattern.shape[0]
        if (lower > upper + _BOUND_TOL).any():
            elapsed = (time.perf_counter() - start, time.thread_time() - cpu_start)
            return QPStatus.INFEASIBLE, np.zeros(n), np.zeros(m), 0, elapsed, "bounds"
        # OSQP rejects l > u (it prints and keeps the old data): make rounding exact.
        upper = np.maximum(upper, lower)
        if self._osqp is None:
            self._osqp = osqp.OSQP()
            self._osqp.setup(
                self.p_pattern.matrix(p_values),
                q,
                self.a_pattern.matrix(a_values),
                lower,
                upper,
                **self.solver_config.osqp_settings(),
            )
            self._a_values = np.array(a_values, dtype=np.float64)
        else:
            kwargs: dict[str, FloatArray] = {"Px": self.p_pattern.data(p_values)}
            if self._a_values is None or not np.array_equal(self._a_values, a_values):
                kwargs["Ax"] = self.a_pattern.data(a_values)
                self._a_values = np.array(a_values, dtype=np.float64)
            self._osqp.update(q=q, l=lower, u=upper, **kwargs)
        if warm is not None:
            wx, wy = (np.asarray(v, dtype=np.float64) for v in warm)
            if wx.shape != (n,) or wy.shape != (m,):
                raise ConfigError(
                    f"warm start must be ({n},) and ({m},), got {wx.shape}, {wy.shape}"
                )
            self._osqp.warm_start(x=wx, y=wy)
        cap = self.solver_config.max_iter if max_iter is None else max(1, int(max_iter))
        if cap != self._max_iter:
            self._osqp.update_settings(max_iter=cap)
            self._max_iter = cap
        res = self._osqp.solve(raise_error=False)
        elapsed = (time.perf_counter() - start, time.thread_time() - cpu_start)
        status = _STATUS.get(res.info.status_val, QPStatus.FAILED)
        x = np.array(res.x, dtype=np.float64, copy=True)
        y = np.array(res.y, dtype=np.float64, copy=True)
        usable = status.ok or status is QPStatus.MAX_ITER
        if not usable or x.shape != (n,) or not np.isfinite(x).all() or not np.isfinite(y).all():
            status = QPStatus.FAILED if usable else status
            x, y = np.zeros(n), np.zeros(m)
        return status, x, y, int(res.info.iter), elapsed, str(res.info.status)


def _jerk_chain_rows(
    n: int, h: float, col_x: int, col_dx: int, col_ddx: int, row0: int
) -> tuple[list[AnyArray], list[AnyArray], list[AnyArray], int]:
    """A's entries of the (n - 1) x' and (n - 1) x continuity equalities, from ``row0``."""
    i = np.arange(n - 1)
    rows: list[AnyArray] = []
    cols: list[AnyArray] = []
    vals: list[AnyArray] = []
    # x'_{i+1} - x'_i - h/2 x''_i - h/2 x''_{i+1} = 0
    r = row0 + i
    for col, val in (
        (col_dx + i + 1, 1.0),
        (col_dx + i, -1.0),
        (col_ddx + i, -h / 2),
        (col_ddx + i + 1, -h / 2),
    ):
        rows.append(r)
        cols.append(col)
        vals.append(np.full(n - 1, val))
    # x_{i+1} - x_i - h x'_i - h^2/3 x''_i - h^2/6 x''_{i+1} = 0
    r = row0 + (n - 1) + i
    for col, val in (
        (col_x + i + 1, 1.0),
        (col_x + i, -1.0),
        (col_dx + i, -h),
        (col_ddx + i, -h * h / 3),
        (col_ddx + i + 1, -h * h / 6),
    ):
        rows.append(r)
        cols.append(col)
        vals.append(np.full(n - 1, val))
    return rows, cols, vals, row0 + 2 * (n - 1)


# --- path QP ------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class PathQPData:
    """One instance of the lateral QP over n knots spaced ``ds_m`` along the reference.

    Attributes:
        ds_m: knot spacing (m).
        l0_m / dl0: the ego's offset (m) and slope dl/ds at knot 0 (fixed).
        ddl0_1pm: l'' at knot 0, fixed when given (None = free within its bounds).
        l_lower_m / l_upper_m: (n,) hard bounds of l (m); ``-inf`` / ``inf`` allowed.
        ddl_lower_1pm / ddl_upper_1pm: (n,) hard bounds of l'' (1/m).
        dddl_max_1pm2: bound of |l''_{i+1} - l''_i| / ds (1/m^2).
        dl_max: bound of |l'|.
        l_ref_m: (n,) target of the reference pull (m).
        c2 / c1: (n,) extra cost ``c2 l^2 + c1 l`` per knot (c2 >= 0), e.g. linearized
            occupancy.
        w_l / w_dl / w_ddl / w_dddl / w_ref: weights (see the module docstring).
    """

    ds_m: float
    l0_m: float
    dl0: float
    l_lower_m: FloatArray = field(repr=False)
    l_upper_m: FloatArray = field(repr=False)
    ddl_lower_1pm: FloatArray = field(repr=False)
    ddl_upper_1pm: FloatArray = field(repr=False)
    dddl_max_1pm2: float
    l_ref_m: FloatArray = field(repr=False)
    c2: FloatArray = field(repr=False)
    c1: FloatArray = field(repr=False)
    w_l: float
    w_dl: float
    w_ddl: float
    w_dddl: float
    w_ref: float
    dl_max: float = 2.0
    ddl0_1pm: float | None = None

    def __post_init__(self) -> None:
        n = len(np.asarray(self.l_lower_m))
        if n < 2:
            raise ConfigError(f"PathQPData needs at least 2 knots, got {n}")
        set_ = object.__setattr__  # frozen: normalized copies are set once, here
        for name in ("l0_m", "dl0"):
            set_(self, name, _finite(f"PathQPData.{name}", getattr(self, name)))
        if self.ddl0_1pm is not None:
            set_(self, "ddl0_1pm", _finite("PathQPData.ddl0_1pm", self.ddl0_1pm))
        for name in ("l_lower_m", "l_upper_m", "ddl_lower_1pm", "ddl_upper_1pm"):
            set_(self, name, _vector(f"PathQPData.{name}", getattr(self, name), n, True))
        for name in ("l_ref_m", "c2", "c1"):
            set_(self, name, _vector(f"PathQPData.{name}", getattr(self, name), n))
        if (self.c2 < 0).any():
            raise ConfigError("PathQPData.c2 must be >= 0 (a convex extra cost)")
        for name in ("ds_m", "dddl_max_1pm2", "dl_max"):
            value = _finite(f"PathQPData.{name}", getattr(self, name))
            if value <= 0:
                raise ConfigError(f"PathQPData.{name} must be > 0, got {value}")
        for name in ("w_l", "w_dl", "w_ddl", "w_dddl", "w_ref"):
            value = _finite(f"PathQPData.{name}", getattr(self, name))
            if value < 0:
                raise ConfigError(f"PathQPData.{name} must be >= 0, got {value}")

    @property
    def num_knots(self) -> int:
        """n, the number of knots."""
        return len(self.l_lower_m)

    def split(self, x: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(l, l', l'') from the stacked variables (3n,)."""
        n = self.num_knots
        return x[:n], x[n : 2 * n], x[2 * n : 3 * n]

    def objective(self, x: FloatArray) -> float:
        """The cost of a solution (3n,), constants included."""
        lat, dl, ddl = self.split(np.asarray(x, dtype=np.float64))
        dddl = np.diff(ddl) / self.ds_m
        return float(
            self.w_l * (lat @ lat)
            + self.w_dl * (dl @ dl)
            + self.w_ddl * (ddl @ ddl)
            + self.w_dddl * (dddl @ dddl)
            + self.w_ref * np.sum((lat - self.l_ref_m) ** 2)
            + self.c2 @ (lat * lat)
            + self.c1 @ lat
        )

    def bounds(
        self,
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
        """Variable bounds (n,) each, knot 0 fixed: l lo / hi, l' lo / hi, l'' lo / hi."""
        l_lo, l_hi = self.l_lower_m.copy(), self.l_upper_m.copy()
        l_lo[0] = l_hi[0] = self.l0_m
        n = self.num_knots
        dl_lo, dl_hi = np.full(n, -self.dl_max), np.full(n, self.dl_max)
        dl_lo[0] = dl_hi[0] = self.dl0
        ddl_lo, ddl_hi = self.ddl_lower_1pm.copy(), self.ddl_upper_1pm.copy()
        if self.ddl0_1pm is not None:
            ddl_lo[0] = ddl_hi[0] = self.ddl0_1pm
        return l_lo, l_hi, dl_lo, dl_hi, ddl_lo, ddl_hi


class PathQP:
    """The lateral QP with a kept, warm-started OSQP workspace (n knots fixed).

    Args:
        num_knots: n.
        ds_m: knot spacing (the constraint matrix depends on it).
        solver: OSQP settings.
    """

    def __init__(self, num_knots: int, ds_m: float, solver: SolverConfig = SOLVER_DEFAULT):
        if num_knots < 2:
            raise ConfigError(f"PathQP needs at least 2 knots, got {num_knots}")
        self.num_knots = n = int(num_knots)
        self.ds_m = float(ds_m)
        self.solver = solver
        # P: diagonals of l, l', l'' and the l'' band of the curvature-rate term.
        i = np.arange(n)
        j = np.arange(n - 1)
        self._p_rows = np.concatenate([i, n + i, 2 * n + i, 2 * n + j])
        self._p_cols = np.concatenate([i, n + i, 2 * n + i, 2 * n + j + 1])
        p_pattern = _Sparse(self._p_rows, self._p_cols, (3 * n, 3 * n))
        # A: identity rows for l, l', l'' bounds, the l'' rate rows, the continuity rows.
        rows: list[AnyArray] = [np.arange(3 * n)]
        cols: list[AnyArray] = [np.arange(3 * n)]
        vals: list[AnyArray] = [np.ones(3 * n)]
        r0 = 3 * n
        rows += [r0 + j, r0 + j]
        cols += [2 * n + j + 1, 2 * n + j]
        vals += [np.ones(n - 1), -np.ones(n - 1)]
        r0 += n - 1
        rr, cc, vv, r0 = _jerk_chain_rows(n, self.ds_m, 0, n, 2 * n, r0)
        rows += rr
        cols += cc
        vals += vv
        self._a_values: FloatArray = np.concatenate(vals).astype(np.float64)
        self.num_constraints = r0
        a_pattern = _Sparse(np.concatenate(rows), np.concatenate(cols), (r0, 3 * n))
        self._workspace = _Workspace(p_pattern, a_pattern, solver)
        self.last: QPResult | None = None

    def _check(self, data: PathQPData) -> None:
        if data.num_knots != self.num_knots or not np.isclose(data.ds_m, self.ds_m):
            raise ConfigError(
                f"PathQP was built for {self.num_knots} knots at {self.ds_m} m, got "
                f"{data.num_knots} at {data.ds_m} m"
            )

    def matrices(self, data: PathQPData) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """(P values in pattern order, q, lower, upper) of an instance."""
        self._check(data)
        n = self.num_knots
        w3 = data.w_dddl / data.ds_m**2
        band = np.full(n, 2.0 * w3)
        band[0] = band[-1] = w3
        p_diag_l = 2.0 * (data.w_l + data.w_ref + data.c2)
        p_values = np.concatenate(
            [
                p_diag_l,
                np.full(n, 2.0 * data.w_dl),
                2.0 * data.w_ddl + 2.0 * band,
                np.full(n - 1, -2.0 * w3),
            ]
        )
        q = np.zeros(3 * n)
        q[:n] = -2.0 * data.w_ref * data.l_ref_m + data.c1
        l_lo, l_hi, dl_lo, dl_hi, ddl_lo, ddl_hi = data.bounds()
        rate = data.dddl_max_1pm2 * data.ds_m
        lower = np.concatenate([l_lo, dl_lo, ddl_lo, np.full(n - 1, -rate), np.zeros(2 * n - 2)])
        upper = np.concatenate([l_hi, dl_hi, ddl_hi, np.full(n - 1, rate), np.zeros(2 * n - 2)])
        return p_values, q, lower, upper

    def shifted(self, result: QPResult, knots: int) -> QPResult:
        """A solution moved ``knots`` knots back along s.

        The warm start of the next cycle on the same reference line: the ego has moved on;
        the last values are repeated.
        """
        n = self.num_knots
        blocks = [_shift_block(result.x[k * n : (k + 1) * n], knots) for k in range(3)]
        duals, start = [], 0
        for length in [n] * 3 + [n - 1] * 3:
            duals.append(_shift_block(result.y[start : start + length], knots))
            start += length
        return QPResult(
            result.status,
            np.concatenate(blocks),
            np.concatenate(duals),
            float("nan"),
            0,
            0.0,
            "shifted",
        )

    def solve(
        self, data: PathQPData, warm: QPResult | None = None, max_iter: int | None = None
    ) -> QPResult:
        """Solve an instance.

        It starts from ``warm`` (a solution's primal and dual variables) when given, else
        from the workspace's previous solution. ``max_iter`` caps this solve's iterations
        (None: the solver settings' cap), as a planner's per-cycle budget does.
        """
        p_values, q, lower, upper = self.matrices(data)
        start = None if warm is None else (warm.x, warm.y)
        status, x, y, iters, elapsed, raw = self._workspace.solve(
            p_values, q, self._a_values, lower, upper, start, max_iter
        )
        objective = data.objective(x) if status.ok else float("nan")
        self.last = QPResult(status, x, y, objective, iters, elapsed[0], raw, elapsed[1])
        return self.last


def _shift_block(v: FloatArray, steps: int) -> FloatArray:
    """A block moved ``steps`` earlier, its last value repeated at the end."""
    if steps <= 0:
        return v.copy()
    out = np.empty_like(v)
    out[: len(v) - steps] = v[steps:]
    out[len(v) - steps :] = v[-1]
    return out


# --- speed QP -----------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class SpeedQPData:
    """One instance of the longitudinal QP over n steps of ``dt_s``.

    Attributes:
        dt_s: time step (s).
        v0_mps / a0_mps2: the ego's speed and acceleration at t = 0 (fixed; s(0) = 0).
        s_lower_m / s_upper_m: (n,) hard bounds of s (m), ``-inf`` / ``inf`` allowed.
        s_soft_lower_m / s_soft_upper_m: (n,) soft bounds: ``s + sigma_l >= s_soft_lower``
            and ``s + headway_s v - sigma_u <= s_soft_upper`` with sigma >= 0.
        slack_w2_upper / slack_w2_lower: (n,) quadratic slack weights (> 0).
        slack_w1_upper / slack_w1_lower: (n,) linear slack weights (>= 0).
        v_upper_mps: (n,) speed cap; the lower one is 0.
        v_ref_mps: (n,) the speed the cost tracks.
        a_min_mps2 / a_max_mps2 / jerk_min_mps3 / jerk_max_mps3: limits.
        headway_s: the time headway of the soft upper bound.
        w_v / w_a / w_jerk: weights.
        a_soft_min_mps2: braking beyond this (down to the hard ``a_min_mps2``) is paid
            for: ``a + sigma_b >= a_soft_min`` with ``sigma_b >= 0``; ``-inf``: never.
        w_brake / w_brake_linear: quadratic (> 0) and linear (>= 0) weights of sigma_b;
            a linear weight above the other terms' marginal cost makes the QP brake past
            ``a_soft_min`` only where its hard bounds leave no other way.
    """

    dt_s: float
    v0_mps: float
    a0_mps2: float
    s_lower_m: FloatArray = field(repr=False)
    s_upper_m: FloatArray = field(repr=False)
    s_soft_lower_m: FloatArray = field(repr=False)
    s_soft_upper_m: FloatArray = field(repr=False)
    slack_w2_upper: FloatArray = field(repr=False)
    slack_w2_lower: FloatArray = field(repr=False)
    slack_w1_upper: FloatArray = field(repr=False)
    slack_w1_lower: FloatArray = field(repr=False)
    v_upper_mps: FloatArray = field(repr=False)
    v_ref_mps: FloatArray = field(repr=False)
    a_min_mps2: float
    a_max_mps2: float
    jerk_min_mps3: float
    jerk_max_mps3: float
    headway_s: float
    w_v: float
    w_a: float
    w_jerk: float
    a_soft_min_mps2: float = -_INF
    w_brake: float = 1.0
    w_brake_linear: float = 0.0

    def __post_init__(self) -> None:
        n = len(np.asarray(self.s_lower_m))
        if n < 2:
            raise ConfigError(f"SpeedQPData needs at least 2 steps, got {n}")
        if np.isnan(self.a_soft_min_mps2) or self.a_soft_min_mps2 >= 0:
            raise ConfigError(
                f"SpeedQPData.a_soft_min_mps2 must be < 0, got {self.a_soft_min_mps2}"
            )
        if not (self.w_brake > 0 and np.isfinite(self.w_brake)):
            raise ConfigError(f"SpeedQPData.w_brake must be > 0, got {self.w_brake}")
        if not (self.w_brake_linear >= 0 and np.isfinite(self.w_brake_linear)):
            raise ConfigError(f"SpeedQPData.w_brake_linear must be >= 0, got {self.w_brake_linear}")
        set_ = object.__setattr__  # frozen: normalized copies are set once, here
        for name in ("v0_mps", "a0_mps2"):
            set_(self, name, _finite(f"SpeedQPData.{name}", getattr(self, name)))
        for name in ("s_lower_m", "s_upper_m", "s_soft_lower_m", "s_soft_upper_m", "v_upper_mps"):
            set_(self, name, _vector(f"SpeedQPData.{name}", getattr(self, name), n, True))
        for name in (
            "slack_w2_upper",
            "slack_w2_lower",
            "slack_w1_upper",
            "slack_w1_lower",
            "v_ref_mps",
        ):
            set_(self, name, _vector(f"SpeedQPData.{name}", getattr(self, name), n))
        if (self.slack_w2_upper <= 0).any() or (self.slack_w2_lower <= 0).any():
            raise ConfigError("SpeedQPData.slack_w2_* must be > 0")
        if (self.slack_w1_upper < 0).any() or (self.slack_w1_lower < 0).any():
            raise ConfigError("SpeedQPData.slack_w1_* must be >= 0")
        for name in ("dt_s", "a_max_mps2", "jerk_max_mps3"):
            value = _finite(f"SpeedQPData.{name}", getattr(self, name))
            if value <= 0:
                raise ConfigError(f"SpeedQPData.{name} must be > 0, got {value}")
        for name in ("a_min_mps2", "jerk_min_mps3"):
            value = _finite(f"SpeedQPData.{name}", getattr(self, name))
            if value >= 0:
                raise ConfigError(f"SpeedQPData.{name} must be < 0, got {value}")
        for name in ("headway_s", "w_v", "w_a", "w_jerk"):
            value = _finite(f"SpeedQPData.{name}", getattr(self, name))
            if value < 0:
                raise ConfigError(f"SpeedQPData.{name} must be >= 0, got {value}")

    @property
    def num_steps(self) -> int:
        """n, the number of knots (t = 0 included)."""
        return len(self.s_lower_m)

    def split(self, x: FloatArray) -> tuple[FloatArray, ...]:
        """(s, v, a, sigma_upper, sigma_lower, sigma_brake) from the stacked variables (6n,)."""
        n = self.num_steps
        return tuple(x[k * n : (k + 1) * n] for k in range(SPEED_BLOCKS))

    def objective(self, x: FloatArray) -> float:
        """The cost of a solution (6n,), constants included."""
        _, v, a, su, sl, sb = self.split(np.asarray(x, dtype=np.float64))
        jerk = np.diff(a) / self.dt_s
        return float(
            self.w_v * np.sum((v - self.v_ref_mps) ** 2)
            + self.w_a * (a @ a)
            + self.w_jerk * (jerk @ jerk)
            + self.slack_w2_upper @ (su * su)
            + self.slack_w1_upper @ su
            + self.slack_w2_lower @ (sl * sl)
            + self.slack_w1_lower @ sl
            + self.w_brake * (sb @ sb)
            + self.w_brake_linear * np.sum(sb)
        )


class SpeedQP:
    """The longitudinal QP with a kept, warm-started OSQP workspace (n steps fixed).

    Args:
        num_steps: n, knots including t = 0.
        dt_s: time step.
        headway_s: time headway in the soft upper rows (part of the constraint matrix).
        solver: OSQP settings.
    """

    def __init__(
        self,
        num_steps: int,
        dt_s: float,
        headway_s: float,
        solver: SolverConfig = SOLVER_DEFAULT,
    ):
        if num_steps < 2:
            raise ConfigError(f"SpeedQP needs at least 2 steps, got {num_steps}")
        self.num_steps = n = int(num_steps)
        self.dt_s = float(dt_s)
        self.headway_s = float(headway_s)
        self.solver = solver
        i = np.arange(n)
        j = np.arange(n - 1)
        s, v, a, su, sl, sb = (k * n for k in range(SPEED_BLOCKS))
        width = SPEED_BLOCKS * n
        # P: diagonals of v, a, sigma_u, sigma_l, sigma_b and the a band of the jerk term.
        self._p_rows = np.concatenate([v + i, a + i, su + i, sl + i, sb + i, a + j])
        self._p_cols = np.concatenate([v + i, a + i, su + i, sl + i, sb + i, a + j + 1])
        p_pattern = _Sparse(self._p_rows, self._p_cols, (width, width))
        rows: list[AnyArray] = []
        cols: list[AnyArray] = []
        vals: list[AnyArray] = []

        def add(r: AnyArray, c: AnyArray, value: float) -> None:
            rows.append(r)
            cols.append(c)
            vals.append(np.full(len(r), value))

        # 0: s hard; 1: s + tau v - sigma_u (soft upper); 2: s + sigma_l (soft lower);
        # 3: sigma_u >= 0; 4: sigma_l >= 0; 5: v; 6: a; 7: jerk; 8: s non-decreasing;
        # then the continuity equalities; last a + sigma_b (soft braking) and sigma_b >= 0.
        add(i, s + i, 1.0)
        add(n + i, s + i, 1.0)
        add(n + i, v + i, self.headway_s)
        add(n + i, su + i, -1.0)
        add(2 * n + i, s + i, 1.0)
        add(2 * n + i, sl + i, 1.0)
        add(3 * n + i, su + i, 1.0)
        add(4 * n + i, sl + i, 1.0)
        add(5 * n + i, v + i, 1.0)
        add(6 * n + i, a + i, 1.0)
        r0 = 7 * n
        add(r0 + j, a + j + 1, 1.0)
        add(r0 + j, a + j, -1.0)
        r0 += n - 1
        add(r0 + j, s + j + 1, 1.0)
        add(r0 + j, s + j, -1.0)
        r0 += n - 1
        rr, cc, vv, r0 = _jerk_chain_rows(n, self.dt_s, s, v, a, r0)
        rows += rr
        cols += cc
        vals += vv
        add(r0 + i, a + i, 1.0)
        add(r0 + i, sb + i, 1.0)
        add(r0 + n + i, sb + i, 1.0)
        r0 += 2 * n
        self._a_values: FloatArray = np.concatenate(vals).astype(np.float64)
        self.num_constraints = r0
        a_pattern = _Sparse(np.concatenate(rows), np.concatenate(cols), (r0, width))
        self._workspace = _Workspace(p_pattern, a_pattern, solver)
        self.last: QPResult | None = None

    def _check(self, data: SpeedQPData) -> None:
        if (
            data.num_steps != self.num_steps
            or not np.isclose(data.dt_s, self.dt_s)
            or not np.isclose(data.headway_s, self.headway_s)
        ):
            raise ConfigError(
                f"SpeedQP was built for {self.num_steps} steps of {self.dt_s} s, headway "
                f"{self.headway_s} s; got {data.num_steps}, {data.dt_s} s, {data.headway_s} s"
            )

    def matrices(self, data: SpeedQPData) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """(P values in pattern order, q, lower, upper) of an instance."""
        self._check(data)
        n = self.num_steps
        wj = data.w_jerk / data.dt_s**2
        band = np.full(n, 2.0 * wj)
        band[0] = band[-1] = wj
        p_values = np.concatenate(
            [
                np.full(n, 2.0 * data.w_v),
                2.0 * data.w_a + 2.0 * band,
                2.0 * data.slack_w2_upper,
                2.0 * data.slack_w2_lower,
                np.full(n, 2.0 * data.w_brake),
                np.full(n - 1, -2.0 * wj),
            ]
        )
        q = np.concatenate(
            [
                np.zeros(n),
                -2.0 * data.w_v * data.v_ref_mps,
                np.zeros(n),
                data.slack_w1_upper,
                data.slack_w1_lower,
                np.full(n, data.w_brake_linear),
            ]
        )
        s_lo, s_hi = data.s_lower_m.copy(), data.s_upper_m.copy()
        s_lo[0] = s_hi[0] = 0.0
        soft_up = data.s_soft_upper_m.copy()
        soft_lo = data.s_soft_lower_m.copy()
        soft_up[0], soft_lo[0] = _INF, -_INF
        v_lo, v_hi = np.zeros(n), np.maximum(data.v_upper_mps, 0.0)
        v_lo[0] = v_hi[0] = data.v0_mps
        a_lo, a_hi = np.full(n, data.a_min_mps2), np.full(n, data.a_max_mps2)
        a_lo[0] = a_hi[0] = data.a0_mps2
        brake_lo = np.full(n, data.a_soft_min_mps2)
        brake_lo[0] = -_INF  # a(0) is the ego's, whatever it is
        zeros = np.zeros(n)
        lower = np.concatenate(
            [
                s_lo,
                np.full(n, -_INF),
                soft_lo,
                zeros,
                zeros,
                v_lo,
                a_lo,
                np.full(n - 1, data.jerk_min_mps3 * data.dt_s),
                np.zeros(n - 1),
                np.zeros(2 * n - 2),
                brake_lo,
                zeros,
            ]
        )
        upper = np.concatenate(
            [
                s_hi,
                soft_up,
                np.full(n, _INF),
                np.full(n, _INF),
                np.full(n, _INF),
                v_hi,
                a_hi,
                np.full(n - 1, data.jerk_max_mps3 * data.dt_s),
                np.full(n - 1, _INF),
                np.zeros(2 * n - 2),
                np.full(n, _INF),
                np.full(n, _INF),
            ]
        )
        return p_values, q, lower, upper

    def solve(
        self, data: SpeedQPData, warm: QPResult | None = None, max_iter: int | None = None
    ) -> QPResult:
        """Solve an instance.

        It starts from ``warm`` (a solution's primal and dual variables) when given, else
        from the workspace's previous solution. ``max_iter`` caps this solve's iterations
        (None: the solver settings' cap), as a planner's per-cycle budget does.
        """
        p_values, q, lower, upper = self.matrices(data)
        start = None if warm is None else (warm.x, warm.y)
        status, x, y, iters, elapsed, raw = self._workspace.solve(
            p_values, q, self._a_values, lower, upper, start, max_iter
        )
        objective = data.objective(x) if status.ok else float("nan")
        self.last = QPResult(status, x, y, objective, iters, elapsed[0], raw, elapsed[1])
        return self.last
