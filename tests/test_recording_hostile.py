"""Hostile recordings: ``gazesel replay`` reads any file in bounded memory and time, skips and
names damaged chunks, reads the chunks after them, and refuses bad recorded settings clearly.

The files are built here byte by byte (MCAP records: opcode, u64 length, fields), around the
start of a real recording; memory is measured in a forked child under ``RLIMIT_AS``, so a
regression fails the test instead of eating the machine.
"""

from __future__ import annotations

import json
import os
import pickle
import resource
import signal
import struct
import time
import zlib
from pathlib import Path

import numpy as np
import pytest

from gazesel.cli import main
from gazesel.fleet.messages import ScoreReport
from gazesel.fleet.recording import (
    MAX_CHUNK_BYTES,
    Recorder,
    RecordingError,
    ReplayResult,
    read_recording,
    replay,
)
from gazesel.fleet.server import SelectionServer

from paper_reference import IDENTITIES, ROBOTS, TABLE_III

zstandard = pytest.importorskip("zstandard")
pytest.importorskip("mcap")

MiB = 1 << 20


# ------------------------------------------------------------------ MCAP records, by hand


def _rec(op: int, body: bytes) -> bytes:
    return bytes([op]) + struct.pack("<Q", len(body)) + body


def _str(text: str) -> bytes:
    b = text.encode()
    return struct.pack("<I", len(b)) + b


def channel(cid: int, topic: str) -> bytes:
    return _rec(0x04, struct.pack("<HH", cid, 0) + _str(topic) + _str("json") + struct.pack("<I", 0))


def message(cid: int, seq: int, t_ns: int, data: bytes) -> bytes:
    return _rec(0x05, struct.pack("<HIQQ", cid, seq, t_ns, t_ns) + data)


def chunk(records: bytes, *, declared: int | None = None, crc: int | None = None, frame: bytes | None = None) -> bytes:
    data = zstandard.ZstdCompressor().compress(records) if frame is None else frame
    head = struct.pack("<QQQI", 0, 0, len(records) if declared is None else declared,
                       zlib.crc32(records) if crc is None else crc)
    return _rec(0x06, head + _str("zstd") + struct.pack("<Q", len(data)) + data)


def tiny_chunk(size: int, cid: int, *, declared: int | None = None, content_size: bool = True) -> bytes:
    """A chunk of ``size`` bytes of empty messages on channel ``cid``, compressed as a stream
    (never held whole): a few KB on disk."""
    one = message(cid, 0, 0, b"")
    n = size // len(one)
    cobj = zstandard.ZstdCompressor().compressobj(size=n * len(one) if content_size else -1)
    per = MiB // len(one)
    block = one * per
    parts, crc, left = [], 0, n
    while left:
        k = min(per, left)
        piece = block[:k * len(one)]
        crc = zlib.crc32(piece, crc)
        parts.append(cobj.compress(piece))
        left -= k
    parts.append(cobj.flush())
    frame = b"".join(parts)
    head = struct.pack("<QQQI", 0, 0, n * len(one) if declared is None else declared, crc)
    return _rec(0x06, head + _str("zstd") + struct.pack("<Q", len(frame)) + frame)


class Clock:
    t = 500.0

    def __call__(self) -> float:
        return self.t


class _Forger(Recorder):
    """A recorder that writes the first selection at or after ``tamper_at`` with Mary's
    robot selected by nobody: a forged record, which replay must find."""

    tamper_at: float | None = None

    def _on_update(self, update):
        d = update.to_dict()
        if self.tamper_at is not None and update.stamp >= self.tamper_at and any(
                e["identity"] == "Mary" for e in d["selection"]):
            self.tamper_at = None
            for e in d["selection"]:
                if e["identity"] == "Mary":
                    e["identity"], e["score"] = None, None
            self._write("selection", update.stamp, d)
            return
        super()._on_update(update)


