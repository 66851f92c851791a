"""Record a selection server's run to MCAP and recompute it offline.

:class:`Recorder` writes every accepted report, every liveliness change and every
selection update of a :class:`~gazesel.fleet.server.SelectionServer` to an MCAP file (the
``mcap`` package) with JSON-schema channels, so the run opens in Foxglove::

    /gazesel/<fleet>/reports     one accepted ScoreReport (+ received_at, the server clock)
    /gazesel/<fleet>/alive       {"robot", "alive", "t"}: a liveliness token appeared / went
    /gazesel/<fleet>/selection   one SelectionUpdate (as ``gazesel serve --json`` prints it)

Other tools' channels can be added to the same file (:meth:`Recorder.add_channel`,
:meth:`Recorder.write_message`: ``gazesel serve --record`` adds the Foxglove scene of
:mod:`gazesel.viz`); the reader skips their messages unread.

The server's settings (:meth:`SelectionServer.settings`: the :class:`ServerConfig` fields
``order``, ``threshold``, ``hysteresis`` beside ``ttl``, ``max_age``, the limits, ...) are in
the metadata record ``gazesel.server``. The recorder ends its
chunk and hands it to the operating system every ``flush_interval`` seconds (0.5 s by
default) while messages arrive, so a recording server killed outright (SIGKILL) loses at
most about that much; :func:`read_recording` reads such a file, which has no summary and
no footer, up to its last complete record and says so. Files are read by one bounded reader
(:class:`_Reader`: chunks streamed and checked, other channels skipped unread, damaged chunks
named and skipped, the chunks after them read; docs/protocol.md gives the limits). :func:`replay` feeds
the recorded reports and liveliness changes, at their recorded server times, to a fresh
server with the same settings (or with overrides, to ask "what if") and compares its
selections with the recorded ones, update by update. Reports are admitted deferred and the
selection is computed at each recorded update time (liveliness changes too: a server that
handles several tokens at once computes once for them): a live server that computes once per
burst of reports and one that computes per report replay alike, because a computation that
changes nothing leaves no trace in the server's state (hysteresis looks at identities only).
"""

from __future__ import annotations

import json
import math
import os
import struct
import threading
import time
import zlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

from .._json import parse_json
from .belief import DEFAULT_GAZE_STD, DEFAULT_IDENTITY_CONFIDENCE
from .messages import ScoreReport, SelectionUpdate, check_name

__all__ = ["Recorder", "Recording", "ReplayResult", "read_recording", "replay", "RecordingError",
           "MAX_CHUNK_BYTES", "MAX_RECORD_BYTES"]

_SCHEMA_VERSION = "1"


class RecordingError(ValueError):
    """The file is not a gazesel recording (or is damaged); the message says why."""


def _schemas() -> dict[str, dict[str, Any]]:
    num = {"type": "number"}
    names = {"type": "array", "items": {"type": "string"}}
    return {
        "gazesel.ScoreReport": {
            "title": "gazesel.ScoreReport",
            "type": "object",
            "properties": {
                "fleet": {"type": "string"}, "robot": {"type": "string"},
                "epoch": {"type": "integer"}, "seq": {"type": "integer"},
                "stamp": {**num, "description": "robot clock, s"},
                "received_at": {**num, "description": "server clock, s"},
                "pose": {"type": ["array", "null"], "items": num, "description": "x, y (m), yaw (rad)"},
                "robots": names, "identities": names,
                "scores": {"type": "array", "items": {"type": "array", "items": num},
                           "description": "scores[robot][identity], -1 = not tracked"},
            },
            "required": ["fleet", "robot", "seq", "stamp", "received_at", "robots", "identities", "scores"],
        },
        "gazesel.Alive": {
            "title": "gazesel.Alive",
            "type": "object",
            "properties": {"robot": {"type": "string"}, "alive": {"type": "boolean"}, "t": num},
            "required": ["robot", "alive", "t"],
        },
        "gazesel.SelectionUpdate": {
            "title": "gazesel.SelectionUpdate",
            "type": "object",
            "properties": {
                "fleet": {"type": "string"}, "epoch": {"type": "integer"}, "seq": {"type": "integer"},
                "stamp": {**num, "description": "server clock, s"},
                "selection": {"type": "array", "items": {
                    "type": "object",
                    "properties": {"robot": {"type": "string"}, "identity": {"type": ["string", "null"]},
                                   "score": {"type": ["number", "null"]}},
                }},
                "alive": names,
            },
            "required": ["fleet", "seq", "stamp", "selection", "alive"],
        },
    }


def _ns(t: float) -> int:
    return max(0, int(round(t * 1e9)))


DEFAULT_FLUSH_INTERVAL = 0.5
"""Seconds between the recorder's flushes while messages arrive: the most a hard kill loses."""


