"""Fleet messages: round trips, the documented wire layout, and every way a frame is refused."""

from __future__ import annotations

import hashlib
import hmac
from typing import Any

import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gazesel.fleet.messages import (
    DEFAULT_MAX_BYTES,
    SCHEMA_VERSION,
    Assignment,
    MessageError,
    OversizedMessage,
    ScoreReport,
    SelectionUpdate,
    Unauthenticated,
    VersionMismatch,
    check_name,
    decode_report,
    decode_selection,
    encode_report,
    encode_selection,
    load_secret,
)

from paper_reference import IDENTITIES, ROBOTS, TABLE_III

SECRET = b"0123456789abcdef-fleet-secret"


def table_report(robot: str = "robot_1", seq: int = 7, **kw) -> ScoreReport:
    args: dict[str, Any] = dict(fleet="lab", robot=robot, seq=seq, stamp=1234.5, robots=ROBOTS, identities=IDENTITIES,
                scores=TABLE_III.get(robot, TABLE_III["robot_1"]), pose=(1.0, -2.0, 0.5), epoch=99)
    args.update(kw)
    return ScoreReport(**args)


def test_report_round_trip_keeps_every_field_exactly():
    rep = table_report()
    back = decode_report(encode_report(rep))
    assert back == rep
    assert back.scores.dtype == np.float64 and back.scores.tolist() == TABLE_III["robot_1"]
    assert back.pose == (1.0, -2.0, 0.5) and back.epoch == 99 and back.seq == 7


def test_wire_layout_is_the_documented_one():
    """docs/protocol.md: a map {v, kind, body[, hmac]}; body scores = row-major little-endian float64."""
    rep = table_report()
    frame = msgpack.unpackb(encode_report(rep, SECRET), raw=False)
    assert set(frame) == {"v", "kind", "body", "hmac"}
    assert frame["v"] == 1 and SCHEMA_VERSION == 2 and frame["kind"] == "report"  # no uncertainty: version 1
    expected = hmac.new(SECRET, b"gazesel/report\x00" + frame["body"], hashlib.sha256).digest()
    assert frame["hmac"] == expected
    body = msgpack.unpackb(frame["body"], raw=False)
    assert body["shape"] == [3, 3]
    assert np.frombuffer(body["scores"], dtype="<f8").reshape(3, 3).tolist() == TABLE_III["robot_1"]
    assert body["robots"] == ROBOTS and body["identities"] == IDENTITIES


def test_a_report_built_by_another_stack_decodes():
    body = msgpack.packb({
        "fleet": "lab", "robot": "r9", "epoch": 1, "seq": 3, "stamp": 10.0, "pose": None,
        "robots": ["r9"], "identities": ["Ann", "Bo"], "shape": [1, 2],
        "scores": np.array([[55.5, -1.0]], dtype="<f8").tobytes(),
    }, use_bin_type=True)
    frame = msgpack.packb({"v": 1, "kind": "report", "body": body}, use_bin_type=True)
    rep = decode_report(frame)
    assert rep.robot == "r9" and rep.scores.tolist() == [[55.5, -1.0]] and rep.pose is None


names = st.text(alphabet="abcdefghijklmnopqrstuvwxyz0123456789_", min_size=1, max_size=12)
# identity names: any printable text without white space at either end (the one identity rule)
person_names = st.text(st.characters(blacklist_categories=("Cc", "Cs", "Zl", "Zp")), min_size=1,
                       max_size=10).filter(lambda s: s == s.strip())


@settings(max_examples=60)
@given(
    robots=st.lists(names, min_size=0, max_size=5, unique=True),
    identities=st.lists(person_names, min_size=0, max_size=5, unique=True),
    data=st.data(),
)
def test_round_trip_property(robots, identities, data):
    shape = (len(robots), len(identities))
    values = data.draw(st.lists(st.floats(-1, 100, allow_nan=False), min_size=shape[0] * shape[1],
                                max_size=shape[0] * shape[1]))
    scores = np.array(values, dtype=float).reshape(shape)
    rep = ScoreReport("f", "me", data.draw(st.integers(0, 2**64 - 1)), data.draw(st.floats(-1e9, 1e9)),
                      tuple(robots), tuple(identities), scores, epoch=data.draw(st.integers(0, 2**64 - 1)))
    for secret in (None, SECRET):
        assert decode_report(encode_report(rep, secret), secret) == rep


def test_report_does_not_keep_or_alter_the_callers_array():
    scores = np.array(TABLE_III["robot_0"], dtype=float)
    rep = table_report("robot_0", scores=scores)
    scores[0, 0] = 1.0
    assert rep.scores[0, 0] == 95.0
    with pytest.raises(ValueError):
        rep.scores[0, 0] = 3.0  # read-only


