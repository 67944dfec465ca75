"""The path and speed QPs: feasibility and agreement with their cvxpy references."""

from __future__ import annotations

from contextlib import nullcontext as does_not_raise

import numpy as np
import pytest

from lonplan.errors import ConfigError, SceneError
from lonplan.planning.config import SOLVER_SPEED, SOLVER_TIGHT, SolverConfig
from lonplan.planning.qp import PathQP, PathQPData, QPStatus, SpeedQP, SpeedQPData
from lonplan.planning.reference import solve_path_reference, solve_speed_reference

N_PATH = 121  # 60 m at 0.5 m
N_SPEED = 81  # 8 s at 0.1 s
DS, DT, HEADWAY = 0.5, 0.1, 1.2
TOL = 1e-4


def random_path(rng: np.random.Generator, n: int = N_PATH, **overrides) -> PathQPData:
    """A lane of +-1.5 m with a random obstacle pushing one bound, random occupancy terms."""
    s = np.arange(n) * DS
    lower, upper = np.full(n, -1.5), np.full(n, 1.5)
    a = rng.uniform(10.0, 30.0)
    m = (s > a) & (s < a + rng.uniform(5.0, 15.0))
    if rng.random() < 0.5:
        upper[m] = rng.uniform(-1.0, 0.3)
    else:
        lower[m] = rng.uniform(-0.3, 1.0)
    lower[rng.random(n) < 0.05] = -np.inf  # some unbounded knots
    kw = dict(
        ds_m=DS,
        l0_m=rng.uniform(-0.4, 0.4),
        dl0=rng.uniform(-0.05, 0.05),
        l_lower_m=lower,
        l_upper_m=upper,
        ddl_lower_1pm=np.full(n, -0.1),
        ddl_upper_1pm=np.full(n, 0.1),
        dddl_max_1pm2=0.1,
        l_ref_m=np.clip(rng.normal(0.0, 0.3, n), lower, upper),
        c2=rng.uniform(0.0, 0.5, n),
        c1=rng.normal(0.0, 0.2, n),
        w_l=1.0,
        w_dl=50.0,
        w_ddl=500.0,
        w_dddl=2000.0,
        w_ref=rng.uniform(0.0, 2.0),
    )
    kw.update(overrides)
    return PathQPData(**kw)


def random_speed(rng: np.random.Generator, n: int = N_SPEED, **overrides) -> SpeedQPData:
    """A lead car (hard and soft bounds), a soft crossing actor behind which to stay or not."""
    t = np.arange(n) * DT
    v0 = rng.uniform(0.0, 15.0)
    lead0, lead_v = rng.uniform(25.0, 60.0), rng.uniform(0.0, 12.0)
    hard_up = np.where(t > 0, lead0 + lead_v * t - 4.0, np.inf)
    soft_up = hard_up.copy()
    soft_lo = np.full(n, -np.inf)
    cross = (t > rng.uniform(1.0, 3.0)) & (t < rng.uniform(4.0, 6.0))
    soft_lo[cross] = rng.uniform(0.0, 10.0)
    p = rng.uniform(0.05, 0.3)
    kw = dict(
        dt_s=DT,
        v0_mps=v0,
        a0_mps2=rng.uniform(-1.0, 1.0),
        s_lower_m=np.full(n, -np.inf),
        s_upper_m=hard_up,
        s_soft_lower_m=soft_lo,
        s_soft_upper_m=soft_up,
        slack_w2_upper=np.full(n, 200.0),
        slack_w2_lower=np.where(cross, 200.0 * p, 2.0),
        slack_w1_upper=np.full(n, 1000.0),
        slack_w1_lower=np.where(cross, 1000.0 * p, 0.0),
        v_upper_mps=np.full(n, 20.0),
        v_ref_mps=np.full(n, rng.uniform(5.0, 15.0)),
        a_min_mps2=-6.0,
        a_max_mps2=2.5,
        jerk_min_mps3=-8.0,
        jerk_max_mps3=6.0,
        headway_s=HEADWAY,
        w_v=1.0,
        w_a=1.0,
        w_jerk=0.5,
        a_soft_min_mps2=-4.0,
        w_brake=100.0,
        w_brake_linear=float(rng.uniform(0.0, 500.0)),
    )
    kw.update(overrides)
    return SpeedQPData(**kw)


