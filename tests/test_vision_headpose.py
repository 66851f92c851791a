"""Head pose: angle conventions, exact recovery of known poses, no mirror solutions, θ both ways,
and accuracy on real labelled faces (AFLW2000-3D, BIWI)."""

from __future__ import annotations

import importlib.util
import math
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gazesel.geometry import face_world_pose
from gazesel.vision.camera import PinholeCamera
from gazesel.vision.headpose import (
    _SFM_FACE_68,
    DEFAULT_MODEL,
    GAZR_MODEL,
    HEAD_MODELS,
    MEAN_FACE_INDICES,
    MEAN_FACE_MODEL,
    OPTICAL_TO_ROBOT,
    SFM_FACE_68,
    SFM_FACE_INDICES,
    SFM_FACE_MODEL,
    SFM_PITCH_TILT_DEG,
    HeadModel,
    HeadPose,
    HeadPoseEstimator,
    HeadPoseFailure,
    build_mean_face,
    euler_from_rotation,
    line_of_sight_rotation,
    rotation_from_euler,
    tilt_head_up,
)
from gazesel.vision.landmarks import MIRROR_68

pytest.importorskip("cv2")

CAM = PinholeCamera.from_fov(640, 480, math.radians(60.0))


def _landmarks(model: HeadModel, rot, t, cam=CAM, noise=0.0, rng=None):
    """68 landmarks whose model points project exactly (or with noise) under the pose."""
    px = cam.project((model.points / 1000.0) @ np.asarray(rot).T + t)
    if noise:
        px = px + rng.normal(0, noise, px.shape)
    lm = np.zeros((68, 2))
    w = model.weights
    for i in range(len(model)):
        idx = np.flatnonzero(w[i])
        lm[idx] = px[i]  # every landmark a model point averages sits at that point
    return lm


def _truth_theta(rot, t):
    f = OPTICAL_TO_ROBOT @ rot[:, 0]
    p = OPTICAL_TO_ROBOT @ t
    a = math.atan2(f[1], f[0]) - math.atan2(-p[1], -p[0])
    return math.atan2(math.sin(a), math.cos(a))


# -- conventions ----------------------------------------------------------------------------

@settings(max_examples=100)
@given(st.floats(-89, 89), st.floats(-89, 89), st.floats(-179, 179))
def test_euler_round_trip(yaw, pitch, roll):
    r = rotation_from_euler(*np.radians([yaw, pitch, roll]))
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0)
    np.testing.assert_allclose(np.degrees(euler_from_rotation(r)), [yaw, pitch, roll], atol=1e-8)


def test_frontal_head_faces_the_camera_and_angle_signs():
    r = rotation_from_euler(0, 0, 0)
    np.testing.assert_allclose(r[:, 0], [0, 0, -1], atol=1e-15)  # forward: toward the camera
    np.testing.assert_allclose(r[:, 1], [1, 0, 0], atol=1e-15)  # person's left: image right
    np.testing.assert_allclose(r[:, 2], [0, -1, 0], atol=1e-15)  # up: image up (y down)
    a = math.radians(20)
    assert rotation_from_euler(a, 0, 0)[0, 0] < 0  # yaw +: face turns toward the image's left
    assert rotation_from_euler(0, a, 0)[1, 0] < 0  # pitch +: head up
    assert rotation_from_euler(0, 0, a)[1, 1] > 0  # roll +: clockwise, the left side goes down


