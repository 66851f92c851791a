"""Face score (Eq 4), score rows (Eqs 4-6) and the server mean (Table III -> Table IV)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from gazesel.geometry import face_world_pose
from gazesel.scoring import NOT_TRACKED, aggregate, face_score, score_rows

import paper_reference as ref


def test_face_score_is_eq_4_in_degrees():
    for deg, expected in [(0, 100), (12, 88), (-12, 88), (99.5, 0.5), (100, 0), (150, 0), (180, 0), (-180, 0)]:
        assert face_score(math.radians(deg)) == pytest.approx(expected, abs=1e-12)


@given(st.floats(-10 * np.pi, 10 * np.pi, allow_nan=False))
def test_face_score_matches_reference(theta):
    deg = ref.wrap_deg(math.degrees(theta))
    assert face_score(theta) == pytest.approx(ref.score(deg), abs=1e-9)
    assert 0.0 <= face_score(theta) <= 100.0


def test_face_score_whole_turns():
    assert face_score(0.1 + 4 * np.pi) == pytest.approx(face_score(0.1))
    assert face_score(np.array([[0.0, np.pi]])).shape == (1, 2)


def test_score_rows_against_reference():
    rng = np.random.default_rng(3)
    robots = np.column_stack([rng.uniform(-3, 3, 4), rng.uniform(-3, 3, 4), rng.uniform(-np.pi, np.pi, 4)])
    faces = np.column_stack([rng.uniform(5, 8, 5), rng.uniform(-3, 3, 5), rng.uniform(-np.pi, np.pi, 5)])
    s = score_rows(faces, robots)
    assert s.shape == (4, 5)
    for r in range(4):
        for f in range(5):
            th = ref.theta_deg(faces[f, 0], faces[f, 1], math.degrees(faces[f, 2]), robots[r, 0], robots[r, 1])
            assert s[r, f] == pytest.approx(ref.score(th), abs=1e-9)


def test_a_face_seen_by_one_robot_scores_every_robot():
    # Fig. 9: robot_0 sees Mary looking straight at robot_1; it scores her 100 for robot_1.
    robots = np.array([[0.0, 0.0, 0.0], [0.0, 2.0, 0.0]])
    mary_at = np.array([2.0, 1.0])
    to_robot_1 = math.atan2(2.0 - 1.0, 0.0 - 2.0)
    dx, dy = mary_at  # robot_0 is at the origin facing +x
    theta_for_robot_0 = to_robot_1 - math.atan2(0.0 - 1.0, 0.0 - 2.0)
    face = face_world_pose(robots[0], dx, dy, theta_for_robot_0)
    s = score_rows(face[None, :], robots)
    assert s[1, 0] == pytest.approx(100.0)
    assert s[0, 0] == pytest.approx(max(100.0 - abs(ref.wrap_deg(math.degrees(theta_for_robot_0))), 0.0))
    assert s[0, 0] == pytest.approx(100.0 - 53.130102354, abs=1e-6)  # 2 atan(1/2) in degrees


def test_score_rows_empty():
    assert score_rows(np.zeros((0, 3)), np.zeros((2, 3))).shape == (2, 0)
    assert score_rows(np.zeros((3, 3)) + [1, 0, 0], np.zeros((0, 3))).shape == (0, 3)


def test_table_iii_to_table_iv_exactly():
    stack = np.array([ref.TABLE_III[r] for r in ref.ROBOTS], dtype=float)
    np.testing.assert_array_equal(aggregate(stack), np.array(ref.TABLE_IV, dtype=float))


def test_aggregate_marks_untracked_pairs():
    stack = np.array([[[50, -1]], [[70, -1]]], dtype=float)
    np.testing.assert_array_equal(aggregate(stack), [[60.0, NOT_TRACKED]])
    # a zero is a real score ("tracked, not looking"), not a missing one
    np.testing.assert_array_equal(aggregate(np.array([[[0.0]], [[80.0]]])), [[40.0]])
    assert aggregate(np.zeros((0, 2, 3))).shape == (2, 3)
    assert np.all(aggregate(np.zeros((0, 2, 3))) == NOT_TRACKED)


@given(hnp.arrays(np.float64, hnp.array_shapes(min_dims=3, max_dims=3, max_side=5),
                  elements=st.one_of(st.just(-1.0), st.floats(0.0, 100.0))))
def test_aggregate_matches_a_loop(stack):
    before = stack.copy()
    out = aggregate(stack)
    np.testing.assert_array_equal(stack, before)
    K, R, H = stack.shape
    for r in range(R):
        for h in range(H):
            vals = [stack[k, r, h] for k in range(K) if stack[k, r, h] >= 0]
            if vals:
                assert out[r, h] == pytest.approx(sum(vals) / len(vals))
                assert min(vals) - 1e-9 <= out[r, h] <= max(vals) + 1e-9
            else:
                assert out[r, h] == NOT_TRACKED


@pytest.mark.parametrize(
    "bad, match",
    [
        (np.zeros((2, 3)),
         r"matrices: expected a 3-D array of shape \(reports, robots, identities\), got shape \(2, 3\)"),
        (np.full((1, 1, 1), 101.0), r"matrices: scores must be at most 100 .* got 101 at index \(0, 0, 0\)"),
        (np.array([[[1.0, np.nan]]]), r"matrices: expected finite numbers, got nan at index \(0, 0, 1\)"),
    ],
)
def test_aggregate_bad_input(bad, match):
    with pytest.raises(ValueError, match=match):
        aggregate(bad)


def test_score_rows_bad_input():
    with pytest.raises(ValueError, match=r"face_poses: expected shape \(F, 3\)"):
        score_rows(np.zeros(3), np.zeros((1, 3)))
    with pytest.raises(ValueError, match="robot_poses: expected poses of shape"):
        score_rows(np.zeros((1, 3)), np.zeros((1, 2)))
    with pytest.raises(ValueError, match="theta: expected finite"):
        face_score(np.inf)