def record_steps(path, steps: int = 12, tamper: int | None = None) -> list[int]:
    """A run of ``steps`` rounds (0.3 s apart) of three reports and a tick, one chunk per
    round; returns the byte offset of each chunk. Mary and Andy swap places every 4 rounds, so
    the selection changes (rounds 0, 4, 8, 12). ``tamper``: the first update from that round
    on is recorded forged."""
    clock = Clock()
    srv = SelectionServer("lab", clock=clock, liveliness=True, epoch=42)
    rec = _Forger(path, srv, flush_interval=3600)
    if tamper is not None:
        rec.tamper_at = 500.0 + 0.3 * tamper - 1e-6
    with rec:
        for r in ROBOTS:
            srv.set_alive(r, True)
        rec.flush()
        for step in range(steps):
            clock.t = 500.0 + 0.3 * step
            names = list(IDENTITIES)
            if (step // 4) % 2:  # Mary and Andy change places: so do their robots
                names[0], names[1] = names[1], names[0]
            for r in ROBOTS:
                srv.submit(ScoreReport("lab", r, step + 1, clock.t, tuple(ROBOTS), tuple(names),
                                       np.array(TABLE_III[r], float), epoch=1), defer=True)
            srv.tick()
            rec.flush()
    assert rec.tamper_at is None or tamper is None
    return _chunk_offsets(Path(path).read_bytes())


def _chunk_offsets(data: bytes) -> list[int]:
    """Offsets of the top-level chunk records of a well-formed file (walked record by record)."""
    pos, out = 8, []
    while pos + 9 <= len(data):
        op, n = struct.unpack_from("<BQ", data, pos)
        if op == 0x06:
            out.append(pos)
        if op == 0x0F:  # the data section ends
            break
        pos += 9 + n
    return out


def _start(path) -> bytes:
    """Header, settings: the bytes a recorder leaves when killed before any message."""
    rec = Recorder(path, SelectionServer("lab"))
    rec.open()
    head = Path(path).read_bytes()
    rec.close()
    return head


# ------------------------------------------------------------------ a forked child under a memory limit


def in_child(fn, *, limit: int = 600 * MiB, timeout: float = 120.0):
    """Run ``fn()`` in a forked child whose address space may grow ``limit`` bytes past the
    parent's; returns ``(value, peak RSS growth in bytes)``, or re-raises what it raised.
    The child is killed after ``timeout`` s (a stall fails the test)."""
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child
        os.close(r)
        try:
            with open("/proc/self/status") as fh:
                vm = next(int(line.split()[1]) * 1024 for line in fh if line.startswith("VmSize:"))
            resource.setrlimit(resource.RLIMIT_AS, (vm + limit, vm + limit))
            before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
            try:
                out: tuple = ("ok", fn())
            except BaseException as exc:  # reported to the parent, which fails the test
                out = ("raised", f"{type(exc).__name__}: {exc}"[:2000])
            grown = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before) * 1024
            payload = pickle.dumps((out, grown))
        except BaseException as exc:
            payload = pickle.dumps((("raised", f"child setup: {exc!r}"), 0))
        with os.fdopen(w, "wb") as fh:
            fh.write(payload)
        os._exit(0)
    os.close(w)
    deadline = time.monotonic() + timeout
    chunks = []
    os.set_blocking(r, False)
    while True:
        try:
            part = os.read(r, 1 << 16)
        except BlockingIOError:
            part = None
        if part:
            chunks.append(part)
        elif part == b"":
            break
        if time.monotonic() > deadline:
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
            os.close(r)
            pytest.fail(f"the child did not finish within {timeout} s")
        if part is None:
            time.sleep(0.01)
    os.close(r)
    _, status = os.waitpid(pid, 0)
    assert os.WIFEXITED(status), f"the child died: status {status}"
    (kind, value), grown = pickle.loads(b"".join(chunks))
    if kind == "raised":
        pytest.fail(f"the child raised {value}")
    return value, grown


# ------------------------------------------------------------------ row 9: bounded memory


def test_bomb_chunks_and_millions_of_ignored_messages_replay_in_bounded_memory(tmp_path):
    """Chunks declaring 60 MiB each (refused unread), zstd frames that hold more than their
    chunk declares (with and without a content size), and 2 x 16 MiB of tiny messages on a
    channel replay ignores (read, never kept), spliced into a real recording: replay reads
    the real run after them in a few MB and reproduces it; the damaged chunks are named."""
    path = tmp_path / "run.mcap"
    offsets = record_steps(path, steps=6)
    data = path.read_bytes()
    first = offsets[0]
    bomb60 = tiny_chunk(60 * MiB, 9)
    over = tiny_chunk(8 * MiB, 9, declared=1000)  # the frame's header says 8 MiB, the chunk 1000
    streamed = tiny_chunk(4 * MiB, 9, declared=4096, content_size=False)  # no size in the frame header
    fill = tiny_chunk(MAX_CHUNK_BYTES, 9)  # within the limit: 16 MiB of messages to skip
    hostile = chunk(channel(9, "/other/tiny")) + bomb60 * 40 + over + streamed + fill * 2
    assert len(hostile) < 300_000  # a quarter of a megabyte on disk
    bad = tmp_path / "bomb.mcap"
    bad.write_bytes(data[:first] + hostile + data[first:])

    def run():
        t0 = time.perf_counter()
        res = replay(bad)
        return res, time.perf_counter() - t0

    (res, seconds), grown = in_child(run)
    assert isinstance(res, ReplayResult)
    assert res.ok and res.recorded_updates >= 2 and res.reports == 18, res.differences
    assert not res.truncated
    assert len(res.damaged) == 21  # 20 lines, then "... and 22 more damaged parts"
    assert "chunk 2 (at byte" in res.damaged[0] and "declares 62914" in res.damaged[0]
    assert res.damaged[-1].endswith("... and 22 more damaged parts")
    assert grown < 120 * MiB, f"{grown / MiB:.0f} MiB"
    assert seconds < 30
    messages_in_file = res.messages
    assert messages_in_file == 18 + 3 + res.recorded_updates  # gazesel messages only


