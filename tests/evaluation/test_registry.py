"""The predictor registry: names, errors, lazy torch, and what each predictor returns."""

from __future__ import annotations

import subprocess
import sys
import warnings

import numpy as np
import pytest

from lonplan.baselines.constant_velocity import predict_constant_velocity
from lonplan.baselines.ukf import predict_ukf
from lonplan.config import UKF_TUNED
from lonplan.errors import ConfigError
from lonplan.predictors.mixture import TrajectoryMixture
from lonplan.predictors.path_occupancy import PathOccupancy
from lonplan.predictors.registry import (
    PREDICTORS,
    Predictor,
    TruthPredictor,
    as_predictor,
    get_predictor,
)
from lonplan.scene import ActorKind
from tests.synthetic import scene_with, track_along, two_lane_road


def _road_scene():
    """Two vehicles along the road and a pedestrian, 6 s at 10 Hz; "late" appears at 2 s."""
    t = np.arange(61) * 0.1
    late_valid = t >= 2.0
    return scene_with(
        two_lane_road(),
        [
            track_along("car", np.stack([10 + 8 * t, np.zeros_like(t)], 1)),
            track_along("late", np.stack([30 + 6 * t, np.full_like(t, 3.6)], 1), valid=late_valid),
            track_along(
                "walker", np.stack([5 + t, np.full_like(t, -4.0)], 1), kind=ActorKind.PEDESTRIAN
            ),
        ],
    )


def test_names_and_classes():
    assert set(PREDICTORS) == {"lon", "mtp", "ukf", "cv", "truth"}
    for name, cls in PREDICTORS.items():
        assert issubclass(cls, Predictor) and cls.name == name
    assert get_predictor("ukf").name == "ukf"
    cv = get_predictor("cv", sigma_growth_mps=0.0)
    assert as_predictor(cv) is cv and as_predictor("truth").name == "truth"


@pytest.mark.parametrize(
    ("name", "kwargs", "match"),
    [
        ("nope", {}, "unknown predictor 'nope'"),
        ("LON", {}, "unknown predictor"),
        ("ukf", {"horizon_s": 3.0}, "takes no"),
        ("lon", {"model_path": "a.pt", "model": object()}, "not both"),
        ("cv", {"sigma_growth_mps": -1.0}, "sigma_growth_mps"),
        ("ukf", {"config": "tuned"}, "UKFConfig"),
    ],
    ids=["unknown", "case", "bad-keyword", "two-models", "negative-sigma", "bad-config"],
)
def test_bad_names_and_keywords_raise_config_errors(name, kwargs, match):
    with pytest.raises(ConfigError, match=match):
        get_predictor(name, **kwargs)


def test_as_predictor_checks():
    with pytest.raises(ConfigError, match="keywords"):
        as_predictor(get_predictor("cv"), sigma_growth_mps=1.0)
    with pytest.raises(ConfigError, match="name or a Predictor"):
        as_predictor(3)  # type: ignore[arg-type]


def test_importing_the_registry_does_not_import_torch():
    code = (
        "import sys; import lonplan.predictors.registry as r; r.get_predictor('lon'); "
        "r.get_predictor('mtp'); print('torch' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_truth_is_the_recorded_future_with_zero_covariance():
    scene = _road_scene()
    result = TruthPredictor().predict_all(scene, 10, horizon_s=3.0)
    # "late" is not observed at step 10; the pedestrian is (the truth serves every kind).
    assert set(result) == {"car", "walker"}
    car = result["car"]
    assert isinstance(car, TrajectoryMixture) and car.num_modes == 1
    np.testing.assert_allclose(car.times_s, np.arange(1, 31) * 0.1)
    np.testing.assert_allclose(car.mean_m[0], scene.track("car").xy_m[11:41])
    assert (car.cov_m2 == 0).all()
    assert TruthPredictor().predict_all(scene, 40, horizon_s=3.0) == {}  # horizon past the end
    assert set(TruthPredictor().predict_all(scene, 30, ["late", "ghost"], horizon_s=3.0)) == {
        "late"
    }


def test_baselines_through_the_registry_equal_the_functions():
    scene = _road_scene()
    ukf = get_predictor("ukf").predict_all(scene, 30, ["car", "late"], horizon_s=3.0)
    direct = predict_ukf(scene, 30, ["car", "late"], horizon_s=3.0, config=UKF_TUNED)
    assert set(ukf) == {"car", "late"}
    np.testing.assert_array_equal(ukf["car"].mean_m, direct["car"].mean_m)
    # Actors the UKF cannot filter (one step of history) are left out, not an error.
    assert get_predictor("ukf").predict_all(scene, 20, ["car", "late"], horizon_s=3.0).keys() == {
        "car"
    }
    cv = get_predictor("cv").predict_all(scene, 30, ["car", "late", "ghost"], horizon_s=3.0)
    ref = predict_constant_velocity(scene, 30, ["car", "late"], horizon_s=3.0)
    np.testing.assert_array_equal(cv["late"].mean_m, ref["late"].mean_m)
    assert get_predictor("cv").predict_all(scene, 10, ["late"], horizon_s=3.0) == {}


@pytest.fixture(scope="module")
def tiny_scene(tiny_scenes):
    from lonplan.io import load_scenes

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return load_scenes(tiny_scenes)[2]


def test_lon_returns_path_occupancy_for_the_asked_vehicles(tiny_scene):
    lon = get_predictor("lon")
    t = 30
    everyone = lon.predict_all(tiny_scene, t, horizon_s=3.0)
    assert everyone and all(isinstance(v, PathOccupancy) for v in everyone.values())
    some = sorted(everyone)[:2]
    asked = lon.predict_all(tiny_scene, t, [*some, "no-such-actor"], horizon_s=3.0)
    assert sorted(asked) == some
    np.testing.assert_allclose(asked[some[0]].p, everyone[some[0]].p, atol=1e-6)


def test_mtp_returns_three_mode_mixtures(tiny_scene, tiny_mtp):
    path, model = tiny_mtp
    by_path = get_predictor("mtp", model_path=path)
    by_model = get_predictor("mtp", model=model)
    ids = [a for a, tr in tiny_scene.tracks.items() if tr.valid[30]][:3]
    out = by_path.predict_all(tiny_scene, 30, ids, horizon_s=3.0)
    assert sorted(out) == sorted(ids)
    for mix in out.values():
        assert isinstance(mix, TrajectoryMixture) and mix.num_modes == 3
        assert mix.times_s[-1] == pytest.approx(3.0)
    again = by_model.predict_all(tiny_scene, 30, ids, horizon_s=3.0)
    np.testing.assert_allclose(again[ids[0]].mean_m, out[ids[0]].mean_m)


def test_ukf_serves_exactly_the_actors_it_can_filter_on_a_real_scene(real_scene):
    (scene,), _ = real_scene("av2/motion_forecasting")
    ukf = get_predictor("ukf")
    for t in (0, 1, 5, 30, 49, 109):
        valid = [a for a, tr in scene.tracks.items() if tr.valid[t]]
        served = set(predict_ukf(scene, t, None, horizon_s=3.0))
        assert set(ukf.predict_all(scene, t, [*scene.track_ids], horizon_s=3.0)) == served
        assert served <= set(valid)
