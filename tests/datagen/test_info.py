import json

from lonplan.datagen import DatasetSummary, dataset_summary


def test_summary_of_a_generated_dataset(tiny_dataset, tiny_scenes):
    summary = dataset_summary(tiny_dataset)
    assert isinstance(summary, DatasetSummary)
    assert summary.layouts == {"lonplan_dataset": 2}
    assert summary.num_scenes == 2 and summary.total_s == 6.0
    assert summary.num_tracks == sum(len(s.tracks) for s in tiny_scenes)
    assert summary.scenes_with_sdv == 2
    assert 0 < summary.moving_vehicles <= summary.vehicle_tracks <= summary.num_tracks
    assert summary.lanes == sum(len(s.map) for s in tiny_scenes)
    assert 0 < summary.branching_lanes < summary.lanes
    assert 0 < summary.intersection_lanes < summary.lanes
    table = summary.table()
    for row in ("scenes", "total time", "moving vehicles", "intersection lanes", "branching"):
        assert row in table
    data = summary.to_json()
    assert json.loads(json.dumps(data)) == data and data["num_tracks"] == summary.num_tracks


def test_summary_of_real_samples(data_dir):
    summary = dataset_summary(data_dir / "av2" / "motion_forecasting")
    assert summary.layouts == {"av2_motion": 1}
    assert summary.num_scenes == 1 and summary.total_s > 5.0
    assert summary.tracks_by_kind.get("vehicle", 0) > 0
    assert summary.lanes > 0 and summary.scenes_with_sdv == 1
    assert "av2_motion (1)" in summary.table()
