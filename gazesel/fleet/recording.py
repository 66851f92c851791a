"""Record a selection server's run to MCAP and recompute it offline.

:class:`Recorder` writes every accepted report, every liveliness change and every
selection update of a :class:`~gazesel.fleet.server.SelectionServer` to an MCAP file (the
``mcap`` package) with JSON-schema channels, so the run opens in Foxglove::

    /gazesel/<fleet>/reports     one accepted ScoreReport (+ received_at, the server clock)
    /gazesel/<fleet>/alive       {"robot", "alive", "t"}: a liveliness token appeared / went
    /gazesel/<fleet>/selection   one SelectionUpdate (as ``gazesel serve --json`` prints it)

The server's settings (:meth:`SelectionServer.settings`: the :class:`ServerConfig` fields
``order``, ``threshold``, ``hysteresis`` beside ``ttl``, ``max_age``, the limits, ...) are in
the metadata record ``gazesel.server``. The recorder ends its
chunk and hands it to the operating system every ``flush_interval`` seconds (0.5 s by
default) while messages arrive, so a recording server killed outright (SIGKILL) loses at
most about that much; :func:`read_recording` reads such a file, which has no summary and
no footer, up to its last complete record and says so. :func:`replay` feeds
the recorded reports and liveliness changes, at their recorded server times, to a fresh
server with the same settings (or with overrides, to ask "what if") and compares its
selections with the recorded ones, update by update. Reports are admitted deferred and the
selection is computed at each recorded update time: a live server that computes once per
burst of reports and one that computes per report replay alike, because a computation that
changes nothing leaves no trace in the server's state (hysteresis looks at identities only).
"""

from __future__ import annotations

import json
import math
import os
import threading
import time
from dataclasses import dataclass, field
from typing import Any

from .._json import parse_json
from .messages import ScoreReport, SelectionUpdate, check_name

