"""FaceTracker.move_boxes: ego-motion compensation (``TrackerConfig.ego_motion``: on in gazesel's
tracker, applied by the perception that knows the camera; the paper's tracker has none)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gazesel.methods import PAPER as PAPER_METHOD
from gazesel.sim import PAPER_NOISE, SensorModel
from gazesel.tracking import FaceTracker

FOV = math.radians(60.0)


def _box(cx: float, size: float = 40.0) -> list[float]:
    return [cx - size / 2, 220.0, cx + size / 2, 260.0]


def _tracker_with_one_confirmed_track() -> FaceTracker:
    tr = FaceTracker(["Mary"], confirm_after=1)
    tr.update([_box(320.0)], votes=[0])
    return tr


def test_without_compensation_a_face_moved_past_the_search_area_restarts_its_track():
    tr = _tracker_with_one_confirmed_track()
    # the camera turned: the face is now 60 px away, past the 2x search area (+-40 px)
    upd = tr.update([_box(380.0)], votes=[0])
    assert upd.created == (1,) and [t.id for t in upd.removed] == []
    assert upd.detection_track.tolist() == [1]


def test_with_compensation_the_same_face_keeps_its_track():
    tr = _tracker_with_one_confirmed_track()
    tr.move_boxes(lambda b: b + np.array([60.0, 0.0, 60.0, 0.0]))
    upd = tr.update([_box(380.0)], votes=[0])
    assert upd.created == () and upd.detection_track.tolist() == [0]
    assert upd.track(0).hits == 2 and upd.track(0).confirmed


def test_move_boxes_passes_a_copy_changes_only_boxes_and_validates_the_result():
    tr = _tracker_with_one_confirmed_track()
    seen = []

    def motion(b):
        seen.append(b.copy())
        b[:] = 0.0  # scribbling on the argument must not reach the tracker
        return np.array([_box(330.0)])

    before = tr.tracks[0]
    tr.move_boxes(motion)
    after = tr.tracks[0]
    np.testing.assert_array_equal(seen[0], [_box(320.0)])
    np.testing.assert_array_equal(after.box, _box(330.0))
    assert (after.id, after.hits, after.identity, after.confirmed) == (before.id, before.hits, before.identity, True)
    with pytest.raises(TypeError, match="motion: expected a callable"):
        tr.move_boxes(np.zeros((1, 4)))
    with pytest.raises(ValueError, match=r"motion\(boxes\): expected shape \(1, 4\)"):
        tr.move_boxes(lambda b: np.zeros((2, 4)) + [0, 0, 1, 1])
    with pytest.raises(ValueError, match=r"motion\(boxes\)"):
        tr.move_boxes(lambda b: b * np.nan)
    empty = FaceTracker(["Mary"])
    empty.move_boxes(lambda b: pytest.fail("not called without tracks"))


def test_rotate_boxes_is_the_pinhole_image_of_a_yaw_change():
    """A face at bearing b appears at u = 320 - f tan(b); after turning by d, at 320 - f tan(b - d)."""
    s = SensorModel(PAPER_NOISE, 1, 1, fov=FOV, detection_range=2.0, seed=0)
    f = 320.0 / math.tan(FOV / 2)
    b = math.radians(10.0)
    u = 320.0 - f * math.tan(b)
    box = np.array([[u - 20.0, 220.0, u + 20.0, 260.0]])
    out = s.rotate_boxes(box, math.radians(15.0))
    cu = (out[0, 0] + out[0, 2]) / 2
    assert cu == pytest.approx(320.0 - f * math.tan(math.radians(-5.0)))
    # the width scales with cos(bearing) / cos(new bearing) (the forward distance changes)
    assert out[0, 2] - out[0, 0] == pytest.approx(40.0 * math.cos(b) / math.cos(math.radians(-5.0)))
    np.testing.assert_array_equal(s.rotate_boxes(box, 0.0), box)
    np.testing.assert_array_equal(box, [[u - 20.0, 220.0, u + 20.0, 260.0]])  # not modified
    back = s.rotate_boxes(out, -math.radians(15.0))
    np.testing.assert_allclose(back, box, atol=1e-9)
    with pytest.raises(ValueError, match="dyaw"):
        s.rotate_boxes(box, math.nan)


def test_rotate_boxes_tracks_the_sensor_through_a_fast_turn():
    """One frame of a 1.5 rad/s turn at 10 fps moves a face ~ 83 px: the paper's tracker
    restarts the track, the compensated one keeps it."""
    nz = PAPER_NOISE.with_(location_error=0.0, angle_error=0.0, pixel_jitter=0.0, p_miss=0.0, false_positive_rate=0.0,
                     vote_accuracy=1.0, vote_unknown=0.0)
    face = np.array([[1.6, -0.45, math.pi]])  # bearing -15.7 deg, +27.3 deg after 5 frames
    restarts = {}
    for comp in (False, True):
        s = SensorModel(nz, 1, 1, fov=FOV, detection_range=2.0, seed=0)
        tr = FaceTracker(["Mary"], PAPER_METHOD.tracker, smoothing=None)
        prev = None
        for k in range(6):
            yaw = -0.15 * k  # turning clockwise at 1.5 rad/s
            if comp and prev is not None:
                tr.move_boxes(lambda b, d=yaw - prev, sensor=s: sensor.rotate_boxes(b, d))
            o = s.observe(0, [0.0, 0.0, yaw], face, 0.1 * k)
            tr.update(o.boxes, votes=o.votes, timestamp=0.1 * k)
            prev = yaw
        restarts[comp] = tr.next_id - 1
    assert restarts[False] == 5  # every frame
    assert restarts[True] == 0
