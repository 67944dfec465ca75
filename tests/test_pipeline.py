import json

from lonplan.models.inference import load_model, shipped_model_path
from lonplan.pipeline import AV2_T_INDEX, bundled_scene, run_demo


def test_shipped_model_loads_within_its_budget():
    assert shipped_model_path().stat().st_size < 5_000_000
    model = load_model()
    assert model.config.name == "lite" and model.card["steps"] > 0


def test_bundled_scene_has_an_sdv_and_a_recorded_future():
    scene = bundled_scene()
    assert scene.sdv_id is not None and scene.num_steps > AV2_T_INDEX + 60
    assert scene.track(scene.sdv_id).valid[AV2_T_INDEX]


def test_demo_on_the_bundled_real_scene(tmp_path):
    summary = run_demo(tmp_path, simulate=False)
    (entry,) = summary["scenes"]
    assert entry["t_index"] == AV2_T_INDEX
    assert entry["coverage"]["share_with_paths"] > 0.5
    assert entry["prediction_9s"]["actors"] > 0 and 0 < entry["prediction_9s"]["max_p"] <= 1

    mlp = entry["most_likely_paths"]
    assert mlp["actors"] >= 1 and mlp["paths"] >= mlp["actors"]
    assert mlp["probability_sum_max"] <= 1 + 1e-9 and 0 < mlp["top_probability_mean"] <= 1
    assert mlp["speed_range_mps"][0] >= 0 and 0 <= mlp["min_ade_k3_m"] <= mlp["ade_top_m"] < 10

    cost = entry["cost_map"]
    assert cost["predictor"] == "lon" and cost["served_by"]["lon"] > 5
    assert cost["grid"] == [400, 400] and cost["time_bins"] == 9
    assert 0.5 < cost["occupancy_max"] <= 1 and 0 < cost["offroad_share"] < 1

    plan = entry["plan"]
    assert plan["status"] in {"optimal", "optimal_inaccurate"} and plan["ok"]
    assert plan["violations"] == [] and 0 < plan["distance_m"] < 160
    assert plan["speed_range_mps"][0] >= -1e-6 and plan["speed_range_mps"][1] <= 20.05
    assert plan["path_qp_ms"] > 0 and plan["speed_qp_ms"] > 0
    assert "mtp" in entry  # the MTP comparison, or why it was skipped

    for figure in (
        entry["figure"],
        entry["prediction_9s"]["figure"],
        mlp["figure"],
        mlp["timing_figure"],
        cost["figure"],
        plan["figure"],
    ):
        assert (tmp_path / figure.split("/")[-1]).stat().st_size > 10_000, figure
    written = json.loads((tmp_path / "summary.json").read_text())
    assert written["scenes"][0]["scene_id"] == entry["scene_id"]
    assert written["scenes"][0]["plan"]["status"] == plan["status"]
    assert written["seconds"] > 0
