"""Ros2Base against a scripted ROS 2 base in another process (tests/ros2_peer.py: cyclonedds
and rosbags only). Cyclone DDS runs on ``lo`` only, without multicast, one domain per test;
every wait is bounded and every process is stopped. The peer decodes each command with
rosbags, so values and bytes are checked by an independent codec."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from gazesel.hw import Limits, Ros2Base, Ros2BaseError
from gazesel.hw.pose import PoseUnavailableError, StalePoseError

from ros2_helpers import Peer

pytest.importorskip("cyclonedds", reason="the 'ros2' extra (cyclonedds) is not installed")
pytest.importorskip("rosbags", reason="rosbags (the independent CDR decoder) is not installed")

# the message types import cyclonedds, so they follow the importorskip
from gazesel.ros2 import msgs  # noqa: E402 - after the importorskip

pytestmark = pytest.mark.network


@pytest.fixture
def peer_factory(tmp_path, domain):
    peers: list[Peer] = []

    def start(*args: str) -> Peer:
        p = Peer(tmp_path / f"peer{len(peers)}.log", domain, *args)
        peers.append(p)
        return p

    yield start
    for p in peers:
        p.stop()


def _padded(raw: bytes) -> str:
    return raw.ljust((len(raw) + 3) & ~3, b"\0").hex()


def test_commands_reach_the_base_as_ros2_twists_clipped_and_a_stop_on_close(peer_factory):
    peer = peer_factory()
    base = Ros2Base(limits=Limits(max_v=0.3, max_omega=1.0))
    with base:
        assert base.subscribers() == 1
        a = base.drive(0.2, 0.5)
        b = base.drive(0.6, 0.5)  # clipped as a whole: same arc, half the speed
        assert (a.v, a.omega, a.clipped) == (0.2, 0.5, False)
        assert (b.v, b.omega, b.clipped) == (0.3, 0.25, True)
        peer.wait_for(lambda c: len(c) >= 2, 5)
    cmds = peer.wait_for(lambda c: len(c) >= 3, 5)
    assert [(c["v"], c["omega"]) for c in cmds] == [(0.2, 0.5), (0.3, 0.25), (0.0, 0.0)]
    assert all(c["others"] == [0.0, 0.0, 0.0, 0.0] for c in cmds)
    want = [msgs.Twist(msgs.Vector3(v, 0, 0), msgs.Vector3(0, 0, w)).serialize() for v, w in ((0.2, 0.5), (0.3, 0.25))]
    assert [c["hex"] for c in cmds[:2]] == [_padded(r) for r in want]
    assert not base.is_connected
    with pytest.raises(ConnectionError, match="not connected"):
        base.drive(0.1, 0.0)
    base.close()  # idempotent


def test_the_watchdog_stops_the_base_when_the_loop_goes_silent(peer_factory):
    peer = peer_factory()
    with Ros2Base(watchdog_timeout=0.3) as base:
        for _ in range(5):
            base.drive(0.2, 0.0)
            time.sleep(0.05)
        cmds = peer.wait_for(lambda c: len(c) >= 6, 5)  # the loop is silent from here
        time.sleep(0.5)  # more stops would show here: only one is sent
        assert base.watchdog_stops == 1 and not base.moving
    cmds = peer.wait_for(lambda c: len(c) >= 7, 5)
    assert [c["v"] for c in cmds] == [0.2] * 5 + [0.0, 0.0]  # the watchdog's stop, then close()'s
    gap = cmds[5]["src"] - cmds[4]["src"]  # the writer's time stamps
    assert 0.3 <= gap < 0.5, gap


def test_no_base_is_a_connection_error_naming_the_topic_and_domain(domain):
    base = Ros2Base("/nobody/cmd_vel", connect_timeout=0.5)
    t0 = time.monotonic()
    with pytest.raises(Ros2BaseError, match=f"no ROS 2 base subscribes to /nobody/cmd_vel on domain {domain}"):
        base.connect()
    assert time.monotonic() - t0 < 5
    assert not base.is_connected
    assert isinstance(Ros2BaseError("x"), ConnectionError)
    base.close()


def test_a_base_that_goes_away_makes_drive_raise_and_the_driver_close(peer_factory):
    peer = peer_factory()
    base = Ros2Base()
    base.connect()
    try:
        base.drive(0.1, 0.0)
        assert peer.stop() == 0  # a clean exit deletes its participant: the match ends
        deadline = time.monotonic() + 10
        with pytest.raises(Ros2BaseError, match="no longer subscribes to /cmd_vel"):
            while time.monotonic() < deadline:
                base.drive(0.1, 0.0)
                time.sleep(0.05)
        assert not base.is_connected
    finally:
        base.close()


def test_twist_stamped_carries_the_frame_and_the_time(peer_factory):
    peer = peer_factory("--stamped")
    with Ros2Base("/cmd_vel", None, stamped=True, frame_id="base_footprint") as base:
        t0 = time.time()
        base.drive(0.1, -0.2)
        cmds = peer.wait_for(lambda c: len(c) >= 1, 5)
    c = cmds[0]
    assert (c["v"], c["omega"], c["frame_id"]) == (0.1, -0.2, "base_footprint")
    assert t0 - 0.01 <= c["stamp"] <= c["t"]


def test_odometry_not_the_command_moves_the_robot(peer_factory):
    """The base turns by itself (it ignores the commands); the approach controller, fed the pose
    source of /odom, turns toward the person at its left until odometry says the robot has turned
    past her, and then back: only the odometry can have changed the command."""
    from gazesel.hw.feedback import SelectionFeedback, Speaker

    peer = peer_factory("--ignore-commands", "--yaw-rate", "0.6", "--rate", "20")
    person = (1.0, 3.0)  # world; the odometry frame sits at (1, 1) facing +x: the person is at bearing +90 deg
    with Ros2Base(limits=Limits(max_v=0.3, max_omega=1.5)) as base:
        poses = base.pose_source("robot_0", origin=(1.0, 1.0, 0.0))
        feedback = SelectionFeedback(base, speaker=Speaker("silent"))
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            try:
                poses.get("robot_0")
                break
            except PoseUnavailableError:
                time.sleep(0.02)
        steps = []
        t_end = time.monotonic() + 3.5  # 0.6 rad/s: past +90 deg after about 2.6 s from the start
        while time.monotonic() < t_end:
            p = poses.get("robot_0")
            step = feedback.update("alice", robot_pose=p.as_array(), person=person)
            steps.append((p.pose, step.applied))
            time.sleep(0.05)
        feedback.halt()
    assert base.odom_received >= 40 and base.odom_rejected == 0
    assert all(abs(pose.x - 1.0) < 1e-9 and abs(pose.y - 1.0) < 1e-9 for pose, _ in steps)  # it never drove
    yaws = np.unwrap([pose.yaw for pose, _ in steps])
    assert yaws[0] < math.pi / 2 - 0.35 and yaws[-1] > math.pi / 2 + 0.35
    signs = []
    for pose, applied in steps:
        err = math.atan2(person[1] - pose.y, person[0] - pose.x) - pose.yaw
        err = math.atan2(math.sin(err), math.cos(err))
        if abs(err) > 0.35:  # outside the centring tolerance the controller must turn toward her
            assert math.copysign(1.0, applied.omega) == math.copysign(1.0, err) and applied.omega != 0, (err, applied)
            signs.append(err > 0)
    assert True in signs and False in signs
    # the peer logged the yaw it published; the commands it received are the controller's turns
    assert np.unwrap([o["odom"][2] for o in peer.odometry()]).max() > math.pi / 2 + 0.35
    assert {math.copysign(1.0, c["omega"]) for c in peer.commands() if c["omega"]} == {1.0, -1.0}


def test_bad_odometry_is_counted_and_never_used(peer_factory):
    """The peer plays a hostile /odom publisher first: NaN positions, zero quaternions and strings
    that are not UTF-8 are rejected and never become a pose; the good samples after them are used, and go stale."""
    peer = peer_factory("--bad-first", "3", "--rate", "20")
    with Ros2Base() as base:
        deadline = time.monotonic() + 10
        while base.odom_received < 3 and time.monotonic() < deadline:
            if base.odom_received == 0:
                with pytest.raises(PoseUnavailableError):
                    base.odometry()
            time.sleep(0.01)
        assert base.odom_rejected == 9
        assert base.odom_last_error is not None and "UnicodeDecodeError" in base.odom_last_error  # no decode
        got = base.odometry(max_age=1.0).pose
        assert (got.x, got.y, got.yaw) == (0.0, 0.0, 0.0)  # the good ones: a base at rest at the origin
    assert any(r.get("bad_odom") == 9 for r in peer.records())
    time.sleep(0.1)
    with pytest.raises(StalePoseError):
        base.odometry(max_age=0.05)  # closed: nothing new arrives


def test_after_sigkill_no_stop_is_sent_only_the_bases_own_timeout_can_stop_it(peer_factory, domain):
    """What docs/ros2.md warns about: a killed process sends nothing, not even the watchdog's stop."""
    import signal
    import subprocess
    import sys

    from ros2_helpers import dds_env

    peer = peer_factory()
    code = ("import time\nfrom gazesel.hw import Ros2Base\nb = Ros2Base(watchdog_timeout=0.3)\nb.connect()\n"
            "while True:\n    b.drive(0.2, 0.0)\n    time.sleep(0.05)\n")
    robot = subprocess.Popen([sys.executable, "-c", code], env=dds_env(domain), stdout=subprocess.DEVNULL,
                             stderr=subprocess.PIPE)
    assert robot.stderr is not None
    try:
        peer.wait_for(lambda c: len(c) >= 5, 30)
        robot.send_signal(signal.SIGKILL)
        robot.wait(10)
    finally:
        if robot.poll() is None:
            robot.kill()
            robot.wait(10)
        robot.stderr.close()
    time.sleep(1.0)  # three watchdog time-outs: a live process would have sent its stop by now
    cmds = peer.commands()
    assert len(cmds) >= 5 and all((c["v"], c["omega"]) == (0.2, 0.0) for c in cmds)