def test_builtin_models():
    assert DEFAULT_MODEL == "meanface" and HEAD_MODELS["gazr8"] is GAZR_MODEL
    np.testing.assert_array_equal(GAZR_MODEL.points[0], [0, 0, 0])  # sellion at the origin
    np.testing.assert_array_equal(GAZR_MODEL.points[7], [10, 0, -75])  # stomion
    assert GAZR_MODEL.weights[7, 62] == GAZR_MODEL.weights[7, 66] == 0.5
    assert len(MEAN_FACE_MODEL) == len(MEAN_FACE_INDICES) == 34
    p = dict(zip(MEAN_FACE_INDICES, MEAN_FACE_MODEL.points, strict=True))
    np.testing.assert_allclose(np.linalg.norm(p[45] - p[36]), 90.0, atol=0.5)  # eye corners ~90 mm apart
    np.testing.assert_allclose(p[36] * [1, -1, 1], p[45], atol=0.15)  # left-right symmetric
    assert p[30][0] > 0 > p[36][0] and p[8][2] < p[30][2] < p[27][2]  # nose forward, chin lowest
    assert HEAD_MODELS["sfm68"] is SFM_FACE_MODEL and len(SFM_FACE_MODEL) == len(SFM_FACE_INDICES) == 44
    assert 0 not in SFM_FACE_INDICES and 16 not in SFM_FACE_INDICES and 8 in SFM_FACE_INDICES  # no jaw contour


@pytest.mark.parametrize("shape", [_SFM_FACE_68, SFM_FACE_68], ids=["fitted", "tilted"])
def test_sfm68_constants_are_a_well_formed_head(shape):
    s = np.asarray(shape)
    assert s.shape == (68, 3)
    np.testing.assert_array_equal(s[27], [0, 0, 0])  # origin at the sellion
    assert np.linalg.norm(s[45] - s[36]) == pytest.approx(90.0, abs=0.1)  # 90 mm outer eye corners
    np.testing.assert_allclose(s[list(MIRROR_68)] * [1, -1, 1], s, atol=0.051)  # symmetric (0.1 mm rounding)
    mid = [27, 28, 29, 30, 33, 51, 57, 62, 66, 8]
    np.testing.assert_allclose(s[mid, 1], 0.0, atol=0.051)  # the midline in the symmetry plane y = 0
    # right-handed x forward, y left, z up: nose in front of the eyes, the left eye on +y, brows above the mouth
    assert s[30, 0] > s[[36, 39, 42, 45], 0].max() + 20
    assert s[45, 1] > 40 > -40 > s[36, 1]
    assert s[17:27, 2].mean() > s[27, 2] > s[30, 2] > s[48:68, 2].mean() > s[8, 2]
    assert np.linalg.det(np.stack([s[30] - s[27], s[45] - s[36], s[27] - s[8]])) > 0  # not the mirror shape


def test_sfm68_frame_rule_and_its_one_constant():
    """x is the normal of the fitted inner points' plane (benchmarks/fit_meanface.py); the shipped
    shape is the fitted one turned head-up by SFM_PITCH_TILT_DEG about y, and nothing else."""
    inner = _SFM_FACE_68[17:68] - _SFM_FACE_68[17:68].mean(axis=0)
    normal = np.linalg.svd(inner)[2][-1]
    assert abs(normal[0]) == pytest.approx(1.0, abs=1e-4) and abs(normal[1]) < 1e-3
    np.testing.assert_allclose(SFM_FACE_68, tilt_head_up(_SFM_FACE_68, math.radians(SFM_PITCH_TILT_DEG)), atol=1e-12)
    np.testing.assert_allclose(SFM_FACE_MODEL.points, SFM_FACE_68[list(SFM_FACE_INDICES)])
    up = tilt_head_up(np.array([[1.0, 0.0, 0.0]]), math.radians(10))[0]
    assert up[2] > 0 and up == pytest.approx([math.cos(math.radians(10)), 0, math.sin(math.radians(10))])


