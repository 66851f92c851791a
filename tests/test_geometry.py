"""Geometry (Eqs 1-3, 5-7) against the independent reference, properties and edges."""

from __future__ import annotations

import math
from collections.abc import Callable
from decimal import Decimal
from fractions import Fraction
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gazesel.geometry import Pose2D, bearing, face_world_pose, gaze_offset, relative_position, wrap_angle

import paper_reference as ref

coord = st.floats(-50.0, 50.0, allow_nan=False)
angle = st.floats(-20.0, 20.0, allow_nan=False)  # radians, several turns
pose = st.tuples(coord, coord, angle)


def angdiff(a, b):
    return np.abs(np.angle(np.exp(1j * (np.asarray(a) - np.asarray(b)))))


# ---------------------------------------------------------------- wrap_angle

# pi to 60 digits: the exact reference for how far a wrapped angle is from the true one
_PI = Fraction(Decimal("3.14159265358979323846264338327950288419716939937510582097494"))
_TWO_PI = 2 * _PI


def exact_error(w, a):
    """|w - a| modulo 2 pi, in exact arithmetic (w and a are floats)."""
    d = (Fraction(float(w)) - Fraction(float(a))) % _TWO_PI
    return float(min(d, _TWO_PI - d))


def ulp_bound(a):
    """What wrapping a float *a* may cost: rounding ``pi - a`` (half an ulp of ``a``), the
    period being float(2 pi) rather than 2 pi (2.45e-16 per turn) and the final ``pi - r``."""
    return math.ulp(a) / 2 + (abs(a) / (2 * math.pi) + 1) * 2.5e-16 + math.ulp(math.pi)


# The two ways in: a Python or numpy float takes a scalar path, everything else the array
# path; both must give the same bits.
WRAPS: list[tuple[str, Callable[[float], Any]]] = [
    ("float", lambda a: wrap_angle(float(a))),
    ("np.float64", lambda a: wrap_angle(np.float64(a))),
    ("0-d array", lambda a: wrap_angle(np.array(a))),
    ("(1,) array", lambda a: wrap_angle(np.array([a]))[0]),
    ("nested list", lambda a: wrap_angle([[a]])[0, 0]),
]
PATHS = [pytest.param(wrap, id=name) for name, wrap in WRAPS]
any_float = st.floats(-1e300, 1e300, allow_nan=False, allow_infinity=False)
near_odd_pi = st.builds(lambda k, e: (2 * k + 1) * math.pi + e,
                        st.integers(-10**6, 10**6), st.floats(-1e-9, 1e-9))


@pytest.mark.parametrize("wrap", PATHS)
def test_wrap_interval_ends(wrap):
    assert wrap(np.pi) == np.pi
    assert wrap(-np.pi) == np.pi  # the open end maps to the closed one
    assert wrap(3 * np.pi) == np.pi
    assert wrap(-3 * np.pi) == np.pi
    assert wrap(0.0) == 0.0
    assert wrap(2 * np.pi) == 0.0
    hair = np.nextafter(-np.pi, 0.0)  # a hair inside the open end
    assert wrap(hair) == hair
    inside = np.nextafter(np.pi, 0.0)  # a hair inside the closed end
    assert wrap(inside) == inside
    # a hair past pi is the same direction as a hair inside -pi; either end is one ulp away
    past = np.nextafter(np.pi, 4.0)
    w = wrap(past)
    assert -np.pi < w <= np.pi
    assert exact_error(w, past) <= ulp_bound(past)
    beyond = np.nextafter(-np.pi, -4.0)  # a hair past -pi: just below pi
    w = wrap(beyond)
    assert -np.pi < w <= np.pi and w == pytest.approx(np.pi, abs=1e-15)
    assert wrap(past + 0.25) == pytest.approx(-np.pi + 0.25, abs=1e-15)


@pytest.mark.parametrize("wrap", PATHS)
def test_wrap_tiny_negative_does_not_land_on_minus_pi(wrap):
    # np.mod(pi - a, 2 pi) rounds up to 2 pi for some a just above pi; the result must stay in (-pi, pi]
    for k in range(-3, 4):
        for e in (1e-17, 2e-16, 4e-16, 1e-15):
            w = wrap(np.pi + e + 2 * np.pi * k)
            assert -np.pi < w <= np.pi