class Recorder:
    """Writes a server's accepted reports, liveliness changes and updates to ``path`` (MCAP).

    ``open()`` creates the file, writes its header and settings to disk and attaches to
    ``server``; ``close()`` (idempotent) writes the summary. Use it as a context manager.

    Messages are collected in a chunk in memory; a background thread ends the chunk and
    writes it to the file (to the operating system, not ``fsync``: what survives a killed
    process, not a power cut) ``flush_interval`` seconds after the chunk's first message at
    the latest, and a chunk is also ended when it reaches 256 KiB. So a recording server
    killed with SIGKILL loses the messages of at most the last ``flush_interval`` seconds
    (plus the time one flush takes). Small intervals make more, smaller chunks (each is
    compressed alone). A write error (e.g. a full disk) is raised as
    :class:`RecordingError` by the next message or by ``close()``.
    """

    def __init__(self, path: str | os.PathLike[str], server: Any, *,
                 flush_interval: float = DEFAULT_FLUSH_INTERVAL) -> None:
        if isinstance(flush_interval, bool) or not isinstance(flush_interval, (int, float)) or not (
                math.isfinite(flush_interval) and flush_interval > 0):
            raise ValueError(f"flush_interval: expected a positive finite number of seconds, got {flush_interval!r}")
        self.path = os.fspath(path)
        self.server = server
        self.flush_interval = float(flush_interval)
        self._writer: Any = None
        self._fh: Any = None
        self._attached = False
        self._n = 0
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._flusher: threading.Thread | None = None
        self._pending_since: float | None = None  # monotonic time of the first unflushed message
        self._failed: BaseException | None = None
        self.written = 0
        self.flushes = 0
        self._extra: set[int] = set()  # channels of add_channel

    def open(self) -> None:
        if self._writer is not None:
            return
        from mcap.writer import Writer

        from .. import __version__

        try:
            self._fh = open(self.path, "wb")  # noqa: SIM115  held until close(): the writer appends to it
        except OSError as exc:
            raise RecordingError(f"{self.path}: cannot write: {exc.strerror or exc}") from None
        w = Writer(self._fh, chunk_size=256 * 1024)
        w.start(profile="", library=f"gazesel {__version__}")
        fleet = self.server.fleet
        self._ch = {}
        self._extra = set()
        for topic, schema in (("reports", "gazesel.ScoreReport"), ("alive", "gazesel.Alive"),
                              ("selection", "gazesel.SelectionUpdate")):
            sid = w.register_schema(schema, "jsonschema", json.dumps(_schemas()[schema]).encode())
            self._ch[topic] = w.register_channel(f"/gazesel/{fleet}/{topic}", "json", sid)
        cfg = self.server.settings()
        meta = {k: json.dumps(v) for k, v in cfg.items()}
        meta["epoch"] = str(self.server.epoch)
        meta["format"] = _SCHEMA_VERSION
        w.add_metadata("gazesel.server", meta)  # the file format's record name (kept across module moves)
        try:
            w.flush()  # the header and the settings are on disk before any message
        except OSError as exc:
            self._fh.close()
            raise RecordingError(f"{self.path}: cannot write: {exc.strerror or exc}") from None
        self._writer = w
        self._failed = None
        self._stop.clear()
        self._flusher = threading.Thread(target=self._flush_loop, name="gazesel-recorder-flush", daemon=True)
        self._flusher.start()
        if not self._attached:
            self.server.add_accept_hook(self._on_report)
            self.server.add_alive_hook(self._on_alive)
            self.server.add_listener(self._on_update)
            self._attached = True

    def _flush_loop(self) -> None:
        """Flush each chunk at most ``flush_interval`` s after its first message."""
        while True:
            with self._lock:
                since = self._pending_since
            wait = self.flush_interval if since is None else since + self.flush_interval - time.monotonic()
            if self._stop.wait(max(wait, 0.0)):
                return
            with self._lock:
                since = self._pending_since
                if self._writer is None or since is None or time.monotonic() - since < self.flush_interval:
                    continue
                self._flush_locked()

    def _flush_locked(self) -> None:
        try:
            self._writer.flush()
            self.flushes += 1
        except (OSError, ValueError) as exc:  # ValueError: the file object was closed
            self._failed = exc
        self._pending_since = None

    def flush(self) -> None:
        """End the chunk in progress now and hand it to the operating system."""
        with self._lock:
            if self._writer is not None and self._pending_since is not None:
                self._flush_locked()
        self._raise_failure()

    def _raise_failure(self) -> None:
        exc = self._failed
        if exc is not None:
            text = getattr(exc, "strerror", None) or str(exc) or type(exc).__name__
            raise RecordingError(f"{self.path}: cannot write: {text}")

    def add_channel(self, topic: str, *, message_encoding: str, schema_name: str, schema_encoding: str,
                    schema_data: bytes) -> int:
        """Add a channel of another tool's messages to the open recording (e.g. the Foxglove scene of
        :mod:`gazesel.viz`); returns its id for :meth:`write_message`. Its messages are flushed with
        gazesel's (the same ``flush_interval``) and :func:`read_recording` skips them unread. A topic
        that the reader would take for one of gazesel's (``/gazesel/.../reports``, ``.../alive``,
        ``.../selection``) is refused (``ValueError``), and so is a call before :meth:`open`."""
        for what, value in (("topic", topic), ("message_encoding", message_encoding), ("schema_name", schema_name)):
            if not isinstance(value, str) or not value:
                raise ValueError(f"{what}: expected a non-empty string, got {value!r}")
        if not isinstance(schema_encoding, str):
            raise TypeError(f"schema_encoding: expected a string, got {type(schema_encoding).__name__}")
        if not isinstance(schema_data, (bytes, bytearray)):
            raise TypeError(f"schema_data: expected bytes, got {type(schema_data).__name__}")
        if topic.startswith("/gazesel/") and topic.rsplit("/", 1)[-1] in _KINDS:
            raise ValueError(f"topic: expected a topic that is not one of gazesel's recorded channels "
                             f"(/gazesel/.../{{{', '.join(_KINDS)}}}), got {topic!r}")
        with self._lock:
            if self._writer is None:
                raise ValueError(f"{self.path}: the recorder is not open (add_channel needs open())")
            sid = self._writer.register_schema(schema_name, schema_encoding, bytes(schema_data))
            cid: int = self._writer.register_channel(topic, message_encoding, sid)
        self._extra.add(cid)
        return cid

    def write_message(self, channel: int, t: float, data: bytes) -> None:
        """Write ``data`` on a channel of :meth:`add_channel` at ``t`` (the server's clock, s);
        nothing once closed. A write error is raised as :class:`RecordingError`, as for gazesel's own."""
        if channel not in self._extra:
            raise ValueError(f"channel: expected an id returned by add_channel, got {channel!r}")
        self._add(channel, t, bytes(data))

    def _write(self, topic: str, t: float, obj: dict[str, Any]) -> None:
        if self._writer is None:
            return
        self._add(self._ch[topic], t, json.dumps(obj).encode())

    def _add(self, channel: int, t: float, data: bytes) -> None:
        if self._writer is None:
            return
        self._raise_failure()
        ns = _ns(t)
        with self._lock:
            if self._writer is None:
                return
            self._n += 1
            try:
                self._writer.add_message(channel, log_time=ns, data=data, publish_time=ns, sequence=self._n)
            except OSError as exc:  # a full chunk is written here
                self._failed = exc
                self._raise_failure()
            if self._pending_since is None:
                self._pending_since = time.monotonic()
            self.written += 1

    def _on_report(self, report: ScoreReport, now: float) -> None:
        self._write("reports", now, {**report.to_dict(), "received_at": now})

    def _on_alive(self, robot: str, alive: bool, now: float) -> None:
        self._write("alive", now, {"robot": robot, "alive": alive, "t": now})

    def _on_update(self, update: SelectionUpdate) -> None:
        self._write("selection", update.stamp, update.to_dict())

    def close(self) -> None:
        if self._writer is None:
            return
        self._stop.set()
        if self._flusher is not None:
            self._flusher.join()
            self._flusher = None
        with self._lock:
            w, self._writer = self._writer, None
            self._pending_since = None
            try:
                if self._failed is None:
                    w.finish()
            except OSError as exc:
                self._failed = exc
            finally:
                self._fh.close()
        self._raise_failure()

    def __enter__(self) -> Recorder:
        self.open()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


