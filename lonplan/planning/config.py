"""Frozen configuration of the ego planner (DESIGN section 10), with named presets.

One dataclass per part: :class:`SolverConfig` (OSQP settings), :class:`PathQPConfig`
(lateral piecewise-jerk QP over arc length), :class:`SpeedQPConfig` (longitudinal
piecewise-jerk QP over time), :class:`VehicleLimits` (what the ego can and may do) and
:class:`PlanConfig`, which holds one of each plus the rules that connect them.

Presets: ``PLAN_DEFAULT`` (urban driving at up to 20 m/s), ``PLAN_CAUTIOUS`` (longer
headway, every predicted path with p >= 0.1 hard), and ``SOLVER_TIGHT`` (eps 1e-6,
polishing on), which the tests use to compare the OSQP problems against their cvxpy
references.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

from lonplan.errors import ConfigError


def _require(ok: bool, message: str) -> None:
    if not ok:
        raise ConfigError(message)


def _positive(owner: str, **values: float) -> None:
    for name, value in values.items():
        _require(math.isfinite(value) and value > 0, f"{owner}.{name} must be > 0, got {value!r}")


def _non_negative(owner: str, **values: float) -> None:
    for name, value in values.items():
        _require(math.isfinite(value) and value >= 0, f"{owner}.{name} must be >= 0, got {value!r}")


@dataclass(frozen=True)
class SolverConfig:
    """OSQP settings shared by both QPs.

    Attributes:
        eps_abs / eps_rel: absolute and relative tolerances.
        max_iter: iteration cap per solve.
        polish: refine the ADMM solution by solving the active set's linear system.
        time_limit_s: wall-clock cap per solve (0 = none).
        adaptive_rho: let OSQP adapt its step size.
        rho: initial ADMM step size.
        scaling: Ruiz equilibration iterations. Off by default: on the path QP (weights
            from 1 to 8000 / ds^2) equilibration doubled the iterations in our tests
            (``tests/planning``, ``benchmarks/planning_bench.py``).
        check_duality_gap: OSQP 1.x stops only once the duality gap is within the
            tolerances too; off, on the primal and dual residuals alone (OSQP 0.6's test).
    """

    eps_abs: float = 1e-4
    eps_rel: float = 1e-4
    max_iter: int = 4000
    polish: bool = True
    time_limit_s: float = 0.0
    adaptive_rho: bool = True
    rho: float = 1.0
    scaling: int = 0
    check_duality_gap: bool = True

    def __post_init__(self) -> None:
        _positive("SolverConfig", eps_abs=self.eps_abs, eps_rel=self.eps_rel, rho=self.rho)
        _require(self.scaling >= 0, f"SolverConfig.scaling must be >= 0, got {self.scaling}")
        _non_negative("SolverConfig", time_limit_s=self.time_limit_s)
        _require(self.max_iter >= 1, f"SolverConfig.max_iter must be >= 1, got {self.max_iter}")

    def osqp_settings(self) -> dict[str, float | int | bool]:
        """Keyword arguments for ``osqp.OSQP.setup``."""
        settings: dict[str, float | int | bool] = {
            "eps_abs": self.eps_abs,
            "eps_rel": self.eps_rel,
            "max_iter": self.max_iter,
            "polishing": self.polish,
            "adaptive_rho": self.adaptive_rho,
            "rho": self.rho,
            "scaling": self.scaling,
            "check_dualgap": self.check_duality_gap,
            "warm_starting": True,
            "verbose": False,
        }
        if self.time_limit_s > 0:  # OSQP rejects 0; leaving it out means no limit
            settings["time_limit"] = self.time_limit_s
        return settings


SOLVER_DEFAULT = SolverConfig()
SOLVER_PATH = SolverConfig(eps_abs=1e-3, eps_rel=1e-3, polish=False)
"""Millimetre tolerances (on closed-loop path QPs, a third fewer iterations at the 99th
percentile than 1e-4)."""
SOLVER_SPEED = SolverConfig(eps_abs=1e-3, eps_rel=1e-3, rho=0.1, scaling=10, max_iter=600)
"""OSQP's own rho and scaling (on speed QPs from logs, half the iterations of unscaled),
millimetre tolerances (median iterations 325 -> 125 on closed-loop speed QPs against 1e-4),
and a cap of 600 iterations (about 16 ms here; the planner's per-cycle budget,
``PlanConfig.qp_iterations_per_cycle``, may stop a solve earlier): the planner checks an
iterate at the cap like a solution (bounds within 5 cm, limits, kinematics) and takes it
as OPTIMAL_INACCURATE, or falls back. On 56 capped speed QPs of the AV2 log replays, the
iterate's objective was within 2.4e-3 of the converged one, its positions within 0.37 m
(median 0.08 m). The QPs that reach the cap are emergency-braking ones: acceleration,
jerk and hard s-bounds active at once, ADMM's hard case. There the duality gap is often the
last test to pass, yet leaving it out (residuals alone, at 3e-4) did not help the closed
loop: fewer solves end unsolved at their cap, but their positions lie farther from the
exact optimum, and LON's 50 spider episodes kept their progress with more near misses
(``python -m benchmarks --only speed_qp``; README, closed loop)."""
SOLVER_TIGHT = SolverConfig(eps_abs=1e-6, eps_rel=1e-6, max_iter=50_000, polish=True)
"""Tight tolerances: what the cvxpy agreement tests solve at."""


@dataclass(frozen=True)
class VehicleLimits:
    """What the ego may do: speeds, accelerations, jerks and curvature.

    Attributes:
        v_max_mps: hard speed cap.
        a_min_mps2 / a_max_mps2: longitudinal acceleration range (a_min < 0 is the hardest
            braking the planner's QP may ask for).
        a_comfort_min_mps2: braking beyond this (towards a_min) is a penalized slack in the
            speed QP: used only where hard bounds leave no other way.
        jerk_min_mps3 / jerk_max_mps3: longitudinal jerk range.
        a_lat_max_mps2: hard lateral acceleration (speed cap v <= sqrt(a_lat / |kappa|)).
        a_lat_comfort_mps2: lateral acceleration the speed reference keeps to.
        yaw_rate_comfort_radps: yaw rate the speed reference keeps to (v <= it / |kappa|).
        yaw_accel_comfort_radps2: yaw acceleration from curvature changes that the speed
            reference keeps to (v <= sqrt(it / |dkappa/ds|)).
        kappa_max_1pm: largest curvature the vehicle can drive (1 / minimum turning radius).
        dkappa_max_1pm2: largest rate of curvature along arc length.
        stop_decel_mps2: deceleration of the comfortable stop (positive number).
        emergency_decel_mps2: deceleration the stop may use when a known stop line needs it
            (positive number, at most -a_min_mps2).
        emergency_jerk_mps3: jerk (magnitude) of a stop that not even the emergency
            deceleration ends short of its line at the comfort jerk (:func:`~lonplan.
            planning.fallback.comfortable_stop`): at 4 m/s^3 the brake needs 1.5 s to reach
            6 m/s^2, and an obstacle found 6 m ahead at 6.5 m/s is hit (grid episode 84).
    """

    # Acceleration and jerk inside nuPlan's comfort box (a <= 2.40 m/s^2, |jerk| <= 4.13
    # m/s^3); braking may go past its -4.05 m/s^2 when a stop needs it (an exact-penalty
    # slack below a_comfort_min keeps every other plan above it).
    v_max_mps: float = 20.0
    a_min_mps2: float = -6.0
    a_comfort_min_mps2: float = -3.8
    a_max_mps2: float = 2.0
    jerk_min_mps3: float = -4.0
    jerk_max_mps3: float = 4.0
    a_lat_max_mps2: float = 4.0
    a_lat_comfort_mps2: float = 2.0
    # Below nuPlan's 0.95 rad/s and 1.93 rad/s^2: the executed motion overshoots a little.
    yaw_rate_comfort_radps: float = 0.8
    yaw_accel_comfort_radps2: float = 1.5
    kappa_max_1pm: float = 0.2
    dkappa_max_1pm2: float = 0.1
    stop_decel_mps2: float = 3.0
    emergency_decel_mps2: float = 6.0
    emergency_jerk_mps3: float = 15.0

    def __post_init__(self) -> None:
        owner = "VehicleLimits"
        _positive(
            owner,
            v_max_mps=self.v_max_mps,
            a_max_mps2=self.a_max_mps2,
            jerk_max_mps3=self.jerk_max_mps3,
            a_lat_max_mps2=self.a_lat_max_mps2,
            a_lat_comfort_mps2=self.a_lat_comfort_mps2,
            yaw_rate_comfort_radps=self.yaw_rate_comfort_radps,
            yaw_accel_comfort_radps2=self.yaw_accel_comfort_radps2,
            kappa_max_1pm=self.kappa_max_1pm,
            dkappa_max_1pm2=self.dkappa_max_1pm2,
            stop_decel_mps2=self.stop_decel_mps2,
            emergency_decel_mps2=self.emergency_decel_mps2,
        )
        _require(
            self.emergency_jerk_mps3 >= max(-self.jerk_min_mps3, self.jerk_max_mps3),
            f"{owner}.emergency_jerk_mps3 ({self.emergency_jerk_mps3}) must be at least the "
            f"jerk range's magnitude ({self.jerk_min_mps3}, {self.jerk_max_mps3})",
        )
        _require(self.a_min_mps2 < 0, f"{owner}.a_min_mps2 must be < 0, got {self.a_min_mps2}")
        _require(
            self.a_min_mps2 <= self.a_comfort_min_mps2 < 0,
            f"{owner}: need a_min_mps2 ({self.a_min_mps2}) <= a_comfort_min_mps2 "
            f"({self.a_comfort_min_mps2}) < 0",
        )
        _require(
            self.jerk_min_mps3 < 0, f"{owner}.jerk_min_mps3 must be < 0, got {self.jerk_min_mps3}"
        )
        _require(
            self.stop_decel_mps2 <= self.emergency_decel_mps2 <= -self.a_min_mps2,
            f"{owner}: need stop_decel_mps2 ({self.stop_decel_mps2}) <= emergency_decel_mps2 "
            f"({self.emergency_decel_mps2}) <= -a_min_mps2 ({-self.a_min_mps2})",
        )

    def at_emergency_jerk(self) -> VehicleLimits:
        """These limits with the jerk range widened to +-``emergency_jerk_mps3``."""
        jerk = self.emergency_jerk_mps3
        return replace(self, jerk_min_mps3=-jerk, jerk_max_mps3=jerk)


@dataclass(frozen=True)
class PathQPConfig:
    """The lateral QP: piecewise jerk in l(s) over arc length (DESIGN section 10).

    Cost per knot ``w_l l^2 + w_dl l'^2 + w_ddl l''^2 + w_dddl ((l''_{i+1} - l''_i)/ds)^2
    + w_ref (l - l_ref)^2`` plus the occupancy term ``w_occupancy p(s, l)`` linearized
    around the previous iterate (with the proximal term ``w_prox (l - l_prev)^2``).

    Attributes:
        ds_m: knot spacing along the reference (1 m: 161 knots, half the cost per ADMM
            iteration of 0.5 m).
        length_m: path length ahead of the ego (fixed, so that the QP keeps its sparsity).
        w_l / w_dl / w_ddl / w_dddl: weights of offset, slope, curvature, curvature rate.
        w_ref: pull towards ``l_ref`` (the middle of the free corridor where an obstacle
            moves it off the reference, else 0).
        w_occupancy: weight of the occupancy layer's p (per knot, dimensionless p).
        w_prox: proximal weight of the linearized occupancy iterations.
        occupancy_iterations: solves with the occupancy term relinearized (warm started).
        occupancy_probe_m: lateral step of the finite differences on the occupancy layer.
        lateral_margin_m: clearance kept from lane edges and static obstacles.
        static_speed_mps: actors slower than this are static: hard lateral bounds.
        static_release_mps: ... and a non-vehicle (cyclist, pedestrian) that the recent
            previous plan took as static stays static until it is this fast (hysteresis:
            a creeping cyclist that flipped between a static actor to pass and a moving
            one to yield to every few cycles kept speed, then braked, then kept speed
            again). Vehicles get none: one starting off is pulling out.
    """

    ds_m: float = 1.0
    length_m: float = 160.0
    w_l: float = 1.0
    w_dl: float = 50.0
    w_ddl: float = 500.0
    w_dddl: float = 2000.0
    w_ref: float = 1.0
    w_occupancy: float = 2.0
    w_prox: float = 1.0
    occupancy_iterations: int = 3
    occupancy_probe_m: float = 0.5
    lateral_margin_m: float = 0.3
    static_speed_mps: float = 0.5
    static_release_mps: float = 1.0

    def __post_init__(self) -> None:
        owner = "PathQPConfig"
        _positive(owner, ds_m=self.ds_m, length_m=self.length_m)
        _positive(owner, occupancy_probe_m=self.occupancy_probe_m)
        _non_negative(
            owner,
            w_l=self.w_l,
            w_dl=self.w_dl,
            w_ddl=self.w_ddl,
            w_dddl=self.w_dddl,
            w_ref=self.w_ref,
            w_occupancy=self.w_occupancy,
            w_prox=self.w_prox,
            lateral_margin_m=self.lateral_margin_m,
            static_speed_mps=self.static_speed_mps,
        )
        _require(self.w_l + self.w_ref > 0, f"{owner}: w_l + w_ref must be > 0")
        _require(
            self.static_release_mps >= self.static_speed_mps,
            f"{owner}: static_release_mps ({self.static_release_mps}) must be >= "
            f"static_speed_mps ({self.static_speed_mps})",
        )
        _require(
            self.length_m / self.ds_m >= 4,
            f"{owner}: length_m / ds_m must give at least 4 knots, got {self.length_m / self.ds_m}",
        )
        _require(
            self.occupancy_iterations >= 1,
            f"{owner}.occupancy_iterations must be >= 1, got {self.occupancy_iterations}",
        )

    @property
    def num_knots(self) -> int:
        """Knots of the path QP, the ego's own included."""
        return round(self.length_m / self.ds_m) + 1


@dataclass(frozen=True)
class SpeedQPConfig:
    """The longitudinal QP: piecewise jerk in s(t) over time (DESIGN section 10).

    Cost per step ``w_v (v - v_ref)^2 + w_a a^2 + w_jerk jerk^2`` plus slack penalties
    ``p (w_slack sigma^2 + w_slack_linear sigma)`` on the soft s-bounds.

    Attributes:
        dt_s / horizon_s: step and horizon (0.1 s, 8 s).
        v_cruise_mps: desired speed where the map has no limit.
        v_ref_decel_mps2: the speed reference anticipates lower limits ahead (curves, lane
            limits) at this deceleration.
        v_ref_brake_mps2: ... but never lower than braking at this from the ego's speed.
        w_v / w_a / w_jerk: weights of speed tracking, acceleration, jerk.
        w_slack / w_slack_linear: quadratic and linear (exact-penalty) slack weights.
        w_brake / w_brake_linear: the same for braking past ``a_comfort_min_mps2``.
        p_hard: timed trajectories with probability >= p_hard are hard constraints.
        p_ignore: trajectories below this probability are dropped.
        min_gap_m: bumper-to-bumper gap kept (hard) to an actor the ego yields to or
            overtakes.
        headway_s: time headway of the following distance (soft), on the lead actor's
            speed along the ego's path (:mod:`lonplan.planning.st`).
        stop_gap_m: gap kept to a stop fence (a blocking static obstacle, a signal's
            stop line, the route's end).
        stop_gap_min_m: the gap shrinks down to this where a comfortable stop
            (``limits.stop_decel_mps2``) no longer ends ``stop_gap_m`` short of the fence
            (:func:`lonplan.planning.speed_profile.fence_gap`): an ego that crept into the
            gap, or saw a red light late, stops gently a little nearer instead of braking
            hard for the full gap.
        signal_decel_mps2: a red or yellow signal's stop line is a stop fence while a
            jerk-limited stop from the ego's speed and acceleration, braking at this or
            less, ends before it; nearer, it is too late to stop and the ego drives on (a
            driver's reading of a yellow light).
        corridor_margin_m: an actor's footprint conflicts with the ego where it comes
            within the ego's half width plus this of the ego's path.
        relax_weight: slack weight (times w_slack) of the hard constraints when the
            speed QP is re-solved relaxed.
        decision_memory_s: a footprint's last YIELD or OVERTAKE is remembered this long
            (also across cycles where the footprint misses the path): the yield / overtake
            test then keeps it with hysteresis (:mod:`lonplan.planning.st`); 0: no memory.
        keep_speed_bracket: an actor's footprints include it keeping its current speed
            along each of its paths (:func:`lonplan.planning.st.keeping_speed`), beside its
            timing brackets. Off: in LON's 99 spider episodes (README, runs/sim70) it
            cost 2.7 m of progress per episode for no fewer near misses.
        decision_match_m: a footprint is the remembered one of its actor whose conflict
            point (where it first meets the ego's path) lies nearest, within this.
        right_of_way: an actor that must give way to the ego at its next junction (the
            map's right of way, or its red signal) and can still stop is expected to wait
            at its stop line (:mod:`lonplan.planning.right_of_way`). On by default (the
            README's closed-loop runs: 1.3 m more progress per grid episode and one near
            miss fewer, the spider unchanged); off in the ``no_right_of_way`` preset, the
            planner before it.
        give_way_decel_mps2: the braking at which such an actor can still stop.
    """

    dt_s: float = 0.1
    horizon_s: float = 8.0
    v_cruise_mps: float = 13.9
    v_ref_decel_mps2: float = 1.0
    v_ref_brake_mps2: float = 2.5
    w_v: float = 1.0
    w_a: float = 1.0
    w_jerk: float = 0.5
    w_slack: float = 200.0
    w_slack_linear: float = 1000.0
    w_brake: float = 100.0
    w_brake_linear: float = 1000.0
    p_hard: float = 0.3
    p_ignore: float = 0.02
    min_gap_m: float = 2.0
    headway_s: float = 1.2
    stop_gap_m: float = 3.0
    stop_gap_min_m: float = 1.0
    signal_decel_mps2: float = 3.0
    corridor_margin_m: float = 0.3
    relax_weight: float = 10.0
    decision_memory_s: float = 1.0
    decision_match_m: float = 4.0
    keep_speed_bracket: bool = False
    right_of_way: bool = True
    give_way_decel_mps2: float = 3.0

    def __post_init__(self) -> None:
        owner = "SpeedQPConfig"
        _positive(
            owner,
            give_way_decel_mps2=self.give_way_decel_mps2,
            dt_s=self.dt_s,
            horizon_s=self.horizon_s,
            v_cruise_mps=self.v_cruise_mps,
            v_ref_decel_mps2=self.v_ref_decel_mps2,
            v_ref_brake_mps2=self.v_ref_brake_mps2,
            w_brake=self.w_brake,
        )
        _non_negative(
            owner,
            w_v=self.w_v,
            w_a=self.w_a,
            w_jerk=self.w_jerk,
            w_slack=self.w_slack,
            w_slack_linear=self.w_slack_linear,
            w_brake_linear=self.w_brake_linear,
            min_gap_m=self.min_gap_m,
            headway_s=self.headway_s,
            stop_gap_m=self.stop_gap_m,
            stop_gap_min_m=self.stop_gap_min_m,
            corridor_margin_m=self.corridor_margin_m,
            relax_weight=self.relax_weight,
            decision_memory_s=self.decision_memory_s,
            decision_match_m=self.decision_match_m,
        )
        _require(self.w_v + self.w_a > 0, f"{owner}: w_v + w_a must be > 0")
        _require(self.w_slack > 0, f"{owner}.w_slack must be > 0, got {self.w_slack}")
        _require(
            self.stop_gap_min_m <= self.stop_gap_m,
            f"{owner}.stop_gap_min_m must be <= stop_gap_m, got {self.stop_gap_min_m}",
        )
        _require(0 < self.p_hard <= 1, f"{owner}.p_hard must be in (0, 1], got {self.p_hard}")
        _require(
            0 <= self.p_ignore < self.p_hard,
            f"{owner}.p_ignore must be in [0, p_hard), got {self.p_ignore}",
        )
        _require(
            self.horizon_s / self.dt_s >= 4,
            f"{owner}: horizon_s / dt_s must give at least 4 steps",
        )

    @property
    def num_steps(self) -> int:
        """Knots of the speed QP, t = 0 included."""
        return round(self.horizon_s / self.dt_s) + 1


@dataclass(frozen=True)
class PlanConfig:
    """Everything :func:`lonplan.planning.plan` reads.

    Attributes:
        name: preset name.
        path: the lateral QP.
        speed: the longitudinal QP.
        limits: the ego's limits.
        path_solver: OSQP settings of the path QP (polishing off: on 321 knots of 0.5 m it
            cost 4 ms against 1 ms of ADMM, and the planner clips to the bounds within 1 cm
            anyway).
        speed_solver: OSQP settings of the speed QP (polishing on: 0.2 ms, and it makes
            the active stop and follow bounds exact).
        previous_plan_max_age_s: a previous plan older than this is not reused.
        stop_at_route_end: put a stop fence where the route's lanes end (else the
            reference is extended straight past them).
        path_iterations_per_cycle: ADMM iterations that one cycle's path QPs may use
            together: each solve is capped at what is left, and the relinearizations stop
            when it is spent (the last accepted solution stays).
        lane_change_wait_m / lane_change_gain_m: a lane change whose plan covers less than
            ``lane_change_wait_m`` over the horizon waits for a gap; the ego's own lane is
            then planned too, and kept while its plan needs no fallback and covers at least
            ``lane_change_gain_m`` more (:meth:`~lonplan.planning.Planner.plan_lane_change`).
        qp_iterations_per_cycle: ADMM iterations of all of a cycle's QPs: the speed QPs
            (each at most ``speed_solver.max_iter``) get what the path QPs left, and the
            fallback chain goes on to the previous plan when it is spent. Both QPs have
            about 500 variables and cost about the same per iteration (27 us here), so
            the budget bounds the cycle's QP time: 600 iterations are about 16 ms, plus
            about 1 ms a solve of updates, factorizations and polishing.
        qp_iterations_cold_cycle: the budget of a cycle without a previous plan (the first
            after the handover, or after a reset): its speed QPs start cold, from another
            problem's solution, and an emergency-braking one needs more than 600 iterations
            there (closed loop: a first cycle fell back to a stop at 600 and was OPTIMAL in
            13.5 ms with 1800). It is one cycle per start, like an initialisation.
    """

    name: str = "default"
    path: PathQPConfig = field(default_factory=PathQPConfig)
    speed: SpeedQPConfig = field(default_factory=SpeedQPConfig)
    limits: VehicleLimits = field(default_factory=VehicleLimits)
    path_solver: SolverConfig = field(default_factory=lambda: SOLVER_PATH)
    speed_solver: SolverConfig = field(default_factory=lambda: SOLVER_SPEED)
    previous_plan_max_age_s: float = 1.0
    stop_at_route_end: bool = False
    path_iterations_per_cycle: int = 200
    qp_iterations_per_cycle: int = 600
    qp_iterations_cold_cycle: int = 1800
    lane_change_wait_m: float = 20.0
    lane_change_gain_m: float = 10.0

    def __post_init__(self) -> None:
        _non_negative(
            "PlanConfig",
            previous_plan_max_age_s=self.previous_plan_max_age_s,
            lane_change_wait_m=self.lane_change_wait_m,
            lane_change_gain_m=self.lane_change_gain_m,
        )
        _require(
            0 < self.path_iterations_per_cycle < self.qp_iterations_per_cycle,
            "PlanConfig: need 0 < path_iterations_per_cycle "
            f"({self.path_iterations_per_cycle}) < qp_iterations_per_cycle "
            f"({self.qp_iterations_per_cycle})",
        )
        _require(
            self.qp_iterations_cold_cycle >= self.qp_iterations_per_cycle,
            f"PlanConfig: qp_iterations_cold_cycle ({self.qp_iterations_cold_cycle}) is below "
            f"qp_iterations_per_cycle ({self.qp_iterations_per_cycle})",
        )
        _require(
            self.speed.v_cruise_mps <= self.limits.v_max_mps,
            f"PlanConfig: speed.v_cruise_mps ({self.speed.v_cruise_mps}) exceeds "
            f"limits.v_max_mps ({self.limits.v_max_mps})",
        )


PLAN_DEFAULT = PlanConfig()
PLAN_CAUTIOUS = PlanConfig(
    name="cautious",
    speed=SpeedQPConfig(p_hard=0.1, headway_s=2.0, min_gap_m=3.0, corridor_margin_m=0.5),
    path=PathQPConfig(lateral_margin_m=0.5, w_occupancy=5.0),
)
PLAN_NO_RIGHT_OF_WAY = PlanConfig(name="no_right_of_way", speed=SpeedQPConfig(right_of_way=False))
PLAN_PRESETS: dict[str, PlanConfig] = {
    "default": PLAN_DEFAULT,
    "cautious": PLAN_CAUTIOUS,
    "no_right_of_way": PLAN_NO_RIGHT_OF_WAY,
}
