import warnings

import numpy as np
import pytest

from lonplan import ConfigError, load_scenes, raster
from lonplan.models.inference import load_model, predict, predict_all
from lonplan.training.trainer import train
from tests.training.test_trainer import SMALL


@pytest.fixture(scope="module")
def tiny_model(tiny_samples, tmp_path_factory):
    run = tmp_path_factory.mktemp("run")
    train(tiny_samples, run, steps=3, train_config=SMALL, progress=False)
    return load_model(run / "model.pt")


@pytest.fixture(scope="module")
def scene(tiny_scenes):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return load_scenes(tiny_scenes)[0]


def test_predict_all_matches_single_predictions_and_is_deterministic(tiny_model, scene):
    t = scene.num_steps // 2
    batch = predict_all(scene, t, tiny_model, horizon_s=6.0)
    assert batch, "some vehicle should have candidate paths"
    for actor_id, occ in list(batch.items())[:3]:
        single = predict(scene, actor_id, t, tiny_model, horizon_s=6.0)
        np.testing.assert_allclose(single.p, occ.p, atol=1e-6)
        assert occ.p.shape == (len(occ.paths), 40)
        assert ((occ.p >= 0) & (occ.p <= 1)).all()
        assert (occ.p[~occ.cell_valid] == 0).all()
        # A cell shared by several paths has one probability.
        for key in np.unique(occ.cell_keys[occ.cell_valid]):
            values = occ.p[(occ.cell_keys == key) & occ.cell_valid]
            assert np.ptp(values) < 1e-9
    again = predict_all(scene, t, tiny_model, horizon_s=6.0)
    assert all(np.array_equal(again[a].p, batch[a].p) for a in batch)


def test_predict_all_draws_the_maps_tiles_once_across_calls(tiny_model, scene):
    # A closed loop predicts on the same map every cycle: redrawing its static layers took
    # up to half of LON's cycle on the grid.
    t = scene.num_steps // 2
    raster.clear_static_cache()
    drawn_fresh = predict_all(scene, t, tiny_model, horizon_s=6.0)
    assert drawn_fresh
    drawn = raster.static_raster(scene.map, tiny_model.raster).tiles_rendered
    assert drawn > 0
    from_cache = predict_all(scene, t, tiny_model, horizon_s=6.0)
    assert raster.static_raster(scene.map, tiny_model.raster).tiles_rendered == drawn
    assert from_cache.keys() == drawn_fresh.keys()
    assert all(np.array_equal(from_cache[a].p, drawn_fresh[a].p) for a in from_cache)


def test_predict_rejects_a_horizon_the_model_does_not_have(tiny_model, scene):
    actor = next(iter(predict_all(scene, 0, tiny_model, horizon_s=3.0)))
    with pytest.raises(ConfigError, match=r"horizon_s 4\.0"):
        predict(scene, actor, 0, tiny_model, horizon_s=4.0)


def test_prediction_figure_draws_each_unique_cell_once(tiny_model, scene):
    from lonplan.viz.occupancy_plot import plot_predictions

    t = scene.num_steps // 2
    preds = predict_all(scene, t, tiny_model, horizon_s=9.0)
    fig = plot_predictions(scene, t, preds)
    (cells,) = [c for c in fig.axes[0].collections if c.get_gid() == "cells_p"]
    expected = sum(
        len(np.unique(o.cell_keys[o.cell_valid & (o.p >= 0.02)])) for o in preds.values()
    )
    assert len(cells.get_paths()) == expected > 0