@dataclass
class Recording:
    """A read recording. ``truncated`` is set (with ``note`` saying where it ends) when the
    file had no valid end (a server killed or a disk full while recording): then
    ``events`` hold what was complete on disk before the break. ``damaged`` has one line per
    damaged part that was skipped (a chunk whose data is broken, bytes between records that
    make no record): the reading went on after it, with the next chunk. ``origins[i]`` names
    the message that ``events[i]`` came from (its number in the file, log time and channel),
    for error messages."""

    config: dict[str, Any]
    epoch: int
    events: list[tuple[str, float, Any]]  # ("report" | "alive" | "selection", t, value)
    truncated: bool = False
    note: str = ""
    origins: list[str] = field(default_factory=list)
    messages: int = 0  # gazesel messages read from the file
    damaged: list[str] = field(default_factory=list)


MAX_CHUNK_BYTES = 16 * 1024 * 1024
"""Largest chunk that :func:`read_recording` decompresses, by the size it declares (checked
before decompressing, and counted while decompressing: the recorder's chunks end at about
256 KiB). A chunk that declares more is reported as damaged and skipped unread."""

MAX_RECORD_BYTES = 16 * 1024 * 1024
"""Largest record that the reader holds in memory: a message on a gazesel channel, a channel
or the settings. Messages on other channels, and records the reader does not use, are skipped
unread whatever their size."""

MAX_DAMAGE_LINES = 20
"""Damaged parts described one by one; any more are counted (:attr:`Recording.damaged` ends
with a line saying how many)."""

_MAGIC = b"\x89MCAP0\r\n"
_HEADER, _FOOTER, _SCHEMA, _CHANNEL, _MESSAGE, _CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
_METADATA, _DATA_END = 0x0C, 0x0F
_KINDS = ("reports", "alive", "selection")
_BLOCK = 1 << 20
_HEAD = struct.Struct("<BQ")
_HEAD_CID = struct.Struct("<BQH")  # a record's opcode and length, and a message's channel id
_MSG = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
_CHUNK_HEAD = struct.Struct("<QQQII")  # start, end, uncompressed size, uncompressed crc, compression length


def _cut(text: str, limit: int = 160) -> str:
    """``text`` cut to ``limit`` characters with an ellipsis (values echoed in error lines)."""
    return text if len(text) <= limit else text[: limit - 1] + "…"


class _Damage(Exception):
    """A fault in the bytes of one record (the message says what)."""


class _Cut(Exception):
    """The bytes ran out inside a record (the file was cut short)."""


class _Slice:
    """``length`` bytes of ``fh`` from ``start``, as a file for the decompressor."""

    def __init__(self, fh: Any, start: int, length: int) -> None:
        self.fh, self.pos, self.left = fh, start, length

    def read(self, n: int = -1) -> bytes:
        n = self.left if n is None or n < 0 else min(n, self.left)
        if n <= 0:
            return b""
        self.fh.seek(self.pos)
        data = self.fh.read(n)
        self.pos += len(data)
        self.left -= len(data)
        if len(data) < n:
            self.left = 0
        return data


def _string(body: bytes, at: int) -> tuple[str, int]:
    """An MCAP string (u32 length, UTF-8) at ``at`` of ``body``; ``(text, next offset)``."""
    if at + 4 > len(body):
        raise _Damage("a string runs past its record")
    (n,) = struct.unpack_from("<I", body, at)
    if at + 4 + n > len(body):
        raise _Damage("a string runs past its record")
    try:
        return body[at + 4:at + 4 + n].decode("utf-8"), at + 4 + n
    except UnicodeDecodeError:
        raise _Damage("a string that is not UTF-8") from None


def _channel(body: bytes) -> tuple[int, str]:
    if len(body) < 4:
        raise _Damage("a channel record shorter than its fields")
    (cid,) = struct.unpack_from("<H", body, 0)
    topic, _ = _string(body, 4)
    return cid, topic


def _metadata(body: bytes) -> tuple[str, dict[str, str]]:
    name, at = _string(body, 0)
    if at + 4 > len(body):
        raise _Damage("a metadata record shorter than its fields")
    (n,) = struct.unpack_from("<I", body, at)
    at += 4
    end = at + n
    if end > len(body):
        raise _Damage("a metadata map runs past its record")
    out: dict[str, str] = {}
    while at < end:
        key, at = _string(body, at)
        value, at = _string(body, at)
        if at > end:
            raise _Damage("a metadata map runs past its length")
        out[key] = value
    return name, out


