"""encode_report assembles its frame by hand: it must be byte for byte what msgpack packs."""

from __future__ import annotations

import hashlib
import hmac

import msgpack
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from gazesel.fleet.messages import ScoreReport, decode_report, encode_report

SECRET = b"0123456789abcdef-fleet-secret"


def reference_frame(report: ScoreReport, secret: bytes | None) -> bytes:
    """The obvious encoder: pack the body map, then the frame map."""
    body = {
        "fleet": report.fleet, "robot": report.robot, "epoch": report.epoch, "seq": report.seq,
        "stamp": report.stamp, "pose": None if report.pose is None else list(report.pose),
        "robots": list(report.robots), "identities": list(report.identities), "shape": list(report.scores.shape),
        "scores": np.ascontiguousarray(report.scores, dtype="<f8").tobytes(),
    }
    if report.positions is not None:
        body["positions"] = {h: list(p) for h, p in report.positions.items()}
    payload = msgpack.packb(body, use_bin_type=True)
    frame = {"v": 1, "kind": "report", "body": payload}
    if secret is not None:
        frame["hmac"] = hmac.new(secret, b"gazesel/report\x00" + payload, hashlib.sha256).digest()
    return msgpack.packb(frame, use_bin_type=True)


@settings(max_examples=80)
@given(n_r=st.sampled_from([0, 1, 3, 40, 100]), n_h=st.sampled_from([0, 1, 4, 100, 130]),
       pose=st.booleans(), positions=st.booleans(), signed=st.booleans(), seq=st.integers(0, 2**64 - 1),
       stamp=st.floats(-1e9, 1e9))
def test_frames_equal_the_reference_encoder_byte_for_byte(n_r, n_h, pose, positions, signed, seq, stamp):
    """Sizes cross every msgpack bin header (bin8 / bin16 / bin32) and fixmap sizes 10 and 11."""
    rng = np.random.default_rng(n_r * 1000 + n_h)
    robots = tuple(f"r{i}" for i in range(n_r))
    ids = tuple(f"h{j}" for j in range(n_h))
    scores = np.where(rng.random((n_r, n_h)) < 0.3, -1.0, rng.uniform(0, 100, (n_r, n_h)))
    rep = ScoreReport("lab", "me", seq, stamp, robots, ids, scores, pose=(1.0, -2.0, 0.5) if pose else None,
                      positions={h: (0.5, 1.5) for h in ids[:2]} if positions else None, epoch=3)
    secret = SECRET if signed else None
    frame = encode_report(rep, secret)
    assert frame == reference_frame(rep, secret)
    assert decode_report(frame, secret) == rep


def test_a_fortran_ordered_or_integer_view_is_written_row_major():
    scores = np.asfortranarray(np.arange(6, dtype=float).reshape(2, 3))
    rep = ScoreReport("lab", "me", 1, 0.0, ("a", "b"), ("x", "y", "z"), scores)
    assert encode_report(rep) == reference_frame(rep, None)
    assert decode_report(encode_report(rep)).scores.tolist() == [[0, 1, 2], [3, 4, 5]]
