"""The simulated camera: its measured error statistics match its calibration (paper IV-B, IV-D)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gazesel.geometry import face_world_pose, wrap_angle
from gazesel.sim import MEASURED_NOISE, PAPER_NOISE, NoiseModel, SensorModel, get_noise
from gazesel.sim.sensor import identity_frame_success, mean_radial_error

FOV = math.radians(60.0)


def _ring(n_people: int, distance: float = 1.5, spread: float = 0.4) -> np.ndarray:
    """People at ``distance`` in front of a robot at the origin, all facing it."""
    b = np.linspace(-spread, spread, n_people)
    return np.column_stack([distance * np.cos(b), distance * np.sin(b), b + math.pi])


def _collect(noise, n_r=8, n_p=8, frames=150, dt=20.0, seed=1, distance=1.5):
    """Position and world-yaw errors of every true detection."""
    s = SensorModel(noise, n_r, n_p, fov=FOV, detection_range=2.0, seed=seed)
    faces = _ring(n_p, distance)
    pose = np.zeros(3)
    pos_err, yaw_err, pairs = [], [], []
    for k in range(frames):
        for r in range(n_r):
            o = s.observe(r, pose, faces, k * dt)
            real = o.truth >= 0
            j = o.truth[real]
            world = face_world_pose(pose, o.dx[real], o.dy[real], o.theta[real])
            pos_err.append(np.hypot(world[:, 0] - faces[j, 0], world[:, 1] - faces[j, 1]))
            yaw_err.append(wrap_angle(world[:, 2] - faces[j, 2]))
            pairs.append(r * n_p + j)
    return np.concatenate(pos_err), np.concatenate(yaw_err), np.concatenate(pairs)


def test_mean_radial_error_formula():
    assert mean_radial_error(1.0, 1.0) == pytest.approx(math.sqrt(math.pi / 2))
    assert mean_radial_error(2.0, 0.0) == pytest.approx(2.0 * math.sqrt(2 / math.pi))  # half-normal
    rng = np.random.default_rng(0)
    x = rng.standard_normal((2, 400_000))
    mc = np.mean(np.hypot(2.0 * x[0], 0.7 * x[1]))
    assert mean_radial_error(2.0, 0.7) == pytest.approx(mc, rel=5e-3)
    assert mean_radial_error(0.7, 2.0) == mean_radial_error(2.0, 0.7)


@pytest.mark.parametrize("noise", [PAPER_NOISE, MEASURED_NOISE], ids=["paper", "measured"])
def test_location_and_angle_errors_match_the_calibration(noise):
    pos, yaw, _ = _collect(noise)
    assert pos.size > 8000
    # the paper: mean face location error 17.68 cm, mean angle error 12 degrees (IV-B)
    assert pos.mean() == pytest.approx(noise.location_error, rel=0.03)
    assert np.abs(yaw).mean() == pytest.approx(noise.angle_error, rel=0.03)
    assert abs(np.median(yaw)) < 0.05 * noise.angle_error  # unbiased on average over people


def test_the_paper_preset_has_the_papers_numbers():
    assert PAPER_NOISE.location_error == pytest.approx(0.1768)
    assert math.degrees(PAPER_NOISE.angle_error) == pytest.approx(12.0)
    assert PAPER_NOISE.identity_success == pytest.approx(0.83)
    assert "PLACEHOLDER" in MEASURED_NOISE.source  # docs/accuracy.md had no numbers yet
    assert get_noise("paper") is PAPER_NOISE and get_noise("measured") is MEASURED_NOISE
    with pytest.raises(ValueError, match="noise"):
        get_noise("perfect")


def test_position_error_grows_with_distance():
    near, _, _ = _collect(PAPER_NOISE, n_r=4, n_p=4, frames=120, distance=0.75)
    far, _, _ = _collect(PAPER_NOISE, n_r=4, n_p=4, frames=120, distance=1.5)
    assert near.mean() == pytest.approx(far.mean() / 2, rel=0.08)


def _ar1_mean_var(phi: float, n: int) -> float:
    """Variance of the mean of n consecutive samples of a unit stationary AR(1)."""
    return (1.0 / n) * ((1 + phi) / (1 - phi) - 2 * phi * (1 - phi**n) / (n * (1 - phi) ** 2))


def test_errors_are_correlated_in_time_so_averaging_frames_does_not_remove_them():
    """A camera's error drifts: the mean of 10 s of frames keeps the AR(1) bias."""
    dt, n = 0.1, 100
    nz = PAPER_NOISE.with_(p_miss=0.0, false_positive_rate=0.0)
    n_r, n_p = 5, 10
    s = SensorModel(nz, n_r, n_p, fov=FOV, detection_range=2.0, seed=3)
    faces = _ring(n_p)
    pose = np.zeros(3)
    means = []
    for block in range(6):  # independent-ish blocks: 60 s apart
        errs = np.zeros((n_r, n_p, n))
        for k in range(n):
            t = block * 60.0 + k * dt
            for r in range(n_r):
                o = s.observe(r, pose, faces, t)
                world = face_world_pose(pose, o.dx, o.dy, o.theta)
                errs[r, o.truth, k] = wrap_angle(world[:, 2] - faces[o.truth, 2])
        means.append(errs.mean(axis=2).ravel())
    got = np.std(np.concatenate(means))
    rho, phi = nz.correlated_fraction, math.exp(-dt / nz.correlation_time)
    expected = nz.sigma_angle * math.sqrt(rho * _ar1_mean_var(phi, n) + (1 - rho) / n)
    white_only = nz.sigma_angle / math.sqrt(n)
    assert got == pytest.approx(expected, rel=0.15)
    assert got > 4 * white_only