_Item = tuple[str, Any]
"""What :class:`_Reader` yields: ``("settings", dict)``, ``("message", (number, log time (ns),
kind, topic, data))`` or ``("gap", line)`` where a damaged part was skipped."""


class _Reader:
    """One pass over an MCAP file in file order, in bounded memory.

    Records are read one at a time from the file; a chunk is decompressed as a stream and
    its records parsed as they come, so no chunk is ever held whole. Messages on channels
    other than gazesel's three are skipped unread. A chunk's gazesel messages are held until
    the chunk is verified (its declared size, its CRC, its records' lengths), at most
    :data:`MAX_CHUNK_BYTES`, then yielded; a chunk that fails is reported (one line in
    ``damaged``) and skipped, and the reading goes on with the next record. Bytes that make
    no record (a damaged length) are skipped up to the next chunk found after them.

    A file whose footer and trailing magic are intact is complete: its data section ends
    where its summary starts (channels are also taken from its summary, so a damaged first
    chunk does not hide the channels of the later ones). Any other file was cut short:
    reading stops at its last complete record (``cut`` says why).
    """

    def __init__(self, fh: Any, source: str) -> None:
        self.fh, self.source = fh, source
        self.size = os.fstat(fh.fileno()).st_size
        self.kinds: dict[int, tuple[str | None, str]] = {}  # channel id -> (gazesel kind | None, topic)
        self.damaged: list[str] = []
        self.damage_count = 0
        self.cut: str | None = None  # why the reading stopped early (a file cut short)
        self.number = 0  # messages in the file so far (any channel)
        self.unknown = 0  # messages on channels no readable record defines
        self.chunks = 0
        self.end = self.size
        self.complete = False
        self._summary()

    # ------------------------------------------------------------------ helpers
    def _read(self, at: int, n: int) -> bytes:
        self.fh.seek(at)
        return self.fh.read(n)

    def _damage(self, line: str) -> _Item:
        self.damage_count += 1
        if len(self.damaged) < MAX_DAMAGE_LINES:
            self.damaged.append(f"{self.source}: {line}")
        return ("gap", line)

    def _note_channel(self, cid: int, topic: str, into: dict[int, tuple[str | None, str]]) -> None:
        kind = topic.rsplit("/", 1)[-1]
        into[cid] = (kind if kind in _KINDS and topic.startswith("/gazesel/") else None, _cut(topic, 120))

    def _summary(self) -> None:
        """Find the footer; a complete file's channels are read from its summary (best effort)."""
        foot = self.size - 8 - 29
        if foot < 8 or self._read(self.size - 8, 8) != _MAGIC:
            return
        head = self._read(foot, 29)
        op, length = _HEAD.unpack_from(head, 0)
        if op != _FOOTER or length != 20:
            return
        summary_start, _offsets, _crc = struct.unpack_from("<QQI", head, 9)
        self.complete = True
        self.end = foot
        # the summary follows the data section's end record: anything else is no summary to use
        if not (summary_start >= 8 + 13 and summary_start <= foot
                and self._read(summary_start - 13, 9) == _HEAD.pack(_DATA_END, 4)):
            return
        self.end = summary_start
        at = summary_start
        while summary_start and at + 9 <= foot:
            op, length = _HEAD.unpack(self._read(at, 9))
            if at + 9 + length > foot:
                return
            if op == _CHANNEL and length <= MAX_RECORD_BYTES:
                try:
                    cid, topic = _channel(self._read(at + 9, length))
                except _Damage:
                    return
                self._note_channel(cid, topic, self.kinds)
            at += 9 + length

    def _next_chunk(self, start: int) -> int | None:
        """The offset of the next plausible zstd chunk record at or after ``start`` (the
        opcode, its length agreeing with its records' length), read in blocks."""
        marker = b"\x04\x00\x00\x00zstd"
        pos = start
        while pos < self.end:
            block = self._read(pos, _BLOCK + 64)
            i = block.find(marker, 37)  # the compression name's length: 37 bytes into a chunk record
            while i >= 0:
                at = pos + i - 37
                if at >= start and block[i - 37] == _CHUNK and i + 16 <= len(block):
                    (length,) = struct.unpack_from("<Q", block, i - 36)
                    (records,) = struct.unpack_from("<Q", block, i + 8)
                    if length == 44 + records and at + 9 + length <= self.end:
                        return at
                i = block.find(marker, i + 1)
            if len(block) <= 64:
                return None
            pos += len(block) - 64
        return None

    # ------------------------------------------------------------------ the walk
    def items(self) -> Iterator[_Item]:
        pos = len(_MAGIC)
        end = self.end
        while pos < end:
            head = self._read(pos, 9)
            if len(head) < 9:
                self.cut = "eof"
                return
            op, length = _HEAD.unpack(head)
            body = pos + 9
            if op == 0 or body + length > end:
                fault = (f"a record of opcode 0x00 at byte {pos}" if op == 0 else
                         f"a record at byte {pos} whose length ({length} bytes) runs past the "
                         + ("data section" if self.complete else "end of the file"))
                nxt = self._next_chunk(pos + 1)
                if nxt is not None:
                    yield self._damage(f"damaged bytes {pos}-{nxt} ({fault}) were skipped; "
                                       f"the reading went on with the chunk at byte {nxt}")
                    pos = nxt
                    continue
                if self.complete:
                    yield self._damage(f"damaged bytes {pos}-{end} ({fault}) were skipped: "
                                       "no chunk follows them before the summary")
                    return
                self.cut = "eof"  # the last record was being written when the file ended
                return
            if op == _CHUNK:
                yield from self._chunk(pos, length)
            elif op == _MESSAGE:
                if length < _MSG.size:
                    yield self._damage(f"the message record at byte {pos} is shorter than its fields")
                else:
                    item = self._top_message(pos, length)
                    if item is not None:
                        yield item
            elif op in (_CHANNEL, _METADATA):
                if length > MAX_RECORD_BYTES:
                    yield self._damage(f"the record at byte {pos} ({length} bytes) is larger than "
                                       f"{MAX_RECORD_BYTES} bytes, the most the reader holds; skipped")
                else:
                    data = self._read(body, length)
                    try:
                        if op == _CHANNEL:
                            cid, topic = _channel(data)
                            self._note_channel(cid, topic, self.kinds)
                        else:
                            name, meta = _metadata(data)
                            if name == "gazesel.server":
                                yield ("settings", meta)
                    except _Damage as exc:
                        what = "channel" if op == _CHANNEL else "metadata"
                        yield self._damage(f"the {what} record at byte {pos} is damaged ({exc}); skipped")
            elif op == _FOOTER:
                return
            pos = body + length
        if not self.complete:
            self.cut = "eof"

    def _top_message(self, pos: int, length: int) -> _Item | None:
        self.number += 1
        (cid,) = struct.unpack("<H", self._read(pos + 9, 2))
        kind, topic = self.kinds.get(cid, (None, ""))
        if kind is None:
            self.unknown += cid not in self.kinds
            return None
        if length > MAX_RECORD_BYTES:
            return self._damage(f"message {self.number} at byte {pos} ({length} bytes) is larger than "
                                f"{MAX_RECORD_BYTES} bytes, the most the reader holds; skipped")
        data = self._read(pos + 9, length)
        _cid, _seq, log_time, _pub = _MSG.unpack_from(data, 0)
        return ("message", (self.number, log_time, kind, topic, data[_MSG.size:]))

    def _chunk(self, pos: int, length: int) -> Iterator[_Item]:
        self.chunks += 1
        try:
            held, kinds = self._chunk_messages(pos, length)
        except _Damage as exc:
            yield self._damage(f"chunk {self.chunks} (at byte {pos}) is damaged: {exc}; its messages were "
                               "skipped, the reading went on after it")
            return
        self.kinds.update(kinds)
        for item in held:
            yield ("message", item)

    def _chunk_messages(self, pos: int, length: int) -> tuple[list[Any], dict[int, tuple[str | None, str]]]:
        """A chunk's gazesel messages and channels, once the whole chunk checks out."""
        import zstandard

        fixed = _CHUNK_HEAD.size
        if length < fixed + 8:
            raise _Damage(f"its record ({length} bytes) is shorter than a chunk's fields")
        head = self._read(pos + 9, fixed + 64 + 8)
        _t0, _t1, declared, crc, clen = _CHUNK_HEAD.unpack_from(head, 0)
        if clen > 64 or fixed + clen + 8 > length:
            raise _Damage(f"its compression name is {clen} bytes long")
        compression = head[fixed:fixed + clen].decode("utf-8", "replace")
        (records,) = struct.unpack_from("<Q", head, fixed + clen)
        data_at = pos + 9 + fixed + clen + 8
        if fixed + clen + 8 + records != length:
            raise _Damage(f"its records' length ({records} bytes) disagrees with the record's ({length} bytes)")
        if declared > MAX_CHUNK_BYTES:
            raise _Damage(f"it declares {declared} bytes decompressed, more than {MAX_CHUNK_BYTES} "
                          "(the recorder writes chunks of about 256 KiB)")
        source: Any = _Slice(self.fh, data_at, records)
        if compression == "zstd":
            frame = self._read(data_at, 18)
            try:
                size = zstandard.frame_content_size(frame)
            except zstandard.ZstdError:
                raise _Damage("its zstd frame header is damaged") from None
            if size != -1 and size != declared:
                raise _Damage(f"its zstd frame holds {size} bytes, the chunk declares {declared}")
            dctx = zstandard.ZstdDecompressor(max_window_size=max(MAX_CHUNK_BYTES, 1 << 20))
            source = dctx.stream_reader(source, read_size=1 << 16, read_across_frames=False)
        elif compression != "":
            raise _Damage(f"it is compressed with {_cut(compression, 40)!r} (gazesel writes zstd); not read")
        elif records != declared:
            raise _Damage(f"it holds {records} bytes uncompressed, it declares {declared}")
        try:
            return self._parse_chunk(source, declared, crc)
        except zstandard.ZstdError as exc:
            raise _Damage(f"its zstd data is damaged ({_cut(str(exc), 100)})") from None

    def _parse_chunk(self, source: Any, declared: int, crc: int) -> tuple[list[Any], dict[int, tuple[str | None, str]]]:
        kinds: dict[int, tuple[str | None, str]] = {}
        outer = self.kinds
        held: list[Any] = []
        number = self.number
        unknown = 0
        total = 0
        check = 0
        buf, at = b"", 0

        def more() -> bool:
            nonlocal buf, at, total, check
            block = source.read(_BLOCK)
            if not block:
                return False
            total += len(block)
            if total > declared:
                raise _Damage(f"it decompresses to more than the {declared} bytes it declares")
            check = zlib.crc32(block, check)
            buf, at = buf[at:] + block, 0
            return True

        skip = {cid for cid, (kind, _topic) in outer.items() if kind is None}  # other tools' channels
        while True:
            if len(buf) - at >= 11:  # the quick path: a message on another tool's channel, whole in the buffer
                op, n, cid = _HEAD_CID.unpack_from(buf, at)
                if op == _MESSAGE and cid in skip and n >= _MSG.size and at + 9 + n <= len(buf):
                    number += 1
                    at += 9 + n
                    continue
            if len(buf) - at < 9:
                if not more():
                    if len(buf) - at:
                        raise _Damage("its data ends inside a record")
                    break
                continue
            op, n = _HEAD.unpack_from(buf, at)
            if op == _MESSAGE:
                if n < _MSG.size:
                    raise _Damage("a message record shorter than its fields")
                if len(buf) - at < 11:
                    if not more():
                        raise _Damage("its data ends inside a record")
                    continue
                (cid,) = struct.unpack_from("<H", buf, at + 9)
                number += 1
                known = kinds.get(cid) or outer.get(cid)
                if known is None or known[0] is None:  # another tool's channel: skipped unread
                    unknown += known is None
                    need = 9 + n
                    while len(buf) - at < need:
                        need -= len(buf) - at
                        buf, at = b"", 0
                        if not more():
                            raise _Damage("its data ends inside a record")
                    at += need
                    continue
                if n > MAX_RECORD_BYTES:
                    raise _Damage(f"message {number} is {n} bytes, more than {MAX_RECORD_BYTES}")
            elif op in (_SCHEMA, _CHANNEL):
                if n > MAX_RECORD_BYTES:
                    raise _Damage(f"a record of {n} bytes, more than {MAX_RECORD_BYTES}")
            else:
                raise _Damage(f"a record of opcode 0x{op:02x} inside it (a chunk holds schemas, channels "
                              "and messages)")
            while len(buf) - at < 9 + n:
                if not more():
                    raise _Damage("its data ends inside a record")
            body = buf[at + 9:at + 9 + n]
            at += 9 + n
            if op == _CHANNEL:
                cid, topic = _channel(body)
                self._note_channel(cid, topic, kinds)
                if kinds[cid][0] is None:
                    skip.add(cid)
                else:
                    skip.discard(cid)
            elif op == _MESSAGE:
                _cid, _seq, log_time, _pub = _MSG.unpack_from(body, 0)
                kind, topic = known  # type: ignore[misc]  # known is a gazesel channel here
                held.append((number, log_time, kind, topic, body[_MSG.size:]))
        if total != declared:
            raise _Damage(f"it decompresses to {total} bytes, it declares {declared}")
        if crc and check != crc:
            raise _Damage(f"its CRC is {check:#010x}, it records {crc:#010x}")
        self.number = number
        self.unknown += unknown
        return held, kinds