@given(st.one_of(any_float, near_odd_pi))
def test_wrap_in_interval_and_exact_to_the_ulp(a):
    w = wrap_angle(a)
    assert -np.pi < w <= np.pi
    assert exact_error(w, a) <= ulp_bound(a)


@given(st.floats(-np.pi, np.pi, allow_nan=False, exclude_min=True))
def test_wrap_identity_inside(a):
    for _, wrap in WRAPS:
        assert wrap(a) == a


@given(st.one_of(any_float, near_odd_pi), st.sampled_from(range(len(WRAPS))))
def test_wrap_scalar_and_array_paths_agree_bit_for_bit(a, i):
    assert WRAPS[i][1](a).tobytes() == wrap_angle(np.array([a])).tobytes()


@given(st.lists(st.one_of(any_float, near_odd_pi), min_size=1, max_size=30))
def test_wrap_array_is_elementwise_and_idempotent(vals):
    w = wrap_angle(vals)
    np.testing.assert_array_equal(w, [wrap_angle(v) for v in vals])
    np.testing.assert_array_equal(wrap_angle(w), w)


def test_wrap_returned_types():
    for scalar in (1.0, 7.0, 7, np.float64(-4.0), np.float32(4.0), np.int64(9), np.array(7.0)):
        w = wrap_angle(scalar)
        assert type(w) is np.float64, scalar  # a float subclass: float(w), json, math all work
    assert wrap_angle(7) == wrap_angle(7.0)
    w = wrap_angle([1, 7, -3])  # ints and lists give float64 arrays
    assert isinstance(w, np.ndarray) and w.dtype == np.float64 and w.shape == (3,)
    assert wrap_angle(np.zeros((0, 3))).shape == (0, 3)


@pytest.mark.parametrize("shape", [(), (1,), (3, 1, 2, 1)])
def test_wrap_shapes_and_no_mutation(shape):
    a = np.random.default_rng(0).uniform(-20, 20, size=shape)
    before = a.copy()
    w = wrap_angle(a)
    assert np.shape(w) == shape
    assert w is not a and not np.shares_memory(w, a)
    np.testing.assert_array_equal(a, before)
    inside = np.clip(a, -3.0, 3.0)  # nothing to wrap: still a new array
    w = wrap_angle(inside)
    assert not np.shares_memory(w, inside)
    np.testing.assert_array_equal(w, inside)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf, [0.0, np.nan], np.array([[1.0], [np.inf]])])
def test_wrap_rejects_nan_and_inf(bad):
    with pytest.raises(ValueError, match="a: expected finite numbers, got"):
        wrap_angle(bad)


@pytest.mark.parametrize("bad", [True, "1.0", None, [1j]])
def test_wrap_rejects_what_is_not_a_real_number(bad):
    with pytest.raises(TypeError, match="a: expected real numbers, got"):
        wrap_angle(bad)


# ---------------------------------------------------------------- against the reference (1e-9)

def test_equations_match_reference_on_random_poses():
    rng = np.random.default_rng(42)
    for _ in range(2000):
        x0, y0 = rng.uniform(-10, 10, 2)
        yaw0_deg = rng.uniform(-720, 720)
        dx, dy = rng.uniform(-5, 5, 2)
        th_deg = rng.uniform(-180, 180)
        robot = np.array([x0, y0, math.radians(yaw0_deg)])
        got = face_world_pose(robot, dx, dy, math.radians(th_deg))
        x1, y1, yaw1_deg = ref.face_world_pose_deg(x0, y0, yaw0_deg, dx, dy, th_deg)
        assert abs(got[0] - x1) < 1e-9 and abs(got[1] - y1) < 1e-9
        assert ref.angle_diff_deg(math.degrees(got[2]), yaw1_deg) < 1e-9
        # another robot
        x2, y2 = rng.uniform(-10, 10, 2)
        yaw2_deg = rng.uniform(-180, 180)
        other = np.array([x2, y2, math.radians(yaw2_deg)])
        face = np.array([x1, y1, math.radians(yaw1_deg)])
        th = gaze_offset(face, other)
        assert ref.angle_diff_deg(math.degrees(th), ref.theta_deg(x1, y1, yaw1_deg, x2, y2)) < 1e-9
        al = bearing(other, face[:2])
        assert ref.angle_diff_deg(math.degrees(al), ref.alpha_deg(x2, y2, yaw2_deg, x1, y1)) < 1e-9
        rdx, rdy = relative_position(other, face)
        edx, edy = ref.robot_frame(x2, y2, yaw2_deg, x1, y1)
        assert abs(rdx - edx) < 1e-9 and abs(rdy - edy) < 1e-9


