"""ApproachController with SimRobot: reaching the person, the paper's rules, no oscillation or overshoot."""

from __future__ import annotations

import math
from itertools import pairwise
from typing import Any

import numpy as np
import pytest

from gazesel.geometry import bearing, relative_position
from gazesel.hw.approach import ApproachConfig, ApproachController, ApproachState
from gazesel.hw.pose import SimPoseSource
from gazesel.hw.twin import CREATE_LIKE_LIMITS, SimRobot
from gazesel.methods import PAPER

FOV = math.radians(60.0)  # the paper's camera
FACE_RANGE = 2.0  # m: the paper's "working distance" of the face detector
PAPER_APPROACH = PAPER.approach  # Fig. 10: stop when deselected, nothing added


def seen_face(robot_pose, person):
    """The face's (dx, dy) in the robot frame if the camera sees it, else None."""
    dx, dy = relative_position(robot_pose, person)
    if math.hypot(dx, dy) <= FACE_RANGE and abs(math.atan2(dy, dx)) <= FOV / 2:
        return float(dx), float(dy)
    return None


def run(start, person, *, dt, config=None, noise=(0.0, 0.0), seed=0, t_max=60.0):
    robot = SimRobot(start, CREATE_LIKE_LIMITS)
    robot.connect()
    ctl = ApproachController(config)
    src = SimPoseSource({"r": robot}, noise_xy=noise[0], noise_yaw=noise[1], seed=seed)
    person = np.asarray(person, dtype=float)
    log: dict[str, list[Any]] = {"d": [], "omega": [], "v": [], "state": [], "source": []}
    t = 0.0
    while t < t_max:
        est = src.get("r").as_array()
        true = robot.pose_array()
        face = seen_face(true, person)
        if face is not None and noise[0] > 0:
            face = (face[0] + src._rng.normal(0, noise[0]), face[1] + src._rng.normal(0, noise[0]))
        cmd = ctl.update(est, face=face, person=person)
        robot.drive(cmd.v, cmd.omega)
        robot.step(dt)
        t += dt
        log["d"].append(math.dist(robot.pose_array()[:2], person))
        log["omega"].append(cmd.omega)
        log["v"].append(cmd.v)
        log["state"].append(cmd.state)
        log["source"].append(cmd.source)
        if cmd.state is ApproachState.ARRIVED and robot.velocity == (0.0, 0.0):
            break
    return robot, log, t


def sign_flips(values, eps=0.02):
    signs = [math.copysign(1.0, w) for w in values if abs(w) > eps]
    return sum(1 for a, b in pairwise(signs) if a != b)


def start_poses(n, seed):
    rng = np.random.default_rng(seed)
    person = np.array([2.0, 1.0])
    out = []
    for _ in range(n):
        ang = rng.uniform(-math.pi, math.pi)
        d = rng.uniform(0.6, 3.5)
        start = (person[0] + d * math.cos(ang), person[1] + d * math.sin(ang), rng.uniform(-math.pi, math.pi))
        out.append((start, person))
    # the hard cases: facing straight away, exactly aligned, just outside the stop distance
    out += [((2.0 + 2.0, 1.0, 0.0), person), ((2.0 - 2.5, 1.0, 0.0), person), ((2.0, 1.0 - 0.5, math.pi / 2), person),
            ((2.0 + 3.0, 1.0, math.pi), person), ((2.0, 1.0 + 1.0, -math.pi / 2 + 0.17), person)]
    return out


@pytest.mark.parametrize("dt", [1 / 6, 0.05], ids=["6Hz", "20Hz"])  # the paper's rate, and faster
def test_reaches_the_person_from_many_start_poses(dt):
    cfg = ApproachConfig()
    for start, person in start_poses(60, seed=7):
        robot, log, t = run(start, person, dt=dt)
        d = np.array(log["d"])
        assert log["state"][-1] is ApproachState.ARRIVED, f"start {start}: not arrived after {t:.1f} s"
        # no overshoot: never closer than the stopping distance (a mm for integration)
        assert d.min() >= cfg.stop_distance - 1e-3, f"start {start}: came to {d.min():.3f} m"
        assert d[-1] <= cfg.stop_distance + cfg.arrive_tolerance + 0.01
        # no oscillation: the turn direction changes at most once (e.g. the face comes into view)
        assert sign_flips(log["omega"]) <= 1, f"start {start}: turn direction flipped {sign_flips(log['omega'])} times"
        assert min(log["v"]) >= 0.0  # never backs up
        assert t < 40.0