def test_each_hostile_chunk_kind_is_named(tmp_path):
    path = tmp_path / "run.mcap"
    offsets = record_steps(path, steps=3)
    data = path.read_bytes()
    first = offsets[0]
    cases = {
        "declares 62914": tiny_chunk(60 * MiB, 9),
        "its zstd frame holds 8388": tiny_chunk(8 * MiB, 9, declared=1000),
        "decompresses to more than the 4096 bytes it declares": tiny_chunk(4 * MiB, 9, declared=4096,
                                                                             content_size=False),
        "its CRC is": chunk(channel(9, "/other/x"), crc=12345),
        "a record of opcode 0x00 inside it": chunk(bytes(64)),
        "its data ends inside a record": chunk(message(9, 0, 0, b"abc")[:-2]),
    }
    for i, (fault, hostile) in enumerate(cases.items()):
        bad = tmp_path / f"bad{i}.mcap"
        bad.write_bytes(data[:first] + chunk(channel(9, "/other/x")) + hostile + data[first:])
        rec = read_recording(bad)
        assert len(rec.damaged) == 1 and fault in rec.damaged[0], (fault, rec.damaged)
        assert rec.damaged[0].startswith(f"{bad}: chunk 2 (at byte {first + len(chunk(channel(9, '/other/x')))}) "
                                         "is damaged: ")
        assert len([k for k, _t, _v in rec.events if k == "report"]) == 9


def test_a_record_length_past_the_end_is_skipped_to_the_next_chunk(tmp_path):
    path = tmp_path / "run.mcap"
    offsets = record_steps(path, steps=3)
    data = path.read_bytes()
    first = offsets[0]
    # a metadata record claiming 1 GiB, whose bytes are not there: the length runs past the file
    huge = bytes([0x0C]) + struct.pack("<Q", 1 << 30) + b"x" * 100
    bad = tmp_path / "huge.mcap"
    bad.write_bytes(data[:first] + huge + data[first:])
    (rec, _), grown = in_child(lambda: (read_recording(bad), None))
    assert grown < 64 * MiB
    assert len(rec.damaged) == 1 and "runs past the data section" in rec.damaged[0]
    assert f"the reading went on with the chunk at byte {first + len(huge)}" in rec.damaged[0]
    assert len([k for k, _t, _v in rec.events if k == "report"]) == 9


def test_a_record_larger_than_the_reader_holds_is_skipped_unread(tmp_path):
    from gazesel.fleet.recording import MAX_RECORD_BYTES

    path = tmp_path / "run.mcap"
    offsets = record_steps(path, steps=3)
    data = path.read_bytes()
    first = offsets[0]
    big = _rec(0x0C, _str("other.tool") + struct.pack("<I", MAX_RECORD_BYTES) + bytes(MAX_RECORD_BYTES))
    bad = tmp_path / "big.mcap"
    bad.write_bytes(data[:first] + big + data[first:])
    (rec, _), grown = in_child(lambda: (read_recording(bad), None))
    assert grown < MAX_RECORD_BYTES
    assert len(rec.damaged) == 1 and "the most the reader holds; skipped" in rec.damaged[0]
    assert len([k for k, _t, _v in rec.events if k == "report"]) == 9


# ------------------------------------------------------------------ row 10: a damaged middle chunk


def _damage_chunk(data: bytes, at: int) -> bytes:
    """Overwrite 8 bytes inside the zstd data of the chunk record at ``at`` (its lengths intact)."""
    frame = data.index(b"\x28\xb5\x2f\xfd", at)
    out = bytearray(data)
    out[frame + 10:frame + 18] = b"\xff" * 8
    return bytes(out)


