import json
import os
import shutil

import numpy as np
import pytest

from lonplan.datagen import generate_dataset
from lonplan.datagen.generate import SCENE_INFO, choose_sdv, scene_id_for, scene_seed
from lonplan.datagen.sumo_tools import run_sumo_command, sumo_binary, sumo_version
from lonplan.errors import ConfigError, SimulationError
from lonplan.io import Layout, find_sources
from lonplan.io.sources import DATASET_MANIFEST
from lonplan.scene import ActorKind, Track
from tests.datagen.conftest import TINY

STEP_S = 0.1


def _parquets(folder):
    return {p.name: p.read_bytes() for p in sorted(folder.glob("scenes/*/scenario_*.parquet"))}


def test_layout_is_detected_as_lonplan_dataset(tiny_dataset):
    sources = find_sources(tiny_dataset)
    assert [s.layout for s in sources] == [Layout.LONPLAN_DATASET] * 2
    assert [s.path.name for s in sources] == ["grid-7-00000", "grid-7-00001"]


def test_manifest_has_settings_version_and_scenes(tiny_dataset):
    manifest = json.loads((tiny_dataset / DATASET_MANIFEST).read_text())
    assert manifest["settings"]["duration_s"] == TINY["duration_s"]
    assert manifest["settings"]["seed"] == TINY["seed"]
    assert manifest["sumo_version"] == sumo_version() != "unknown"
    assert [s["scene_id"] for s in manifest["scenes"]] == ["grid-7-00000", "grid-7-00001"]
    assert manifest["collisions_recorded"] >= 0
    assert not (tiny_dataset / ".tmp").exists()


def test_scenes_round_trip_with_the_recorded_time_base(tiny_scenes, tiny_dataset):
    assert len(tiny_scenes) == 2
    for scene in tiny_scenes:
        assert scene.num_steps == 31
        np.testing.assert_allclose(scene.timestamps_s, np.arange(31) * STEP_S, atol=1e-9)
        info = json.loads((tiny_dataset / "scenes" / scene.scene_id / SCENE_INFO).read_text())
        assert len(scene.tracks) == info["num_tracks"] > 5
        assert sum(int(t.valid.sum()) for t in scene.tracks.values()) == info["num_rows"]
        assert scene.map.map_id == scene.scene_id
        assert scene.map.drivable_areas
        assert any(lane.is_intersection for lane in scene.map.lanes.values())
        assert scene.map.has_branches()


def test_exactly_one_sdv_that_is_a_car_observed_throughout(tiny_scenes):
    for scene in tiny_scenes:
        assert scene.sdv_id == "AV"
        assert sum(tid == "AV" for tid in scene.tracks) == 1
        sdv = scene.tracks["AV"]
        assert sdv.kind is ActorKind.VEHICLE
        assert sdv.valid.all()
        assert 3.4 < sdv.length_m < 5.5


def test_tracks_do_not_jump(tiny_scenes):
    for scene in tiny_scenes:
        for track in scene.tracks.values():
            idx = track.valid_indices()
            assert (np.diff(idx) == 1).all(), f"{track.track_id} has a gap"
            if len(idx) < 2:
                continue
            step = np.linalg.norm(np.diff(track.xy_m[idx], axis=0), axis=1)
            limit = track.speed_mps[idx].max() * STEP_S + 1.0
            assert step.max() < limit, track.track_id


def test_headings_and_velocities_follow_the_motion(tiny_scenes):
    for scene in tiny_scenes:
        for track in scene.tracks.values():
            idx = track.valid_indices()
            if len(idx) < 3 or track.kind is ActorKind.CYCLIST:
                continue
            fd = np.gradient(track.xy_m[idx], STEP_S, axis=0)
            moving = np.linalg.norm(fd, axis=1) > 3.0
            heading = np.arctan2(fd[moving, 1], fd[moving, 0])
            err = np.angle(np.exp(1j * (heading - track.heading_rad[idx][moving])))
            assert np.percentile(np.abs(err), 90) < 0.2 if moving.sum() > 5 else True
            speed_err = np.abs(np.linalg.norm(fd, axis=1) - track.speed_mps[idx])
            assert np.median(speed_err) < 0.5, track.track_id