def test_the_default_approach_is_gazesels_and_the_papers_only_stops():
    assert ApproachController().config == ApproachConfig()
    d = ApproachConfig()
    assert (d.return_home, d.return_delay, d.engage_hold, d.switch_hold, d.engage_margin) == (True, 2.0, 8.0, 0.0, 0.15)
    p = PAPER_APPROACH
    assert (p.return_home, p.engage_hold, p.switch_hold, p.engage_margin) == (False, 0.0, None, 0.0)
    # the paper's numbers (35 cm, +-10 degrees) are the same in both
    for cfg in (d, p):
        assert (cfg.stop_distance, cfg.center_tolerance, cfg.search_tolerance) == (
            0.35, pytest.approx(math.radians(10.0)), pytest.approx(math.radians(10.0)))


def test_paper_rule_unseen_person_turn_first_then_drive():
    ctl = ApproachController(PAPER_APPROACH)
    pose = np.array([0.0, 0.0, 0.0])
    left = ctl.update(pose, person=(0.0, 2.0))  # alpha = +90 degrees
    assert left.source == "world" and left.state is ApproachState.TURNING
    assert left.v == 0.0 and left.omega > 0 and left.alpha == pytest.approx(bearing(pose, (0.0, 2.0)))
    right = ctl.update(pose, person=(1.0, -1.0))  # alpha = -45 degrees: turn right, no driving
    assert right.v == 0.0 and right.omega < 0
    edge = ctl.update(pose, person=(2.0 * math.cos(math.radians(10.5)), 2.0 * math.sin(math.radians(10.5))))
    assert edge.v == 0.0  # |alpha| >= 10 degrees: no forward motion
    inside = ctl.update(pose, person=(2.0 * math.cos(math.radians(9.0)), 2.0 * math.sin(math.radians(9.0))))
    assert inside.v > 0.0 and inside.state is ApproachState.APPROACHING


def test_paper_rule_face_in_view_is_used_and_centred():
    ctl = ApproachController(PAPER_APPROACH)
    pose = np.array([0.0, 0.0, 0.0])
    cmd = ctl.update(pose, face=(1.5, 0.0), person=(0.0, 3.0))  # the face wins over a stale world position
    assert cmd.source == "face" and cmd.omega == 0.0 and cmd.v > 0
    off = ctl.update(pose, face=(1.0, math.tan(math.radians(20.0))))
    assert off.v == 0.0 and off.omega > 0  # outside +-10 degrees: centre it first
    near = ctl.update(pose, face=(0.36, 0.0))
    assert near.state is ApproachState.ARRIVED and near.v == 0.0


def test_stops_when_deselected_or_bumped():
    ctl = ApproachController(PAPER_APPROACH)
    pose = (0.0, 0.0, 0.0)
    assert ctl.update(pose, face=(1.0, 0.0)).v > 0
    idle = ctl.update(pose, face=(1.0, 0.0), selected=False)
    assert (idle.v, idle.omega, idle.state) == (0.0, 0.0, ApproachState.IDLE)
    assert ctl.update(pose, face=(1.0, 0.0), bumped=True).state is ApproachState.BUMPED
    still = ctl.update(pose, face=(1.0, 0.0))  # the bump stop latches
    assert (still.v, still.omega, still.state) == (0.0, 0.0, ApproachState.BUMPED)
    ctl.reset()
    assert ctl.update(pose, face=(1.0, 0.0)).v > 0
    assert ctl.update(pose).state is ApproachState.NO_TARGET


def test_bump_from_the_simulator_stops_the_approach():
    # something (0.1 m radius) stands between the robot and the person
    robot = SimRobot((0.0, 0.0, 0.0), CREATE_LIKE_LIMITS, obstacles=[(1.0, 0.0, 0.1)])
    robot.connect()
    ctl = ApproachController()
    person = (2.5, 0.0)
    for _ in range(200):
        cmd = ctl.update(robot.pose_array(), person=person, bumped=robot.read_sensors().bumped)
        robot.drive(cmd.v, cmd.omega)
        robot.step(0.05)
    assert cmd.state is ApproachState.BUMPED and robot.velocity == (0.0, 0.0)
    assert robot.pose_array()[0] == pytest.approx(1.0 - 0.27, abs=2e-3)


def test_rearms_when_the_person_walks_away():
    ctl = ApproachController()
    assert ctl.update((0, 0, 0), face=(0.36, 0.0)).state is ApproachState.ARRIVED
    assert ctl.update((0, 0, 0), face=(0.45, 0.0)).state is ApproachState.ARRIVED  # small drift: stay
    assert ctl.update((0, 0, 0), face=(0.60, 0.0)).state is ApproachState.APPROACHING