def assert_path_feasible(data: PathQPData, x: np.ndarray, tol: float = TOL) -> None:
    lat, dl, ddl = data.split(x)
    l_lo, l_hi, dl_lo, dl_hi, ddl_lo, ddl_hi = data.bounds()
    for v, lo, hi in ((lat, l_lo, l_hi), (dl, dl_lo, dl_hi), (ddl, ddl_lo, ddl_hi)):
        assert (v >= lo - tol).all() and (v <= hi + tol).all()
    assert (np.abs(np.diff(ddl)) / data.ds_m <= data.dddl_max_1pm2 + tol / data.ds_m).all()
    h = data.ds_m
    np.testing.assert_allclose(dl[1:], dl[:-1] + h * (ddl[:-1] + ddl[1:]) / 2, atol=tol)
    expect = lat[:-1] + h * dl[:-1] + h * h * ddl[:-1] / 3 + h * h * ddl[1:] / 6
    np.testing.assert_allclose(lat[1:], expect, atol=tol)


def assert_speed_feasible(data: SpeedQPData, x: np.ndarray, tol: float = TOL) -> None:
    s, v, a, su, sl, sb = data.split(x)
    assert abs(s[0]) <= tol and abs(v[0] - data.v0_mps) <= tol and abs(a[0] - data.a0_mps2) <= tol
    assert (s[1:] <= data.s_upper_m[1:] + tol).all() and (s[1:] >= data.s_lower_m[1:] - tol).all()
    assert (s[1:] + data.headway_s * v[1:] - su[1:] <= data.s_soft_upper_m[1:] + tol).all()
    assert (s[1:] + sl[1:] >= data.s_soft_lower_m[1:] - tol).all()
    assert (su >= -tol).all() and (sl >= -tol).all() and (sb >= -tol).all()
    assert (a[1:] + sb[1:] >= data.a_soft_min_mps2 - tol).all()
    assert (v >= -tol).all() and (v[1:] <= data.v_upper_mps[1:] + tol).all()
    assert (a[1:] >= data.a_min_mps2 - tol).all() and (a[1:] <= data.a_max_mps2 + tol).all()
    jerk = np.diff(a) / data.dt_s
    assert (jerk >= data.jerk_min_mps3 - tol / data.dt_s).all()
    assert (jerk <= data.jerk_max_mps3 + tol / data.dt_s).all()
    assert (np.diff(s) >= -tol).all()
    h = data.dt_s
    np.testing.assert_allclose(v[1:], v[:-1] + h * (a[:-1] + a[1:]) / 2, atol=tol)
    expect = s[:-1] + h * v[:-1] + h * h * a[:-1] / 3 + h * h * a[1:] / 6
    np.testing.assert_allclose(s[1:], expect, atol=tol)


def agree(a: float, b: float) -> bool:
    return abs(a - b) <= 1e-3 * max(1.0, abs(a), abs(b))


@pytest.mark.parametrize("seed", range(4))
def test_path_qp_feasible_and_agrees_with_cvxpy(seed):
    rng = np.random.default_rng(seed)
    data = random_path(rng)
    ours = PathQP(N_PATH, DS, SOLVER_TIGHT).solve(data)
    ref = solve_path_reference(data)
    assert ours.status is QPStatus.OPTIMAL and ref.status == "optimal"
    assert_path_feasible(data, ours.x)
    assert agree(ours.objective, ref.objective), (ours.objective, ref.objective)


@pytest.mark.parametrize("seed", range(4))
def test_speed_qp_feasible_and_agrees_with_cvxpy(seed):
    rng = np.random.default_rng(100 + seed)
    data = random_speed(rng)
    ours = SpeedQP(N_SPEED, DT, HEADWAY, SOLVER_TIGHT).solve(data)
    ref = solve_speed_reference(data)
    assert ours.status is QPStatus.OPTIMAL and ref.status == "optimal"
    assert_speed_feasible(data, ours.x)
    assert agree(ours.objective, ref.objective), (ours.objective, ref.objective)


