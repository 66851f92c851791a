"""ReportDecoder: the server's decoder must accept, refuse and explain exactly like decode_report,
whatever it remembers from earlier frames of the same robot."""

from __future__ import annotations

import hashlib
import hmac

import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gazesel.fleet.messages import MessageError, ReportDecoder, ScoreReport, decode_report, encode_report

from paper_reference import IDENTITIES, ROBOTS, TABLE_III

SECRET = b"0123456789abcdef-fleet-secret"


def rep(robot="robot_1", seq=1, robots=ROBOTS, identities=IDENTITIES, scores=None, **kw) -> ScoreReport:
    return ScoreReport("lab", robot, seq, 10.0, tuple(robots), tuple(identities),
                       np.array(TABLE_III["robot_1"]) if scores is None else scores, **kw)


def frame_of(body: dict) -> bytes:
    return msgpack.packb({"v": 1, "kind": "report", "body": msgpack.packb(body, use_bin_type=True)}, use_bin_type=True)


def body_of(report: ScoreReport) -> dict:
    return msgpack.unpackb(msgpack.unpackb(encode_report(report), raw=False)["body"], raw=False)


def outcome(fn, data):
    try:
        return ("ok", fn(data))
    except MessageError as exc:
        return (exc.reason, str(exc))


def test_round_trip_and_the_scores_are_a_read_only_float64_view():
    dec = ReportDecoder()
    for seq in (1, 2):
        r = rep(seq=seq, pose=(1.0, 2.0, 0.5), positions={"Mary": (1.0, 2.0)})
        back = dec.decode(encode_report(r))
        assert back == r == decode_report(encode_report(r))
    assert back.scores.dtype == np.float64 and back.scores.tolist() == TABLE_III["robot_1"]
    assert back.positions is not None
    assert back.pose == (1.0, 2.0, 0.5) and dict(back.positions) == {"Mary": (1.0, 2.0)}
    with pytest.raises(ValueError):
        back.scores[0, 0] = 1.0


def test_unchanged_lists_are_shared_between_reports_of_a_robot():
    dec = ReportDecoder()
    a, b = dec.decode(encode_report(rep(seq=1))), dec.decode(encode_report(rep(seq=2)))
    assert a.robots is b.robots and a.identities is b.identities


@pytest.mark.parametrize(
    "mutate, words",
    [
        (lambda b: b.update(robots=["robot_0", "robot_0", "robot_2"]), "more than once"),
        (lambda b: b.update(robots=["robot_0", "a/b", "robot_2"]), r"robots\[1\]"),
        (lambda b: b.update(robots=["robot_0", 7, "robot_2"]), r"robots\[1\]"),
        (lambda b: b.update(identities=["Mary", "", "Bill"]), r"identities\[1\]"),
        (lambda b: b.update(identities=["Mary", "Mary", "Bill"]), "more than once"),
        (lambda b: b.update(scores=np.full(9, 100.5).astype("<f8").tobytes()), "at most 100"),
        (lambda b: b.update(scores=np.full(9, -np.inf).astype("<f8").tobytes()), "finite"),
        (lambda b: b.update(scores=np.r_[np.zeros(8), np.nan].astype("<f8").tobytes()), "finite"),
        (lambda b: b.update(positions={"Nobody": [1.0, 2.0]}), "positions"),
        (lambda b: b.update(pose=[1.0, 2.0]), "pose"),
        (lambda b: b.update(fleet="a b"), "fleet"),
        (lambda b: b.update(seq=-3), "seq"),
    ],
)
def test_a_bad_frame_after_good_ones_of_the_same_robot_is_refused_like_decode_report(mutate, words):
    dec = ReportDecoder()
    for seq in (1, 2):
        dec.decode(encode_report(rep(seq=seq)))  # the decoder now remembers robot_1's lists
    body = body_of(rep(seq=3))
    mutate(body)
    bad = frame_of(body)
    with pytest.raises(MessageError, match=words) as info:
        dec.decode(bad)
    assert info.value.reason == "malformed"
    assert outcome(dec.decode, bad) == outcome(decode_report, bad)
    assert dec.decode(encode_report(rep(seq=4))).seq == 4  # and the next good one still passes


names = st.text(alphabet="abcdefghij_.-", min_size=0, max_size=4)


@settings(max_examples=150)
@given(st.lists(st.tuples(st.sampled_from(["r1", "r2"]), st.lists(names, max_size=3), st.lists(names, max_size=3),
                          st.lists(st.sampled_from([-1.0, 0.0, 55.5, 100.0, 100.5, float("nan")]), max_size=9)),
                min_size=1, max_size=8))
def test_any_stream_decodes_exactly_as_decode_report(stream):
    """Valid and invalid robots/identities/scores, in any order: the remembered lists never change a verdict."""
    dec = ReportDecoder(SECRET)
    for k, (robot, robots, ids, vals) in enumerate(stream):
        body = body_of(rep(robot=robot, seq=k + 1, robots=(), identities=(), scores=np.zeros((0, 0))))
        n = len(robots) * len(ids)
        flat = (vals * n)[:n] if vals else [0.0] * n
        body.update(robots=robots, identities=ids, shape=[len(robots), len(ids)],
                    scores=np.array(flat, dtype="<f8").tobytes())
        raw = msgpack.packb(body, use_bin_type=True)
        data = msgpack.packb({"v": 1, "kind": "report", "body": raw,
                              "hmac": hmac.new(SECRET, b"gazesel/report\x00" + raw, hashlib.sha256).digest()},
                             use_bin_type=True)
        got, want = outcome(dec.decode, data), outcome(lambda d: decode_report(d, SECRET), data)
        assert got == want  # the same report, or the same reason and message


def test_the_memory_is_bounded_and_the_settings_are_checked():
    dec = ReportDecoder(max_robots=3)
    for i in range(10):
        dec.decode(encode_report(rep(robot=f"r{i}")))
        assert len(dec._names) <= 3
    with pytest.raises(ValueError, match="max_robots"):
        ReportDecoder(max_robots=0)
    with pytest.raises(ValueError, match="max_bytes"):
        ReportDecoder(max_bytes=0)
    with pytest.raises(ValueError, match="at least 16"):
        ReportDecoder(b"short")


def test_the_size_cap_and_the_secret_apply():
    dec = ReportDecoder(SECRET, max_bytes=200)
    with pytest.raises(MessageError) as info:
        dec.decode(encode_report(rep(), SECRET))
    assert info.value.reason == "oversized"
    dec = ReportDecoder(SECRET)
    with pytest.raises(MessageError) as info:
        dec.decode(encode_report(rep()))
    assert info.value.reason == "unauthenticated"
    assert dec.decode(encode_report(rep(), SECRET)) == rep()
