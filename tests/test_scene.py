import numpy as np
import pytest

from lonplan import SceneError
from lonplan.scene import ActorKind, Scene, Track
from tests.synthetic import scene_with, straight, track_along, two_lane_road


def _track(**changes):
    fields = dict(
        track_id="a",
        kind=ActorKind.VEHICLE,
        xy_m=straight(0, 9, n=10),
        heading_rad=np.zeros(10),
        velocity_mps=np.tile([10.0, 0.0], (10, 1)),
        valid=np.ones(10, bool),
        length_m=4.5,
        width_m=1.9,
    )
    fields.update(changes)
    return Track(**fields)


def test_nan_at_a_valid_step_is_an_error_and_at_an_invalid_step_is_zeroed():
    xy = straight(0, 9, n=10)
    xy[3] = np.nan
    with pytest.raises(
        SceneError, match=r"track 'a': xy_m is NaN or infinite at valid steps \[3\]"
    ):
        _track(xy_m=xy)
    valid = np.ones(10, bool)
    valid[3] = False
    track = _track(xy_m=xy, valid=valid)
    assert (track.xy_m[3] == 0).all()


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"heading_rad": np.zeros(9)}, r"heading_rad must have shape \(10,\)"),
        ({"length_m": 0.0}, "length_m must be > 0"),
        ({"width_m": float("inf")}, "width_m must be > 0"),
        ({"valid": np.zeros(10, bool)}, "has no valid step"),
    ],
    ids=["shape", "zero-length", "inf-width", "never-valid"],
)
def test_track_validation(changes, message):
    with pytest.raises(SceneError, match=message):
        _track(**changes)


def test_scene_validation():
    lane_map = two_lane_road()
    track = _track()
    with pytest.raises(SceneError, match="strictly increasing"):
        Scene("s", lane_map, np.zeros(10), {"a": track})
    with pytest.raises(SceneError, match="has 10 steps, scene has 5"):
        Scene("s", lane_map, np.arange(5) * 0.1, {"a": track})
    with pytest.raises(SceneError, match="SDV id 'AV' is not a track"):
        Scene("s", lane_map, np.arange(10) * 0.1, {"a": track}, sdv_id="AV")


def test_time_helpers():
    scene = scene_with(two_lane_road(), [track_along("a", straight(0, 99, n=100))])
    assert scene.dt_s == pytest.approx(0.1)
    assert scene.t_index_at(2.04) == 20
    assert scene.horizon_steps(6.0) == 60
    assert scene.check_t_index(-1) == 99