def test_figure_7_sign():
    # Robot at the origin facing +x; a face 2 m ahead looks back at the robot: theta = 0.
    robot = np.array([0.0, 0.0, 0.0])
    face = face_world_pose(robot, 2.0, 0.0, 0.0)
    np.testing.assert_allclose(face, [2.0, 0.0, np.pi], atol=1e-12)
    # The face turns its gaze to its own right (clockwise seen from above): theta < 0.
    face = np.array([2.0, 0.0, np.pi + 0.3])
    assert gaze_offset(face, robot) == pytest.approx(wrap_angle(np.pi + 0.3 - np.pi))
    face = np.array([2.0, 0.0, np.pi - 0.3])
    assert gaze_offset(face, robot) == pytest.approx(-0.3)


def test_figure_10_alpha_sign():
    robot = np.array([0.0, 0.0, 0.0])
    assert bearing(robot, [1.0, 1.0]) == pytest.approx(np.pi / 4)  # to the left: turn left
    assert bearing(robot, [1.0, -1.0]) == pytest.approx(-np.pi / 4)  # to the right
    assert bearing(robot, [-1.0, 0.0]) == pytest.approx(np.pi)  # behind: the closed end


# ---------------------------------------------------------------- properties

@given(pose, st.floats(0.2, 5.0), st.floats(-3.0, 3.0), st.floats(-np.pi, np.pi))
def test_theta_roundtrip_for_the_observing_robot(robot, dist, bearing_angle, theta):
    dx, dy = dist * math.cos(bearing_angle), dist * math.sin(bearing_angle)
    face = face_world_pose(np.array(robot), dx, dy, theta)
    assert angdiff(gaze_offset(face, np.array(robot)), theta) < 1e-9


@given(pose, st.tuples(coord, coord))
def test_relative_position_inverts_eqs_1_2(robot, point):
    r = np.array(robot)
    dx, dy = relative_position(r, point)
    if abs(dx) + abs(dy) < 1e-9:
        return
    back = face_world_pose(r, dx, dy, 0.0)
    np.testing.assert_allclose(back[:2], point, atol=1e-9)
    assert abs(math.hypot(dx, dy) - math.hypot(point[0] - r[0], point[1] - r[1])) < 1e-9


@settings(max_examples=200)
@given(pose, pose, pose, st.floats(-np.pi, np.pi), st.floats(-30, 30), st.floats(-30, 30))
def test_invariance_under_rigid_motion(robot, face, other, rot, tx, ty):
    r, f, o = (np.array(p) for p in (robot, face, other))
    if np.hypot(*(f[:2] - r[:2])) < 1e-3 or np.hypot(*(f[:2] - o[:2])) < 1e-3:
        return

    def move(p):
        c, s = math.cos(rot), math.sin(rot)
        return np.array([c * p[0] - s * p[1] + tx, s * p[0] + c * p[1] + ty, p[2] + rot])

    assert angdiff(gaze_offset(f, o), gaze_offset(move(f), move(o))) < 1e-8
    assert angdiff(bearing(o, f), bearing(move(o), move(f))) < 1e-8
    d0 = np.array(relative_position(r, f))
    d1 = np.array(relative_position(move(r), move(f)))
    np.testing.assert_allclose(d0, d1, atol=1e-8)
    th = gaze_offset(f, r)
    w0 = face_world_pose(r, d0[0], d0[1], th)
    w1 = face_world_pose(move(r), d1[0], d1[1], th)
    np.testing.assert_allclose(move(w0)[:2], w1[:2], atol=1e-8)
    assert angdiff(move(w0)[2], w1[2]) < 1e-8


def test_broadcasting_faces_against_robots():
    rng = np.random.default_rng(1)
    faces = rng.uniform(-5, 5, (4, 3))
    robots = rng.uniform(-5, 5, (3, 3)) + np.array([20.0, 0.0, 0.0])
    th = gaze_offset(faces[:, None, :], robots[None, :, :])
    assert th.shape == (4, 3)
    for i in range(4):
        for j in range(3):
            assert th[i, j] == pytest.approx(gaze_offset(faces[i], robots[j]), abs=1e-15)
    al = bearing(robots[:, None, :], faces[None, :, :2])
    assert al.shape == (3, 4)
    dx, dy = relative_position(robots[:, None, :], faces[None, :, :])
    assert dx.shape == dy.shape == (3, 4)


