"""Monte Carlo occupancy per actor-frame (paper IV-B) against the shapely reference.

For moving vehicles of each real source (frames at 1 Hz, evenly spread), a 3-mode
trajectory mixture of 90 steps (9 s at 10 Hz) is built from the actor's state: constant
speed with yaw rates 0 and +-0.08 rad/s, Gaussian errors growing along and across the
track (the shape of MTP's and the UKF's outputs). lonplan turns it into a 150 m x 150 m,
1 m occupancy grid from N = 1000 samples (:func:`lonplan.grid.mixture_occupancy`).

The reference (:func:`benchmarks.reference_grid.ref_mixture_occupancy`: one shapely union
of hulls per sample, prepared ``intersects`` against all 22,500 cell boxes) costs tens of
milliseconds per sample, so it runs on a subset of ``reference_samples`` samples per
actor-frame and its times are scaled by N / subset (its cost is linear in the samples;
the table's note says so). Equality is checked on that subset: lonplan's grid from the same
number of samples and seed must equal the reference's exactly.
"""

from __future__ import annotations

from functools import partial

import numpy as np

from benchmarks.common import Settings, actor_frames, case_name, evenly, real_sources
from benchmarks.harness import Row, Timing, measure
from benchmarks.reference_grid import ref_mixture_occupancy
from lonplan.grid import GridSpec, mixture_occupancy
from lonplan.predictors.mixture import TrajectoryMixture
from lonplan.scene import Scene

NAME = "grid_monte_carlo"
NUM_SAMPLES = 1000
HORIZON_S = 9.0
STEPS = 90  # 9 s at 10 Hz
YAW_RATES_RPS = (0.0, 0.08, -0.08)
MODE_PROB = (0.6, 0.25, 0.15)
MIN_SPEED_MPS = 0.5


def mixture_for(scene: Scene, actor_id: str, t_index: int) -> TrajectoryMixture:
    """A 3-mode, 90-step mixture from the actor's current position, heading and speed."""
    track = scene.track(actor_id)
    xy, heading = track.xy_m[t_index], float(track.heading_rad[t_index])
    speed = max(float(track.speed_mps[t_index]), MIN_SPEED_MPS)
    t = np.arange(1, STEPS + 1) * (HORIZON_S / STEPS)
    means, covs = [], []
    for yaw_rate in YAW_RATES_RPS:
        th = heading + yaw_rate * t
        if yaw_rate == 0.0:
            d = speed * t[:, None] * np.array([np.cos(heading), np.sin(heading)])
        else:
            r = speed / yaw_rate
            d = np.stack([np.sin(th) - np.sin(heading), np.cos(heading) - np.cos(th)], 1) * r
        means.append(xy + d)
        along, across = 0.3 + 0.3 * t, 0.15 + 0.12 * t  # standard deviations, m
        rot = np.stack(
            [np.stack([np.cos(th), -np.sin(th)], -1), np.stack([np.sin(th), np.cos(th)], -1)], 1
        )
        diag = np.zeros((STEPS, 2, 2))
        diag[:, 0, 0], diag[:, 1, 1] = along**2, across**2
        cov = rot @ diag @ np.swapaxes(rot, 1, 2)
        covs.append(0.5 * (cov + np.swapaxes(cov, 1, 2)))
    return TrajectoryMixture(
        actor_id=actor_id,
        t_index=t_index,
        times_s=t,
        mean_m=np.array(means),
        cov_m2=np.array(covs),
        mode_prob=np.array(MODE_PROB),
        start_xy_m=xy.copy(),
        start_heading_rad=heading,
        length_m=track.length_m,
        width_m=track.width_m,
    )


def moving_frames(scene: Scene, at_most: int) -> list[tuple[str, int]]:
    """Evenly spread actor-frames of vehicles moving faster than 0.5 m/s."""
    frames = [(a, t) for a, t in actor_frames(scene) if scene.track(a).speed_mps[t] > MIN_SPEED_MPS]
    return evenly(frames, at_most)


Case = tuple[GridSpec, TrajectoryMixture, int]


def cases_for(scene: Scene, frames: list[tuple[str, int]]) -> list[Case]:
    """(actor-centred paper grid, mixture, seed) per actor-frame."""
    out = []
    for seed, (actor_id, t) in enumerate(frames):
        track = scene.track(actor_id)
        spec = GridSpec.actor_centred(track.xy_m[t], float(track.heading_rad[t]))
        out.append((spec, mixture_for(scene, actor_id, t), seed))
    return out


def lonplan_run(cases: list[Case], num_samples: int) -> list[np.ndarray]:
    """lonplan's grids (H,W) per actor-frame."""
    return [
        mixture_occupancy(spec, mix, HORIZON_S, num_samples, rng=seed).p
        for spec, mix, seed in cases
    ]


def reference_run(cases: list[Case], num_samples: int) -> list[np.ndarray]:
    """The reference's grids (H,W) per actor-frame."""
    return [
        ref_mixture_occupancy(spec, mix, HORIZON_S, num_samples, seed=seed)
        for spec, mix, seed in cases
    ]


def assert_same(cases: list[Case], ours: list[np.ndarray], theirs: list[np.ndarray], where: str):
    """Raise AssertionError at the first actor-frame whose grids differ."""
    for (_, mix, _), a, b in zip(cases, ours, theirs, strict=True):
        assert np.array_equal(a, b), (
            f"{where}: actor {mix.actor_id!r} at t_index {mix.t_index}: "
            f"{int((a != b).sum())} cells differ (max |dp| {float(np.abs(a - b).max())})"
        )


def run(settings: Settings, log: list[str]) -> list[Row]:
    """One row per readable source with moving vehicles; notes in ``log`` for the others."""
    frames_per_source, ref_samples = (1, 10) if settings.quick else (3, 40)
    sources, skipped = real_sources(settings.data_dir)
    log.extend(skipped)
    rows = []
    for source in sources:
        scene = source.read()
        frames = moving_frames(scene, frames_per_source)
        if not frames:
            log.append(f"{NAME}: {case_name(source)} has no moving vehicle; skipped")
            continue
        cases = cases_for(scene, frames)
        lon_timing, _ = measure(partial(lonplan_run, cases, NUM_SAMPLES), settings.lonplan)
        ref_timing, theirs = measure(partial(reference_run, cases, ref_samples), settings.reference)
        assert_same(cases, lonplan_run(cases, ref_samples), theirs, case_name(source))
        scale = NUM_SAMPLES / ref_samples
        scaled = Timing(tuple(s * scale for s in ref_timing.samples_s), ref_timing.warmup)
        rows.append(
            Row(
                benchmark=NAME,
                case=case_name(source),
                unit="ms / actor-frame",
                items=len(cases),
                scale=1e3,
                lonplan=lon_timing,
                reference=scaled,
                check=(
                    f"grids equal on all {len(cases)} actor-frames at {ref_samples} samples "
                    "(same seeds)"
                ),
                notes={
                    "num_samples": NUM_SAMPLES,
                    "modes": len(MODE_PROB),
                    "steps": STEPS,
                    "grid": "150 x 150 cells of 1 m, actor-centred",
                    "reference_samples": ref_samples,
                    "reference_scaled": (
                        f"reference timed on {ref_samples} samples per actor-frame and scaled "
                        f"x{scale:g} to {NUM_SAMPLES} (its cost is linear in the samples)"
                    ),
                    "actor_frames": [f"{m.actor_id}@{m.t_index}" for _, m, _ in cases],
                },
            )
        )
    return rows
