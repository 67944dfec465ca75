import json

from lonplan.models.inference import load_model, shipped_model_path
from lonplan.pipeline import run_demo


def test_shipped_model_loads_within_its_budget():
    assert shipped_model_path().stat().st_size < 5_000_000
    model = load_model()
    assert model.config.name == "lite" and model.card["steps"] > 0


def test_demo_on_the_bundled_real_scene(tmp_path):
    summary = run_demo(tmp_path, simulate=False)
    (entry,) = summary["scenes"]
    assert entry["coverage"]["share_with_paths"] > 0.5
    assert entry["prediction_9s"]["actors"] > 0 and 0 < entry["prediction_9s"]["max_p"] <= 1
    for key in ("figure",):
        assert (tmp_path / entry[key].split("/")[-1]).stat().st_size > 10_000
    assert (
        json.loads((tmp_path / "summary.json").read_text())["scenes"][0]["scene_id"]
        == entry["scene_id"]
    )
