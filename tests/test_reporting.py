"""gazesel.robot.reporter: a tracker update into one robot's score rows, poses and positions."""

from __future__ import annotations

import dataclasses
import json
import math
import re
from types import SimpleNamespace

import numpy as np
import pytest

from gazesel.methods import GAZESEL, PAPER
from gazesel.robot.reporter import ReportingConfig, ScoreReporter
from gazesel.scoring import score_rows
from gazesel.tracking import FaceTracker

FLEET = np.array([[0.0, 0.45, 0.0], [0.0, 0.0, 0.0], [0.0, -0.45, 0.0]])
IDS = ("Mary", "Andy", "Bill")


def paper_reporting(**changes) -> ReportingConfig:
    """The paper's reporting (``PAPER.reporting``: each frame's poses as they are) with ``changes``."""
    return dataclasses.replace(PAPER.reporting, **changes)


def track(tid, pose, *, identity="Mary", detected=True, confirmed=True):
    """What the reporter reads of a Track (its uncertainty: a frontal 90 px face, 5 of 5 votes)."""
    return SimpleNamespace(id=tid, detected=detected, confirmed=confirmed, identity=identity,
                           pose=None if pose is None else np.asarray(pose, dtype=float), theta=0.0,
                           box=np.array([0.0, 0.0, 90.0, 90.0]), confidences=np.array([5.0, 0.0, 0.0]),
                           identity_index=0)


def upd(*tracks, removed=()):
    return SimpleNamespace(tracks=tuple(tracks), removed=tuple(removed))


def test_paper_config_scores_each_frames_pose_and_marks_untracked_columns():
    rep = ScoreReporter(IDS, PAPER.reporting)
    a, b = [1.6, 0.0, math.pi], [1.6, -0.45, math.pi - 0.2]
    out = rep.update(upd(track(4, a, identity="Andy"), track(7, b, identity="Bill"),
                         track(9, [1.0, 1.0, 0.0], identity="Mary", confirmed=False),
                         track(11, [1.0, 1.0, 0.0], identity=None)), FLEET, 0.0, robots=("r0", "r1", "r2"))
    assert out.robots == ("r0", "r1", "r2") and out.identities == IDS
    rows = score_rows(np.array([a, b]), FLEET)
    np.testing.assert_array_equal(out.scores[:, 0], [-1.0, -1.0, -1.0])
    np.testing.assert_array_equal(out.scores[:, 1], rows[:, 0])
    np.testing.assert_array_equal(out.scores[:, 2], rows[:, 1])
    assert out.positions == {"Andy": (1.6, 0.0), "Bill": (1.6, -0.45)}
    # a missed track reports its current (predicted) pose without hold_missed
    out = rep.update(upd(track(4, [1.7, 0.1, math.pi], identity="Andy", detected=False)), FLEET, 0.1)
    assert out.positions == {"Andy": (1.7, 0.1)}


def test_scores_equal_the_perception_path_on_a_real_tracker():
    tr = FaceTracker(IDS, confirm_after=2)
    rep = ScoreReporter(IDS)
    boxes = np.array([[100.0, 100.0, 150.0, 150.0]])
    pose = np.array([[1.6, 0.45, math.pi - 0.1]])
    votes = np.array([0])
    for k in range(3):
        u = tr.update(boxes, votes=votes, poses=pose, timestamp=0.1 * k)
        out = rep.update(u, FLEET, 0.1 * k)
    assert u.tracks[0].confirmed
    np.testing.assert_allclose(out.scores[:, 0], score_rows(pose, FLEET)[:, 0])
    assert out.scores[:, 1:].tolist() == [[-1.0, -1.0]] * 3


def test_hold_missed_reports_the_last_detected_pose():
    rep = ScoreReporter(IDS, paper_reporting(hold_missed=True))
    rep.update(upd(track(1, [1.6, 0.0, 3.0])), FLEET, 0.0)
    out = rep.update(upd(track(1, [1.9, 0.3, 2.0], detected=False)), FLEET, 0.1)
    np.testing.assert_array_equal(out.poses["Mary"], [1.6, 0.0, 3.0])
    # detected again: the new pose
    out = rep.update(upd(track(1, [1.65, 0.0, 3.0])), FLEET, 0.2)
    np.testing.assert_array_equal(out.poses["Mary"], [1.65, 0.0, 3.0])
    # a removed track is forgotten: a new track with the same id (never in a real tracker)
    # that is missed reports its own pose
    rep.update(upd(removed=(track(1, None),)), FLEET, 0.3)
    out = rep.update(upd(track(1, [2.0, 0.0, 3.0], detected=False)), FLEET, 0.4)
    np.testing.assert_array_equal(out.poses["Mary"], [2.0, 0.0, 3.0])