def _real(value: Any, name: str) -> float:
    """A finite JSON number (not a string such as ``"NaN"``, not a boolean)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise TypeError(f"{name}: expected a finite number of seconds, got {json.dumps(value)[:60]}")
    if not math.isfinite(value):
        raise ValueError(f"{name}: expected a finite number of seconds, got {value}")
    return float(value)


def _field(obj: dict[str, Any], key: str) -> Any:
    if key not in obj:
        raise ValueError(f"{key}: missing")
    return obj[key]


def _event(kind: str, obj: Any) -> tuple[str, float, Any]:
    """One decoded message as an event; ``TypeError``/``ValueError`` name the faulty field."""
    if not isinstance(obj, dict):
        raise TypeError(f"expected a JSON object, got {type(obj).__name__}")
    if kind == "reports":
        obj = dict(obj)
        t = _real(_field(obj, "received_at"), "received_at")
        del obj["received_at"]
        return "report", t, ScoreReport.from_dict(obj)
    if kind == "alive":
        unknown = sorted(set(obj) - {"robot", "alive", "t"})
        if unknown:
            raise ValueError(f"unknown key(s) {unknown}")
        robot = check_name(_field(obj, "robot"), "robot")  # the one robot id rule
        alive = _field(obj, "alive")
        if not isinstance(alive, bool):
            raise TypeError(f"alive: expected true or false, got {json.dumps(alive)[:60]}")
        return "alive", _real(_field(obj, "t"), "t"), (robot, alive)
    upd = SelectionUpdate.from_dict(obj)
    return "selection", upd.stamp, upd



_CUT_SHORT = "it ends without its summary and footer: the recorder never closed it, e.g. it was killed"


class _Stream:
    """A recording's settings (read on opening) and then its events as they come: what
    :func:`read_recording` collects and :func:`replay` consumes one at a time."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.source = source = os.fspath(path)
        try:
            self.fh = open(path, "rb")  # noqa: SIM115  closed by close(); only open()'s OSError is "cannot read"
        except OSError as exc:
            raise RecordingError(f"{source}: cannot read: {exc.strerror or exc}") from None
        try:
            self._open()
        except BaseException:
            self.fh.close()
            raise
        self.messages = 0
        self.last_ns: int | None = None

    def _open(self) -> None:
        source = self.source
        try:
            magic = self.fh.read(len(_MAGIC))
            if magic != _MAGIC:
                what = "it is empty" if not magic else "it does not start with the MCAP magic"
                raise RecordingError(f"{source}: not a readable MCAP file ({what})")
            self.reader = _Reader(self.fh, source)
            self._items = self.reader.items()
            meta = None
            for item in self._items:
                if item[0] == "settings":
                    meta = item[1]
                    break
                if item[0] == "message":
                    raise RecordingError(f"{source}: message {item[1][0]} comes before the recorded settings "
                                         "(the 'gazesel.server' metadata): not a gazesel recording")
        except OSError as exc:
            raise RecordingError(f"{source}: cannot read: {exc.strerror or exc}") from None
        if meta is None:
            rd = self.reader
            if rd.damaged:
                raise RecordingError(f"{source}: not a readable MCAP file (it is damaged before the recorded "
                                     f"settings: {rd.damaged[0][len(source) + 2:]})")
            if rd.cut:
                raise RecordingError(f"{source}: not a readable MCAP file (it ends before the recorded settings)")
            raise RecordingError(f"{source}: no 'gazesel.server' metadata: not a gazesel recording")
        self.config = {}
        for k, v in meta.items():
            if k not in ("epoch", "format"):
                self.config[k] = parse_json(v, f"{source}: recorded setting {_cut(repr(k), 60)}", RecordingError)
        try:
            self.epoch = int(meta.get("epoch", "0"))
        except ValueError:
            raise RecordingError(f"{source}: recorded setting 'epoch': expected an integer, "
                                 f"got {_cut(repr(meta.get('epoch', '')), 60)}") from None

    def events(self) -> Iterator[tuple[str, float, Any, str]]:
        """``(kind, t, value, origin)`` in file order; ``("gap", nan, line, "")`` where a damaged
        part was skipped. A message that is not what its channel carries raises."""
        source = self.source
        try:
            for what, item in self._items:
                if what == "gap":
                    yield "gap", math.nan, item, ""
                    continue
                if what != "message":
                    continue  # a second 'gazesel.server' record: the first one is the settings
                number, ns_t, kind, topic, data = item
                self.messages += 1
                self.last_ns = ns_t if self.last_ns is None else max(self.last_ns, ns_t)
                origin = f"message {number} (log time {ns_t / 1e9:.3f} s, channel {topic})"
                obj = parse_json(data, f"{source}: {origin}", RecordingError)
                try:
                    kind_, t, value = _event(kind, obj)
                except (ValueError, TypeError) as exc:
                    raise RecordingError(f"{source}: {origin}: {_cut(str(exc), 200)}") from None
                yield kind_, t, value, origin
        except OSError as exc:
            raise RecordingError(f"{source}: cannot read: {exc.strerror or exc}") from None

    @property
    def truncated(self) -> bool:
        return self.reader.cut is not None

    @property
    def damaged(self) -> list[str]:
        rd = self.reader
        lines = list(rd.damaged)
        if rd.damage_count > len(lines):
            lines.append(f"{self.source}: ... and {rd.damage_count - len(lines)} more damaged parts")
        if rd.damage_count and rd.unknown:
            lines.append(f"{self.source}: {rd.unknown} messages on channels that no readable channel record "
                         "defines were skipped (their channels were in a damaged part)")
        return lines

    @property
    def note(self) -> str:
        if not self.truncated:
            return ""
        where = f"{self.messages} messages were recovered"
        if self.last_ns is not None:
            where += f", the last logged at t = {self.last_ns / 1e9:.3f} s"
        return f"{self.source}: the recording is cut short ({_CUT_SHORT}); read up to the break: {where}"

    def close(self) -> None:
        self.fh.close()

    def __enter__(self) -> _Stream:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def read_recording(path: str | os.PathLike[str]) -> Recording:
    """Read a recording: its server settings and its events in recorded (file) order.

    The file is read in bounded memory (:class:`_Reader`): what the result holds is the
    gazesel messages; messages on other channels are never kept. A file cut short (the
    recording server was killed, the disk filled up) is read up to its last complete
    record: the result has ``truncated=True`` and a ``note`` that says how many messages
    were recovered; what the writer held in memory when it died (at most the recorder's
    ``flush_interval`` of messages) was never on disk. A damaged chunk (or damaged bytes
    between records) is skipped and named in ``damaged``; the chunks after it are read. A
    file that is not an MCAP recording at all, or a message that is not what its channel
    carries, raises :class:`RecordingError` naming the message (number in the file, log
    time, channel) and its faulty field.
    """
    with _Stream(path) as st:
        events: list[tuple[str, float, Any]] = []
        origins: list[str] = []
        for kind, t, value, origin in st.events():
            if kind != "gap":
                events.append((kind, t, value))
                origins.append(origin)
        return Recording(st.config, st.epoch, events, truncated=st.truncated, note=st.note, origins=origins,
                         messages=st.messages, damaged=st.damaged)


