"""The cost map around the SDV on the bundled Argoverse 2 scene (notebook 01 as a script).

Predicts every actor with the shipped LaneOccupancyNet (one batch), builds the cost map
(DESIGN section 9: occupancy within 9 s, 1 s time bins from the timed most likely paths,
off-road cells) and samples it along the SDV's recorded future.

Usage: python examples/cost_map.py OUT_DIR [--quick]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import lonplan
from lonplan.grid import GridSpec
from lonplan.pipeline import AV2_T_INDEX, bundled_scene
from lonplan.viz.planning_plot import plot_cost_map_layers
from lonplan.viz.scene_plot import save_figure


def main(argv: list[str] | None = None) -> dict[str, float]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path, help="folder for the figures")
    parser.add_argument("--quick", action="store_true", help="a 100 m grid, 50 MC samples")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)

    scene = bundled_scene()
    t = AV2_T_INDEX
    sdv = scene.track(scene.sdv_id)
    spec = GridSpec.world_aligned(sdv.xy_m[t], 100.0, 0.5) if args.quick else None
    start = time.perf_counter()
    cost_map = lonplan.costmap(scene, t, spec=spec, mc_samples=50 if args.quick else 200)
    seconds = time.perf_counter() - start

    save_figure(plot_cost_map_layers(cost_map, time_bin=2), args.out / "cost_map.png")

    future = sdv.xy_m[t : t + 61][sdv.valid[t : t + 61]]
    along = cost_map.sample(future, "occupancy")
    offroad = cost_map.sample(future, "offroad")
    numbers = {
        "costmap_seconds": round(seconds, 3),
        "actors": len(cost_map.served_by),
        "served_by_lon": sum(v == "lon" for v in cost_map.served_by.values()),
        "occupancy_max": round(float(cost_map.occupancy.max()), 4),
        "occupied_cells_p_ge_0.5": int((cost_map.occupancy >= 0.5).sum()),
        "offroad_share": round(float(cost_map.offroad.mean()), 4),
        "future_occupancy_max": round(float(along.max()), 4),
        "future_offroad_max": round(float(offroad.max()), 4),
    }
    print(
        f"cost map {cost_map.spec.shape} cells of {cost_map.spec.resolution_m} m, "
        f"{cost_map.num_bins} time bins, predictors {sorted(set(cost_map.served_by.values()))}"
    )
    for key, value in numbers.items():
        print(f"{key} = {value}")
    print(f"figure: {args.out / 'cost_map.png'}")
    return numbers


if __name__ == "__main__":
    main(sys.argv[1:])