@pytest.mark.parametrize("seed", range(4))
def test_termination_on_the_residuals_alone_stays_near_the_optimum(seed):
    # OSQP 1.x's duality-gap test, on in the planner's settings, can be left out
    # (check_duality_gap=False): solutions then stay feasible within centimetres and their
    # positions within decimetres of the exact optimum's.
    assert SOLVER_SPEED.osqp_settings()["check_dualgap"] is True
    residuals = SolverConfig(
        eps_abs=3e-4, eps_rel=3e-4, rho=0.1, scaling=10, max_iter=600, check_duality_gap=False
    )
    assert residuals.osqp_settings()["check_dualgap"] is False
    data = random_speed(np.random.default_rng(100 + seed))
    ours = SpeedQP(N_SPEED, DT, HEADWAY, residuals).solve(data)
    exact = SpeedQP(N_SPEED, DT, HEADWAY, SOLVER_TIGHT).solve(data)
    assert ours.status is exact.status is QPStatus.OPTIMAL
    assert_speed_feasible(data, ours.x, tol=0.02)
    assert np.abs(ours.x[:N_SPEED] - exact.x[:N_SPEED]).max() < 0.3
    assert abs(ours.objective - exact.objective) <= 1e-2 * max(1.0, abs(exact.objective))


@pytest.mark.parametrize("stop_at_m", [None, 25.0], ids=["free", "stop-in-25m"])
def test_braking_past_the_soft_limit_only_where_the_hard_bounds_need_it(stop_at_m):
    # 15 m/s, the reference drops to 0: tracking alone would brake past 4 m/s^2. A stop
    # within 25 m needs over 4.5 m/s^2: the slack lets the QP brake harder there, and only
    # as much as the stop needs.
    rng = np.random.default_rng(3)
    n = N_SPEED
    upper = np.full(n, np.inf) if stop_at_m is None else np.full(n, stop_at_m)
    common = dict(
        v0_mps=15.0,
        a0_mps2=0.0,
        s_lower_m=np.full(n, -np.inf),
        s_upper_m=upper,
        s_soft_lower_m=np.full(n, -np.inf),
        s_soft_upper_m=np.full(n, np.inf),
        v_ref_mps=np.zeros(n),
        w_v=5.0,
        jerk_min_mps3=-20.0,
        jerk_max_mps3=20.0,
    )
    qp = SpeedQP(n, DT, HEADWAY, SOLVER_TIGHT)
    hard = qp.solve(random_speed(rng, **common, a_soft_min_mps2=-np.inf, w_brake_linear=0.0))
    soft_data = random_speed(rng, **common, a_soft_min_mps2=-4.0, w_brake_linear=1000.0)
    soft = qp.solve(soft_data)
    ref = solve_speed_reference(soft_data)
    assert hard.status is soft.status is QPStatus.OPTIMAL
    assert agree(soft.objective, ref.objective), (soft.objective, ref.objective)
    assert_speed_feasible(soft_data, soft.x)
    a_hard, a_soft = hard.x[2 * n : 3 * n], soft.x[2 * n : 3 * n]
    if stop_at_m is None:
        assert a_hard.min() < -4.5
        assert a_soft.min() >= -4.0 - 1e-3
    else:
        assert a_soft.min() < -4.2  # the stop needs it
        assert (a_soft < -4.0 - 1e-3).sum() < (a_hard < -4.0 - 1e-3).sum()


def test_kept_workspace_matches_a_fresh_one():
    rng = np.random.default_rng(7)
    kept = SpeedQP(N_SPEED, DT, HEADWAY, SOLVER_TIGHT)
    path_kept = PathQP(N_PATH, DS, SOLVER_TIGHT)
    for _ in range(3):
        data = random_speed(rng)
        a, b = kept.solve(data), SpeedQP(N_SPEED, DT, HEADWAY, SOLVER_TIGHT).solve(data)
        assert a.status is b.status is QPStatus.OPTIMAL
        assert agree(a.objective, b.objective)
        pdata = random_path(rng)
        a, b = path_kept.solve(pdata), PathQP(N_PATH, DS, SOLVER_TIGHT).solve(pdata)
        assert agree(a.objective, b.objective)


