"""The robot layer's command-line options (used by `gazesel robot`)."""

from __future__ import annotations

import argparse
import math

import pytest

from gazesel.cli import hw_options as cli
from gazesel.fleet.nodes import NetworkPoseSource
from gazesel.hw.approach import ApproachConfig
from gazesel.hw.create import CreateRobot
from gazesel.hw.pose import SimPoseSource, StaticPoseSource
from gazesel.hw.twin import SimRobot
from gazesel.methods import GAZESEL, PAPER


def parse(*argv):
    p = argparse.ArgumentParser()
    cli.add_driver_arguments(p)
    return p.parse_args(list(argv))


def test_sim_driver_and_pose_source():
    args = parse("--driver", "sim", "--start-pose", "1,2,90", "--pose-noise", "0.01,1", "--pose-seed", "4")
    robot = cli.build_robot(args, name="r1")
    assert isinstance(robot, SimRobot) and not robot.is_connected
    assert robot.pose.x == 1.0 and robot.pose.yaw == pytest.approx(math.pi / 2)
    src = cli.build_pose_source(args, robot, name="r1")
    assert isinstance(src, SimPoseSource) and src.noise_xy == 0.01
    assert src.noise_yaw == pytest.approx(math.radians(1.0))


def test_create_driver_is_built_not_connected():
    args = parse("--driver", "create", "--port", "/dev/ttyUSB0", "--model", "create2", "--watchdog", "0.3")
    robot = cli.build_robot(args)
    assert isinstance(robot, CreateRobot) and not robot.is_connected
    assert robot.baudrate == 115200 and robot.watchdog_timeout == 0.3 and robot.mode == "safe"
    assert cli.build_robot(parse("--driver", "create", "--port", "x", "--watchdog", "0")).watchdog_timeout is None
    with pytest.raises(ValueError, match="--port"):
        cli.build_robot(parse("--driver", "create"))
    with pytest.raises(ValueError, match="--driver"):
        cli.build_robot(parse())


def test_other_pose_sources():
    args = parse("--driver", "create", "--port", "x", "--pose-source", "static", "--pose", "0.5,0,180")
    src = cli.build_pose_source(args, name="r9")
    assert isinstance(src, StaticPoseSource) and src.get("r9").pose.yaw == pytest.approx(math.pi)
    args = parse("--driver", "create", "--port", "x", "--pose-connect", "tcp/127.0.0.1:7447", "--pose-max-age", "0.2")
    src = cli.build_pose_source(args, fleet="lab")
    assert isinstance(src, NetworkPoseSource) and not src.is_open and src.max_age == 0.2 and src.fleet == "lab"
    assert src.transport is not None  # its own Zenoh session, opened and closed with it
    with pytest.raises(ValueError, match="--pose-connect"):
        cli.build_pose_source(parse("--driver", "create", "--port", "x"))
    with pytest.raises(ValueError, match="--pose"):
        cli.build_pose_source(parse("--pose-source", "static"))
    with pytest.raises(ValueError, match="sim"):
        cli.build_pose_source(parse("--driver", "create", "--port", "x", "--pose-source", "sim"))
    with pytest.raises(ValueError, match="--start-pose"):
        cli.build_robot(parse("--driver", "sim", "--start-pose", "1,2"))


def test_controller_and_speaker_options():
    args = parse("--stop-distance", "0.5", "--center-tolerance-deg", "5", "--max-speed", "0.2", "--speech", "silent")
    ctl = cli.build_controller(args)
    assert ctl.config.stop_distance == 0.5 and ctl.config.center_tolerance == pytest.approx(math.radians(5))
    assert ctl.config.max_v == 0.2
    assert cli.build_speaker(args).engine == "silent"
    with pytest.raises(ValueError, match="stop-distance"):
        cli.build_controller(parse("--stop-distance", "-1"))
    robot = cli.build_robot(parse("--driver", "sim"))
    fb = cli.build_feedback(args, robot, names={"p1": "Alice"})
    assert fb.controller.config.stop_distance == 0.5 and fb.name_of("p1") == "Alice"
    with robot:
        step = fb.update("p1", robot_pose=robot.pose_array(), person=(2.0, 0.0))
        assert step.speech.engine == "silent" and step.applied.v > 0
        robot.step_to(0.5)
        robot.step_to(0.2)  # the past: nothing happens
        assert robot.time == 0.5 and robot.pose.x > 0


