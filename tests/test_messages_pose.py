"""Pose frames: the wire of every other frame (msgpack, one HMAC scheme), checked field by field.

A pose decides every score a robot computes for the others, so a pose frame is held to a
report's rules: bounded size, finite and bounded numbers, and with a fleet secret a valid
HMAC-SHA256 tag (checked here against an independent ``hmac`` computation).
"""

from __future__ import annotations

import hashlib
import hmac
import math
from typing import Any

import msgpack
import numpy as np
import pytest

from gazesel.fleet.messages import (
    MAX_POSE_BYTES,
    MessageError,
    PoseMessage,
    ScoreReport,
    decode_pose,
    decode_report,
    encode_pose,
    encode_report,
)
from gazesel.hw.pose import InvalidPoseError

SECRET = b"fleet-test-secret-0123456789"


def _msg(**kw):
    fields: dict[str, Any] = dict(fleet="lab", robot="r1", seq=3, stamp=12.5, pose=(1.0, -2.0, 0.5), epoch=9)
    fields.update(kw)
    return PoseMessage(**fields)


def test_a_signed_pose_frame_is_a_msgpack_map_with_the_hmac_of_kind_and_body():
    data = encode_pose(_msg(), SECRET)
    assert len(data) < 200
    frame = msgpack.unpackb(data, raw=False)
    assert sorted(frame) == ["body", "hmac", "kind", "v"] and frame["v"] == 1 and frame["kind"] == "pose"
    assert msgpack.unpackb(frame["body"], raw=False) == {"fleet": "lab", "robot": "r1", "epoch": 9, "seq": 3,
                                                          "stamp": 12.5, "pose": [1.0, -2.0, 0.5]}
    assert frame["hmac"] == hmac.new(SECRET, b"gazesel/pose\x00" + frame["body"], hashlib.sha256).digest()
    assert decode_pose(data, SECRET) == _msg()
    assert decode_pose(encode_pose(_msg())) == _msg()  # unsigned, for a fleet without a secret


def _retagged(data: bytes, body: bytes | None = None, tag: bytes | None = None) -> bytes:
    frame = msgpack.unpackb(data, raw=False)
    if body is not None:
        frame["body"] = body
    if tag is not None:
        frame["hmac"] = tag
    return msgpack.packb(frame, use_bin_type=True)


@pytest.mark.parametrize("bad", [
    encode_pose(_msg()),                                          # unsigned
    encode_pose(_msg(), b"another-secret-0123456789"),            # another fleet's secret
    _retagged(encode_pose(_msg(), SECRET), body=msgpack.packb(_msg(pose=(9.0, 9.0, 0.0)).to_dict())),  # tampered
    _retagged(encode_pose(_msg(), SECRET), tag=b"\x00" * 32),
])
def test_an_unsigned_or_wrongly_signed_pose_is_refused(bad):
    with pytest.raises(MessageError, match="HMAC") as err:
        decode_pose(bad, SECRET)
    assert err.value.reason == "unauthenticated"


def test_a_pose_frame_is_no_report_and_a_report_no_pose():
    rep = ScoreReport("lab", "r1", 1, 1.0, ("r1",), ("Ann",), np.array([[50.0]]))
    with pytest.raises(MessageError, match="expected kind 'pose'"):
        decode_pose(encode_report(rep, SECRET), SECRET)
    with pytest.raises(MessageError, match="expected kind 'report'"):
        decode_report(encode_pose(_msg(), SECRET), SECRET)


def test_an_oversized_pose_frame_is_dropped_unread():
    with pytest.raises(MessageError, match=f"over the size cap of {MAX_POSE_BYTES} bytes") as err:
        decode_pose(b"\x00" * (MAX_POSE_BYTES + 1))
    assert err.value.reason == "oversized"


def _body_frame(body) -> bytes:
    return msgpack.packb({"v": 1, "kind": "pose", "body": msgpack.packb(body, use_bin_type=True)},
                         use_bin_type=True)


@pytest.mark.parametrize(("change", "what"), [
    ({"pose": [1.0, math.nan, 0.0]}, r"pose\[1\]: expected a finite number"),
    ({"pose": [math.inf, 0.0, 0.0]}, r"pose\[0\]: expected a finite number"),
    ({"pose": [1.7e308, 0.0, 0.0]}, r"expected \|x\| and \|y\| at most 100000 m"),
    ({"pose": [1.0, 2.0]}, r"pose: expected \(x, y, yaw\)"),
    ({"pose": [True, 0.0, 0.0]}, r"pose\[0\]: expected a real number"),
    ({"pose": "1,2,3"}, r"pose: expected \(x, y, yaw\)"),
    ({"stamp": math.nan}, "stamp: expected a finite number"),
    ({"seq": -1}, r"seq: expected an integer in \[0, 2\*\*64\)"),
    ({"seq": 1.0}, r"seq: expected an integer in \[0, 2\*\*64\)"),
    ({"robot": "-evil"}, "robot: expected a robot id"),
    ({"extra": 1}, r"unknown key\(s\) \['extra'\]"),
])
def test_every_field_is_checked(change, what):
    body = {**_msg().to_dict(), **change}
    with pytest.raises(MessageError, match=what) as err:
        decode_pose(_body_frame(body))
    assert err.value.reason == "malformed"


def test_a_missing_field_is_named():
    body = _msg().to_dict()
    del body["epoch"]
    with pytest.raises(MessageError, match=r"missing key\(s\) \['epoch'\]"):
        decode_pose(_body_frame(body))


def test_the_constructor_is_the_boundary():
    assert _msg(pose=[1, 2, 3]).pose == (1.0, 2.0, 3.0)
    with pytest.raises(InvalidPoseError, match=r"expected \|x\| and \|y\| at most 100000 m"):
        _msg(pose=(2e5, 0.0, 0.0))
    with pytest.raises(TypeError, match="stamp: expected a real number"):
        _msg(stamp="now")
    with pytest.raises(TypeError, match="message: expected a PoseMessage"):
        encode_pose(_msg().to_dict())


def test_deep_nesting_is_malformed_not_a_crash():
    for data in (b"\x91" * 4000 + b"\xc0", _retagged(encode_pose(_msg()), body=b"\x91" * 3000 + b"\xc0")):
        with pytest.raises(MessageError, match="not valid msgpack") as err:
            decode_pose(data)
        assert err.value.reason == "malformed"