def test_with_localisation_and_face_noise():
    cfg = ApproachConfig()
    for k, (start, person) in enumerate(start_poses(15, seed=11)):
        robot, log, t = run(start, person, dt=1 / 6, noise=(0.01, math.radians(1.0)), seed=k)
        d = np.array(log["d"])
        assert log["state"][-1] is ApproachState.ARRIVED
        assert d.min() >= cfg.stop_distance - 0.015  # within the noise, no real overshoot
        assert d[-1] <= cfg.stop_distance + cfg.arrive_tolerance + 0.03


def test_every_number_is_configurable():
    cfg = ApproachConfig.from_degrees(center_tolerance_deg=5.0, search_tolerance_deg=20.0, stop_distance=0.6,
                                      max_v=0.2, max_omega=1.0)
    assert cfg.center_tolerance == pytest.approx(math.radians(5.0))
    robot, log, _ = run((3.0, 0.0, math.pi), (0.0, 0.0), dt=0.1, config=cfg)
    d = np.array(log["d"])
    assert log["state"][-1] is ApproachState.ARRIVED and d.min() >= 0.6 - 1e-3 and d[-1] <= 0.6 + 0.03
    assert max(log["v"]) <= 0.2 + 1e-12 and max(abs(w) for w in log["omega"]) <= 1.0 + 1e-12
    ctl = ApproachController(cfg)
    pose = (0.0, 0.0, 0.0)
    assert ctl.update(pose, person=(2 * math.cos(0.3), 2 * math.sin(0.3))).v > 0  # 17 degrees < 20


@pytest.mark.parametrize("kw", [{"stop_distance": 0.0}, {"max_v": -1.0}, {"center_tolerance": 4.0},
                                {"k_omega": math.nan}])
def test_bad_config(kw):
    with pytest.raises(ValueError):
        ApproachConfig(**kw)


def test_bad_inputs():
    ctl = ApproachController()
    with pytest.raises(ValueError, match="face"):
        ctl.update(face=(0.0, 0.0))
    with pytest.raises(ValueError, match="robot_pose"):
        ctl.update(person=(1.0, 1.0))
    with pytest.raises(ValueError, match="face"):
        ctl.update(face=(1.0, math.inf))


# ------------------------------------------------------------------ return_home


def _drive(robot, ctl, steps, dt=0.05, **kw):
    states = []
    for _ in range(steps):
        cmd = ctl.update(robot.pose_array(), now=robot.time, **kw)
        robot.drive(cmd.v, cmd.omega)
        robot.step(dt)
        states.append(cmd.state)
    return states


@pytest.mark.parametrize("start, person", [((0.0, 0.0, 0.0), (2.0, 1.0)), ((1.0, -0.5, 2.5), (-0.5, 1.0)),
                                           ((0.0, 0.4, -1.2), (1.2, -1.3))])
def test_a_deselected_robot_goes_back_to_where_it_was_selected(start, person):
    cfg = ApproachConfig(return_home=True)
    robot = SimRobot(start, CREATE_LIKE_LIMITS)
    robot.connect()
    ctl = ApproachController(cfg)
    _drive(robot, ctl, 5, selected=False)  # at rest: home follows the robot
    assert ctl.home == pytest.approx(tuple(start))
    _drive(robot, ctl, 60, person=person, selected=True)  # 3 s toward the person
    moved = math.hypot(*(robot.pose_array()[:2] - np.array(start[:2])))
    assert moved > 0.3 and ctl.home == pytest.approx(tuple(start))
    states = _drive(robot, ctl, 1200, selected=False)  # withdrawn: back home
    assert ApproachState.RETURNING in states and states[-1] is ApproachState.IDLE
    end = robot.pose_array()
    assert math.hypot(*(end[:2] - np.array(start[:2]))) <= cfg.home_tolerance + 1e-9
    assert abs(math.remainder(end[2] - start[2], 2 * math.pi)) <= cfg.center_tolerance + 1e-9
    # once home it rests there, and home follows it again
    assert set(_drive(robot, ctl, 20, selected=False)) == {ApproachState.IDLE}
    assert ctl.home == pytest.approx(tuple(robot.pose_array()))


def test_without_return_home_a_deselected_robot_stops_where_it_is():
    robot = SimRobot((0.0, 0.0, 0.0), CREATE_LIKE_LIMITS)
    robot.connect()
    ctl = ApproachController(PAPER_APPROACH)
    _drive(robot, ctl, 60, person=(2.0, 0.0), selected=True)
    assert set(_drive(robot, ctl, 20, selected=False)) == {ApproachState.IDLE}  # it brakes (acceleration limit)
    here = robot.pose_array().copy()
    assert here[0] > 0.5
    assert set(_drive(robot, ctl, 40, selected=False)) == {ApproachState.IDLE}
    assert np.allclose(robot.pose_array(), here)