@pytest.mark.parametrize("frames", [1, 2, 3, 5])
def test_a_jump_is_ignored_until_it_held_for_jump_frames(frames):
    rep = ScoreReporter(IDS, paper_reporting(hold_missed=True, max_jump=0.5, jump_frames=frames))
    rep.update(upd(track(1, [1.6, 0.0, 3.0])), FLEET, 0.0)
    got = []
    for k in range(1, 7):
        out = rep.update(upd(track(1, [1.6, 1.0, 3.0])), FLEET, 0.1 * k)
        got.append(float(out.poses["Mary"][1]))
    # the jump is reported from its frames-th detection on
    assert got == [0.0] * (frames - 1) + [1.0] * (7 - frames)
    # a small move is never a jump
    out = rep.update(upd(track(1, [1.6, 1.4, 3.0])), FLEET, 0.8)
    assert float(out.poses["Mary"][1]) == 1.4


def test_the_jump_check_needs_hold_missed():
    rep = ScoreReporter(IDS, paper_reporting(hold_missed=False, max_jump=0.5))
    rep.update(upd(track(1, [1.6, 0.0, 3.0])), FLEET, 0.0)
    out = rep.update(upd(track(1, [1.6, 1.0, 3.0])), FLEET, 0.1)
    assert float(out.poses["Mary"][1]) == 1.0


def test_pose_average_is_the_normalised_exponentially_weighted_mean():
    tau = 2.0
    rep = ScoreReporter(IDS, paper_reporting(pose_average=tau, average_reset=1.0))
    samples = [(0.0, 1.0, 0.0, 3.0), (0.5, 2.0, 0.2, 2.8), (1.0, 1.5, -0.2, -3.0), (1.5, 1.2, 0.1, 3.1)]
    for k, (t, x, y, yaw) in enumerate(samples):
        out = rep.update(upd(track(k, [x, y, yaw])), FLEET, t)  # a new track each frame: the mean is per identity
        w = np.array([math.exp(-(t - s[0]) / tau) for s in samples[: k + 1]])
        xs = np.array([s[1:] for s in samples[: k + 1]])
        want_xy = (w[:, None] * xs[:, :2]).sum(0) / w.sum()
        want_yaw = math.atan2((w * np.sin(xs[:, 2])).sum(), (w * np.cos(xs[:, 2])).sum())
        np.testing.assert_allclose(out.poses["Mary"][:2], want_xy, rtol=1e-12)
        assert out.poses["Mary"][2] == pytest.approx(want_yaw, abs=1e-12)
    np.testing.assert_allclose(out.scores[:, 0], score_rows(out.poses["Mary"][None], FLEET)[:, 0])
    # not reported for longer than average_reset: the mean restarts
    out = rep.update(upd(track(9, [3.0, 3.0, 0.5])), FLEET, 2.6)
    np.testing.assert_allclose(out.poses["Mary"], [3.0, 3.0, 0.5])


def test_face_is_the_reported_pose_in_the_robot_frame():
    rep = ScoreReporter(IDS)
    out = rep.update(upd(track(1, [1.0, 2.0, 0.0])), FLEET, 0.0)
    face = out.face("Mary", (1.0, 1.0, math.pi / 2))
    assert face is not None
    fx, fy = face
    assert fx == pytest.approx(1.0) and fy == pytest.approx(0.0, abs=1e-12)
    assert out.face("Andy", (0.0, 0.0, 0.0)) is None


def test_no_fleet_poses_gives_no_rows_but_poses():
    out = ScoreReporter(IDS).update(upd(track(1, [1.0, 2.0, 0.0])), None, 0.0)
    assert out.scores.shape == (0, 3) and out.positions == {"Mary": (1.0, 2.0)}


