"""Network poses are untrusted input: bounded, checked, and with a fleet secret signed and fresh.

A pose decides every score a robot computes for the others, so a peer that can publish on
``gazesel/<fleet>/pose/<robot>`` could mislead the whole fleet: with a secret, only signed,
newer poses are taken (HMAC-SHA256 over the robot and the payload's bytes, checked here against
an independent ``hmac`` computation); without one, what a peer can cost is bounded.
"""

from __future__ import annotations

import hashlib
import hmac
import json
import time

import pytest

from gazesel.geometry import Pose2D
from gazesel.hw.pose import (
    MAX_POSE_PAYLOAD,
    PoseUnavailableError,
    ZenohPosePublisher,
    ZenohPoseSource,
    decode_pose_payload,
    encode_pose_payload,
    loopback_config,
    pose_key,
)

from fleet_helpers import endpoint, free_port

SECRET = b"fleet-test-secret-0123456789"


def test_a_signed_payload_is_the_json_a_newline_and_the_hmac_of_robot_and_bytes():
    data = encode_pose_payload((1.0, -2.0, 0.5), stamp=12.5, secret=SECRET, robot="r1")
    body, tag = data.rsplit(b"\n", 1)
    assert json.loads(body) == {"x": 1.0, "y": -2.0, "yaw": 0.5, "stamp": 12.5}
    want = hmac.new(SECRET, b"gazesel/pose\x00r1\x00" + body, hashlib.sha256).hexdigest().encode()
    assert tag == want
    assert decode_pose_payload(data, secret=SECRET, robot="r1") == (Pose2D(1.0, -2.0, 0.5), 12.5)


@pytest.mark.parametrize("bad", [
    encode_pose_payload((1.0, 2.0, 0.0), stamp=1.0),                                   # unsigned
    encode_pose_payload((1.0, 2.0, 0.0), stamp=1.0, secret=b"another-secret-0123456", robot="r1"),
    encode_pose_payload((1.0, 2.0, 0.0), stamp=1.0, secret=SECRET, robot="r2"),         # another robot's
    encode_pose_payload((1.0, 2.0, 0.0), stamp=1.0, secret=SECRET, robot="r1").replace(b"2.0", b"3.0"),
])
def test_unsigned_or_wrongly_signed_poses_are_refused(bad):
    with pytest.raises(ValueError, match="unauthenticated"):
        decode_pose_payload(bad, secret=SECRET, robot="r1")


def test_a_signed_pose_needs_its_stamp():
    with pytest.raises(ValueError, match="stamp"):
        encode_pose_payload((0.0, 0.0, 0.0), secret=SECRET, robot="r1")
    body = b'{"x": 0, "y": 0, "yaw": 0}'
    tag = hmac.new(SECRET, b"gazesel/pose\x00r1\x00" + body, hashlib.sha256).hexdigest().encode()
    with pytest.raises(ValueError, match="stamp"):
        decode_pose_payload(body + b"\n" + tag, secret=SECRET, robot="r1")


def test_a_replayed_pose_is_refused_and_a_newer_one_taken():
    src = ZenohPoseSource("lab", secret=SECRET)
    first = encode_pose_payload((1.0, 0.0, 0.0), stamp=10.0, secret=SECRET, robot="r1")
    src.feed("r1", first)
    src.feed("r1", encode_pose_payload((2.0, 0.0, 0.0), stamp=11.0, secret=SECRET, robot="r1"))
    for old in (first, encode_pose_payload((9.0, 0.0, 0.0), stamp=11.0, secret=SECRET, robot="r1")):
        with pytest.raises(ValueError, match="replayed"):
            src.feed("r1", old)
    assert src.get("r1").pose == Pose2D(2.0, 0.0, 0.0)


def test_what_a_peer_can_cost_a_pose_source_is_bounded():
    src = ZenohPoseSource("lab", max_robots=2)
    with pytest.raises(ValueError, match=f"at most {MAX_POSE_PAYLOAD} bytes"):
        src.feed("r1", b" " * (MAX_POSE_PAYLOAD + 1))
    with pytest.raises(ValueError, match="expected a robot id"):
        src.feed("-evil", encode_pose_payload((0.0, 0.0, 0.0)))
    src.feed("r1", encode_pose_payload((0.0, 0.0, 0.0)))
    src.feed("r2", encode_pose_payload((0.0, 0.0, 0.0)))
    with pytest.raises(ValueError, match="2 robots"):
        src.feed("r3", encode_pose_payload((0.0, 0.0, 0.0)))
    src.feed("r1", encode_pose_payload((1.0, 0.0, 0.0)))  # a held robot goes on
    assert src.known_robots() == ["r1", "r2"] and src.get("r1").pose.x == 1.0


@pytest.mark.network
def test_over_zenoh_a_peer_without_the_secret_cannot_move_a_robot():
    pytest.importorskip("zenoh")
    ep = endpoint(free_port())
    src = ZenohPoseSource("lab", secret=SECRET, config=loopback_config(listen=[ep]), max_age=5.0)
    pub = ZenohPosePublisher("lab", "r1", secret=SECRET, config=loopback_config(connect=[ep]))
    liar = ZenohPosePublisher("lab", "r1", config=loopback_config(connect=[ep]))
    with src, pub, liar:
        deadline = time.monotonic() + 10.0
        got = None
        while got is None and time.monotonic() < deadline:
            pub.publish((1.0, 2.0, 0.25))
            try:
                got = src.get("r1")
            except PoseUnavailableError:
                time.sleep(0.05)
        assert got is not None and got.pose == Pose2D(1.0, 2.0, 0.25)
        before = src.rejected
        for _ in range(5):
            liar.publish((9.0, 9.0, 0.0), stamp=time.time() + 100.0)
            liar._session.put(pose_key("lab", "r1"), b"\x00" * (MAX_POSE_PAYLOAD + 10))
        deadline = time.monotonic() + 5.0
        while src.rejected < before + 10 and time.monotonic() < deadline:
            time.sleep(0.02)
        assert src.rejected >= before + 10
        assert src.get("r1").pose == Pose2D(1.0, 2.0, 0.25)