def test_detection_follows_field_of_view_range_and_face_angle():
    nz = PAPER_NOISE.with_(false_positive_rate=0.0)
    s = SensorModel(nz, 1, 4, fov=FOV, detection_range=2.0, seed=0)
    faces = np.array([
        [1.0, 0.0, math.pi],  # in front, facing the camera: detected 98% of frames
        [-1.0, 0.0, 0.0],  # behind the camera, facing it
        [2.5, 0.0, math.pi],  # beyond the range
        [1.0, 0.3, math.pi / 2 + math.atan2(-0.3, -1.0) + math.pi / 2],  # turned 90 degrees away
    ])
    seen = np.zeros(4)
    n = 2000
    for k in range(n):
        o = s.observe(0, [0, 0, 0], faces, k * 0.1)
        seen[o.truth] += 1
    assert seen[0] / n == pytest.approx(1 - nz.p_miss, abs=0.01)
    assert seen[1:].tolist() == [0, 0, 0]


def test_false_positives_appear_at_the_configured_rate_and_are_marked():
    nz = PAPER_NOISE.with_(false_positive_rate=0.2)
    s = SensorModel(nz, 1, 1, fov=FOV, detection_range=2.0, seed=0)
    far = np.array([[10.0, 0.0, math.pi]])  # nobody in view
    n_fp = 0
    n = 3000
    for k in range(n):
        o = s.observe(0, [0, 0, 0], far, k * 0.1)
        assert np.all(o.truth == -1)
        assert np.all(o.dx > 0)
        assert np.all((o.boxes[:, 0] >= 0) & (o.boxes[:, 2] <= s.width + 10))
        n_fp += len(o)
    # each lives 1.5 frames on average: 0.2 new per frame -> 0.3 present per frame
    assert n_fp / n == pytest.approx(0.3, rel=0.12)


def test_boxes_follow_the_pinhole_camera():
    nz = PAPER_NOISE.with_(pixel_jitter=0.0, p_miss=0.0, false_positive_rate=0.0)
    s = SensorModel(nz, 1, 2, fov=FOV, detection_range=3.0, seed=0)
    faces = np.array([[2.0, 0.0, math.pi], [1.0, 0.5, math.pi]])
    o = s.observe(0, [0, 0, 0], faces, 0.0)
    order = np.argsort(o.truth)
    b = o.boxes[order]
    f = 320 / math.tan(math.radians(30))
    assert (b[0, 0] + b[0, 2]) / 2 == pytest.approx(320.0)  # straight ahead: image centre
    assert b[0, 2] - b[0, 0] == pytest.approx(f * 0.16 / 2.0)  # width = f * face width / depth
    assert (b[1, 0] + b[1, 2]) / 2 == pytest.approx(320 - f * 0.5)  # to the left: smaller u


