"""Most likely paths and their ruckig timing on the bundled Argoverse 2 scene (notebook 02).

For the moving vehicles: LaneOccupancyNet's path occupancy (one batch), the branch tree read
as the k = 3 most likely paths (DESIGN section 9: branch probabilities, reaches at 0.5 and
their 0.8 / 0.2 brackets), each timed with ruckig into nominal / early / late profiles;
scored against the recorded future (ADE / FDE of the most probable path, minADE over k).

Usage: python examples/most_likely_paths.py OUT_DIR [--quick]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

import lonplan
from lonplan.models.inference import SERVED_KINDS
from lonplan.pipeline import AV2_T_INDEX, bundled_scene
from lonplan.viz.planning_plot import plot_most_likely_paths, plot_timed_trajectories
from lonplan.viz.scene_plot import save_figure

MOVING_MPS = 1.0


def main(argv: list[str] | None = None) -> dict[str, float]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path, help="folder for the figures")
    parser.add_argument("--quick", action="store_true", help="two actors only")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)

    scene = bundled_scene()
    t = AV2_T_INDEX
    moving = [
        a
        for a, tr in scene.tracks.items()
        if a != scene.sdv_id
        and tr.kind in SERVED_KINDS
        and tr.valid[t]
        and tr.speed_mps[t] > MOVING_MPS
    ]
    if args.quick:
        moving = moving[:2]
    preds = lonplan.predict_all(scene, t, actor_ids=moving, horizon_s=9.0)
    start = time.perf_counter()
    paths = {a: lonplan.most_likely_paths(occ, k=3) for a, occ in preds.items() if occ.paths}
    timed = {a: [p.timed() for p in ps] for a, ps in paths.items()}
    seconds = time.perf_counter() - start

    save_figure(plot_most_likely_paths(scene, t, paths), args.out / "most_likely_paths.png")
    actor = max(timed, key=lambda a: scene.track(a).speed_mps[t])
    save_figure(plot_timed_trajectories(timed[actor]), args.out / "timing.png")

    ade, fde, min_ade = [], [], []
    for a, trajs in timed.items():
        track = scene.track(a)
        steps = np.arange(t, min(t + 61, scene.num_steps))  # the recorded 6 s
        steps = steps[track.valid[steps]]
        errors = []
        for traj in trajs:
            k = np.minimum(steps - t, len(traj.t_s) - 1)
            errors.append(np.linalg.norm(traj.xy_m[k] - track.xy_m[steps], axis=1))
        ade.append(float(errors[0].mean()))
        fde.append(float(errors[0][-1]))
        min_ade.append(min(float(e.mean()) for e in errors))
    trajs = [tr for ts in timed.values() for tr in ts]
    sums = [sum(p.probability for p in ps) for ps in paths.values()]
    tops = [ps[0].probability for ps in paths.values()]
    numbers = {
        "actors": len(paths),
        "paths": sum(len(ps) for ps in paths.values()),
        "search_and_timing_seconds": round(seconds, 3),
        "max_probability_sum": round(max(sums), 4),
        "top_probability_mean": round(float(np.mean(tops)), 4),
        "max_speed_mps": round(max(float(tr.v_mps.max()) for tr in trajs), 3),
        "min_speed_mps": round(min(float(tr.v_mps.min()) for tr in trajs), 3),
        "max_abs_accel_mps2": round(max(float(np.abs(tr.a_mps2).max()) for tr in trajs), 3),
        "ade_6s_top_m": round(float(np.mean(ade)), 3),
        "fde_6s_top_m": round(float(np.mean(fde)), 3),
        "min_ade_6s_k3_m": round(float(np.mean(min_ade)), 3),
    }
    for a, ps in paths.items():
        print(
            f"{a}: "
            + ", ".join(
                f"p={p.probability:.2f} reach {p.reach_late_s_m:.0f}/{p.reach_s_m:.0f}/"
                f"{p.reach_early_s_m:.0f} m"
                for p in ps
            )
        )
    for key, value in numbers.items():
        print(f"{key} = {value}")
    print(f"figures: {args.out / 'most_likely_paths.png'}, {args.out / 'timing.png'}")
    return numbers


if __name__ == "__main__":
    main(sys.argv[1:])