MAX_DIFFERENCES = 1000
"""Differences a :class:`ReplayResult` lists one by one; any more are only counted."""


@dataclass
class ReplayResult:
    """The outcome of :func:`replay`; ``ok`` when every recorded update was reproduced.

    ``truncated``, ``note``, ``damaged`` and ``messages`` (the gazesel messages read from the
    file) are :func:`read_recording`'s: a recording cut short is replayed up to its break (its
    last selections may be ones whose reports were lost); a damaged part is skipped, and the
    comparison goes on after it (the first update after it sets how its ``seq`` numbers
    line up: the recorded updates of the damaged part are missing). ``differences`` lists at
    most :data:`MAX_DIFFERENCES`; ``difference_count`` counts them all.
    """

    reports: int = 0
    recorded_updates: int = 0
    replayed_updates: int = 0
    differences: list[str] = field(default_factory=list)
    config: dict[str, Any] = field(default_factory=dict)
    truncated: bool = False
    note: str = ""
    messages: int = 0
    damaged: list[str] = field(default_factory=list)
    difference_count: int = 0

    @property
    def ok(self) -> bool:
        return not self.differences and not self.difference_count

    def _differ(self, line: str) -> None:
        self.difference_count += 1
        if len(self.differences) < MAX_DIFFERENCES:
            self.differences.append(line)


