"""One robot composition: a scripted measurement sequence through the real RobotLoop.

The simulation's robots are :class:`gazesel.robot.loop.RobotLoop` with the sensor-model
seam (:class:`gazesel.sim.SensorPerception`). Here the measurements are written by hand (no
noise), the loops run over the in-process transport against a real server, and every report
and drive command is checked against values computed independently: the scores with the
paper's equations in tests/paper_reference.py, the commands with the control law written out.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from gazesel.fleet.nodes import RobotNode, ServerNode
from gazesel.fleet.transport import InProcessBus
from gazesel.hw.feedback import Speaker
from gazesel.hw.twin import SimRobot
from gazesel.methods import GAZESEL, PAPER
from gazesel.sim import SensorModel, SensorPerception
from gazesel.sim.sensor import Observation

import paper_reference as ref

ROBOTS = ("robot_0", "robot_1")
POSES = {"robot_0": (0.0, 0.0, 0.0), "robot_1": (2.0, 0.0, math.pi)}
FACE = (1.2, 0.4)  # Mary's face in the world (m); she looks at robot_1, 15 degrees off
OFFSET_DEG = 15.0


class _Poses:
    def get(self, robot):
        return np.array(POSES[robot])


class _Clock:
    def __init__(self):
        self.now = 0.0

    def __call__(self):
        return self.now


def _gaze_deg():
    """Mary's face yaw (degrees): toward robot_1 plus the offset."""
    return math.degrees(math.atan2(POSES["robot_1"][1] - FACE[1], POSES["robot_1"][0] - FACE[0])) + OFFSET_DEG


def _observation(sensor, robot):
    """What ``robot`` measures of Mary: robot_0 sees her (exactly), robot_1 has her behind it."""
    if robot == "robot_1":
        z = np.zeros(0)
        return Observation(np.zeros((0, 4)), z, z, z, np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64))
    x0, y0, yaw0 = POSES[robot]
    dx, dy = ref.robot_frame(x0, y0, math.degrees(yaw0), *FACE)
    theta = ref.wrap_deg(_gaze_deg() - math.degrees(yaw0) - math.degrees(math.atan2(dy, dx)) - 180.0)  # Eq 3 inverted
    u = sensor.width / 2.0 - sensor.focal * dy / dx
    w = sensor.focal * sensor.face_width / dx
    box = np.array([[u - w / 2, 240 - w / 2, u + w / 2, 240 + w / 2]])
    return Observation(box, np.array([dx]), np.array([dy]), np.array([math.radians(theta)]), np.array([0]),
                       np.array([0]))


def _run(method, frames):
    clock = _Clock()
    bus = InProcessBus()
    server = method.build_server("t", clock=clock)
    snode = ServerNode(server, bus.server("t"), republish=None)
    snode.open()
    sensor = SensorModel("paper", 2, 1, fov=math.radians(60.0), detection_range=4.0, seed=0)
    loops = []
    for i, r in enumerate(ROBOTS):
        node = RobotNode(r, bus.robot("t", r), fleet="t", clock=clock, epoch=i + 1)
        node.open()
        bot = SimRobot(POSES[r], name=r)
        bot.connect()
        loops.append(method.build_robot_loop(node, SensorPerception(sensor, ["Mary"], method),
                                             _Poses(), robot=bot, speaker=Speaker("silent"), robots=ROBOTS,
                                             clock=clock))
    steps = []
    for k in range(frames):
        clock.now = 0.1 * k
        steps.append([lp.step(_observation(sensor, r)) for lp, r in zip(loops, ROBOTS, strict=True)])
        snode.step(0.0)  # the server answers after every robot has reported; the answer arrives next frame
    return steps


def _turn_rate(alpha, cfg):
    """The controller's turn law written out: sign(a) min(max_omega, k_omega |a|, sqrt(2 max_alpha |a|))."""
    a = abs(alpha)
    return math.copysign(min(cfg.max_omega, cfg.k_omega * a, math.sqrt(2.0 * cfg.max_alpha * a)), alpha)


def test_paper_method_reports_the_papers_scores_and_drives_the_unseeing_robot_by_eq7():
    steps = _run(PAPER, 8)
    yaw1 = _gaze_deg()
    expected = [ref.score(ref.theta_deg(*FACE, yaw1, *POSES[r][:2])) for r in ROBOTS]
    assert expected[1] == pytest.approx(100.0 - OFFSET_DEG) and expected[0] < 80.0
    for k, (s0, s1) in enumerate(steps):
        rep = s0.report
        assert rep.robots == ROBOTS
        if k < PAPER.tracker.confirm_after - 1:  # not yet effective: nothing reported, nobody listed
            assert rep.identities == () and rep.scores.shape == (2, 0)
        else:
            assert rep.identities == ("Mary",)
            assert rep.scores[:, 0] == pytest.approx(expected, abs=1e-9)
            assert rep.positions["Mary"] == pytest.approx(FACE, abs=1e-12)
        assert s1.report.identities == ()  # robot_1 sees nobody: it lists nobody (as good as -1)
    first = PAPER.tracker.confirm_after  # the frame after the first effective report
    for k, (s0, s1) in enumerate(steps):
        assert s0.identity is None and s0.feedback.approach.v == 0.0 and s0.feedback.approach.omega == 0.0
        if k < first:
            assert s1.identity is None and s1.feedback.approach.state.value == "idle"
            continue
        # robot_1 was chosen by someone it cannot see: it turns toward her fleet position (Eq 7)
        assert s1.identity == "Mary" and s1.position == pytest.approx(FACE)
        assert s1.face is None
        alpha = math.radians(ref.alpha_deg(POSES["robot_1"][0], POSES["robot_1"][1], 180.0, *FACE))
        cmd = s1.feedback.approach
        assert abs(alpha) > PAPER.approach.search_tolerance
        assert cmd.state.value == "turning" and cmd.v == 0.0
        assert cmd.alpha == pytest.approx(alpha, abs=1e-12)
        assert cmd.omega == pytest.approx(_turn_rate(alpha, PAPER.approach), abs=1e-12)
    assert steps[first][1].spoken is not None and steps[first][1].spoken.text == "Mary"
    assert all(s1.spoken is None for _, s1 in steps[first + 1:])  # the name is said once


def test_gazesel_method_reports_the_same_person_once_her_track_is_named():
    steps = _run(GAZESEL, 60)
    yaw1 = _gaze_deg()
    expected = [ref.score(ref.theta_deg(*FACE, yaw1, *POSES[r][:2])) for r in ROBOTS]
    scored = [k for k, (s0, _) in enumerate(steps) if np.any(s0.report.scores >= 0)]
    # one right vote per frame: named at the vote that exceeds min_identity_confidence (the third),
    # which confirms the track (confirm_on_identity) before confirm_after frames
    votes = math.floor(GAZESEL.tracker.min_identity_confidence) + 1
    assert GAZESEL.tracker.confirm_on_identity and votes < GAZESEL.tracker.confirm_after
    assert scored and scored[0] == votes - 1
    # exact measurements of a still face: the filter and the mean stay on them
    for k in scored:
        assert steps[k][0].report.scores[:, 0] == pytest.approx(expected, abs=1e-6)
    # the belief server selects once sure of her, and holds the selection from then on
    told = [k for k, (_, s1) in enumerate(steps) if s1.identity == "Mary"]
    assert told and told[0] > scored[0] and all(s1.identity == "Mary" for _, s1 in steps[told[0]:])