def test_warm_starts_cut_iterations():
    data = random_path(np.random.default_rng(3))
    qp = PathQP(N_PATH, DS, SOLVER_TIGHT)
    first = qp.solve(data)
    kept = qp.solve(data)  # the workspace starts from its previous solution
    fresh = PathQP(N_PATH, DS, SOLVER_TIGHT)
    fresh.solve(random_path(np.random.default_rng(4)))
    given = fresh.solve(data, warm=first)  # primal and dual of a solution
    for again in (kept, given):
        assert again.status is QPStatus.OPTIMAL
        assert again.iterations < first.iterations / 2
        assert agree(again.objective, first.objective)


def test_infeasible_speed_instance_is_reported():
    # 15 m/s, a wall 5 m ahead from t = 0.1 s: no braking within the limits stops in time.
    data = random_speed(
        np.random.default_rng(0),
        v0_mps=15.0,
        a0_mps2=0.0,
        s_upper_m=np.r_[np.inf, np.full(N_SPEED - 1, 5.0)],
    )
    result = SpeedQP(N_SPEED, DT, HEADWAY).solve(data)
    assert result.status is QPStatus.INFEASIBLE
    assert not result.status.ok and np.isnan(result.objective)


def test_crossed_bounds_are_infeasible_without_calling_osqp():
    data = random_path(
        np.random.default_rng(0), l_lower_m=np.full(N_PATH, 1.0), l_upper_m=np.full(N_PATH, 0.0)
    )
    result = PathQP(N_PATH, DS).solve(data)
    assert result.status is QPStatus.INFEASIBLE and result.osqp_status == "bounds"


@pytest.mark.parametrize(
    ("overrides", "expectation"),
    [
        ({}, does_not_raise()),
        ({"l0_m": float("nan")}, pytest.raises(SceneError, match="l0_m")),
        ({"c1": np.full(N_PATH, np.nan)}, pytest.raises(SceneError, match="c1")),
        ({"l_upper_m": np.full(N_PATH, np.nan)}, pytest.raises(SceneError, match="l_upper_m")),
        ({"c2": -np.ones(N_PATH)}, pytest.raises(ConfigError, match="c2")),
        ({"ds_m": 0.0}, pytest.raises(ConfigError, match="ds_m")),
        ({"l_ref_m": np.zeros(3)}, pytest.raises(ConfigError, match="shape")),
    ],
    ids=["ok", "nan-state", "nan-cost", "nan-bound", "concave", "zero-step", "bad-shape"],
)
def test_path_data_is_validated(overrides, expectation):
    with expectation:
        random_path(np.random.default_rng(0), **overrides)


@pytest.mark.parametrize(
    ("overrides", "expectation"),
    [
        ({}, does_not_raise()),
        ({"v0_mps": float("nan")}, pytest.raises(SceneError, match="v0_mps")),
        ({"a0_mps2": float("inf")}, pytest.raises(SceneError, match="a0_mps2")),
        ({"v_ref_mps": np.full(N_SPEED, np.nan)}, pytest.raises(SceneError, match="v_ref")),
        ({"a_min_mps2": 1.0}, pytest.raises(ConfigError, match="a_min")),
        ({"slack_w2_upper": np.zeros(N_SPEED)}, pytest.raises(ConfigError, match="slack")),
        ({"a_soft_min_mps2": 0.5}, pytest.raises(ConfigError, match="a_soft_min")),
        ({"w_brake": 0.0}, pytest.raises(ConfigError, match="w_brake")),
    ],
    ids=[
        "ok",
        "nan-speed",
        "inf-accel",
        "nan-reference",
        "positive-a-min",
        "zero-slack",
        "positive-soft-braking",
        "zero-brake-weight",
    ],
)
def test_speed_data_is_validated(overrides, expectation):
    with expectation:
        random_speed(np.random.default_rng(0), **overrides)