@pytest.mark.parametrize(
    "kw, exc, words",
    [
        (dict(fleet="a/b"), ValueError, "fleet"),
        (dict(robot=""), ValueError, "robot"),
        (dict(robot=3), TypeError, "robot"),
        (dict(seq=-1), ValueError, "seq"),
        (dict(seq=1.5), TypeError, "seq"),
        (dict(seq=True), TypeError, "seq"),
        (dict(stamp=float("nan")), ValueError, "stamp"),
        (dict(scores=[[1, 2, 3]]), ValueError, "shape"),
        (dict(scores=[[101, 0, 0]] * 3), ValueError, "at most 100"),
        (dict(scores=[[np.inf, 0, 0]] * 3), ValueError, "finite"),
        (dict(robots=["robot_0", "robot_0", "robot_2"]), ValueError, "more than once"),
        (dict(robots=["robot_0", "a\nb", "robot_2"]), ValueError, r"robots\[1\]"),
        (dict(robots=["robot_0", 7, "robot_2"]), TypeError, r"robots\[1\]"),
        (dict(identities=["Mary", "", "Bill"]), ValueError, "identities"),
        (dict(pose=(1.0, 2.0)), ValueError, "pose"),
        (dict(pose=(1.0, 2.0, float("inf"))), ValueError, "pose"),
    ],
)
def test_bad_report_fields_are_named(kw, exc, words):
    with pytest.raises(exc, match=words):
        table_report(**kw)


@pytest.mark.parametrize("bad", ["", "a b", "*", "x/y", "-lead", ".dot", "a" * 65, "ü"])
def test_ids_that_cannot_be_key_segments_are_refused(bad):
    with pytest.raises(ValueError, match="robot"):
        check_name(bad, "robot")


def test_oversized_frames_are_refused_before_parsing():
    data = b"\xc1" * (DEFAULT_MAX_BYTES + 1)  # 0xc1 is never valid msgpack: parsing would fail differently
    with pytest.raises(OversizedMessage) as info:
        decode_report(data)
    assert info.value.reason == "oversized"
    small = encode_report(table_report())
    with pytest.raises(OversizedMessage):
        decode_report(small, max_bytes=len(small) - 1)
    assert decode_report(small, max_bytes=len(small)) == table_report()


def test_wrong_version_is_its_own_reason():
    frame = msgpack.unpackb(encode_report(table_report()), raw=False)
    for v in (3, 0, True, "1"):
        frame["v"] = v
        with pytest.raises(VersionMismatch, match="schema version") as info:
            decode_report(msgpack.packb(frame, use_bin_type=True))
        assert info.value.reason == "version"
    sel = msgpack.unpackb(encode_selection(SelectionUpdate("lab", 1, 0.0, ())), raw=False)
    sel["v"] = 2  # a selection has only version 1
    with pytest.raises(VersionMismatch, match="reads 1"):
        decode_selection(msgpack.packb(sel, use_bin_type=True))


def test_hmac_is_required_and_checked_with_a_secret():
    rep = table_report()
    with pytest.raises(Unauthenticated, match="no HMAC"):
        decode_report(encode_report(rep), SECRET)
    with pytest.raises(Unauthenticated, match="wrong HMAC"):
        decode_report(encode_report(rep, b"another-secret-of-16+"), SECRET)
    frame = msgpack.unpackb(encode_report(rep, SECRET), raw=False)
    body = msgpack.unpackb(frame["body"], raw=False)
    body["seq"] += 1  # tampered payload, original tag
    frame["body"] = msgpack.packb(body, use_bin_type=True)
    with pytest.raises(Unauthenticated):
        decode_report(msgpack.packb(frame, use_bin_type=True), SECRET)
    assert decode_report(encode_report(rep, SECRET), SECRET) == rep
    # a tag over a report does not authenticate the same bytes as a selection
    frame = msgpack.unpackb(encode_report(rep, SECRET), raw=False)
    frame["kind"] = "selection"
    with pytest.raises(MessageError):
        decode_selection(msgpack.packb(frame, use_bin_type=True), SECRET)


def test_short_secrets_are_refused():
    with pytest.raises(ValueError, match="at least 16 bytes"):
        encode_report(table_report(), b"short")


def _body_frame(body: dict, kind: str = "report") -> bytes:
    return msgpack.packb({"v": 1, "kind": kind, "body": msgpack.packb(body, use_bin_type=True)}, use_bin_type=True)


def _good_body() -> dict:
    return msgpack.unpackb(msgpack.unpackb(encode_report(table_report()), raw=False)["body"], raw=False)


