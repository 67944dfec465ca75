"""Timing of most likely paths (``ActorPath.timed``, ruckig) against a straightforward reference.

Cases: moving vehicles (> 0.5 m/s) of each real source observed through the 9 s horizon,
actor-frames at 1 Hz evenly spread. Each actor-frame's path occupancy is made from its 9 s
labels (p = 0.95 on occupied cells, 0.05 exp(-k / 8) on the others, k the cell index, so
that every branch keeps some probability and the reaches follow the recorded future), read
by :func:`lonplan.most_likely_paths` (k = 3); each path is timed with its early and late
profiles (three profiles, 91 samples each).

The reference (:func:`ref_timed`) computes the same trajectories the plain way: new ruckig
objects for every ramp it evaluates, ``scipy.optimize.brentq`` for each cruise speed,
``Trajectory.at_time`` for each of the 91 samples of a profile, and the geometry (projection,
curvature, positions, headings) point by point in Python. Its outputs must equal lonplan's
to 1e-4 m / m/s. lonplan reuses its ruckig objects within one timing, solves the cruise
speed by regula falsi, and samples a profile in one vectorized pass over its phases.

Also reported (no reference): :func:`lonplan.most_likely_paths` per actor-frame.
"""

from __future__ import annotations

import math
from functools import partial

import numpy as np
import ruckig
import scipy.optimize

from benchmarks.common import Settings, actor_frames, case_name, evenly, real_sources
from benchmarks.harness import Row, measure
from lonplan.config import TIMING_DEFAULT
from lonplan.labels import occupancy_labels
from lonplan.paths import candidate_paths
from lonplan.predictors.path_occupancy import PathOccupancy, actor_state
from lonplan.scene import Scene
from lonplan.search import ActorPath, most_likely_paths
from lonplan.timing import TimedTrajectory

NAME = "timing"
HORIZON_S = 9.0
DT_S = 0.1
MIN_SPEED_MPS = 0.5
TOLERANCE = 1e-4


def occupancies(scene: Scene, frames: list[tuple[str, int]]) -> list[PathOccupancy]:
    """Label-based path occupancies (with the actor's state) of the actor-frames with paths."""
    out = []
    for actor_id, t in frames:
        paths = candidate_paths(scene, actor_id, t)
        if not paths:
            continue
        labels = occupancy_labels(scene, actor_id, t, paths, HORIZON_S)
        valid = np.stack([p.cell_valid for p in paths])
        fading = 0.05 * np.exp(-np.arange(labels.shape[1]) / 8.0)
        p = np.where(valid, np.where(labels == 1, 0.95, fading[None, :]), 0.0)
        out.append(
            PathOccupancy(
                actor_id=actor_id,
                t_index=t,
                horizon_s=HORIZON_S,
                paths=tuple(paths),
                p=p,
                p_by_horizon=p[:, None, :],
                horizons_s=(HORIZON_S,),
                cell_keys=np.stack([q.cell_keys for q in paths]),
                cell_valid=valid,
                state=actor_state(scene, actor_id, t),
            )
        )
    return out


def search_run(occs: list[PathOccupancy]) -> list[ActorPath]:
    """The three most likely paths of every actor-frame."""
    return [path for occ in occs for path in most_likely_paths(occ, k=3)]


def lonplan_run(paths: list[ActorPath]) -> list[TimedTrajectory]:
    """lonplan's timed trajectories (each with early and late)."""
    return [path.timed(HORIZON_S, DT_S) for path in paths]


# --- the reference -----------------------------------------------------------------------


def _ref_ramp(start, v_target, cap, bounds):
    """A fresh ruckig velocity-interface ramp (new objects every call)."""
    otg, inp, traj = ruckig.Ruckig(1), ruckig.InputParameter(1), ruckig.Trajectory(1)
    inp.control_interface = ruckig.ControlInterface.Velocity
    inp.current_position, inp.current_velocity = [start[0]], [start[1]]
    inp.current_acceleration = [start[2]]
    inp.target_velocity, inp.target_acceleration = [v_target], [0.0]
    inp.max_velocity, inp.min_velocity = [cap], [0.0]
    inp.max_acceleration, inp.min_acceleration = [bounds[0]], [-bounds[1]]
    inp.max_jerk = [bounds[2]]
    otg.calculate(inp, traj)
    return traj


def _ref_segment_headings(xy, s):
    """Unwrapped heading of each segment and its middle arc length (one loop, once per path)."""
    heads, mids = [], []
    for i in range(len(xy) - 1):
        h = math.atan2(xy[i + 1, 1] - xy[i, 1], xy[i + 1, 0] - xy[i, 0])
        if heads:
            h += 2 * math.pi * round((heads[-1] - h) / (2 * math.pi))
        heads.append(h)
        mids.append(0.5 * (s[i] + s[i + 1]))
    return np.array(heads), np.array(mids)