def test_return_home_and_engage_hold_options():
    cfg = cli.build_controller(parse()).config  # no options: the method's, by default gazesel's
    assert cfg == ApproachConfig()
    assert (cfg.return_home, cfg.return_delay, cfg.engage_hold, cfg.switch_hold) == (True, 2.0, 8.0, 0.0)
    cfg = cli.build_controller(parse(), PAPER.approach).config  # --method paper: the paper's behaviour
    assert cfg == PAPER.approach
    assert (cfg.return_home, cfg.return_delay, cfg.engage_hold, cfg.switch_hold) == (False, 2.0, 0.0, None)
    args = parse("--return-home", "--return-delay", "0.5", "--engage-hold", "3")
    cfg = cli.build_controller(args, PAPER.approach).config
    assert (cfg.return_home, cfg.return_delay, cfg.engage_hold) == (True, 0.5, 3.0)
    cfg = cli.build_controller(parse("--engage-hold", "8", "--switch-hold", "0"), PAPER.approach).config
    assert cfg.switch_hold == 0.0


def test_the_methods_approach_and_its_overrides():
    fields = ("return_home", "return_delay", "engage_hold", "switch_hold", "engage_margin")
    cfg = cli.build_controller(parse(), GAZESEL.approach).config
    assert [getattr(cfg, f) for f in fields] == [True, 2.0, 8.0, 0.0, 0.15]
    assert cfg.stop_distance == 0.35  # the paper's geometry in both methods
    cfg = cli.build_controller(parse("--no-return-home", "--engage-margin", "0"), GAZESEL.approach).config
    assert [getattr(cfg, f) for f in fields] == [False, 2.0, 8.0, 0.0, 0.0]
    cfg = cli.build_controller(parse("--engage-margin", "0.1"), PAPER.approach).config  # on the paper's behaviour
    assert [getattr(cfg, f) for f in fields] == [False, 2.0, 0.0, None, 0.1]
    # the geometry options are in SI / degrees on any base; the base is not modified
    cfg = cli.build_controller(parse("--stop-distance", "0.5", "--center-tolerance-deg", "5"), PAPER.approach).config
    assert (cfg.stop_distance, cfg.center_tolerance, cfg.return_home) == (0.5, pytest.approx(math.radians(5)), False)
    assert PAPER.approach.stop_distance == 0.35


@pytest.mark.parametrize("argv, message", [
    (["--stop-distance", "-1"], "--stop-distance: expected a positive distance in metres, got -1.0"),
    (["--stop-distance", "nan"], "--stop-distance: expected a positive distance in metres, got nan"),
    (["--center-tolerance-deg", "200"], "--center-tolerance-deg: expected degrees in (0, 180), got 200.0"),
    (["--search-tolerance-deg", "0"], "--search-tolerance-deg: expected degrees in (0, 180), got 0.0"),
    (["--max-speed", "-0.3"], "--max-speed: expected a positive speed in m/s, got -0.3"),
    (["--max-turn-rate", "inf"], "--max-turn-rate: expected a positive turn rate in rad/s, got inf"),
    (["--return-delay", "-1"], "--return-delay: expected seconds >= 0, got -1.0"),
    (["--engage-hold", "nan"], "--engage-hold: expected seconds >= 0, got nan"),
    (["--switch-hold", "-2"], "--switch-hold: expected seconds >= 0, got -2.0"),
    (["--engage-margin", "-0.1"], "--engage-margin: expected metres >= 0, got -0.1"),
])
def test_bad_approach_numbers_name_the_option_in_its_unit(argv, message):
    args = parse(*argv)
    with pytest.raises(ValueError) as info:
        cli.check_approach_arguments(args)
    assert str(info.value) == message
    with pytest.raises(ValueError) as info:  # the builder checks the same way
        cli.build_controller(args)
    assert str(info.value) == message


@pytest.mark.parametrize("text, pose", [
    ("-1.5,0,90", (-1.5, 0.0, math.pi / 2)),
    ("-1,-2,-90", (-1.0, -2.0, -math.pi / 2)),
    ("-.5,1e-3,0", (-0.5, 1e-3, 0.0)),
])
def test_a_pose_may_start_with_a_minus_sign(text, pose):
    # argparse took "-1.5,0,90" for an unknown option: "--start-pose: expected one argument"
    args = parse("--driver", "sim", "--start-pose", text, "--pose", text)
    assert args.start_pose == text and args.pose == text
    assert cli.parse_pose_deg(args.pose, "--pose") == pytest.approx(pose)
    assert cli.build_robot(args).pose_array() == pytest.approx(pose)


def test_an_unknown_option_is_still_an_option():
    p = argparse.ArgumentParser()
    cli.add_driver_arguments(p)
    with pytest.raises(SystemExit):
        p.parse_args(["--start-pose", "-x"])  # not a number: an (unknown) option, as before
