"""The robots' pose averaging (robot.reporter) and ego-motion (tracking.egomotion), alone and in the simulation."""

from __future__ import annotations

import dataclasses
import math
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gazesel.methods import GAZESEL
from gazesel.robot.reporter import ReportingConfig, ScoreReporter
from gazesel.sim import PAPER_NOISE, SensorModel, paper_scenarios, run
from gazesel.tracking.egomotion import turn_boxes


def _averager(tau):
    """The robots' pose average (gazesel.robot.reporter), fed one identity's pose at a time."""
    rep = ScoreReporter(["Mary", "A"], ReportingConfig(pose_average=tau, uncertainty=False))  # the poses alone
    ids = iter(range(10**6))

    def feed(state, identities, pose, t, _tau):
        tracks = [SimpleNamespace(id=next(ids), detected=True, confirmed=True, identity=h, pose=p)
                  for h, p in zip(identities, pose, strict=True)]
        out = rep.update(SimpleNamespace(tracks=tuple(tracks), removed=()), None, t)
        return np.stack([out.poses[h] for h in identities])

    return feed

NOISE_FREE = PAPER_NOISE.with_(
    name="none", location_error=0.0, angle_error=0.0, vote_accuracy=1.0, vote_unknown=0.0, p_miss=0.0,
    false_positive_rate=0.0, pixel_jitter=0.0,
)


def _reference(samples, tau):
    """The exponentially weighted mean of (t, x, y, yaw) samples at the last sample's time."""
    t_end = samples[-1][0]
    w = np.array([math.exp(-(t_end - t) / tau) for t, *_ in samples])
    arr = np.array([s[1:] for s in samples])
    x, y = (w @ arr[:, 0]) / w.sum(), (w @ arr[:, 1]) / w.sum()
    yaw = math.atan2(w @ np.sin(arr[:, 2]), w @ np.cos(arr[:, 2]))
    return x, y, yaw


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.tuples(st.floats(0.01, 0.5), st.floats(-3, 3), st.floats(-3, 3), st.floats(-math.pi, math.pi)),
             min_size=1, max_size=30),
    st.floats(0.2, 20.0),
)
def test_pose_average_is_the_exponentially_weighted_mean(steps, tau):
    state: dict = {}
    _average_poses = _averager(tau)
    t, samples = 0.0, []
    for dt, x, y, yaw in steps:
        t += dt
        samples.append((t, x, y, yaw))
        pose = np.array([[x, y, yaw]])
        before = pose.copy()
        out = _average_poses(state, ["Mary"], pose, t, tau)
        np.testing.assert_array_equal(pose, before)  # not modified
    x, y, yaw = _reference(samples, tau)
    assert out[0, 0] == pytest.approx(x, abs=1e-9)
    assert out[0, 1] == pytest.approx(y, abs=1e-9)
    # the yaw is the direction of the weighted mean of unit vectors (through the +-pi seam)
    mean_vec = np.hypot(*_reference_vec(samples, tau))
    if mean_vec > 1e-6:
        assert math.remainder(out[0, 2] - yaw, 2 * math.pi) == pytest.approx(0.0, abs=1e-6)


def _reference_vec(samples, tau):
    t_end = samples[-1][0]
    w = np.array([math.exp(-(t_end - t) / tau) for t, *_ in samples])
    yaws = np.array([s[3] for s in samples])
    return (w @ np.cos(yaws)) / w.sum(), (w @ np.sin(yaws)) / w.sum()


def test_pose_average_wraps_through_pi_and_restarts_after_a_gap():
    state: dict = {}
    _average_poses = _averager(5.0)
    _average_poses(state, ["A"], np.array([[0.0, 0.0, math.pi - 0.1]]), 0.0, 5.0)
    out = _average_poses(state, ["A"], np.array([[0.0, 0.0, -math.pi + 0.1]]), 0.1, 5.0)
    assert abs(abs(out[0, 2]) - math.pi) < 0.06  # near pi, not near 0
    out = _average_poses(state, ["A"], np.array([[2.0, 1.0, 0.5]]), 5.0, 5.0)  # unseen for > 1 s
    np.testing.assert_allclose(out[0], [2.0, 1.0, 0.5])


def test_the_options_are_validated_by_their_configs():
    for bad in (-1.0, math.inf, math.nan, True, "2"):
        with pytest.raises((TypeError, ValueError), match="pose_average"):
            ReportingConfig(pose_average=bad)  # type: ignore[arg-type]  # the wrong type is the point of the test
    from gazesel.tracking import TrackerConfig

    with pytest.raises(TypeError, match="ego_motion"):
        TrackerConfig(ego_motion=1)  # type: ignore[arg-type]  # the wrong type is the point of the test
    assert (GAZESEL.reporting.pose_average, GAZESEL.tracker.ego_motion) == (3.0, True)


@settings(max_examples=80, deadline=None)
@given(st.floats(-0.6, 0.6), st.floats(20, 620), st.floats(10, 120))
def test_turn_boxes_moves_a_face_where_the_camera_sees_it_after_the_turn(dyaw, u, w):
    """A face at bearing b (its box centre u) is at bearing b - dyaw after the camera turns
    by dyaw: turn_boxes agrees with projecting that bearing through the sensor's pinhole."""
    s = SensorModel("paper", 1, 1, fov=math.radians(60), detection_range=3.0, seed=0)
    box = np.array([[u - w / 2, 200.0, u + w / 2, 200.0 + w]])
    brg = math.atan((s.width / 2 - u) / s.focal)
    out = turn_boxes(box, dyaw, focal=s.focal, centre=s.width / 2)
    if abs(brg - dyaw) >= math.radians(85):
        np.testing.assert_array_equal(out, box)
        return
    cu = (out[0, 0] + out[0, 2]) / 2
    assert cu == pytest.approx(s.width / 2 - s.focal * math.tan(brg - dyaw), abs=1e-6)
    assert (out[0, 2] - out[0, 0]) == pytest.approx(w * math.cos(brg) / math.cos(brg - dyaw), rel=1e-9)
    assert (out[0, 1] + out[0, 3]) / 2 == pytest.approx(200.0 + w / 2, abs=1e-9)  # rows: the centre stays


@pytest.mark.parametrize("delay", ["none", None], ids=["instant", "method's delay"])
@pytest.mark.parametrize("key", ["a", "f"])
def test_with_a_perfect_camera_every_option_still_succeeds_without_flicker(key, delay):
    """An instant camera (``delay="none"``) decides in one change; with the method's delay the
    robots see their people at different times, so the selection may grow in steps, never flicker."""
    sc = paper_scenarios()[key]
    m = GAZESEL.replace(name="all", reporting=dataclasses.replace(GAZESEL.reporting, pose_average=5.0))
    o = run(sc, seed=0, noise=NOISE_FREE, method=m, delay=delay)
    assert o.success and o.flicker == 0 and o.selection_changes <= (1 if delay == "none" else sc.n_robots)
    assert o.time_to_first_correct is not None and o.time_to_first_correct <= 8.0  # the belief's time to be sure