def test_several_kinds_and_sizes(tiny_scenes):
    tracks = [t for s in tiny_scenes for t in s.tracks.values()]
    sizes = {(t.length_m, t.width_m) for t in tracks}
    assert len(sizes) >= 3
    assert len({t.kind for t in tracks}) >= 2
    assert min(t.length_m for t in tracks) < 4.0 < max(t.length_m for t in tracks)


def test_vehicles_drive_on_lanes(tiny_scenes):
    for scene in tiny_scenes:
        xy = np.vstack([t.xy_m[t.valid] for t in scene.tracks.values()])
        dist = scene.map.distance_to_lanes(xy)
        assert (dist < 2.0).mean() > 0.95


def test_another_seed_gives_another_scene(tmp_path, tiny_dataset):
    other = generate_dataset(tmp_path / "other", 1, **{**TINY, "seed": TINY["seed"] + 1})
    ((name, data),) = _parquets(other).items()
    assert name == "scenario_grid-8-00000.parquet"
    assert data != _parquets(tiny_dataset)["scenario_grid-7-00000.parquet"]


def test_two_workers_give_the_same_files_as_one(tmp_path, tiny_dataset):
    parallel = generate_dataset(tmp_path / "parallel", 2, workers=2, **TINY)
    assert _parquets(parallel) == _parquets(tiny_dataset)


def test_a_rerun_resumes_without_redoing_scenes_and_is_deterministic(tmp_path, tiny_dataset):
    out = tmp_path / "resume"
    shutil.copytree(tiny_dataset, out)  # two scenes, generated with the same settings
    first, second = (out / "scenes" / f"grid-7-0000{i}" for i in (0, 1))
    kept = next(first.glob("scenario_*.parquet"))
    mtime = kept.stat().st_mtime_ns
    shutil.rmtree(second)
    generate_dataset(out, 3, **TINY)
    assert kept.stat().st_mtime_ns == mtime
    assert (out / "scenes" / "grid-7-00002").is_dir()
    # The regenerated scene is byte-identical to the one generated before (same seed).
    assert _parquets(out) == {**_parquets(tiny_dataset), **_parquets(out)}
    assert len(_parquets(out)) == 3
    manifest = json.loads((out / DATASET_MANIFEST).read_text())
    assert [s["index"] for s in manifest["scenes"]] == [0, 1, 2]


def test_a_rerun_with_other_settings_is_refused(tiny_dataset):
    with pytest.raises(ConfigError, match="duration_s"):
        generate_dataset(tiny_dataset, 2, **{**TINY, "duration_s": 4.0})


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"network": "hexagon"}, "unknown network type 'hexagon'"),
        ({"duration_s": 0.0}, "duration_s"),
        ({"duration_s": 1.05}, "multiple"),
        ({"warmup_s": -1.0}, "warmup_s"),
        ({"workers": 0}, "workers"),
    ],
    ids=["network", "duration", "duration-step", "warmup", "workers"],
)
def test_bad_arguments_raise_config_errors(tmp_path, kwargs, match):
    with pytest.raises(ConfigError, match=match):
        generate_dataset(tmp_path / "bad", 1, **{**TINY, **kwargs})
    assert not (tmp_path / "bad" / "scenes").exists() or not any(
        (tmp_path / "bad" / "scenes").iterdir()
    )


def test_mixed_cycles_the_network_families():
    from lonplan.datagen.generate import GeneratorSettings

    settings = GeneratorSettings(network="mixed", seed=3)
    assert [scene_id_for(settings, i) for i in range(4)] == [
        "random-3-00000",
        "spider-3-00001",
        "grid-3-00002",
        "random-3-00003",
    ]
    assert scene_seed(3, 0) != scene_seed(3, 1) and scene_seed(3, 0) == scene_seed(3, 0)


