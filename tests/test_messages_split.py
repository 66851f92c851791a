"""The frame splitter (``gazesel.fleet.messages._split_frame``): the fast way to the frame map of a
frame in the encoders' own layout, whose body is a view into the frame instead of a copy. Where
it answers, the answer must be what unpacking the frame gives; anything else must be left to
msgpack (``None``)."""

from __future__ import annotations

import msgpack
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from gazesel.fleet.messages import (
    ScoreReport,
    SelectionUpdate,
    _split_frame,
    decode_report,
    encode_report,
    encode_selection,
)

SECRET = b"0123456789abcdef-secret"


def unpacked(data):
    try:
        out = msgpack.unpackb(data, raw=False, strict_map_key=True, use_list=True)
    except Exception:
        return "invalid"
    return out


def as_plain(frame):
    return {k: bytes(v) if isinstance(v, memoryview) else v for k, v in frame.items()}


@st.composite
def frames(draw):
    n_r, n_h = draw(st.integers(0, 4)), draw(st.integers(0, 40))  # bodies under 256 B, under 64 KiB
    robots = tuple(f"r{i}" for i in range(n_r))
    ids = tuple(f"h{j}" for j in range(n_h))
    scores = np.array(draw(st.lists(st.integers(-1, 100), min_size=n_r * n_h, max_size=n_r * n_h)), float)
    positions = draw(st.none() | st.just({h: (1.0, 2.0) for h in ids[:2]}))
    rep = ScoreReport("lab", "r0", 1, 0.0, robots, ids, scores.reshape(n_r, n_h), positions=positions)
    return encode_report(rep, draw(st.sampled_from([None, SECRET])))


@settings(max_examples=300, deadline=None)
@given(data=frames(), edits=st.lists(st.tuples(st.integers(0, 10**6), st.integers(0, 255)), max_size=3),
       cut=st.integers(-3, 3))
def test_where_the_splitter_answers_it_is_what_unpacking_gives(data, edits, cut):
    assert as_plain(_split_frame(data, "report")) == unpacked(data)  # the encoders' own frames: always split
    raw = bytearray(data)
    for pos, val in edits:  # mostly in the header, where the splitter looks
        raw[pos % min(len(raw), 40)] = val
    edited = bytes(raw[: len(raw) + cut] if cut < 0 else raw + bytes(cut))
    got = _split_frame(edited, "report")
    if got is not None:
        assert as_plain(got) == unpacked(edited)


def test_the_view_is_the_frames_own_bytes_and_other_layouts_are_left_to_msgpack():
    rep = ScoreReport("lab", "r0", 1, 0.0, ("r0",), ("Mary",), np.array([[90.0]]))
    data = encode_report(rep)
    got = _split_frame(data, "report")
    assert got is not None
    assert isinstance(got["body"], memoryview) and got["body"].obj is data
    # the same map with its keys in another order, or a frame of another kind: not split
    other = msgpack.packb({"kind": "report", "v": 1, "body": bytes(got["body"])}, use_bin_type=True)
    assert _split_frame(other, "report") is None and decode_report(other) == rep
    assert _split_frame(data, "selection") is None
    sel = encode_selection(SelectionUpdate("lab", 1, 0.0, (), (), 1), SECRET)
    assert as_plain(_split_frame(sel, "selection")) == unpacked(sel)
    assert _split_frame(data + b"\x00", "report") is None  # trailing bytes: msgpack's "extra data"


def test_the_entry_lookups_of_an_update_equal_a_scan_of_its_entries():
    from gazesel.fleet.messages import Assignment

    entries = tuple(Assignment(f"r{i}", f"h{i}" if i % 2 else None, 90.0 - i if i % 2 else None) for i in range(7))
    upd = SelectionUpdate("lab", 3, 1.5, entries, tuple(e.robot for e in entries), 9)
    for e in entries:
        assert upd.entry(e.robot) is e and upd.identity_of(e.robot) == e.identity
        one = upd.for_robot(e.robot)
        assert one == SelectionUpdate("lab", 3, 1.5, (e,), (), 9)
    assert upd.entry("r9") is None and upd.identity_of("r9") is None
    assert upd.for_robot("r9") == SelectionUpdate("lab", 3, 1.5, (Assignment("r9", None, None),), (), 9)
    assert upd == SelectionUpdate("lab", 3, 1.5, entries, upd.alive, 9)  # the cached index is not a field
