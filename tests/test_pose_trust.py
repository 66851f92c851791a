"""Network poses are untrusted input: bounded, checked, and with a fleet secret signed and fresh.

A pose decides every score a robot computes for the others, so a peer that can publish on
``gazesel/<fleet>/pose/<robot>`` could mislead the whole fleet: with a secret, only signed
pose frames (the HMAC scheme of every frame, ``tests/test_messages_pose.py``) that follow the
robot's last one by the replay rule of reports are taken; without one, what a peer can cost
is bounded.
"""

from __future__ import annotations

import time

import pytest

from gazesel.fleet.messages import MAX_POSE_BYTES, MessageError, PoseMessage, encode_pose
from gazesel.fleet.nodes import NetworkPoseSource, PosePublisher, replay_verdict
from gazesel.fleet.server import MAX_SEQ_JUMP, RESYNC_AFTER
from gazesel.fleet.transport import InProcessBus, pose_key
from gazesel.geometry import Pose2D
from gazesel.hw.pose import PoseUnavailableError

from fleet_helpers import endpoint, free_port

SECRET = b"fleet-test-secret-0123456789"


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def _frame(x, seq, stamp, epoch=1, robot="r1", secret=SECRET, fleet="lab"):
    return encode_pose(PoseMessage(fleet, robot, seq, stamp, (x, 0.0, 0.0), epoch), secret)


def test_only_signed_poses_are_taken_with_a_secret():
    src = NetworkPoseSource(InProcessBus().poses("lab"), secret=SECRET)
    for bad in (_frame(1.0, 1, 1.0, secret=None), _frame(1.0, 1, 1.0, secret=b"another-secret-0123456789")):
        with pytest.raises(MessageError, match="HMAC") as err:
            src.feed("r1", bad)
        assert err.value.reason == "unauthenticated"
    with pytest.raises(ValueError, match="names robot 'r2'"):  # another robot's signed pose, on r1's key
        src.feed("r1", _frame(1.0, 1, 1.0, robot="r2"))
    with pytest.raises(ValueError, match="of fleet 'other'"):
        src.feed("r1", _frame(1.0, 1, 1.0, fleet="other"))
    assert src.known_robots() == []
    src.feed("r1", _frame(1.0, 1, 1.0))
    assert src.get("r1").pose == Pose2D(1.0, 0.0, 0.0)


def test_a_replayed_pose_is_refused_and_a_newer_one_taken():
    clock = FakeClock()
    src = NetworkPoseSource(InProcessBus().poses("lab"), secret=SECRET, clock=clock)
    first = _frame(1.0, 1, 10.0)
    src.feed("r1", first)
    src.feed("r1", _frame(2.0, 2, 11.0))
    for old, why in ((first, "out of order"), (_frame(9.0, 2, 12.0), "duplicate"),
                     (_frame(9.0, 2 + MAX_SEQ_JUMP + 1, 12.0), "out of order"),  # a forged jump
                     (_frame(9.0, 5, 9.0, epoch=0), "out of order")):            # an earlier run's pose
        with pytest.raises(ValueError, match=f"{why}, a replayed pose"):
            src.feed("r1", old)
    assert src.get("r1").pose == Pose2D(2.0, 0.0, 0.0)
    src.feed("r1", _frame(3.0, 1, 20.0, epoch=2))  # a restarted publisher: a new epoch, newer stamp
    assert src.get("r1").pose == Pose2D(3.0, 0.0, 0.0)


def test_the_replay_rule_is_the_reports_rule():
    last = (1, 10, 50.0, 100.0)
    assert replay_verdict(None, 1, 0, 0.0, 0.0) is None
    assert replay_verdict(last, 1, 11, 51.0, 100.1) is None
    assert replay_verdict(last, 1, 10, 51.0, 100.1) == "duplicate"
    assert replay_verdict(last, 1, 9, 51.0, 100.1) == "out_of_order"
    assert replay_verdict(last, 1, 9, 51.0, 100.0 + RESYNC_AFTER) is None  # the sender resynchronises
    assert replay_verdict(last, 1, 9, 49.0, 100.0 + RESYNC_AFTER) == "out_of_order"  # an old frame
    assert replay_verdict(last, 1, 10 + MAX_SEQ_JUMP + 1, 51.0, 100.1) == "out_of_order"
    assert replay_verdict(last, 2, 1, 49.0, 100.1) == "out_of_order"
    assert replay_verdict(last, 2, 1, 50.0, 100.1) is None