def _same(a: SelectionUpdate, b: SelectionUpdate, offset: int = 0) -> str | None:
    if a.seq != b.seq + offset:
        return f"seq {a.seq} recorded, {b.seq + offset} recomputed"
    if a.alive != b.alive:
        return f"seq {a.seq}: alive {list(a.alive)} recorded, {list(b.alive)} recomputed"
    ra = {e.robot: e for e in a.entries}
    rb = {e.robot: e for e in b.entries}
    for r in sorted(set(ra) | set(rb)):
        ea, eb = ra.get(r), rb.get(r)
        ia = ea.identity if ea else None
        ib = eb.identity if eb else None
        if ia != ib:
            return f"seq {a.seq}: {r} selected by {ia!r} recorded, by {ib!r} recomputed"
        sa = None if ea is None else ea.score
        sb = None if eb is None else eb.score
        if ia is not None and sa is not None and sb is not None and not math.isclose(sa, sb, rel_tol=0, abs_tol=1e-9):
            return f"seq {a.seq}: {r} score {sa} recorded, {sb} recomputed"
    return None


_RETIRED_SETTINGS = {"dwell": 0.0, "first_dwell": 0.0, "release_dwell": 0.0, "self_weight": 1.0}
"""Server settings that recordings of earlier versions carry, with the value that means 'off'."""