@pytest.mark.parametrize("how", ["data", "length"])
def test_a_damaged_middle_chunk_is_named_and_the_chunks_after_it_are_compared(tmp_path, capsys, how):
    honest, forged = tmp_path / "honest.mcap", tmp_path / "forged.mcap"
    record_steps(honest, steps=14)
    record_steps(forged, steps=14, tamper=10)
    whole = replay(honest)
    assert whole.ok and whole.recorded_updates >= 3
    assert not replay(forged).ok  # the forged selection (round 10) shows when read whole
    middle = 6  # chunk 7: round 5's three reports (the first chunk holds the alive messages)
    for p in (honest, forged):
        data = p.read_bytes()
        at = _chunk_offsets(data)[middle]
        # "length": the record's length field, so the walk must find the next chunk by itself
        lengthless = data[:at + 1] + struct.pack("<Q", 1 << 40) + data[at + 9:]
        p.write_bytes(_damage_chunk(data, at) if how == "data" else lengthless)

    status = main(["replay", str(honest)])
    out, err = capsys.readouterr()
    lines = err.strip().splitlines()
    assert status == 3, (out, err)
    assert len(lines) == 1 and lines[0].startswith(f"gazesel replay: error: {honest}: "), err
    if how == "data":
        assert f"chunk {middle + 1} (at byte " in lines[0] and "is damaged: " in lines[0]
    else:
        assert "damaged bytes" in lines[0] and "the reading went on with the chunk at byte" in lines[0]
    assert "cut short" not in err
    assert "identical in the parts that could be read" in out
    rec = read_recording(honest)
    assert not rec.truncated and len(rec.damaged) == 1
    assert len([k for k, _t, _v in rec.events if k == "report"]) == 13 * 3  # only round 5's are lost

    status = main(["replay", "--json", str(forged)])
    out, err = capsys.readouterr()
    assert status == 3
    doc = json.loads(out)
    assert doc["identical"] is False and len(doc["damaged"]) == 1 and doc["truncated"] is False
    assert any("Mary" in d for d in doc["differences"]), doc["differences"]  # found after the damage


def test_a_damaged_first_chunk_hides_no_channel_of_a_complete_file(tmp_path):
    """The recorder's channels are in its first chunk; a complete file repeats them in its
    summary, so the later chunks' messages are still read."""
    path = tmp_path / "run.mcap"
    offsets = record_steps(path, steps=6)
    path.write_bytes(_damage_chunk(path.read_bytes(), offsets[0]))
    rec = read_recording(path)
    assert len(rec.damaged) == 1 and "chunk 1 " in rec.damaged[0]
    assert len([k for k, _t, _v in rec.events if k == "report"]) == 6 * 3  # on channels of the first chunk


def test_a_damaged_chunk_of_a_file_cut_short_is_named_and_the_rest_read(tmp_path):
    path = tmp_path / "run.mcap"
    offsets = record_steps(path, steps=6)
    data = _damage_chunk(path.read_bytes(), offsets[2])
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[:offsets[5] + 20])  # killed while writing round 5's chunk
    rec = read_recording(cut)
    assert rec.truncated and "cut short" in rec.note
    assert len(rec.damaged) == 1 and "chunk 3 " in rec.damaged[0]
    assert len([k for k, _t, _v in rec.events if k == "report"]) == 3 * 3  # rounds 0, 2 and 3


# ------------------------------------------------------------------ recorded settings


def _write_recording(path, settings: dict[str, str]) -> None:
    from mcap.writer import Writer

    meta = {k: json.dumps(v) for k, v in SelectionServer("lab").settings().items()}
    meta.update(settings)
    meta.update(epoch="7", format="1")
    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start(profile="", library="test")
        sid = w.register_schema("gazesel.alive", "jsonschema", b"{}")
        ch = w.register_channel("/gazesel/lab/alive", "json", sid)
        w.add_metadata("gazesel.server", meta)
        w.add_message(ch, log_time=10**9, data=b'{"robot": "robot_0", "alive": true, "t": 1.0}',
                      publish_time=10**9, sequence=1)
        w.finish()


def _one_error_line(capsys) -> str:
    out, err = capsys.readouterr()
    assert out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return lines[0]


@pytest.mark.parametrize("value", ['"no"', '"false"', "0", "1", "null", '"yes"'])
def test_liveliness_must_be_a_recorded_boolean(tmp_path, capsys, value):
    p = tmp_path / "run.mcap"
    _write_recording(p, {"liveliness": value})
    assert main(["replay", str(p)]) == 2
    assert _one_error_line(capsys) == (f"gazesel replay: error: {p}: recorded setting 'liveliness': "
                                       f"expected true or false, got {value}")
    with pytest.raises(RecordingError, match="liveliness"):
        replay(p)


@pytest.mark.parametrize("value", ["false", "true"])
def test_a_boolean_liveliness_replays_as_recorded(tmp_path, value):
    p = tmp_path / "run.mcap"
    _write_recording(p, {"liveliness": value})
    assert replay(p).config["liveliness"] is json.loads(value)