def test_what_a_peer_can_cost_a_pose_source_is_bounded():
    src = NetworkPoseSource(InProcessBus().poses("lab"), max_robots=2)
    with pytest.raises(MessageError, match=f"over the size cap of {MAX_POSE_BYTES} bytes"):
        src.feed("r1", b" " * (MAX_POSE_BYTES + 1))
    with pytest.raises(ValueError, match="expected a robot id"):
        src.feed("-evil", _frame(0.0, 1, 1.0, secret=None))
    src.feed("r1", _frame(0.0, 1, 1.0, secret=None))
    src.feed("r2", _frame(0.0, 1, 1.0, robot="r2", secret=None))
    with pytest.raises(ValueError, match="2 robots"):
        src.feed("r3", _frame(0.0, 1, 1.0, robot="r3", secret=None))
    src.feed("r1", _frame(1.0, 2, 2.0, secret=None))  # a held robot goes on
    assert src.known_robots() == ["r1", "r2"] and src.get("r1").pose.x == 1.0


def test_refusals_from_the_transport_are_counted_never_raised():
    bus = InProcessBus()
    src = NetworkPoseSource(bus.poses("lab"), secret=SECRET)
    liar = bus.poses("lab", ())
    with src, liar:
        liar.send_pose("r1", _frame(9.0, 1, 1.0, secret=None))
        liar.send_pose("r1", b"\x00" * (MAX_POSE_BYTES + 10))
        liar.send_pose("r1", _frame(1.0, 1, 1.0)[:-3])  # cut short
        assert src.rejected == 3 and "gazesel/lab/pose/r1" in (src.last_error or "")
        with pytest.raises(PoseUnavailableError):
            src.get("r1")


@pytest.mark.network
def test_over_zenoh_a_peer_without_the_secret_cannot_move_a_robot():
    pytest.importorskip("zenoh")
    from gazesel.fleet.transport import ZenohConfig, ZenohTransport

    ep = endpoint(free_port())
    listener_t = ZenohTransport(ZenohConfig.for_server(ep))
    robot_t = ZenohTransport(ZenohConfig.for_robot(ep))
    liar_t = ZenohTransport(ZenohConfig.for_robot(ep))
    try:
        listener_t.open()
        robot_t.open(wait=5)
        liar_t.open(wait=5)
        src = NetworkPoseSource(listener_t.poses("lab"), secret=SECRET, max_age=5.0)
        pub = PosePublisher("r1", robot_t.poses("lab", ()), secret=SECRET)
        liar = PosePublisher("r1", liar_t.poses("lab", ()))
        with src, pub, liar:
            deadline = time.monotonic() + 10.0
            got = sent = None
            while got is None and time.monotonic() < deadline:
                sent = pub.publish((1.0, 2.0, 0.25))
                try:
                    got = src.get("r1")
                except PoseUnavailableError:
                    time.sleep(0.05)
            assert got is not None and got.pose == Pose2D(1.0, 2.0, 0.25) and sent is not None
            before = src.rejected
            deadline = time.monotonic() + 10.0
            while src.rejected < before + 15 and time.monotonic() < deadline:  # puts may be dropped under load
                liar.publish((9.0, 9.0, 0.0), stamp=time.time() + 100.0)         # unsigned
                liar_t.session.put(pose_key("lab", "r1"), b"\x00" * (MAX_POSE_BYTES + 10))  # oversized
                liar_t.session.put(pose_key("lab", "r1"), encode_pose(sent, SECRET))  # a captured frame
                time.sleep(0.05)
            assert src.rejected >= before + 15
            assert "gazesel/lab/pose/r1" in (src.last_error or "")
            assert src.get("r1").pose == Pose2D(1.0, 2.0, 0.25)
    finally:
        for t in (liar_t, robot_t, listener_t):
            t.close()