def test_by_default_a_deselected_robot_waits_then_goes_back():
    robot = SimRobot((0.0, 0.0, 0.0), CREATE_LIKE_LIMITS)
    robot.connect()
    ctl = ApproachController()  # gazesel's: return_home after return_delay (2 s)
    _drive(robot, ctl, 60, person=(2.0, 0.0), selected=True)
    assert robot.pose_array()[0] > 0.5
    states = _drive(robot, ctl, 39, selected=False)  # 1.95 s of the 2 s delay
    assert set(states) == {ApproachState.WAITING}
    states = _drive(robot, ctl, 600, selected=False)
    assert ApproachState.RETURNING in states and states[-1] is ApproachState.IDLE
    assert math.hypot(*robot.pose_array()[:2]) <= ApproachConfig().home_tolerance + 1e-9


def test_a_new_selection_interrupts_the_return_and_a_bump_ends_it():
    cfg = ApproachConfig(return_home=True)
    robot = SimRobot((0.0, 0.0, 0.0), CREATE_LIKE_LIMITS)
    robot.connect()
    ctl = ApproachController(cfg)
    _drive(robot, ctl, 60, person=(2.0, 0.0), selected=True)
    states = _drive(robot, ctl, 10, selected=False)
    assert set(states) == {ApproachState.WAITING}  # the first 0.5 s: within return_delay
    states = _drive(robot, ctl, 50, selected=False)
    assert states[-1] is ApproachState.RETURNING
    # selected again: it approaches again; the spot it returns to is still its first one
    states = _drive(robot, ctl, 10, person=(2.0, 0.0), selected=True)
    assert states[-1] in (ApproachState.APPROACHING, ApproachState.TURNING)
    assert ctl.home == pytest.approx((0.0, 0.0, 0.0))
    # a bump on the way back ends the return where it happened
    _drive(robot, ctl, 5, selected=False)
    cmd = ctl.update(robot.pose_array(), selected=False, bumped=True)
    assert cmd.state is ApproachState.IDLE and (cmd.v, cmd.omega) == (0.0, 0.0)
    assert ctl.home == pytest.approx(tuple(robot.pose_array()))


def test_a_robot_selected_without_moving_has_nothing_to_return_to():
    ctl = ApproachController(ApproachConfig(return_home=True))
    pose = (0.3, -0.2, 0.5)
    ctl.update(pose, selected=False, now=0.0)
    ctl.update(pose, selected=True, now=0.1)  # no target yet: does not move
    cmd = ctl.update(pose, selected=False, now=0.2)
    assert cmd.state is ApproachState.WAITING and (cmd.v, cmd.omega) == (0.0, 0.0)
    cmd = ctl.update(pose, selected=False, now=2.5)  # the delay passed: it is home already
    assert cmd.state is ApproachState.IDLE and (cmd.v, cmd.omega) == (0.0, 0.0)


def test_return_home_options_are_checked():
    with pytest.raises(TypeError, match="return_home"):
        ApproachConfig(return_home=1)  # type: ignore[arg-type]  # the wrong type is the point of the test
    with pytest.raises(ValueError, match="home_tolerance"):
        ApproachConfig(home_tolerance=0.0)
    with pytest.raises(ValueError, match="return_delay"):
        ApproachConfig(return_delay=-1.0)
    ctl = ApproachController(ApproachConfig(return_home=True))
    with pytest.raises(ValueError, match="robot_pose"):
        ctl.update((0.0, 0.0), selected=False)
    ctl.update((0.0, 0.0, 0.0), selected=True, now=0.0)
    with pytest.raises(ValueError, match="now"):
        ctl.update((0.0, 0.0, 0.0), selected=False)  # the delay needs a time


def test_the_return_waits_for_return_delay():
    cfg = ApproachConfig(return_home=True, return_delay=1.5)
    robot = SimRobot((0.0, 0.0, 0.0), CREATE_LIKE_LIMITS)
    robot.connect()
    ctl = ApproachController(cfg)
    _drive(robot, ctl, 60, person=(2.0, 0.0), selected=True)
    # a dropout shorter than the delay: the robot waits, then approaches again
    assert set(_drive(robot, ctl, 20, selected=False)) == {ApproachState.WAITING}  # 1.0 s
    assert _drive(robot, ctl, 5, person=(2.0, 0.0), selected=True)[-1] is not ApproachState.RETURNING
    # a withdrawal longer than the delay: waits 1.5 s (30 steps), then goes back
    states = _drive(robot, ctl, 40, selected=False)
    assert states[:29] == [ApproachState.WAITING] * 29 and states[-1] is ApproachState.RETURNING