_SELECTION_SETTINGS = {"order": "mask", "threshold": 80.0, "hysteresis": 0.0, "decision": "score",
                       "level": 0.9, "hazard": 0.01, "evidence_time": 1.5, "gaze_std": DEFAULT_GAZE_STD,
                       "identity_confidence": DEFAULT_IDENTITY_CONFIDENCE, "memory": 5.0}
"""The :class:`~gazesel.fleet.server.ServerConfig` fields of a recording, and the value a
recording without one was made with: no hysteresis (the server before ``ServerConfig``), and
the score decision (every server before the belief decision; the belief's numbers then do not
act). A recording made since carries them all."""

_BOOLEAN_SETTINGS = ("liveliness",)
"""Recorded settings that are JSON booleans: anything else (``"no"``, ``0``) is refused, never
read by its truthiness."""


def _server(source: str, config: dict[str, Any], overrides: dict[str, Any], clock: Any, epoch: int) -> Any:
    """The replaying server from the recorded settings (and ``overrides``); a setting it
    refuses is a :class:`RecordingError` naming it (an override's own error is re-raised,
    for the caller to name its flag), with the value cut to a readable length."""
    from .server import SelectionServer, ServerConfig

    for key in _BOOLEAN_SETTINGS:
        if key in config and not isinstance(config[key], bool):
            got = _cut(json.dumps(config[key]) if key not in overrides else repr(config[key]), 80)
            raise RecordingError(f"{source}: recorded setting {key!r}: expected true or false, got {got}")
    try:
        selection = ServerConfig(**{k: config[k] for k in _SELECTION_SETTINGS})
        return SelectionServer(config=selection, clock=clock, epoch=epoch,
                               **{k: v for k, v in config.items() if k not in _SELECTION_SETTINGS})
    except TypeError as exc:
        name = str(exc).split(":", 1)[0]
        if name in overrides:
            raise type(exc)(_cut(str(exc), 200)) from None
        raise RecordingError(f"{source}: unusable server settings ({_cut(str(exc), 200)})") from None
    except ValueError as exc:
        name = str(exc).split(":", 1)[0]
        if name in overrides:
            raise ValueError(_cut(str(exc), 200)) from None
        where = f"recorded setting {name!r}: " if name in config else "recorded settings: "
        text = str(exc)[len(name) + 2:] if name in config else str(exc)
        raise RecordingError(f"{source}: {where}{_cut(text, 200)}") from None


def replay(path: str | os.PathLike[str], *, observe: Callable[[Any, float], None] | None = None,
           **overrides: Any) -> ReplayResult:
    """Recompute a recording's selections offline; ``overrides`` change server settings
    (by their recorded names, :meth:`SelectionServer.settings`).

    ``observe(server, t)``, when given, is called before each recorded event is fed, with the
    replaying server and the event's recorded time (a viewer paces the replay and draws the
    server's state with it, e.g. ``gazesel replay --foxglove``); it must only read the server.

    The recording is streamed: its messages are fed to the server as they are read and
    compared as they come, none is kept, so the memory is the server's and the comparison's
    whatever the file (:data:`MAX_CHUNK_BYTES`, :data:`MAX_RECORD_BYTES`)."""
    from collections import deque

    source = os.fspath(path)
    with _Stream(path) as st:
        config = {**st.config, **overrides}
        for key, off in _RETIRED_SETTINGS.items():  # settings of older servers, gone from the library
            if key in config:
                value = config.pop(key)
                if value != off:
                    raise RecordingError(f"{source}: recorded with {key}={_cut(repr(value), 80)}, a server setting "
                                         f"this version no longer has (only {key}={off} can be replayed)")
        if config.get("max_age") is None:
            config["max_age"] = math.inf
        for key, before in _SELECTION_SETTINGS.items():
            config.setdefault(key, before)
        now = [0.0]
        server = _server(source, config, overrides, lambda: now[0], st.epoch)
        produced: deque[SelectionUpdate] = deque()
        server.add_listener(produced.append)
        res = ReplayResult(config=config)
        offset, realign = 0, False
        for kind, t, value, origin in st.events():
            if kind == "gap":  # the recorded updates of a damaged part are missing: line the seqs up again
                realign = True
                continue
            if observe is not None:
                observe(server, t)
            now[0] = t
            try:
                if kind == "report":
                    res.reports += 1
                    verdict = server.submit(value, now=t, defer=True)  # computed at the recorded update times
                    if verdict != "accepted":
                        res._differ(f"report {value.robot} seq {value.seq} was accepted, now {verdict}")
                    continue
                if kind == "alive":
                    server.set_alive(value[0], value[1], now=t, defer=True)  # as reports
                    continue
                res.recorded_updates += 1
                server.tick(now=t)
            except (TypeError, ValueError) as exc:  # a recorded message this server refuses
                raise RecordingError(f"{source}: {origin}: {_cut(str(exc), 200)}") from None
            if not produced:
                res._differ(f"seq {value.seq}: recorded, not recomputed")
                continue
            got = produced.popleft()
            res.replayed_updates += 1
            if realign:
                offset, realign = value.seq - got.seq, False
            diff = _same(value, got, offset)
            if diff:
                res._differ(diff)
        res.replayed_updates += len(produced)
        for extra in produced:
            res._differ(f"seq {extra.seq + offset}: recomputed, not in the recording")
        res.truncated, res.note, res.messages, res.damaged = st.truncated, st.note, st.messages, st.damaged
    return res