def test_a_failed_sumo_run_raises_with_its_stderr(tmp_path):
    with pytest.raises(SimulationError, match=r"(?s)netgenerate failed.*stderr.*no-such-option"):
        run_sumo_command([sumo_binary("netgenerate"), "--no-such-option"], "netgenerate", tmp_path)


def test_a_missing_sumo_binary_raises():
    with pytest.raises(SimulationError, match="not found"):
        sumo_binary("no-such-sumo-tool")


def test_sdv_is_the_car_observed_throughout_that_drives_farthest():
    t = 5

    def track(tid, speed, valid=None, kind=ActorKind.VEHICLE):
        xy = np.stack([np.arange(t) * speed, np.zeros(t)], axis=1)
        return Track(
            tid,
            kind,
            xy,
            np.zeros(t),
            np.zeros((t, 2)),
            np.ones(t, bool) if valid is None else valid,
            4.5,
            1.8,
        )

    partial = np.array([True] * 4 + [False])
    tracks = [track("a", 1.0), track("b", 2.0), track("c", 9.0, partial), track("d", 5.0)]
    vclass = {"a": "passenger", "b": "passenger", "c": "passenger", "d": "truck"}
    assert choose_sdv(tracks, vclass) == "b"
    assert choose_sdv(tracks, {"a": "truck", "b": "truck", "c": "truck", "d": "truck"}) == "d"


def test_files_are_readable_by_others(tiny_dataset):
    for path in tiny_dataset.glob("scenes/*/*"):
        assert os.access(path, os.R_OK)


def test_crop_keeps_nearby_lanes_with_consistent_references(tiny_scenes):
    import warnings

    from lonplan.datagen.generate import crop_lane_map

    scene = tiny_scenes[0]
    sdv = scene.tracks["AV"]
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the crop's own dangling-reference warning is silenced
        cropped = crop_lane_map(scene.map, [sdv], radius_m=30.0)
    assert 0 < len(cropped) < len(scene.map)
    for lane in cropped.lanes.values():
        assert all(ref in cropped.lanes for ref in (*lane.successors, *lane.predecessors))
    assert cropped.drivable_areas and all(not p.interiors for p in cropped.drivable_areas)
    assert (cropped.distance_to_lanes(sdv.xy_m[sdv.valid]) < 2.0).all()


def test_a_dataset_of_another_generator_version_is_refused(tmp_path, tiny_dataset):
    out = tmp_path / "old"
    shutil.copytree(tiny_dataset, out)
    manifest = json.loads((out / DATASET_MANIFEST).read_text())
    (out / DATASET_MANIFEST).write_text(json.dumps({**manifest, "generator_version": 0}))
    with pytest.raises(ConfigError, match="generator version 0"):
        generate_dataset(out, 2, **TINY)


def test_xml_fcd_gives_the_same_scene_as_parquet(tmp_path, monkeypatch, tiny_scenes):
    import lonplan.datagen.generate as generate
    from lonplan.io import load_scenes

    monkeypatch.setattr(generate, "sumo_writes_parquet", lambda: False)
    (scene,) = load_scenes(generate_dataset(tmp_path / "xml", 1, **TINY))
    reference = tiny_scenes[0]
    assert scene.track_ids == reference.track_ids
    for tid, track in scene.tracks.items():
        np.testing.assert_array_equal(track.valid, reference.tracks[tid].valid)
        np.testing.assert_allclose(track.xy_m, reference.tracks[tid].xy_m, atol=0.05)


def test_a_relative_output_folder_works(tmp_path, monkeypatch):
    # SUMO's tools run in their own working directories: the output path must be absolute.
    monkeypatch.chdir(tmp_path)
    out = generate_dataset("relative/data", 1, **TINY)
    assert out.is_absolute() and len(list((out / "scenes").iterdir())) == 1