def ref_timed(path: ActorPath) -> list[TimedTrajectory | None]:
    """(nominal, early, late) trajectories of one path, computed point by point."""
    state, config = path.state, TIMING_DEFAULT
    assert state is not None
    limits = config.limits_for(state.kind)
    keep = np.concatenate([[True], np.diff(path.stations_s_m) > 1e-9])
    xy, s = path.centerline_m[keep], path.stations_s_m[keep]
    # Projection: the nearest point over all segments.
    best = (math.inf, 0.0, 0.0)
    for i in range(len(xy) - 1):
        a, d = xy[i], xy[i + 1] - xy[i]
        u = min(max(float(np.dot(state.xy_m - a, d) / np.dot(d, d)), 0.0), 1.0)
        foot = a + u * d
        dist = float(np.sum((state.xy_m - foot) ** 2))
        if dist < best[0]:
            rel = state.xy_m - foot
            cross = float(d[0] * rel[1] - d[1] * rel[0]) / math.sqrt(float(np.dot(d, d)))
            best = (dist, float(s[i] + u * (s[i + 1] - s[i])), cross)
    _, s0, l0 = best
    heads, mids = _ref_segment_headings(xy, s)

    def heading(q):
        return float(np.interp(q, mids, heads))

    h0 = heading(s0)
    along = math.cos(state.heading_rad - h0)
    v0 = max(0.0, state.speed_mps * along)
    a0 = min(max(state.accel_mps2 * along, -limits.max_decel_mps2), limits.max_accel_mps2)
    # Speed cap over the nominal stretch.
    s_hi = max(path.reach_s_m, s0) + state.length_m / 2
    cap = limits.max_speed_mps
    lim = path.station_speed_limit_mps
    values = [
        lim[i]
        for i in range(len(lim))
        if np.isfinite(lim[i]) and s0 - 1e-9 <= path.stations_s_m[i] <= s_hi + 1e-9
    ]
    before = [i for i in range(len(lim)) if np.isfinite(lim[i]) and path.stations_s_m[i] <= s0]
    if before:
        values.append(lim[before[-1]])
    if values:
        cap = min(cap, config.speed_limit_factor * min(values))
    w = config.curvature_window_m
    kappa = 0.0
    for q in np.arange(s0, max(s_hi, s0) + 1.0, 1.0):
        lo, hi = min(max(q - w, s[0]), s[-1]), min(max(q + w, s[0]), s[-1])
        dh = heading(hi) - heading(lo)
        kappa = max(kappa, abs(dh) / max(hi - lo, 1e-6))
    if kappa > 1e-9:
        cap = min(cap, math.sqrt(limits.max_lat_accel_mps2 / kappa))
    cap = max(cap, v0, config.min_speed_cap_mps)
    # One level for the three targets.
    levels = (
        (limits.comfort_accel_mps2, limits.comfort_decel_mps2, limits.comfort_jerk_mps3),
        (limits.max_accel_mps2, limits.max_decel_mps2, limits.max_jerk_mps3),
    )
    jerk = min(b[2] for b in levels)
    cap = max(cap, v0 + max(a0, 0.0) ** 2 / (2 * jerk))
    start = (s0, v0, max(a0, -math.sqrt(2 * jerk * v0)))
    nominal = max(path.reach_s_m, s0)
    targets = [
        nominal,
        max(path.reach_early_s_m, nominal),
        min(max(path.reach_late_s_m, s0), nominal),
    ]

    def at_reach(v_c, bounds):
        return _ref_ramp(start, v_c, cap, bounds).at_time(path.horizon_s)[0][0]

    for bounds in levels:
        lo_s, hi_s = at_reach(0.0, bounds), at_reach(cap, bounds)
        if all(lo_s - 0.05 <= x <= hi_s + 0.05 for x in targets):
            break
    times = np.arange(round(HORIZON_S / DT_S) + 1) * DT_S
    settle = max(config.lateral_settle_min_m, v0 * config.lateral_settle_s)
    out: list[TimedTrajectory | None] = []
    for target in targets:
        if target <= lo_s + 0.05:
            v_c = 0.0
        elif target >= hi_s - 0.05:
            v_c = cap
        else:
            v_c = scipy.optimize.brentq(
                lambda v, x=target: at_reach(v, bounds) - x, 0.0, cap, xtol=1e-12
            )
        traj = _ref_ramp(start, v_c, cap, bounds)
        rows = []
        for t in times:
            p, v, a = (x[0] for x in traj.at_time(float(t)))
            u = min(max((p - s0) / settle, 0.0), 1.0)
            lateral = l0 * (1 - u * u * (3 - 2 * u))
            dl_ds = -l0 * 6 * u * (1 - u) / settle if u < 1 else 0.0
            h = heading(p)
            if p > s[-1]:
                c = xy[-1] + (p - s[-1]) * np.array([math.cos(heads[-1]), math.sin(heads[-1])])
            else:
                c = np.array([np.interp(p, s, xy[:, 0]), np.interp(p, s, xy[:, 1])])
            pos = c + lateral * np.array([-math.sin(h), math.cos(h)])
            rows.append((p - s0, pos[0], pos[1], h + math.atan(dl_ds), max(v, 0.0), a))
        arr = np.array(rows)
        out.append(
            TimedTrajectory(
                actor_id=path.actor_id,
                probability=path.probability,
                t_s=times,
                s_m=arr[:, 0],
                xy_m=arr[:, 1:3],
                heading_rad=(arr[:, 3] + np.pi) % (2 * np.pi) - np.pi,
                v_mps=arr[:, 4],
                a_mps2=arr[:, 5],
                length_m=state.length_m,
                width_m=state.width_m,
            )
        )
    return out