def test_qp_refuses_data_of_another_size():
    data = random_path(np.random.default_rng(0))
    with pytest.raises(ConfigError, match="knots"):
        PathQP(N_PATH + 1, DS).solve(data)
    with pytest.raises(ConfigError, match="headway"):
        SpeedQP(N_SPEED, DT, 2.0).solve(random_speed(np.random.default_rng(0)))


def test_path_solution_shifted_along_s_warm_starts_the_next_cycle():
    rng = np.random.default_rng(11)
    qp = PathQP(N_PATH, DS, SOLVER_TIGHT)
    data = random_path(rng)
    first = qp.solve(data)
    moved = qp.shifted(first, 4)
    n = N_PATH
    for k in range(3):
        block = moved.x[k * n : (k + 1) * n]
        np.testing.assert_array_equal(block[:-4], first.x[k * n + 4 : (k + 1) * n])
        assert (block[-4:] == first.x[(k + 1) * n - 1]).all()
    assert moved.y.shape == first.y.shape == (qp.num_constraints,)
    # The same optimum from the shifted start as from a fresh workspace.
    nxt = random_path(rng)
    warm = qp.solve(nxt, moved)
    cold = PathQP(N_PATH, DS, SOLVER_TIGHT).solve(nxt)
    assert warm.status is cold.status is QPStatus.OPTIMAL
    assert agree(warm.objective, cold.objective)


def test_hard_braking_near_rest_starts_from_a_releasable_deceleration():
    from lonplan.planning.config import PLAN_DEFAULT
    from lonplan.planning.speed_profile import start_acceleration

    lim = PLAN_DEFAULT.limits
    # 2.3 m/s braking at 4.4 m/s^2: easing off at 4 m/s^3 would cost 2.4 m/s, more than is
    # left, so with v >= 0 no profile starts from the measured braking.
    kw = dict(
        v0_mps=2.3,
        s_upper_m=np.full(N_SPEED, np.inf),
        s_soft_lower_m=np.full(N_SPEED, -np.inf),
        jerk_min_mps3=lim.jerk_min_mps3,
        jerk_max_mps3=lim.jerk_max_mps3,
        a_min_mps2=lim.a_min_mps2,
    )
    qp = SpeedQP(N_SPEED, DT, HEADWAY, SOLVER_TIGHT)
    measured = qp.solve(random_speed(np.random.default_rng(1), a0_mps2=-4.4, **kw))
    assert not measured.status.ok
    a0 = start_acceleration(2.3, -4.4, lim)
    assert -4.4 < a0 < -3.5
    data = random_speed(np.random.default_rng(1), a0_mps2=a0, **kw)
    eased = qp.solve(data)
    assert eased.status is QPStatus.OPTIMAL
    assert_speed_feasible(data, eased.x)
    # far from rest, the measured acceleration is kept
    assert start_acceleration(10.0, -4.4, lim) == -4.4


def test_hard_bounds_just_out_of_reach_are_moved_onto_it():
    from lonplan.planning.st import SpeedBounds

    n = 4
    inf = np.full(n, np.inf)
    sb = SpeedBounds(
        hard_lower_m=np.array([-np.inf, 0.5, 2.0, 9.0]),
        hard_upper_m=np.array([np.inf, -0.01, 3.0, 10.0]),
        soft_lower_m=-inf,
        soft_upper_m=inf,
        w2_lower=np.ones(n),
        w2_upper=np.ones(n),
        w1_lower=np.zeros(n),
        w1_upper=np.zeros(n),
        decisions={},
    )
    s_min, s_max = np.zeros(n), np.array([0.0, 0.45, 5.0, 12.0])
    moved = sb.clamped(s_min, s_max)
    # the stopped ego's bumper bound (1 cm behind it) rises to 0; the lower bound 5 cm
    # ahead of the strongest acceleration falls onto it; bounds within reach stay
    np.testing.assert_allclose(moved.hard_upper_m, [np.inf, 0.0, 3.0, 10.0])
    np.testing.assert_allclose(moved.hard_lower_m, [-np.inf, 0.45, 2.0, 9.0])
