"""Record a selection server's run to MCAP and recompute it offline.

:class:`Recorder` writes every accepted report, every liveliness change and every
selection update of a :class:`~gazesel.server.SelectionServer` to an MCAP file (the
``mcap`` package) with JSON-schema channels, so the run opens in Foxglove::

    /gazesel/<fleet>/reports     one accepted ScoreReport (+ received_at, the server clock)
    /gazesel/<fleet>/alive       {"robot", "alive", "t"}: a liveliness token appeared / went
    /gazesel/<fleet>/selection   one SelectionUpdate (as ``gazesel serve --json`` prints it)

The server's settings are in the metadata record ``gazesel.server``. :func:`replay` feeds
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
from dataclasses import dataclass, field
from typing import Any

from .messages import ScoreReport, SelectionUpdate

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


class Recorder:
    """Writes a server's accepted reports, liveliness changes and updates to ``path`` (MCAP).

    ``open()`` creates the file and attaches to ``server``; ``close()`` (idempotent) writes
    the summary. Use it as a context manager.
    """

    def __init__(self, path: str | os.PathLike[str], server: Any) -> None:
        self.path = os.fspath(path)
        self.server = server
        self._writer: Any = None
        self._fh: Any = None
        self._attached = False
        self._n = 0
        self.written = 0

    def open(self) -> None:
        if self._writer is not None:
            return
        from mcap.writer import Writer

        from . import __version__

        try:
            self._fh = open(self.path, "wb")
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
        cfg = self.server.config()
        meta = {k: json.dumps(v) for k, v in cfg.items()}
        meta["epoch"] = str(self.server.epoch)
        meta["format"] = _SCHEMA_VERSION
        w.add_metadata("gazesel.server", meta)
        self._writer = w
        if not self._attached:
            self.server.add_accept_hook(self._on_report)
            self.server.add_alive_hook(self._on_alive)
            self.server.add_listener(self._on_update)
            self._attached = True

    def _write(self, topic: str, t: float, obj: dict[str, Any]) -> None:
        if self._writer is None:
            return
        self._n += 1
        ns = _ns(t)
        self._writer.add_message(self._ch[topic], log_time=ns, data=json.dumps(obj).encode(),
                                 publish_time=ns, sequence=self._n)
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
        w, self._writer = self._writer, None
        try:
            w.finish()
        finally:
            self._fh.close()

    def __enter__(self) -> "Recorder":
        self.open()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


@dataclass
class Recording:
    """A read recording. ``truncated`` is set (with ``note`` saying where it ends) when the
    file had no valid end (a server killed or a disk full while recording): then
    ``events`` hold what was complete on disk before the break."""

    config: dict[str, Any]
    epoch: int
    events: list[tuple[str, float, Any]]  # ("report" | "alive" | "selection", t, value)
    truncated: bool = False
    note: str = ""


def _read_stream(fh: Any) -> tuple[dict[str, str] | None, list[tuple[int, int, str, bytes]], BaseException | None]:
    """Read records from the start of ``fh`` until the end or the first broken record.

    Records are read in file order, so a file whose summary and footer are missing (the
    writer never finished) keeps whatever was complete. Returns ``(metadata, rows, error)``;
    ``error`` is the exception that stopped the reading, ``None`` for a whole file.
    """
    import struct

    from mcap.exceptions import McapError
    from mcap.records import Channel, Message, Metadata
    from mcap.stream_reader import StreamReader

    meta: dict[str, str] | None = None
    rows: list[tuple[int, int, str, bytes]] = []
    topics: dict[int, str] = {}
    try:
        for rec in StreamReader(fh, emit_chunks=False).records:
            if isinstance(rec, Channel):
                topics[rec.id] = rec.topic.rsplit("/", 1)[-1]
            elif isinstance(rec, Message) and rec.channel_id in topics:
                rows.append((rec.log_time, rec.sequence, topics[rec.channel_id], rec.data))
            elif isinstance(rec, Metadata) and rec.name == "gazesel.server":
                meta = dict(rec.metadata)
    except (McapError, ValueError, KeyError, EOFError, OSError, struct.error, IndexError) as exc:
        return meta, rows, exc
    return meta, rows, None


def read_recording(path: str | os.PathLike[str]) -> Recording:
    """Read a recording: its server settings and its events in recorded order.

    A file cut short (the recording server was killed, the disk filled up) is read up to
    its last complete record: the result has ``truncated=True`` and a ``note``; data still
    in the writer's memory when it died (up to one 256 KB chunk) was never on disk. A
    file that is not an MCAP recording at all raises :class:`RecordingError`.
    """
    source = os.fspath(path)
    try:
        fh = open(path, "rb")
    except OSError as exc:
        raise RecordingError(f"{source}: cannot read: {exc.strerror or exc}") from None
    with fh:
        # one pass over the records in file order: a complete file and one without its
        # summary and footer (the writer never finished) are read the same way
        meta, rows, err = _read_stream(fh)
    truncated, note = err is not None, ""
    if truncated:
        if meta is None:
            raise RecordingError(f"{source}: not a readable MCAP file ({str(err) or type(err).__name__})")
        last = max((r[0] for r in rows), default=None)
        where = "before its first message" if last is None else f"after {len(rows)} messages, the last at t = {last / 1e9:.3f} s"
        text = str(err) or type(err).__name__  # some of mcap's errors carry no message
        note = f"{source}: the recording is cut short ({text}); read up to the break, {where}"
    if meta is None:
        raise RecordingError(f"{source}: no 'gazesel.server' metadata: not a gazesel recording")
    try:
        config = {k: json.loads(v) for k, v in meta.items() if k not in ("epoch", "format")}
        epoch = int(meta.get("epoch", "0"))
    except ValueError as exc:
        raise RecordingError(f"{source}: bad 'gazesel.server' metadata ({exc})") from None
    events: list[tuple[str, float, Any]] = []
    rows.sort(key=lambda r: (r[0], r[1]))
    for _ns_t, _seq, topic, data in rows:
        try:
            obj = json.loads(data)
            if topic == "reports":
                t = float(obj.pop("received_at"))
                events.append(("report", t, ScoreReport.from_dict(obj)))
            elif topic == "alive":
                events.append(("alive", float(obj["t"]), (obj["robot"], bool(obj["alive"]))))
            elif topic == "selection":
                upd = SelectionUpdate.from_dict(obj)
                events.append(("selection", upd.stamp, upd))
        except (ValueError, TypeError, KeyError) as exc:
            raise RecordingError(f"{source}: a bad {topic} message ({exc})") from None
    return Recording(config, epoch, events, truncated=truncated, note=note)


@dataclass
class ReplayResult:
    """The outcome of :func:`replay`; ``ok`` when every recorded update was reproduced.

    ``truncated`` and ``note`` come from :func:`read_recording`: a recording cut short is
    replayed up to its break (its last selections may be ones whose reports were lost).
    """

    reports: int = 0
    recorded_updates: int = 0
    replayed_updates: int = 0
    differences: list[str] = field(default_factory=list)
    config: dict[str, Any] = field(default_factory=dict)
    truncated: bool = False
    note: str = ""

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
        if ia is not None and not math.isclose(ea.score, eb.score, rel_tol=0, abs_tol=1e-9):  # type: ignore[union-attr,arg-type]
            return f"seq {a.seq}: {r} score {ea.score} recorded, {eb.score} recomputed"  # type: ignore[union-attr]
    return None


def replay(path: str | os.PathLike[str], **overrides: Any) -> ReplayResult:
    """Recompute a recording's selections offline; ``overrides`` change server settings."""
    from .server import SelectionServer

    rec = read_recording(path)
    config = {**rec.config, **overrides}
    if config.get("max_age") is None:
        config["max_age"] = math.inf
    now = [0.0]
    try:
        server = SelectionServer(clock=lambda: now[0], epoch=rec.epoch, **config)
    except TypeError as exc:
        raise RecordingError(f"{os.fspath(path)}: unusable server settings ({exc})") from None
    produced: list[SelectionUpdate] = []
    server.add_listener(produced.append)
    res = ReplayResult(config=config, truncated=rec.truncated, note=rec.note)
    k = 0
    for kind, t, value in rec.events:
        now[0] = t
        if kind == "report":
            res.reports += 1
            verdict = server.submit(value, now=t, defer=True)  # computed at the recorded update times
            if verdict != "accepted":
                res.differences.append(f"report {value.robot} seq {value.seq} was accepted, now {verdict}")
        elif kind == "alive":
            server.set_alive(value[0], value[1], now=t)
        else:
            res.recorded_updates += 1
            server.tick(now=t)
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
