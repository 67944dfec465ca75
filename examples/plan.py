"""One planning cycle of the QP ego planner on the bundled Argoverse 2 scene (notebook 03).

The cost map from the shipped LaneOccupancyNet, then ``plan`` (DESIGN section 10): the path
QP (piecewise jerk over arc length, hard bounds from the road and static actors, the
occupancy as a soft cost) and the speed QP (piecewise jerk over time, ST footprints of the
moving actors' timed paths) on OSQP; prints the status, the solve times and the limits.

Usage: python examples/plan.py OUT_DIR [--quick]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

import lonplan
from lonplan.grid import GridSpec
from lonplan.pipeline import AV2_T_INDEX, bundled_scene
from lonplan.planning import PLAN_DEFAULT, Planner
from lonplan.viz.planning_plot import plot_plan
from lonplan.viz.scene_plot import save_figure


def main(argv: list[str] | None = None) -> dict[str, float | str]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path, help="folder for the figures")
    parser.add_argument("--quick", action="store_true", help="a 100 m cost map, 50 MC samples")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)

    scene = bundled_scene()
    t = AV2_T_INDEX
    sdv = scene.track(scene.sdv_id)
    spec = GridSpec.world_aligned(sdv.xy_m[t], 100.0, 0.5) if args.quick else None
    cost_map = lonplan.costmap(scene, t, spec=spec, mc_samples=50 if args.quick else 200)
    planner = Planner(PLAN_DEFAULT)  # keeps the OSQP workspaces: the second cycle warm starts
    result = planner.plan(scene, t, cost_map=cost_map)
    again = planner.plan(scene, t, cost_map=cost_map)

    save_figure(
        plot_plan(scene, result, cost_map.trajectories, cost_map=cost_map), args.out / "plan.png"
    )
    traj, lim = result.trajectory, PLAN_DEFAULT.limits
    decisions = {a: d.value for a, d in result.decisions.items() if d.value != "ignore"}
    numbers: dict[str, float | str] = {
        "status": result.status.value,
        "violations": len(result.violations),
        "path_qp_ms": round(result.solve_time_s.path_s * 1e3, 2),
        "speed_qp_ms": round(result.solve_time_s.speed_s * 1e3, 2),
        "cycle_ms": round(result.solve_time_s.total_s * 1e3, 2),
        "warm_cycle_ms": round(again.solve_time_s.total_s * 1e3, 2),
        "iterations_path": result.iterations[0],
        "iterations_speed": result.iterations[1],
        "horizon_s": round(float(traj.t_s[-1]), 2),
        "distance_m": round(float(traj.s_m[-1]), 2),
        "max_abs_offset_m": round(float(np.abs(traj.l_m).max()), 3),
        "v_min_mps": round(float(traj.v_mps.min()), 3),
        "v_max_mps": round(float(traj.v_mps.max()), 3),
        "a_min_mps2": round(float(traj.a_mps2.min()), 3),
        "a_max_mps2": round(float(traj.a_mps2.max()), 3),
        "jerk_min_mps3": round(float(traj.jerk_mps3.min()), 3),
        "jerk_max_mps3": round(float(traj.jerk_mps3.max()), 3),
        "within_limits": str(
            bool(
                traj.v_mps.min() >= -1e-6
                and traj.v_mps.max() <= lim.v_max_mps + 0.05
                and lim.a_min_mps2 - 0.05 <= traj.a_mps2.min()
                and traj.a_mps2.max() <= lim.a_max_mps2 + 0.05
                and lim.jerk_min_mps3 - 0.5 <= traj.jerk_mps3.min()
                and traj.jerk_mps3.max() <= lim.jerk_max_mps3 + 0.5
            )
        ),
    }
    print(f"route: {list(result.route_lanes)}")
    print(f"decisions (not ignored): {decisions}")
    for key, value in numbers.items():
        print(f"{key} = {value}")
    print(f"figure: {args.out / 'plan.png'}")
    return numbers


if __name__ == "__main__":
    main(sys.argv[1:])