def reference_run(paths: list[ActorPath]) -> list[list[TimedTrajectory | None]]:
    """The reference's (nominal, early, late) per path."""
    return [ref_timed(path) for path in paths]


def assert_same(ours: list[TimedTrajectory], theirs: list[list], where: str) -> None:
    """Raise AssertionError at the first profile whose samples differ by more than 1e-4."""
    for ours_one, ref in zip(ours, theirs, strict=True):
        for name, mine, other in zip(
            ("nominal", "early", "late"),
            (ours_one, ours_one.early, ours_one.late),
            ref,
            strict=True,
        ):
            assert mine is not None and other is not None
            for field in ("s_m", "v_mps", "a_mps2", "xy_m"):
                diff = float(np.abs(getattr(mine, field) - getattr(other, field)).max())
                assert diff <= TOLERANCE, (
                    f"{where}: actor {mine.actor_id!r} {name} {field} differs by {diff:.2e}"
                )


def run(settings: Settings, log: list[str]) -> list[Row]:
    """Two rows per readable source with moving vehicles: timing, then the search."""
    at_most = 8 if settings.quick else 40
    sources, skipped = real_sources(settings.data_dir)
    log.extend(skipped)
    rows = []
    for source in sources:
        scene = source.read()
        end = scene.horizon_steps(HORIZON_S)
        frames = [
            (a, t)
            for a, t in actor_frames(scene)
            if scene.track(a).speed_mps[t] > MIN_SPEED_MPS
            and t + end < scene.num_steps
            and scene.track(a).valid[t + end]
        ]
        occs = occupancies(scene, evenly(frames, at_most))
        if not occs:
            log.append(
                f"{NAME}: {case_name(source)} has no moving vehicle on a lane observed "
                f"through {HORIZON_S:g} s; skipped"
            )
            continue
        search_timing, paths = measure(partial(search_run, occs), settings.lonplan)
        lon_timing, ours = measure(partial(lonplan_run, paths), settings.lonplan)
        ref_timing, theirs = measure(partial(reference_run, paths), settings.reference)
        assert_same(ours, theirs, case_name(source))
        clamped = sum(t.reach_clamped for t in ours)
        rows.append(
            Row(
                benchmark=NAME,
                case=case_name(source),
                unit="ms / ActorPath.timed",
                items=len(paths),
                scale=1e3,
                lonplan=lon_timing,
                reference=ref_timing,
                check=(
                    f"s, v, a, xy of all {3 * len(paths)} profiles within {TOLERANCE:g} "
                    "of the reference"
                ),
                notes={
                    "actor_frames": len(occs),
                    "paths": len(paths),
                    "profiles_per_path": 3,
                    "samples_per_profile": len(ours[0].t_s),
                    "nominal_clamped": clamped,
                    "reference": (
                        "fresh ruckig objects per ramp, scipy brentq per cruise speed, "
                        "Trajectory.at_time per sample, geometry point by point"
                    ),
                },
            )
        )
        rows.append(
            Row(
                benchmark="most_likely_paths",
                case=case_name(source),
                unit="ms / actor-frame",
                items=len(occs),
                scale=1e3,
                lonplan=search_timing,
                reference=None,
                notes={"paths_per_actor_frame": len(paths) / len(occs), "k": 3},
            )
        )
    return rows