@pytest.mark.parametrize("key, value", [
    ("order", json.dumps("x" * 100_000)),
    ("fleet", json.dumps("x" * 100_000)),
    ("ttl", json.dumps("1" * 100_000)),
    ("threshold", json.dumps("9" * 100_000)),
    ("liveliness", json.dumps("n" * 100_000)),
    ("dwell", json.dumps("7" * 100_000)),
    ("x" * 100_000, "1"),
])
def test_a_100_kb_recorded_setting_is_cut_in_the_error_line(tmp_path, capsys, key, value):
    p = tmp_path / "run.mcap"
    _write_recording(p, {key: value})
    assert main(["replay", str(p)]) == 2
    line = _one_error_line(capsys)
    assert len(line) < 400 + len(str(p)), line
    assert line.startswith(f"gazesel replay: error: {p}: ")


def test_settings_after_the_messages_are_refused(tmp_path):
    head = _start(tmp_path / "x.mcap")
    end = head.index(b"\x0c", 8 + 9)  # the metadata record after the header
    body = chunk(channel(1, "/gazesel/lab/alive") + message(1, 1, 10**9, b'{"robot": "a", "alive": true, "t": 1}'))
    p = tmp_path / "late.mcap"
    p.write_bytes(head[:end] + body + head[end:])
    with pytest.raises(RecordingError, match="message 1 comes before the recorded settings"):
        read_recording(p)


# ------------------------------------------------------------------ fuzz


def test_mutated_recordings_end_in_a_result_or_a_clean_error(tmp_path):
    """Hypothesis mutates a small valid recording (bytes overwritten, cut, inserted, slices
    repeated); read_recording and replay either return or raise RecordingError, in a forked
    child under a memory limit, within the time limit."""
    hypothesis = pytest.importorskip("hypothesis")
    from hypothesis import HealthCheck, given, settings
    from hypothesis import strategies as st

    path = tmp_path / "run.mcap"
    record_steps(path, steps=4)
    good = path.read_bytes()
    target = tmp_path / "mutant.mcap"
    n = len(good)

    edit = st.one_of(
        st.tuples(st.just("set"), st.integers(0, n - 1), st.binary(min_size=1, max_size=12)),
        st.tuples(st.just("cut"), st.integers(0, n), st.just(b"")),
        st.tuples(st.just("insert"), st.integers(0, n), st.binary(min_size=1, max_size=40)),
        st.tuples(st.just("repeat"), st.integers(0, n - 1), st.integers(1, 400).map(lambda k: bytes(k))),
        st.tuples(st.just("length"), st.integers(0, n - 9),
                  st.sampled_from([0, 1, 21, 1 << 20, 1 << 31, (1 << 64) - 1]).map(lambda v: struct.pack("<Q", v))),
    )

    def mutate(data: bytes, edits) -> bytes:
        for kind, at, arg in edits:
            at = min(at, len(data))
            if kind == "set":
                data = data[:at] + arg + data[at + len(arg):]
            elif kind == "cut":
                data = data[:at]
            elif kind == "insert":
                data = data[:at] + arg + data[at:]
            elif kind == "repeat":
                data = data[:at] + data[at:at + len(arg)] * 3 + data[at:]
            else:
                data = data[:at] + arg + data[at + 8:]
        return data

    outcomes: dict[str, int] = {}

    @settings(max_examples=300, deadline=None, derandomize=True, database=None,
              suppress_health_check=list(HealthCheck))
    @given(st.lists(edit, min_size=1, max_size=3))
    def check(edits):
        target.write_bytes(mutate(good, edits))
        for fn in (read_recording, replay):
            try:
                out = fn(target)
            except RecordingError as exc:
                assert str(exc).startswith(f"{target}: ") and "\n" not in str(exc), str(exc)
                outcomes["error"] = outcomes.get("error", 0) + 1
                continue
            damaged = getattr(out, "damaged", [])
            assert all(line.startswith(f"{target}: ") and "\n" not in line for line in damaged)
            key = "damaged" if damaged else "truncated" if out.truncated else "read"
            outcomes[key] = outcomes.get(key, 0) + 1

    def run():
        check()
        return dict(outcomes)

    seen, grown = in_child(run, limit=600 * MiB, timeout=240)
    assert grown < 200 * MiB
    print("outcomes", seen, f"{grown / MiB:.0f} MiB")
    assert seen.get("error", 0) and seen.get("damaged", 0) and seen.get("read", 0), seen
    assert hypothesis  # the import is the skip guard