@pytest.mark.parametrize("shape", [(), (1,), (3, 1, 2, 1)])
def test_face_world_pose_batch_shapes(shape):
    rng = np.random.default_rng(2)
    robot = rng.uniform(-1, 1, shape + (3,))
    dx = rng.uniform(0.5, 2.0, shape)
    dy = rng.uniform(-1, 1, shape)
    th = rng.uniform(-1, 1, shape)
    before = robot.copy()
    out = face_world_pose(robot, dx, dy, th)
    assert out.shape == shape + (3,)
    np.testing.assert_array_equal(robot, before)
    assert np.all(out[..., 2] > -np.pi) and np.all(out[..., 2] <= np.pi)


# ---------------------------------------------------------------- bad input

@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: face_world_pose([0, 0], 1, 0, 0), r"robot_pose: expected poses of shape \(\.\.\., 3\)"),
        (lambda: face_world_pose([0, 0, 0], 0, 0, 0), "dx, dy: a face at the robot origin"),
        (lambda: face_world_pose([0, 0, np.inf], 1, 0, 0), "robot_pose: expected finite"),
        (lambda: face_world_pose([0, 0, 0], 1, np.nan, 0), "dy: expected finite"),
        (lambda: gaze_offset([1, 1, 0], [1, 1, 0]), "has no direction"),
        (lambda: gaze_offset([1, 1, 0, 0], [0, 0, 0]), "face_pose: expected poses"),
        (lambda: bearing([0, 0, 0], [0, 0]), "has no bearing"),
        (lambda: bearing([0, 0, 0], [1.0]), "point: expected points"),
        (lambda: relative_position([0, 0, 0], [[1, 2], [3]]), "point: expected a rectangular array"),
    ],
)
def test_bad_input_names_the_argument(call, match):
    with pytest.raises(ValueError, match=match):
        call()


def test_bad_types():
    with pytest.raises(TypeError, match="robot_pose: expected real numbers"):
        face_world_pose("abc", 1, 0, 0)
    with pytest.raises(TypeError, match="a: expected real numbers"):
        wrap_angle([1j])


def test_pose2d():
    p = Pose2D.from_degrees(1.0, 2.0, 90.0)
    assert p.yaw == pytest.approx(np.pi / 2)
    np.testing.assert_allclose(np.asarray(p), [1.0, 2.0, np.pi / 2])
    x, y, yaw = p
    assert (x, y) == (1.0, 2.0)
    assert bearing(p, [1.0, 3.0]) == pytest.approx(0.0)
    assert Pose2D.from_array([1, 2, 3]) == Pose2D(1.0, 2.0, 3.0)
    with pytest.raises(ValueError, match="Pose2D: expected finite"):
        Pose2D(0.0, float("nan"), 0.0)
    with pytest.raises(ValueError, match=r"expected one pose of shape \(3,\)"):
        Pose2D.from_array(np.zeros((2, 3)))


@pytest.mark.parametrize("call, names", [
    (lambda: gaze_offset(np.zeros((2, 3)), np.ones((3, 3))),
     "face_pose, robot_pose: leading shapes do not broadcast: face_pose (2,), robot_pose (3,)"),
    (lambda: face_world_pose(np.zeros((2, 3)), [1.0, 2.0, 3.0], 1.0, 0.0),
     "robot_pose, dx, dy, theta: leading shapes do not broadcast: robot_pose (2,), dx (3,), dy (), theta ()"),
    (lambda: bearing(np.zeros((2, 3)), np.ones((3, 2))),
     "robot_pose, point: leading shapes do not broadcast: robot_pose (2,), point (3,)"),
    (lambda: relative_position(np.zeros((4, 2, 3)), np.ones((3, 3))),
     "robot_pose, point: leading shapes do not broadcast: robot_pose (4, 2), point (3,)"),
])
def test_shapes_that_do_not_broadcast_are_named(call, names):
    # numpy said only "operands could not be broadcast together with shapes (3,) (2,)"
    with pytest.raises(ValueError) as info:
        call()
    assert str(info.value) == names + " (the last axis is the coordinate axis and is not broadcast)"