@pytest.mark.slow
def test_identity_votes_match_the_papers_83_percent_frame_success_through_the_real_tracker():
    # Table VIII: all three identities right in 83% of the frames (the tracker's output),
    # three rounds of two minutes as in IV-D
    assert identity_frame_success(PAPER_NOISE, seed=0) == pytest.approx(0.83, abs=0.02)
    assert identity_frame_success(PAPER_NOISE, seed=5, rounds=1, seconds=60) == pytest.approx(0.83, abs=0.04)


@pytest.mark.slow
def test_the_measured_preset_is_calibrated_the_same_way():
    success = identity_frame_success(MEASURED_NOISE, seed=0, rounds=2, seconds=60)
    assert success == pytest.approx(MEASURED_NOISE.identity_success, abs=0.03)


def test_same_seed_same_frames_and_inputs_are_not_modified():
    faces = _ring(3)
    keep = faces.copy()
    pose = np.array([0.1, -0.2, 0.05])
    keep_pose = pose.copy()
    a = SensorModel("paper", 2, 3, fov=FOV, detection_range=2.0, seed=7)
    b = SensorModel("paper", 2, 3, fov=FOV, detection_range=2.0, seed=7)
    c = SensorModel("paper", 2, 3, fov=FOV, detection_range=2.0, seed=8)
    differ = False
    for k in range(20):
        oa, ob, oc = (m.observe(k % 2, pose, faces, k * 0.1) for m in (a, b, c))
        for name in ("boxes", "dx", "dy", "theta", "votes", "truth"):
            assert np.array_equal(getattr(oa, name), getattr(ob, name))
        differ |= len(oa) != len(oc) or not np.allclose(oa.dx[: len(oc)], oc.dx[: len(oa)])
    assert differ
    assert np.array_equal(faces, keep) and np.array_equal(pose, keep_pose)


def test_observe_rejects_bad_input():
    s = SensorModel("paper", 2, 3, fov=FOV, detection_range=2.0)
    faces = _ring(3)
    with pytest.raises(ValueError, match="robot"):
        s.observe(2, [0, 0, 0], faces, 0.0)
    with pytest.raises(ValueError, match="faces"):
        s.observe(0, [0, 0, 0], faces[:2], 0.0)
    with pytest.raises(ValueError, match="robot_pose"):
        s.observe(0, [0, 0], faces, 0.0)
    s.observe(0, [0, 0, 0], faces, 1.0)
    with pytest.raises(ValueError, match="after the previous frame"):
        s.observe(0, [0, 0, 0], faces, 0.5)
    with pytest.raises(ValueError, match="fov"):
        SensorModel("paper", 1, 1, fov=math.pi, detection_range=2.0)
    with pytest.raises(ValueError, match="n_people"):
        SensorModel("paper", 1, 0, fov=FOV, detection_range=2.0)


def test_noise_model_validates_its_numbers():
    with pytest.raises(ValueError, match="p_miss"):
        PAPER_NOISE.with_(p_miss=1.0)
    with pytest.raises(ValueError, match="vote_accuracy"):
        PAPER_NOISE.with_(vote_accuracy=1.5)
    with pytest.raises(ValueError, match="location_error"):
        PAPER_NOISE.with_(location_error=-0.1)
    with pytest.raises(ValueError, match="max_face_angle"):
        PAPER_NOISE.with_(max_face_angle=0.1)
    with pytest.raises(TypeError, match="correlation_time"):
        PAPER_NOISE.with_(correlation_time="3")
    assert isinstance(PAPER_NOISE.with_(p_miss=0.0), NoiseModel)


def test_a_noise_free_camera_reports_the_truth():
    nz = PAPER_NOISE.with_(location_error=0.0, angle_error=0.0, vote_accuracy=1.0, vote_unknown=0.0, p_miss=0.0,
                     false_positive_rate=0.0, pixel_jitter=0.0)
    s = SensorModel(nz, 1, 3, fov=FOV, detection_range=2.0)
    faces = _ring(3) + np.array([0.0, 0.0, 0.2])  # not quite facing the camera
    o = s.observe(0, [0, 0, 0], faces, 0.0)
    world = face_world_pose([0, 0, 0], o.dx, o.dy, o.theta)
    assert world == pytest.approx(np.column_stack([faces[o.truth, :2], wrap_angle(faces[o.truth, 2])]))
    assert o.votes.tolist() == o.truth.tolist()