@pytest.mark.parametrize(
    "mutate, words",
    [
        (lambda b: b.pop("seq"), "missing"),
        (lambda b: b.update(extra=1), "unknown"),
        (lambda b: b.update(shape=[3, 2]), "shape"),
        (lambda b: b.update(scores=b["scores"][:-8]), "bytes"),
        (lambda b: b.update(scores=[1, 2]), "scores"),
        (lambda b: b.update(robots="robot_0"), "robots"),
        (lambda b: b.update(seq="7"), "seq"),
        (lambda b: b.update(stamp=None), "stamp"),
        (lambda b: b.update(pose="here"), "pose"),
        (lambda b: b.update(scores=np.full(9, 250.0).astype("<f8").tobytes()), "at most"),
        (lambda b: b.update(scores=np.full(9, np.nan).astype("<f8").tobytes()), "finite"),
    ],
)
def test_malformed_bodies_are_refused_with_the_fault(mutate, words):
    body = _good_body()
    mutate(body)
    with pytest.raises(MessageError, match=words) as info:
        decode_report(_body_frame(body))
    assert info.value.reason == "malformed"


@pytest.mark.parametrize(
    "data",
    [b"", b"\x00", b"\xc1", b"\x93\x01\x02\x03", msgpack.packb([1, 2]), msgpack.packb({"v": 1}),
     msgpack.packb({"v": 1, "kind": "report", "body": "text"}), msgpack.packb({1: 2}),
     msgpack.packb({"v": 1, "kind": "report", "body": b"\xc1"})],
)
def test_garbage_is_malformed(data):
    with pytest.raises(MessageError) as info:
        decode_report(data)
    assert info.value.reason in ("malformed", "version")


@settings(max_examples=200)
@given(st.binary(max_size=300))
def test_random_bytes_only_ever_raise_message_error(data):
    with pytest.raises(MessageError):
        decode_report(data)


@settings(max_examples=100)
@given(st.data())
def test_every_truncation_or_bit_flip_of_a_signed_frame_is_refused(data):
    good = encode_report(table_report(), SECRET)
    if data.draw(st.booleans()):
        bad = good[: data.draw(st.integers(0, len(good) - 1))]
    else:
        i = data.draw(st.integers(0, len(good) - 1))
        bad = good[:i] + bytes([good[i] ^ (1 << data.draw(st.integers(0, 7)))]) + good[i + 1:]
    with pytest.raises(MessageError):
        decode_report(bad, SECRET)


def test_selection_round_trip_and_per_robot_view():
    upd = SelectionUpdate("lab", 5, 12.5, (Assignment("robot_0", "Mary", 94.0), Assignment("robot_1", None, None)),
                          ("robot_0", "robot_1"), epoch=3)
    for secret in (None, SECRET):
        assert decode_selection(encode_selection(upd, secret), secret) == upd
    one = upd.for_robot("robot_1")
    assert one.entries == (Assignment("robot_1", None, None),) and one.seq == 5 and one.alive == ()
    assert upd.for_robot("robot_9").entries == (Assignment("robot_9", None, None),)
    assert upd.as_dict() == {"robot_0": "Mary"} and upd.identity_of("robot_1") is None
    assert SelectionUpdate.from_dict(upd.to_dict()) == upd


@pytest.mark.parametrize(
    "make, words",
    [
        (lambda: Assignment("r", "Mary", None), "both"),
        (lambda: Assignment("r", None, 50.0), "both"),
        (lambda: Assignment("r", "Mary", 120.0), "score"),
        (lambda: SelectionUpdate("f", 1, 0.0, (Assignment("a", "M", 1.0), Assignment("b", "M", 2.0))), "identity"),
        (lambda: SelectionUpdate("f", 1, 0.0, (Assignment("a", "M", 1.0), Assignment("a", None, None))), "robot"),
        (lambda: SelectionUpdate("f", 1, 0.0, ("a",)), "Assignment"),  # type: ignore[arg-type]  # the wrong type is the point
    ],
)
def test_bad_selections_are_refused(make, words):
    with pytest.raises((ValueError, TypeError), match=words):
        make()


def test_a_report_frame_is_not_a_selection_frame():
    with pytest.raises(MessageError, match="kind"):
        decode_selection(encode_report(table_report()))


def test_load_secret(tmp_path):
    p = tmp_path / "k"
    p.write_bytes(SECRET + b"\n")
    assert load_secret(p) == SECRET
    p.write_bytes(b"short\n")
    with pytest.raises(ValueError, match="at least 16"):
        load_secret(p)
    with pytest.raises(ValueError, match="cannot read"):
        load_secret(tmp_path / "missing")