def test_line_of_sight_rotation():
    rng = np.random.default_rng(3)
    for _ in range(20):
        p = np.array([rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(0.5, 3)])
        q = line_of_sight_rotation(np.eye(3), p)
        np.testing.assert_allclose(q @ q.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(q) == pytest.approx(1.0)
        np.testing.assert_allclose(q @ (p / np.linalg.norm(p)), [0, 0, 1], atol=1e-12)  # the ray -> optical axis
        axis = np.cross(p, [0, 0, 1])
        np.testing.assert_allclose(q @ axis, axis, atol=1e-12)  # the smallest such rotation
    rot = rotation_from_euler(0.3, 0.1, -0.2)
    np.testing.assert_array_equal(line_of_sight_rotation(rot, [0, 0, 2.0]), rot)  # on the axis: unchanged
    with pytest.raises(ValueError, match="in front of the camera"):
        line_of_sight_rotation(rot, [0, 0, -1.0])


def test_sight_angles_of_a_face_looking_at_the_camera_are_zero():
    """Off the optical axis, a face turned straight at the camera has camera-frame yaw and pitch
    (the viewing angle) but line-of-sight yaw and pitch zero: what a benchmark label says."""
    m = MEAN_FACE_MODEL
    centroid = m.points.mean(axis=0) / 1000.0
    for t in ([0.6, 0.0, 1.5], [0.0, -0.4, 1.2], [-0.5, 0.3, 2.0]):
        c = np.array(t)
        look = -c / np.linalg.norm(c)  # forward axis: toward the camera
        rot = line_of_sight_rotation(np.eye(3), c).T @ rotation_from_euler(0, 0, 0)
        np.testing.assert_allclose(rot[:, 0], look, atol=1e-12)
        trans = c - rot @ centroid  # the model's centroid on that ray
        sight = HeadPoseEstimator(CAM).estimate(_landmarks(m, rot, trans))
        camera = HeadPoseEstimator(CAM, angles="camera").estimate(_landmarks(m, rot, trans))
        assert sight.angles == "sight" and camera.angles == "camera"
        assert sight.yaw == pytest.approx(0.0, abs=1e-6) and sight.pitch == pytest.approx(0.0, abs=1e-6)
        assert max(abs(camera.yaw), abs(camera.pitch)) > math.radians(10)
        assert camera.sight_angles == pytest.approx((sight.yaw, sight.pitch, sight.roll), abs=1e-9)
        assert sight.camera_angles == pytest.approx((camera.yaw, camera.pitch, camera.roll), abs=1e-9)
        np.testing.assert_allclose(sight.rotation, camera.rotation)  # the choice changes the angles only
        assert sight.theta == camera.theta


def test_build_mean_face_symmetrises_and_scales():
    from gazesel.vision.landmarks import MIRROR_68

    rng = np.random.default_rng(0)
    raw = rng.normal(0, 30, (68, 3))
    base = (raw + raw[list(MIRROR_68)] * [1, -1, 1]) / 2  # a symmetric face
    base -= base[27]
    base *= 90.0 / np.linalg.norm(base[45] - base[36])
    shift = np.array([5.0, -3.0, 2.0])
    m = build_mean_face(np.stack([base * 2.0 + shift, base * 0.5]), eye_distance_mm=90.0)
    np.testing.assert_allclose(m, base, atol=1e-9)  # position and size removed, symmetric kept
    asym = build_mean_face(raw[None])
    np.testing.assert_allclose(asym[list(MIRROR_68)] * [1, -1, 1], asym, atol=1e-9)  # mirrored in
    with pytest.raises(ValueError, match=r"shapes: expected shape \(n, 68, 3\)"):
        build_mean_face(np.zeros((68, 3)))


# -- exact recovery -----------------------------------------------------------------------------

@pytest.mark.parametrize("model", ["meanface", "gazr8", "sfm68"])
@pytest.mark.parametrize("solver", ["sqpnp", "iterative"])
def test_recovers_known_poses_exactly(model, solver):
    rng = np.random.default_rng(7)
    est = HeadPoseEstimator(CAM, model, solver=solver, angles="camera")
    sight_est = HeadPoseEstimator(CAM, model, solver=solver)
    m = HEAD_MODELS[model]
    for _ in range(25):
        ang = np.radians([rng.uniform(-50, 50), rng.uniform(-25, 25), rng.uniform(-20, 20)])
        rot = rotation_from_euler(*ang)
        t = np.array([rng.uniform(-0.3, 0.3), rng.uniform(-0.2, 0.2), rng.uniform(0.8, 2.5)])
        pose = est.estimate(_landmarks(m, rot, t))
        assert pose and isinstance(pose, HeadPose)
        np.testing.assert_allclose(pose.rotation, rot, atol=1e-5)
        np.testing.assert_allclose(pose.translation, t, atol=1e-5)
        np.testing.assert_allclose([pose.yaw, pose.pitch, pose.roll], ang, atol=1e-5)
        sight = sight_est.estimate(_landmarks(m, rot, t))
        centre = rot @ (m.points.mean(axis=0) / 1000.0) + t
        np.testing.assert_allclose([sight.yaw, sight.pitch, sight.roll],
                                   euler_from_rotation(line_of_sight_rotation(rot, centre)), atol=1e-5)
        assert (pose.dx, pose.dy) == pytest.approx((t[2], -t[0]), abs=1e-5)  # robot frame: x forward, y left
        assert pose.distance == pytest.approx(float(np.linalg.norm(t)), abs=1e-5)
        assert pose.theta == pose.theta_exact == pytest.approx(_truth_theta(rot, t), abs=1e-5)
        assert pose.reprojection_error < 1e-3
        with pytest.raises(ValueError):
            pose.rotation[0, 0] = 1.0  # results are read-only


def test_theta_agrees_with_geometry_eq3():
    """face_world_pose(robot, dx, dy, theta) must give the head's true gaze direction."""
    rng = np.random.default_rng(11)
    est = HeadPoseEstimator(CAM)
    for _ in range(20):
        rot = rotation_from_euler(*np.radians([rng.uniform(-60, 60), rng.uniform(-15, 15), rng.uniform(-10, 10)]))
        t = np.array([rng.uniform(-0.5, 0.5), rng.uniform(-0.2, 0.2), rng.uniform(1, 3)])
        pose = est.estimate(_landmarks(MEAN_FACE_MODEL, rot, t))
        robot = np.array([1.0, -2.0, 0.7])
        world = face_world_pose(robot, pose.dx, pose.dy, pose.theta)
        f = OPTICAL_TO_ROBOT @ rot[:, 0]
        true_yaw = 0.7 + math.atan2(f[1], f[0])
        assert math.cos(world[2] - true_yaw) == pytest.approx(1.0, abs=1e-9)


def test_looking_at_the_camera_is_theta_zero_and_turning_left_is_positive():
    est = HeadPoseEstimator(CAM)
    t = np.array([0.4, 0.0, 1.5])  # to the camera's right
    look = -t / np.linalg.norm(t)  # forward axis toward the camera
    yaw_to_camera = math.atan2(-look[0], -look[2])
    pose = est.estimate(_landmarks(MEAN_FACE_MODEL, rotation_from_euler(yaw_to_camera, 0, 0), t))
    assert pose.theta == pytest.approx(0.0, abs=1e-6)
    turned = est.estimate(_landmarks(MEAN_FACE_MODEL, rotation_from_euler(yaw_to_camera - 0.3, 0, 0), t))
    # yaw - 0.3: the face turns toward the image's right = its own left = counter-clockwise from above
    assert turned.theta == pytest.approx(0.3, abs=1e-6)


def test_paper_theta_matches_exact_on_axis_and_errs_off_axis():
    est = HeadPoseEstimator(CAM, theta="paper")
    rot = rotation_from_euler(math.radians(30), 0, 0)
    on_axis = est.estimate(_landmarks(MEAN_FACE_MODEL, rot, np.array([0.0, 0.0, 1.5])))
    assert on_axis.theta == on_axis.theta_paper
    assert on_axis.theta_paper == pytest.approx(on_axis.theta_exact, abs=math.radians(0.5))
    t = np.array([0.9, 0.0, 1.5])  # 31 deg off the optical axis
    off = est.estimate(_landmarks(MEAN_FACE_MODEL, rot, t))
    assert off.theta_exact == pytest.approx(_truth_theta(rot, t), abs=1e-6)
    # re-centring is a small-angle approximation: it keeps most of the off-axis angle
    assert off.theta_paper is not None
    assert abs(off.theta_paper - _truth_theta(rot, t)) < math.radians(10)
    assert abs(off.theta_paper - off.theta_exact) > math.radians(0.5)


def test_robot_from_camera_extrinsics():
    mount = np.eye(4)
    mount[:3, :3] = OPTICAL_TO_ROBOT
    mount[:3, 3] = [0.1, 0.0, 0.3]  # camera 10 cm ahead of the robot origin, 30 cm up
    rot, t = rotation_from_euler(0.2, 0.0, 0.0), np.array([0.2, 0.0, 1.2])
    lm = _landmarks(MEAN_FACE_MODEL, rot, t)
    a = HeadPoseEstimator(CAM).estimate(lm)
    b = HeadPoseEstimator(CAM, robot_from_camera=mount).estimate(lm)
    assert b.dx == pytest.approx(a.dx + 0.1) and b.dy == pytest.approx(a.dy)
    f = OPTICAL_TO_ROBOT @ rot[:, 0]
    p = OPTICAL_TO_ROBOT @ t + [0.1, 0, 0.3]
    expected = math.atan2(f[1], f[0]) - math.atan2(-p[1], -p[0])
    assert b.theta == pytest.approx(math.atan2(math.sin(expected), math.cos(expected)), abs=1e-6)
    bad = np.eye(4)
    bad[0, 0] = 2
    with pytest.raises(ValueError, match="robot_from_camera: the upper-left 3x3 block is not a rotation"):
        HeadPoseEstimator(CAM, robot_from_camera=bad)


def test_distortion_is_modelled():
    cam = PinholeCamera(500.0, 500.0, 320.0, 240.0, np.array([-0.3, 0.1, 0.0, 0.0, 0.0]), 640, 480)
    rot, t = rotation_from_euler(0.3, -0.1, 0.05), np.array([0.35, -0.15, 1.2])
    pose = HeadPoseEstimator(cam).estimate(_landmarks(MEAN_FACE_MODEL, rot, t, cam=cam))
    np.testing.assert_allclose(pose.translation, t, atol=1e-4)
    assert pose.theta_paper is not None


# -- failure and mirror solutions ------------------------------------------------------------------

@pytest.mark.parametrize("model", [MEAN_FACE_MODEL, SFM_FACE_MODEL], ids=["meanface", "sfm68"])
def test_never_a_mirror_solution_under_noise(model):
    rng = np.random.default_rng(5)
    for solver in ("sqpnp", "iterative"):
        est = HeadPoseEstimator(CAM, model, solver=solver, angles="camera")
        ok = 0
        for _ in range(60):
            rot = rotation_from_euler(*np.radians([rng.uniform(-70, 70), rng.uniform(-30, 30), rng.uniform(-20, 20)]))
            t = np.array([rng.uniform(-0.6, 0.6), rng.uniform(-0.3, 0.3), rng.uniform(1.5, 4.0)])  # small faces
            pose = est.estimate(_landmarks(model, rot, t, noise=1.5, rng=rng))
            if not pose:
                continue
            pts = (model.points / 1000) @ pose.rotation.T + pose.translation
            assert np.all(pts[:, 2] > 0)
            assert pose.forward @ -pose.translation > 0  # the face is turned toward the camera
            assert abs(pose.theta) < math.radians(100)
            truth = np.degrees(euler_from_rotation(rot))
            assert abs(pose.yaw_deg - truth[0]) < 25  # noisy small faces, but never the mirrored yaw
            ok += 1
        assert ok >= 50


def test_failure_is_falsy_and_has_no_numbers():
    est = HeadPoseEstimator(CAM)
    rng = np.random.default_rng(2)
    lm = rng.uniform(0, 640, (68, 2))  # no face
    pose = est.estimate(lm)
    assert not pose and isinstance(pose, HeadPoseFailure) and pose.reason
    with pytest.raises(AttributeError, match="a failed head-pose estimate has no 'yaw'"):
        pose.yaw  # noqa: B018 - the attribute access itself must raise
    degenerate = est.estimate(np.full((68, 2), 100.0))
    assert not degenerate


def test_iterative_is_seeded_by_the_previous_pose():
    est = HeadPoseEstimator(CAM, solver="iterative")
    rot, t = rotation_from_euler(0.5, 0.1, 0.0), np.array([0.1, 0.0, 1.0])
    first = est.estimate(_landmarks(MEAN_FACE_MODEL, rot, t))
    assert isinstance(first, HeadPose), first
    rot2 = rotation_from_euler(0.55, 0.1, 0.0)
    second = est.estimate(_landmarks(MEAN_FACE_MODEL, rot2, t), previous=first)
    np.testing.assert_allclose(second.rotation, rot2, atol=1e-5)
    with pytest.raises(TypeError, match="previous"):
        est.estimate(_landmarks(MEAN_FACE_MODEL, rot2, t), previous="x")  # type: ignore[arg-type]  # the wrong type is the point of the test


def test_input_checks():
    with pytest.raises(TypeError, match="camera: expected a PinholeCamera"):
        HeadPoseEstimator("cam")  # type: ignore[arg-type]  # the wrong type is the point of the test
    with pytest.raises(ValueError, match="model: expected a HeadModel or one of"):
        HeadPoseEstimator(CAM, "nope")
    with pytest.raises(ValueError, match="solver"):
        HeadPoseEstimator(CAM, solver="epnp")
    with pytest.raises(ValueError, match="theta"):
        HeadPoseEstimator(CAM, theta="both")
    with pytest.raises(ValueError, match="angles: expected 'sight' or 'camera', got 'view'"):
        HeadPoseEstimator(CAM, angles="view")
    est = HeadPoseEstimator(CAM)
    with pytest.raises(ValueError, match=r"one face, shape \(68, 2\)"):
        est.estimate(np.zeros((2, 68, 2)))
    with pytest.raises(ValueError, match="finite"):
        est.estimate(np.full((68, 2), np.nan))
    lm = _landmarks(MEAN_FACE_MODEL, rotation_from_euler(0, 0, 0), np.array([0, 0, 1.0]))
    before = lm.copy()
    assert len(est.estimate_many(np.stack([lm, lm]))) == 2
    np.testing.assert_array_equal(lm, before)


# -- real data ---------------------------------------------------------------------------------------

def _benchmark():
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "accuracy.py"
    spec = importlib.util.spec_from_file_location("gazesel_accuracy_benchmark", path)
    assert spec is not None and spec.loader is not None, path
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look their module up
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def aflw(shared_data):
    bench = _benchmark()
    return bench, bench.load_aflw(shared_data)


def _aflw_errors(bench, test, model_for, los=True):
    err = []
    for f in test:
        model = model_for(f)
        p = HeadPoseEstimator(bench.aflw_camera(f), model, angles="sight" if los else "camera").estimate(f.landmarks)
        assert p, f"{f.name}: {p!r}"
        err.append(np.abs([p.yaw_deg - f.yaw, p.pitch_deg - f.pitch, p.roll_deg - f.roll]))
    return np.mean(err, axis=0)


@pytest.mark.data
@pytest.mark.slow
def test_aflw_accuracy_held_out(aflw):
    """The issue's targets on the detected AFLW faces with |yaw| <= 60 (f = image width, SQPnP,
    line-of-sight angles): the mean face refitted without each test image (docs/accuracy.md:
    yaw 1.94, pitch 3.23, roll 0.83) and the shipped constants; the paper's 8 points miss pitch."""
    bench, faces = aflw
    test = [f for f in faces if f.landmarks is not None and f.usual and abs(f.yaw) <= 60]
    assert len(test) >= 20

    def held_out(f):
        mean = bench.fit_mean_face([g for g in faces if g.name != f.name], line_of_sight=True)
        return HeadModel.from_indices("meanface", mean[list(MEAN_FACE_INDICES)], MEAN_FACE_INDICES)

    yaw, pitch, roll = _aflw_errors(bench, test, held_out)
    assert yaw <= 2.0 and pitch <= 4.0 and roll <= 1.5
    yaw, pitch, roll = _aflw_errors(bench, test, lambda f: MEAN_FACE_MODEL)
    assert yaw <= 2.0 and pitch <= 4.0 and roll <= 1.5
    gazr = _aflw_errors(bench, test, lambda f: GAZR_MODEL)
    assert gazr[1] > 4.0  # 4.4 deg


@pytest.mark.data
@pytest.mark.slow
def test_aflw_sfm68_independent_model(aflw):
    """sfm68 comes from other images (rows 64.. of the 3DDFA annotations); with its pitch constant
    refitted without each test image it measures yaw 2.02, pitch 4.83, roll 0.87 (docs/accuracy.md):
    close to the targets on yaw and roll, not on pitch, which is why it is not the default."""
    bench, faces = aflw
    test = [f for f in faces if f.landmarks is not None and f.usual and abs(f.yaw) <= 60]

    def held_out(f):
        shape = bench.calibrate_tilt(_SFM_FACE_68, [g for g in faces if g.name != f.name], SFM_FACE_INDICES,
                                     line_of_sight=True)[0]
        return HeadModel.from_indices("sfm68", shape[list(SFM_FACE_INDICES)], SFM_FACE_INDICES)

    yaw, pitch, roll = _aflw_errors(bench, test, held_out)
    assert yaw <= 2.1 and roll <= 1.5 and 4.0 < pitch <= 5.5


@pytest.mark.data
@pytest.mark.slow
def test_fit_meanface_regenerates_the_shipped_sfm68(shared_data):
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "fit_meanface.py"
    spec = importlib.util.spec_from_file_location("gazesel_fit_meanface", path)
    assert spec is not None and spec.loader is not None, path
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    res = mod.fit(shared_data)
    assert res["views"] == 2 * (2000 - 64) and not np.any(np.isnan(res["model"]))
    np.testing.assert_allclose(res["model"], _SFM_FACE_68, atol=0.05 + 1e-9)  # the printed 0.1 mm table


@pytest.mark.data
@pytest.mark.slow
def test_aflw_label_signs(aflw):
    """Estimates correlate positively with each label: the sign conventions match the data."""
    _, faces = aflw
    est, lab = [], []
    for f in faces:
        if f.landmarks is None or not f.usual:
            continue
        h, w = f.image.shape[:2]
        p = HeadPoseEstimator(PinholeCamera(w, w, (w - 1) / 2, (h - 1) / 2)).estimate(f.landmarks)
        est.append([p.yaw_deg, p.pitch_deg, p.roll_deg])
        lab.append(f.labels)
    est_a, lab_a = np.array(est), np.array(lab)
    for k in range(3):
        assert np.corrcoef(est_a[:, k], lab_a[:, k])[0, 1] > 0.6  # 0.73 to 0.97 here; a flipped sign gives < 0


@pytest.mark.data
def test_biwi_frame(shared_data):
    bench = _benchmark()
    from gazesel.vision.detect import HogFaceDetector
    from gazesel.vision.landmarks import LandmarkDetector

    biwi = bench.load_biwi(shared_data, HogFaceDetector(1), LandmarkDetector())
    assert biwi is not None and biwi["landmarks"] is not None
    assert (biwi["yaw"], biwi["pitch"], biwi["roll"]) == pytest.approx((3.29, 7.61, -1.57), abs=0.01)  # SOURCES.md
    pose = HeadPoseEstimator(biwi["camera"], angles="camera").estimate(biwi["landmarks"])  # camera-frame labels
    assert pose
    assert abs(pose.yaw_deg - biwi["yaw"]) < 3 and abs(pose.pitch_deg - biwi["pitch"]) < 5
    assert abs(pose.roll_deg - biwi["roll"]) < 2
    assert 0.75 < pose.translation[2] < 1.0  # head centre labelled at 0.87 m
    assert abs(math.degrees(pose.theta - biwi["theta"])) < 3


def test_headpose_docstring_documents_every_field_and_its_unit():
    import dataclasses
    import inspect

    from gazesel.vision.headpose import HeadPose

    doc = inspect.getdoc(HeadPose)
    assert doc is not None
    for f in dataclasses.fields(HeadPose):
        if f.name in ("angles", "line_of_sight", "theta_exact", "theta_paper"):
            assert f.name in doc, f.name
        else:
            assert f"``{f.name}``" in doc, f.name
    for unit in ("(m)", "(rad", "pixels", "REP-103", "counter-clockwise"):
        assert unit in doc, unit
    for name in ("yaw_deg", "pitch_deg", "roll_deg", "theta_deg"):
        prop_doc = inspect.getdoc(getattr(HeadPose, name))
        assert prop_doc is not None and "degrees" in prop_doc, name