__all__ = ["Recorder", "ReplayResult", "read_recording", "replay", "RecordingError"]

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

    def _write(self, topic: str, t: float, obj: dict[str, Any]) -> None:
        if self._writer is None:
            return
        self._raise_failure()
        data = json.dumps(obj).encode()
        ns = _ns(t)
        with self._lock:
            if self._writer is None:
                return
            self._n += 1
            try:
                self._writer.add_message(self._ch[topic], log_time=ns, data=data, publish_time=ns, sequence=self._n)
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
    ``events`` hold what was complete on disk before the break. ``origins[i]`` names the
    message that ``events[i]`` came from (its number in the file, log time and channel), for
    error messages."""

    config: dict[str, Any]
    epoch: int
    events: list[tuple[str, float, Any]]  # ("report" | "alive" | "selection", t, value)
    truncated: bool = False
    note: str = ""
    origins: list[str] = field(default_factory=list)
    messages: int = 0  # gazesel messages read from the file


_Row = tuple[int, int, int, str, bytes]  # log time (ns), sequence, number in the file, channel, data


MAX_CHUNK_BYTES = 64 * 1024 * 1024
"""Largest record, and largest chunk once decompressed, that :func:`read_recording` reads
(the recorder's chunks end at 256 KiB): a hostile file cannot make it allocate more."""


def _check_chunk(chunk: Any) -> None:
    """Refuse a chunk that would decompress to more than ``MAX_CHUNK_BYTES`` (checked before
    decompressing: a zstd frame's declared size is allocated whatever the chunk claims)."""
    size = chunk.uncompressed_size
    if chunk.compression == "zstd":
        import zstandard

        try:
            declared = zstandard.frame_content_size(chunk.data)
        except zstandard.ZstdError:
            raise ValueError("a chunk whose zstd data is damaged") from None
        size = max(size, declared)
    elif chunk.compression not in ("", "zstd"):
        raise ValueError(f"a chunk compressed with {chunk.compression!r} (gazesel writes zstd)"[:120])
    if size > MAX_CHUNK_BYTES:
        raise ValueError(f"a chunk of {size} bytes decompressed, more than {MAX_CHUNK_BYTES} "
                         "(the recorder writes 256 KiB chunks)")


def _read_stream(fh: Any) -> tuple[dict[str, str] | None, list[_Row], BaseException | None]:
    """Read records from the start of ``fh`` until the end or the first broken record.

    Records are read in file order, so a file whose summary and footer are missing (the
    writer never finished) keeps whatever was complete: every chunk before the break.
    Returns ``(metadata, rows, error)``; ``error`` is the exception that stopped the
    reading, ``None`` for a whole file.
    """
    import struct

    from mcap.exceptions import McapError
    from mcap.records import Channel, Chunk, Footer, Message, Metadata
    from mcap.stream_reader import StreamReader, breakup_chunk

    def records() -> Any:
        for rec in StreamReader(fh, emit_chunks=True, record_size_limit=MAX_CHUNK_BYTES).records:
            if isinstance(rec, Chunk):
                _check_chunk(rec)
                try:
                    parts = breakup_chunk(rec)
                except Exception as exc:  # the decompressors' own errors (zstandard.ZstdError, ...)
                    if isinstance(exc, (McapError, EOFError, struct.error, MemoryError)):
                        raise
                    raise ValueError(f"a damaged chunk ({type(exc).__name__}: {exc})"[:200]) from None
                yield from parts
            else:
                yield rec

    meta: dict[str, str] | None = None
    rows: list[_Row] = []
    topics: dict[int, str] = {}
    ended = False
    try:
        for rec in records():
            if isinstance(rec, Channel):
                topics[rec.id] = rec.topic
            elif isinstance(rec, Message) and rec.channel_id in topics:
                rows.append((rec.log_time, rec.sequence, len(rows) + 1, topics[rec.channel_id], rec.data))
            elif isinstance(rec, Metadata) and rec.name == "gazesel.server":
                meta = dict(rec.metadata)
            elif isinstance(rec, Footer):
                ended = True
    except (McapError, ValueError, KeyError, EOFError, OSError, struct.error, IndexError, MemoryError) as exc:
        return meta, rows, exc
    if not ended:  # the records stopped at a record boundary, before the footer
        return meta, rows, EOFError("no footer")
    return meta, rows, None


def _break(err: BaseException) -> str:
    """What stopped the reading, in words."""
    import struct

    from mcap.exceptions import EndOfFile

    if isinstance(err, (EndOfFile, EOFError, struct.error)):  # the bytes ran out
        return "it ends without its summary and footer: the recorder never closed it, e.g. it was killed"
    return str(err) or type(err).__name__  # some of mcap's errors carry no message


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


def read_recording(path: str | os.PathLike[str]) -> Recording:
    """Read a recording: its server settings and its events in recorded order.

    A file cut short (the recording server was killed, the disk filled up) is read up to
    its last complete record: the result has ``truncated=True`` and a ``note`` that says
    how many messages were recovered; what the writer held in memory when it died (at
    most the recorder's ``flush_interval`` of messages) was never on disk. A file that is
    not an MCAP recording at all, or a message that is not what its channel carries, raises
    :class:`RecordingError` naming the message (number in the file, log time, channel) and
    its faulty field.
    """
    source = os.fspath(path)
    try:
        fh = open(path, "rb")  # noqa: SIM115  closed by the `with fh:` below; only open()'s OSError is "cannot read"
    except OSError as exc:
        raise RecordingError(f"{source}: cannot read: {exc.strerror or exc}") from None
    with fh:
        # one pass over the records in file order: a complete file and one without its
        # summary and footer (the writer never finished) are read the same way
        meta, rows, err = _read_stream(fh)
    truncated, note = err is not None, ""
    if err is not None:
        if meta is None:
            why = _break(err)
            if why.startswith("it ends"):
                why = "it ends before the recorded settings"
            raise RecordingError(f"{source}: not a readable MCAP file ({why})")
        last = max((r[0] for r in rows), default=None)
        where = f"{len(rows)} messages were recovered"
        if last is not None:
            where += f", the last logged at t = {last / 1e9:.3f} s"
        note = f"{source}: the recording is cut short ({_break(err)}); read up to the break: {where}"
    if meta is None:
        raise RecordingError(f"{source}: no 'gazesel.server' metadata: not a gazesel recording")
    config = {}
    for k, v in meta.items():
        if k not in ("epoch", "format"):
            config[k] = parse_json(v, f"{source}: recorded setting {k!r}", RecordingError)
    try:
        epoch = int(meta.get("epoch", "0"))
    except ValueError:
        raise RecordingError(f"{source}: recorded setting 'epoch': expected an integer, "
                             f"got {meta.get('epoch', '')[:40]!r}") from None
    events: list[tuple[str, float, Any]] = []
    origins: list[str] = []
    rows.sort(key=lambda r: (r[0], r[1]))
    for ns_t, _seq, number, channel, data in rows:
        origin = f"message {number} (log time {ns_t / 1e9:.3f} s, channel {channel})"
        kind = channel.rsplit("/", 1)[-1]
        if kind not in ("reports", "alive", "selection"):
            continue  # a channel of another tool's
        obj = parse_json(data, f"{source}: {origin}", RecordingError)
        try:
            events.append(_event(kind, obj))
        except (ValueError, TypeError) as exc:
            raise RecordingError(f"{source}: {origin}: {exc}") from None
        origins.append(origin)
    return Recording(config, epoch, events, truncated=truncated, note=note, origins=origins, messages=len(rows))


@dataclass
class ReplayResult:
    """The outcome of :func:`replay`; ``ok`` when every recorded update was reproduced.

    ``truncated``, ``note`` and ``messages`` (the gazesel messages read from the file) come
    from :func:`read_recording`: a recording cut short is replayed up to its break (its last
    selections may be ones whose reports were lost).
    """

    reports: int = 0
    recorded_updates: int = 0
    replayed_updates: int = 0
    differences: list[str] = field(default_factory=list)
    config: dict[str, Any] = field(default_factory=dict)
    truncated: bool = False
    note: str = ""
    messages: int = 0

    @property
    def ok(self) -> bool:
        return not self.differences


def _same(a: SelectionUpdate, b: SelectionUpdate) -> str | None:
    if a.seq != b.seq:
        return f"seq {a.seq} recorded, {b.seq} recomputed"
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

_SELECTION_SETTINGS = {"order": "mask", "threshold": 80.0, "hysteresis": 0.0}
"""The :class:`~gazesel.fleet.server.ServerConfig` fields of a recording, and the value a
recording without one was made with (the server's default before ``ServerConfig``: no
hysteresis; every recording so far carries all three)."""


def replay(path: str | os.PathLike[str], **overrides: Any) -> ReplayResult:
    """Recompute a recording's selections offline; ``overrides`` change server settings
    (by their recorded names, :meth:`SelectionServer.settings`)."""
    from .server import SelectionServer, ServerConfig

    rec = read_recording(path)
    config = {**rec.config, **overrides}
    for key, off in _RETIRED_SETTINGS.items():  # settings of older servers, gone from the library
        if key in config:
            value = config.pop(key)
            if value != off:
                raise RecordingError(f"{os.fspath(path)}: recorded with {key}={value}, a server setting this "
                                     f"version no longer has (only {key}={off} can be replayed)")
    if config.get("max_age") is None:
        config["max_age"] = math.inf
    for key, before in _SELECTION_SETTINGS.items():
        config.setdefault(key, before)
    now = [0.0]
    try:
        selection = ServerConfig(**{k: config[k] for k in _SELECTION_SETTINGS})
        server = SelectionServer(config=selection, clock=lambda: now[0], epoch=rec.epoch,
                                 **{k: v for k, v in config.items() if k not in _SELECTION_SETTINGS})
    except TypeError as exc:
        raise RecordingError(f"{os.fspath(path)}: unusable server settings ({exc})") from None
    produced: list[SelectionUpdate] = []
    server.add_listener(produced.append)
    res = ReplayResult(config=config, truncated=rec.truncated, note=rec.note, messages=rec.messages)
    k = 0
    for i, (kind, t, value) in enumerate(rec.events):
        now[0] = t
        try:
            if kind == "report":
                res.reports += 1
                verdict = server.submit(value, now=t, defer=True)  # computed at the recorded update times
                if verdict != "accepted":
                    res.differences.append(f"report {value.robot} seq {value.seq} was accepted, now {verdict}")
                continue
            if kind == "alive":
                server.set_alive(value[0], value[1], now=t)
                continue
            res.recorded_updates += 1
            server.tick(now=t)
        except (TypeError, ValueError) as exc:  # a recorded message this server refuses
            origin = rec.origins[i] if i < len(rec.origins) else f"event {i}"
            raise RecordingError(f"{os.fspath(path)}: {origin}: {exc}") from None
        if k >= len(produced):
            res.differences.append(f"seq {value.seq}: recorded, not recomputed")
            continue
        diff = _same(value, produced[k])
        k += 1
        if diff:
            res.differences.append(diff)
    res.replayed_updates = len(produced)
    for extra in produced[k:]:
        res.differences.append(f"seq {extra.seq}: recomputed, not in the recording")
    return res