def test_huge_finite_odometry_is_refused_and_counted_and_the_world_pose_stays_unknown(peer_factory):
    """A hostile /odom publisher sends finite but huge positions (+-1.7e308, valid quaternion): each
    is refused at the pose boundary and counted like a NaN sample, so the odometry stays unknown and
    the world pose through a rotated origin is 'unavailable', never a ValueError or a NaN."""
    from gazesel.hw.pose import MAX_POSE_COORDINATE

    peer_factory("--huge-odom", "--rate", "50")
    with Ros2Base() as base:
        source = base.pose_source("robot_0", origin=(1.0, 2.0, math.radians(45.0)))
        deadline = time.monotonic() + 10
        while base.odom_rejected < 5 and time.monotonic() < deadline:
            with pytest.raises(PoseUnavailableError):
                source.get("robot_0")
            time.sleep(0.01)
        assert base.odom_rejected >= 5 and base.odom_received == 0
        assert base.odom_last_error is not None and f"at most {MAX_POSE_COORDINATE:g} m" in base.odom_last_error
        with pytest.raises(PoseUnavailableError):
            base.odometry()


def test_the_odometry_bound_is_the_bases_setting():
    assert Ros2Base(odom_limit=10.0).odom_limit == 10.0
    with pytest.raises(ValueError, match="odom_limit"):
        Ros2Base(odom_limit=math.nan)


def test_the_base_node_name_and_namespace_are_checked_ros2_names():
    base = Ros2Base()
    assert (base.node_name, base.node_namespace) == ("gazesel_base", "/")
    assert Ros2Base(node_name="base_2", node_namespace="/robot_0").node_namespace == "/robot_0"
    with pytest.raises(ValueError, match="^node_name"):
        Ros2Base(node_name="2base")
    with pytest.raises(ValueError, match="^node_namespace"):
        Ros2Base(node_namespace="robot_0/")
