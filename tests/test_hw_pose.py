"""Pose sources: static, simulated (truth plus noise), and the fleet's network poses (pose
frames on the fleet transport, in process and over Zenoh on 127.0.0.1) with staleness."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from gazesel.fleet.messages import PoseMessage, encode_pose
from gazesel.fleet.nodes import NetworkPoseSource, PosePublisher
from gazesel.fleet.transport import InProcessBus, NotConnected, pose_key
from gazesel.geometry import Pose2D
from gazesel.hw.pose import (
    PoseSource,
    PoseUnavailableError,
    SimPoseSource,
    StalePoseError,
    StaticPoseSource,
)
from gazesel.hw.twin import SimRobot

from fleet_helpers import endpoint, free_port


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def test_static_source():
    src = StaticPoseSource({"r1": (1.0, 2.0, 0.5), "r2": Pose2D.from_degrees(0, 0, 90)})
    with src:
        got = src.get("r1")
        assert got.pose == Pose2D(1.0, 2.0, 0.5) and got.age == 0.0
        assert src.pose("r2").yaw == pytest.approx(math.pi / 2)
        with pytest.raises(PoseUnavailableError, match="r3"):
            src.get("r3")
    with pytest.raises(ValueError, match="poses"):
        StaticPoseSource({"r1": (1.0, 2.0)})


def test_sim_source_noise_statistics_and_reproducibility():
    robot = SimRobot((1.0, -2.0, 3.1))
    src = SimPoseSource({"r": robot}, noise_xy=0.02, noise_yaw=math.radians(2.0), seed=3)
    draws = np.array([src.get("r").as_array() for _ in range(4000)])
    err = draws - robot.pose_array()
    err[:, 2] = np.arctan2(np.sin(err[:, 2]), np.cos(err[:, 2]))  # yaw noise across the +-pi seam
    assert np.all(np.abs(err.mean(axis=0)) < 4 * np.array([0.02, 0.02, math.radians(2.0)]) / math.sqrt(4000))
    np.testing.assert_allclose(err.std(axis=0), [0.02, 0.02, math.radians(2.0)], rtol=0.06)
    assert np.all((draws[:, 2] > -math.pi) & (draws[:, 2] <= math.pi))
    again = SimPoseSource({"r": robot}, noise_xy=0.02, noise_yaw=math.radians(2.0), seed=3)
    assert again.get("r").as_array().tolist() == draws[0].tolist()
    exact = SimPoseSource({"r": robot})
    assert exact.get("r").as_array().tolist() == robot.pose_array().tolist()
    with pytest.raises(ValueError, match="noise"):
        SimPoseSource({"r": robot}, noise_xy=-1.0)


def test_pose_key_and_names():
    assert pose_key("lab", "create-1") == "gazesel/lab/pose/create-1"
    for bad in ["", "a/b", "r*", "$x", "-x", ".x", "r" * 65]:
        with pytest.raises(ValueError, match="robot: expected a robot id"):
            pose_key("lab", bad)
    with pytest.raises(TypeError, match="robot: expected a robot id"):
        pose_key("lab", None)  # type: ignore[arg-type]  # the wrong type is the point of the test


def test_in_process_poses_reach_the_sources_that_receive_that_robot():
    bus = InProcessBus()
    everyone = NetworkPoseSource(bus.poses("lab"))
    only_r2 = NetworkPoseSource(bus.poses("lab", ["r2"]))
    other_fleet = NetworkPoseSource(bus.poses("elsewhere"))
    pub = PosePublisher("r1", bus.poses("lab", ()), clock=lambda: 42.0, epoch=1)
    assert isinstance(everyone, PoseSource) and everyone.robots is None and only_r2.robots == ("r2",)
    with pytest.raises(NotConnected, match="call open\\(\\) first"):
        pub.publish((0.0, 0.0, 0.0))
    with everyone, only_r2, other_fleet, pub:
        sent = pub.publish(Pose2D(1.0, 2.0, 0.25))
        assert (sent.seq, sent.stamp, sent.pose) == (1, 42.0, (1.0, 2.0, 0.25))
        got = everyone.get("r1")
        assert got.pose == Pose2D(1.0, 2.0, 0.25) and got.stamp == 42.0 and got.age < 1.0
        assert everyone.pose("r1") == Pose2D(1.0, 2.0, 0.25)
        for src in (only_r2, other_fleet):
            with pytest.raises(PoseUnavailableError, match="r1"):
                src.get("r1")
        assert everyone.known_robots() == ["r1"] and only_r2.known_robots() == []
        with pytest.raises(ValueError, match="pose"):
            pub.publish((0.0, math.nan, 0.0))
        assert pub.seq == 1  # nothing was sent
    assert not everyone.is_open
    everyone.close()  # idempotent


def test_staleness_with_a_fake_clock():
    clock = FakeClock()
    src = NetworkPoseSource(InProcessBus().poses("lab"), max_age=0.5, clock=clock)  # not opened: fed by hand
    with pytest.raises(PoseUnavailableError, match="r1"):
        src.get("r1")
    src.feed("r1", encode_pose(PoseMessage("lab", "r1", 1, 5.0, (1.0, 2.0, 0.0))))
    clock.t += 0.5
    got = src.get("r1")
    assert got.age == pytest.approx(0.5) and got.stamp == 5.0
    clock.t += 0.01
    with pytest.raises(StalePoseError, match="0.510 s old"):
        src.get("r1")
    assert issubclass(StalePoseError, PoseUnavailableError)
    with pytest.raises(ValueError, match="max_age"):
        NetworkPoseSource(InProcessBus().poses("lab"), max_age=0)


@pytest.mark.network
def test_zenoh_loopback_poses_and_staleness():
    pytest.importorskip("zenoh")
    from gazesel.fleet.transport import ZenohConfig, ZenohTransport

    ep = endpoint(free_port())
    clock = FakeClock()
    listener_t = ZenohTransport(ZenohConfig.for_server(ep))
    robot_t = ZenohTransport(ZenohConfig.for_robot(ep))
    src = NetworkPoseSource(listener_t.poses("lab"), max_age=0.5, clock=clock, transport=listener_t)
    try:
        src.open()  # opens its own transport, then its endpoint
        assert listener_t.is_open
        robot_t.open(wait=5)
        pub = PosePublisher("r1", robot_t.poses("lab", ()))
        other = PosePublisher("r1", robot_t.poses("otherfleet", ()))
        r2 = PosePublisher("r2", robot_t.poses("lab", ()))
        only_r2 = NetworkPoseSource(listener_t.poses("lab", ["r2"]), max_age=0.5, clock=clock)
        with src, pub, other, r2, only_r2:
            deadline = time.monotonic() + 10.0
            got = None
            while time.monotonic() < deadline:
                pub.publish((1.0, 2.0, 0.25), stamp=7.0 + pub.seq)
                other.publish((9.0, 9.0, 0.0))
                r2.publish((3.0, 3.0, 0.0))
                try:
                    got = src.get("r1")
                    src.get("r2")
                    only_r2.get("r2")
                    break
                except PoseUnavailableError:
                    time.sleep(0.05)
            assert got is not None, "no pose arrived over loopback within 10 s"
            assert got.pose == Pose2D(1.0, 2.0, 0.25) and got.stamp is not None and got.stamp >= 7.0
            assert src.known_robots() == ["r1", "r2"]  # the other fleet's key is not ours
            assert only_r2.known_robots() == ["r2"]  # subscribed to r2's key only
            clock.t += 0.6
            with pytest.raises(StalePoseError):
                src.get("r1")
            # a malformed sample is counted and does not replace the last good pose
            deadline = time.monotonic() + 10.0
            while src.rejected == 0 and time.monotonic() < deadline:  # a put may be dropped under load
                robot_t.session.put(pose_key("lab", "r1"), b'{"x": 1}')
                time.sleep(0.05)
            assert src.rejected >= 1 and src.last_error is not None and "msgpack" in src.last_error
            clock.t -= 0.6
            assert src.get("r1").pose == Pose2D(1.0, 2.0, 0.25)
        assert not listener_t.is_open  # closed with the source that owns it
        src.close()  # idempotent
        pub.close()
    finally:
        robot_t.close()
        listener_t.close()
