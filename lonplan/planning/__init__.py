"""The ego planner (DESIGN section 10): a path QP and a speed QP on OSQP, with fallbacks.

:func:`plan` runs one planning cycle on a scene (see :mod:`lonplan.planning.planner`);
:class:`PathQP` and :class:`SpeedQP` are the low-level problems, usable without a scene,
and :mod:`lonplan.planning.reference` holds their cvxpy references.
"""

from lonplan.planning.config import (
    PLAN_CAUTIOUS,
    PLAN_DEFAULT,
    PLAN_PRESETS,
    SOLVER_DEFAULT,
    SOLVER_TIGHT,
    PathQPConfig,
    PlanConfig,
    SolverConfig,
    SpeedQPConfig,
    VehicleLimits,
)
from lonplan.planning.fallback import comfortable_stop
from lonplan.planning.planner import EgoState, Planner, Signal, plan
from lonplan.planning.qp import PathQP, PathQPData, QPResult, QPStatus, SpeedQP, SpeedQPData
from lonplan.planning.reference_line import ReferenceLine, route_from_log
from lonplan.planning.result import (
    Decision,
    EgoTrajectory,
    PathPlan,
    PlanResult,
    PlanStatus,
    RememberedDecision,
    SolveTimes,
)

__all__ = [
    "PLAN_CAUTIOUS",
    "PLAN_DEFAULT",
    "PLAN_PRESETS",
    "SOLVER_DEFAULT",
    "SOLVER_TIGHT",
    "Decision",
    "EgoState",
    "EgoTrajectory",
    "PathPlan",
    "PathQP",
    "PathQPConfig",
    "PathQPData",
    "PlanConfig",
    "PlanResult",
    "PlanStatus",
    "Planner",
    "QPResult",
    "QPStatus",
    "ReferenceLine",
    "RememberedDecision",
    "Signal",
    "SolveTimes",
    "SolverConfig",
    "SpeedQP",
    "SpeedQPConfig",
    "SpeedQPData",
    "VehicleLimits",
    "comfortable_stop",
    "plan",
    "route_from_log",
]