def test_the_default_reporting_is_gazesels_and_the_papers_is_raw():
    fields = ("hold_missed", "max_jump", "jump_frames", "pose_average", "average_reset")
    assert ReportingConfig() == GAZESEL.reporting
    assert [getattr(ReportingConfig(), f) for f in fields] == [True, 0.6, 3, 3.0, 1.0]
    assert [getattr(PAPER.reporting, f) for f in fields[:2]] + [PAPER.reporting.pose_average] == [False, math.inf, 0.0]
    # the default reporter holds a missed track's last detected pose and rejects a one-frame
    # jump; the paper's reports the (predicted) pose and the jump as they are
    default, paper = ScoreReporter(IDS), ScoreReporter(IDS, PAPER.reporting)
    for rep in (default, paper):
        rep.update(upd(track(1, [1.6, 0.0, 3.0])), FLEET, 0.0)
    missed = upd(track(1, [1.7, 0.1, 3.0], detected=False))
    np.testing.assert_array_equal(default.update(missed, FLEET, 0.1).poses["Mary"], [1.6, 0.0, 3.0])
    np.testing.assert_array_equal(paper.update(missed, FLEET, 0.1).poses["Mary"], [1.7, 0.1, 3.0])
    jumped = upd(track(1, [1.6, 1.0, 3.0]))
    assert default.update(jumped, FLEET, 0.2).poses["Mary"][1] == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_array_equal(paper.update(jumped, FLEET, 0.2).poses["Mary"], [1.6, 1.0, 3.0])


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"hold_missed": 1}, "hold_missed: expected a bool"),
        ({"max_jump": 0.0}, "max_jump: expected a number of metres in (0, 1000] (inf: off), got 0.0"),
        ({"max_jump": 1e308}, "max_jump: expected a number of metres in (0, 1000]"),
        ({"max_jump": float("nan")}, "max_jump"),
        ({"jump_frames": 0}, "jump_frames: expected an integer in [1, 1000000], got 0"),
        ({"jump_frames": 2**63}, "jump_frames: expected an integer in [1, 1000000]"),
        ({"jump_frames": 2.0}, "jump_frames"),
        ({"pose_average": -1.0}, "pose_average: expected a number of seconds in [0, 3600], got -1.0"),
        ({"pose_average": math.inf}, "pose_average"),
        ({"average_reset": 0.0}, "average_reset: expected a number of seconds in (0, 3600], got 0.0"),
    ],
)
def test_config_rejects_bad_values(kwargs, match):
    with pytest.raises((TypeError, ValueError), match=re.escape(match)):
        ReportingConfig(**kwargs)


def test_reporter_rejects_bad_input():
    with pytest.raises(TypeError, match="identities"):
        ScoreReporter("Mary")
    with pytest.raises(ValueError, match="distinct"):
        ScoreReporter(["a", "a"])
    with pytest.raises(TypeError, match="config: expected a ReportingConfig"):
        ScoreReporter(IDS, {"hold_missed": True})  # type: ignore[arg-type]  # the wrong type is the point of the test
    rep = ScoreReporter(IDS)
    with pytest.raises(ValueError, match=r"fleet_poses: expected finite \(R, 3\)"):
        rep.update(upd(), np.zeros((2, 2)), 0.0)
    with pytest.raises(ValueError, match="robots: expected 3 labels"):
        rep.update(upd(), FLEET, 0.0, robots=("a",))
    rep.update(upd(), FLEET, 1.0)
    with pytest.raises(ValueError, match="t: expected a time after"):
        rep.update(upd(), FLEET, 1.0)
    rep.reset()
    rep.update(upd(), FLEET, 0.5)


def test_a_report_frame_becomes_a_report_file_that_reads_back(tmp_path):
    from gazesel.fleet.report_files import JsonReport, load_report

    rep = ScoreReporter(IDS, PAPER.reporting)
    out = rep.update(upd(track(4, [1.6, 0.0, math.pi], identity="Andy")), FLEET, 0.0, robots=("r0", "r1", "r2"))
    jr = JsonReport.from_frame(out, "r1")
    path = tmp_path / "r1.json"
    path.write_text(json.dumps(jr.to_json()))
    back = load_report(path)
    assert (back.robot, back.robots, back.identities) == ("r1", ("r0", "r1", "r2"), IDS)
    np.testing.assert_array_equal(back.scores, out.scores)
    with pytest.raises(ValueError, match="from_frame: expected a report frame with scores"):
        JsonReport.from_frame(SimpleNamespace(robots=(), identities=()), "r1")
