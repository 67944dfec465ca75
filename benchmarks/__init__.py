"""lonplan's benchmark suite: ``python -m benchmarks [--quick] [--only NAME]``.

Each benchmark times lonplan on the real samples under ``tests/data`` against a
deliberately straightforward reference implementation (``benchmarks/reference.py``) that
computes the same result, checks that both agree, and reports medians, interquartile ranges
and the speed-up (reference / lonplan) in one table, plus ``benchmarks/results/latest.json``.

Benchmarks:

- ``load_scenes``: :func:`lonplan.io.load_scenes` per source (AV2 motion forecasting, AV2
  sensor logs, CommonRoad), against a loader that walks rows and points in Python.
- ``paths_cells_labels``: candidate paths, cells and 6 s labels per actor-frame (every
  vehicle observed at frames sampled at 1 Hz; at most 150 per source, evenly spread, 12 with
  ``--quick``), against per-vertex projection, per-cell polygons and nested-loop labels.
- ``raster``: scene rasters per actor-frame, LITE and PAPER presets (at most 60 vehicle
  actor-frames per source, 12 with ``--quick``), against a rasterizer that redraws every map
  primitive and every box per frame (``benchmarks/bench_raster.py``).
- ``grid_monte_carlo``: Monte Carlo occupancy (N = 1000 samples of a 3-mode, 90-step
  mixture on the paper's 150 x 150 grid of 1 m) per moving-vehicle actor-frame, against one
  shapely swept polygon per sample (``benchmarks/reference_grid.py``), timed on a subset of
  the samples and scaled (``benchmarks/bench_grid.py``).
- ``lon_model``: LaneOccupancyNet inference (paths/s) and training (samples/s), LITE and
  PAPER, batched channels-last against per-path / NCHW use of the same network, with peak
  memory (``benchmarks/bench_model.py``).
- ``timing``: :meth:`lonplan.search.ActorPath.timed` (ruckig; nominal, early and late
  profiles of 91 samples) per most likely path of moving vehicles, their path occupancy
  made from the 9 s labels, against the same profiles computed with fresh ruckig objects,
  scipy's brentq and ``Trajectory.at_time`` per sample (``benchmarks/timing_bench.py``);
  plus :func:`lonplan.most_likely_paths` per actor-frame (no reference).
- ``costmap``: :func:`lonplan.costmap` around the SDV of an AV2 sensor log cut to its 30
  nearest actors (400 x 400 cells of 0.5 m, 9 one-second bins), given the predictions,
  against full-grid per-actor shapely rasterization (its Monte Carlo part timed on a subset
  of the samples and scaled); and end to end with LON inference
  (``benchmarks/costmap_bench.py``).
- ``evaluation``: the paper's evaluation per actor-frame and method (LON, MTP, UKF, constant
  velocity, and the scoring alone): predictions, 150 x 150 grids (N = 1000 Monte Carlo
  samples for mixtures), ground truth and metrics, as actor-frames per second; no reference
  (``benchmarks/evaluation_bench.py``).
- ``planning``: the ego planner replaying AV2 logs at 10 Hz (constant-velocity cost maps):
  every path and speed QP solve in the kept, warm-started OSQP workspaces (p50 / p99 in the
  notes, and the same instances solved cold) against their cvxpy formulations on a subset,
  objectives checked to agree; and the planning cycle (``benchmarks/planning_bench.py``).
- ``speed_qp``: every speed-QP solve of closed-loop SUMO episodes (spider, seed 7,
  constant-velocity predictor; 8 episodes, 1 with ``--quick``) replayed with the planner's
  OSQP settings (full termination test, residuals and duality gap, at 1e-3) against the
  residuals alone at 3e-4, on the same instances and iteration caps: time per solve,
  iterations, the solves left unsolved at their cap, and distance to a tight solve
  (``benchmarks/speed_qp_bench.py``).
"""

from __future__ import annotations

from collections.abc import Callable

from benchmarks import (
    bench_grid,
    bench_model,
    bench_raster,
    costmap_bench,
    evaluation_bench,
    load_scenes,
    paths_cells_labels,
    planning_bench,
    speed_qp_bench,
    timing_bench,
)
from benchmarks.common import Settings
from benchmarks.harness import Row

BENCHMARKS: dict[str, Callable[[Settings, list[str]], list[Row]]] = {
    load_scenes.NAME: load_scenes.run,
    paths_cells_labels.NAME: paths_cells_labels.run,
    bench_grid.NAME: bench_grid.run,
    bench_raster.NAME: bench_raster.run,
    bench_model.NAME: bench_model.run,
    timing_bench.NAME: timing_bench.run,
    costmap_bench.NAME: costmap_bench.run,
    evaluation_bench.NAME: evaluation_bench.run,
    planning_bench.NAME: planning_bench.run,
    speed_qp_bench.NAME: speed_qp_bench.run,
}
"""Benchmark name -> function running it (one row per case; notes on skipped cases)."""
