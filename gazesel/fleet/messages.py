"""Fleet messages: score reports (robot -> server), selection updates (server -> robots) and
robots' world poses (a robot or a motion-capture bridge -> the robots).

All three travel as msgpack *frames* with a schema version and an optional HMAC-SHA256 tag;
``docs/protocol.md`` is the normative description of the wire format, so that other stacks
can speak it. Decoding checks, in this order: the size cap (an oversized frame is dropped
unread), the frame (msgpack, version, kind), the tag when a secret is configured, and then
every field's type, shape and range. Each failure raises a :class:`MessageError` whose
``reason`` is one of :data:`DECODE_REASONS`, so a server can count rejections by reason.

Messages are plain frozen values; nothing here does any I/O. msgpack is imported when a
message is encoded or decoded (the ``fleet`` extra).
"""

from __future__ import annotations

import hashlib
import hmac
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, TypeVar, cast

import numpy as np
from numpy.typing import NDArray

from .._validate import (
    MIN_SECRET_BYTES,
    check_count,
    check_identity,
    check_real,
    check_reals,
    check_robot_id,
    check_secret,
    check_uint64,
    first_duplicate,
    identities_ok,
    robot_ids_ok,
    show_value,
)
from ..hw.pose import bounded_pose
from ..scoring import MAX_SCORE

_T = TypeVar("_T")

__all__ = [
    "SCHEMA_VERSION",
    "SCHEMA_VERSIONS",
    "DEFAULT_MAX_BYTES",
    "DECODE_REASONS",
    "MessageError",
    "OversizedMessage",
    "VersionMismatch",
    "Unauthenticated",
    "ScoreReport",
    "Assignment",
    "SelectionUpdate",
    "check_name",
    "encode_report",
    "decode_report",
    "ReportDecoder",
    "encode_selection",
    "decode_selection",
    "PoseMessage",
    "MAX_POSE_BYTES",
    "encode_pose",
    "decode_pose",
    "load_secret",
    "MIN_SECRET_BYTES",
]

SCHEMA_VERSION = 2
"""The newest schema version: a report that carries its uncertainty (``gaze_std``,
``identity_confidence``) is a version-2 frame; every other frame is written as version 1, byte
for byte as before, so older servers and recordings read it. Both versions are read."""

SCHEMA_VERSIONS = (1, 2)
"""The versions a frame may carry; any other is rejected (reason ``version``)."""

DEFAULT_MAX_BYTES = 1 << 20
"""Default size cap of one frame (1 MiB: a 350 x 350 score matrix fits)."""


DECODE_REASONS = ("oversized", "malformed", "version", "unauthenticated")
"""The ``reason`` of a :class:`MessageError`."""

KINDS = ("report", "selection", "pose")

_VERSIONS = {"report": (1, 2), "selection": (1,), "pose": (1,)}
"""The schema versions each kind of frame may carry (a selection and a pose have only version 1)."""

MAX_POSE_BYTES = 4096
"""Default size cap of one pose frame, in bytes (a pose frame takes under 200)."""



class MessageError(ValueError):
    """A frame that cannot be accepted; ``reason`` is one of :data:`DECODE_REASONS`."""

    reason = "malformed"

    def __init__(self, message: str, reason: str | None = None) -> None:
        super().__init__(message)
        if reason is not None:
            self.reason = reason


class OversizedMessage(MessageError):
    """The frame is larger than the size cap; it was not parsed."""

    reason = "oversized"


class VersionMismatch(MessageError):
    """The frame carries another schema version."""

    reason = "version"


class Unauthenticated(MessageError):
    """A secret is configured and the frame has no tag or a wrong one."""

    reason = "unauthenticated"


# ---------------------------------------------------------------------------- checks


check_name = check_robot_id
"""A fleet or robot id (:data:`gazesel._validate.ROBOT_ID_RULE`): the one rule, re-exported."""


def _names_ok(values: tuple[Any, ...], ids: bool) -> bool:
    """The fast path: every item is a valid robot id or identity name."""
    return robot_ids_ok(values) if ids else identities_ok(values)


def _check_names(values: Any, name: str, ids: bool) -> tuple[str, ...]:
    if isinstance(values, (str, bytes)) or not isinstance(values, Sequence):
        raise TypeError(f"{name}: expected a sequence of strings, got {type(values).__name__}")
    out = tuple(values)
    if out and not _names_ok(out, ids):  # find the culprit and name it
        for i, v in enumerate(out):
            check_name(v, f"{name}[{i}]") if ids else check_identity(v, f"{name}[{i}]")
    if len(set(out)) != len(out):
        raise ValueError(f"{name}: {first_duplicate(out)!r} appears more than once")
    return out


def _check_score_matrix(value: Any, shape: tuple[int, int], name: str) -> NDArray[np.float64]:
    if isinstance(value, (str, bytes)):
        raise TypeError(f"{name}: expected a {shape} array of scores, got {type(value).__name__}")
    try:
        arr = np.array(value, dtype=np.float64, copy=True)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: expected a {shape} array of real scores ({exc})") from None
    if arr.size == 0 and 0 in shape:
        arr = arr.reshape(shape)
    if arr.shape != shape:
        raise ValueError(f"{name}: expected shape {shape} = (robots, identities), got {arr.shape}")
    _check_score_values(arr, name)
    arr.setflags(write=False)
    return arr


def _check_score_values(arr: NDArray[np.float64], name: str) -> None:
    """Finite and at most 100, in two reductions (NaN propagates into both, so it fails too)."""
    if not arr.size:
        return
    lo, hi = arr.min(), arr.max()
    if lo > -math.inf and hi <= MAX_SCORE:
        return
    if not np.all(np.isfinite(arr)):
        where = tuple(int(i) for i in np.argwhere(~np.isfinite(arr))[0])
        raise ValueError(f"{name}: expected finite scores, got {arr[where]} at index {where}")
    if arr.size and arr.max() > MAX_SCORE:
        where = tuple(int(i) for i in np.unravel_index(int(np.argmax(arr)), arr.shape))
        raise ValueError(f"{name}: scores must be at most {MAX_SCORE:g} (negative = not tracked), "
                         f"got {arr[where]:g} at {where}")


def _check_numbered(msg: Any) -> None:
    """The numbered head of a robot's message (a report, a pose), checked in place and in this
    order: ``fleet``, ``robot``, ``seq``, ``epoch``, ``stamp``."""
    s = object.__setattr__
    s(msg, "fleet", check_name(msg.fleet, "fleet"))
    s(msg, "robot", check_name(msg.robot, "robot"))
    s(msg, "seq", check_uint64(msg.seq, "seq"))
    s(msg, "epoch", check_uint64(msg.epoch, "epoch"))
    s(msg, "stamp", check_real(msg.stamp, "stamp"))


# ---------------------------------------------------------------------------- values


@dataclass(frozen=True, eq=False)
class ScoreReport:
    """One robot's scores for every robot and identity it knows (paper Table III, one block).

    ``scores[i, j]`` is the score of identity ``identities[j]`` for robot ``robots[i]``, in
    ``[0, 100]``, negative (the paper's -1) where the reporting robot does not track the
    identity. ``seq`` increases by one per report within one ``epoch`` (a random number a
    robot draws when it starts, so that a restarted robot is not mistaken for a replay);
    ``stamp`` is the robot's clock in seconds (Unix time unless a simulation says otherwise);
    ``pose`` is the robot's ``(x, y, yaw)`` in metres and radians, or ``None`` if unknown.
    ``positions`` maps an identity the robot tracks to that person's estimated world
    ``(x, y)`` in metres (Eqs 1-2), so that a robot that cannot see the person who selected
    it can still turn toward them (Eq 7); identities without an entry have no estimate.
    The uncertainty of the observations (optional; both or neither): ``gaze_std[i, j]`` the
    standard deviation (rad, in (0, pi]) of the gaze angle behind ``scores[i, j]`` (any value
    in that range where the score is negative), and ``identity_confidence[j]`` the probability
    (in [0, 1]) that the track named ``identities[j]`` is that person
    (:class:`gazesel.robot.reporter.ReportingConfig`); the belief server weighs each
    observation by them (:mod:`gazesel.fleet.belief`).
    The constructor validates everything and keeps read-only copies of the arrays.
    """

    fleet: str
    robot: str
    seq: int
    stamp: float
    robots: tuple[str, ...]
    identities: tuple[str, ...]
    scores: NDArray[np.float64]
    pose: tuple[float, float, float] | None = None
    epoch: int = 0
    positions: Mapping[str, tuple[float, float]] | None = None
    gaze_std: NDArray[np.float64] | None = None
    identity_confidence: NDArray[np.float64] | None = None

    def __post_init__(self) -> None:
        s = object.__setattr__
        _check_numbered(self)
        s(self, "robots", _check_names(self.robots, "robots", ids=True))
        s(self, "identities", _check_names(self.identities, "identities", ids=False))
        s(self, "scores", _check_score_matrix(self.scores, (len(self.robots), len(self.identities)), "scores"))
        s(self, "pose", _check_pose(self.pose))
        s(self, "positions", _check_positions(self.positions, self.identities))
        std, conf = _check_uncertainty(self.gaze_std, self.identity_confidence, self.scores.shape)
        s(self, "gaze_std", std)
        s(self, "identity_confidence", conf)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, ScoreReport):
            return NotImplemented
        return (
            (self.fleet, self.robot, self.seq, self.epoch, self.stamp, self.robots, self.identities, self.pose,
             self.positions)
            == (other.fleet, other.robot, other.seq, other.epoch, other.stamp, other.robots, other.identities,
                other.pose, other.positions)
            and np.array_equal(self.scores, other.scores)
            and _same(self.gaze_std, other.gaze_std) and _same(self.identity_confidence, other.identity_confidence)
        )

    __hash__ = None  # type: ignore[assignment]  # unhashable on purpose: equality compares arrays

    def to_dict(self) -> dict[str, Any]:
        """A JSON-able dict (scores as nested lists): the recording format."""
        return {
            "fleet": self.fleet,
            "robot": self.robot,
            "epoch": self.epoch,
            "seq": self.seq,
            "stamp": self.stamp,
            "pose": None if self.pose is None else list(self.pose),
            "robots": list(self.robots),
            "identities": list(self.identities),
            "scores": self.scores.tolist(),
            **({} if self.positions is None else {"positions": {h: list(p) for h, p in self.positions.items()}}),
            **({} if self.gaze_std is None or self.identity_confidence is None else {
                "gaze_std": self.gaze_std.tolist(), "identity_confidence": self.identity_confidence.tolist()}),
        }

    @classmethod
    def from_dict(cls, obj: Mapping[str, Any]) -> ScoreReport:
        if not isinstance(obj, Mapping):
            raise TypeError(f"report: expected a mapping, got {type(obj).__name__}")
        unknown = sorted(set(obj) - _REPORT_KEYS)
        if unknown:
            raise ValueError(f"report: unknown key(s) {unknown}")
        missing = sorted(_REPORT_REQUIRED - set(obj))
        if missing:
            raise ValueError(f"report: missing key(s) {missing}")
        robots = obj["robots"]
        identities = obj["identities"]
        if not isinstance(robots, (list, tuple)) or not isinstance(identities, (list, tuple)):
            raise TypeError("report: 'robots' and 'identities' must be lists of strings")
        return cls(
            fleet=obj["fleet"], robot=obj["robot"], seq=obj["seq"], stamp=obj["stamp"], robots=tuple(robots),
            identities=tuple(identities), scores=_rows(obj["scores"], len(robots), len(identities)),
            pose=obj.get("pose"), epoch=obj.get("epoch", 0), positions=obj.get("positions"),
            gaze_std=None if obj.get("gaze_std") is None else _rows(obj["gaze_std"], len(robots), len(identities),
                                                                     "gaze_std"),
            identity_confidence=obj.get("identity_confidence"),
        )


def _rows(value: Any, n_r: int, n_h: int, name: str = "scores") -> Any:
    if not isinstance(value, (list, tuple)) or len(value) != n_r or not all(
        isinstance(r, (list, tuple)) and len(r) == n_h
        and all(not isinstance(v, bool) and isinstance(v, (int, float)) for v in r)
        for r in value
    ):
        raise ValueError(f"{name}: expected {n_r} rows of {n_h} numbers")
    return np.array(value, dtype=np.float64).reshape(n_r, n_h)


_REPORT_KEYS = {"fleet", "robot", "epoch", "seq", "stamp", "pose", "robots", "identities", "scores", "positions",
                "gaze_std", "identity_confidence"}
_REPORT_REQUIRED = _REPORT_KEYS - {"pose", "epoch", "positions", "gaze_std", "identity_confidence"}


def _same(a: NDArray[np.float64] | None, b: NDArray[np.float64] | None) -> bool:
    return (a is None and b is None) or (a is not None and b is not None and np.array_equal(a, b))


def _check_uncertainty(std: Any, conf: Any, shape: tuple[int, ...]
                       ) -> tuple[NDArray[np.float64] | None, NDArray[np.float64] | None]:
    """``gaze_std`` (``shape``, each in (0, pi]) and ``identity_confidence`` (``(shape[1],)``, each
    in [0, 1]) as read-only float64 arrays, both or neither (``ValueError`` naming the field)."""
    if std is None and conf is None:
        return None, None
    if std is None or conf is None:
        raise ValueError("gaze_std, identity_confidence: expected both or neither, got "
                         f"{'gaze_std' if conf is None else 'identity_confidence'} alone")
    out = []
    for name, value, want, lo, hi, lo_open in (("gaze_std", std, shape, 0.0, math.pi, True),
                                               ("identity_confidence", conf, shape[1:], 0.0, 1.0, False)):
        if isinstance(value, (str, bytes)):
            raise TypeError(f"{name}: expected an array of shape {want}, got {type(value).__name__}")
        try:
            arr = np.array(value, dtype=np.float64, copy=True)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{name}: expected an array of shape {want} of numbers ({exc})"[:200]) from None
        if arr.size == 0 and 0 in want:
            arr = arr.reshape(want)
        if arr.shape != want:
            raise ValueError(f"{name}: expected shape {want}, got {arr.shape}")
        if arr.size:
            low, high = float(arr.min()), float(arr.max())
            if not (low > lo if lo_open else low >= lo) or not high <= hi:  # NaN fails too
                bad = arr[~((arr > lo if lo_open else arr >= lo) & (arr <= hi))].flat[0]
                raise ValueError(f"{name}: expected values in {'(' if lo_open else '['}{lo:g}, {hi:.6g}], got {bad!r}")
        arr.setflags(write=False)
        out.append(arr)
    return out[0], out[1]


def _check_pose(value: Any) -> tuple[float, float, float] | None:
    if value is None:
        return None
    return cast(tuple[float, float, float], check_reals(value, 3, "pose", "(x, y, yaw) in metres and radians or None"))


def _check_xy(value: Any, name: str) -> tuple[float, float]:
    return cast(tuple[float, float], check_reals(value, 2, name, "a world position (x, y) in metres"))


def _check_positions(value: Any, identities: tuple[str, ...]) -> Mapping[str, tuple[float, float]] | None:
    """``None``, or a read-only ``{identity: (x, y)}`` whose keys are among ``identities``."""
    if value is None:
        return None
    if not isinstance(value, Mapping):
        raise TypeError(f"positions: expected a mapping identity -> (x, y) or None, got {type(value).__name__}")
    known = set(identities)
    out: dict[str, tuple[float, float]] = {}
    for h, xy in value.items():
        if h not in known:
            raise ValueError(f"positions: {h!r} is not one of the report's identities"[:200])
        out[h] = _check_xy(xy, f"positions[{h!r}]")
    return MappingProxyType(out)


@dataclass(frozen=True)
class Assignment:
    """One robot's state in a selection: the identity that selected it (or ``None``) and the score.

    ``position`` is the selecting person's world ``(x, y)`` in metres: the mean of the
    positions that the live robots reported for that identity, or ``None`` when no robot
    reported one (or nobody selected this robot).
    """

    robot: str
    identity: str | None
    score: float | None
    position: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        check_name(self.robot, "robot")
        if (self.identity is None) != (self.score is None):
            raise ValueError(f"assignment of {self.robot}: identity and score are both set or both None, "
                             f"got identity={self.identity!r}, score={self.score!r}")
        if self.identity is not None:
            check_identity(self.identity, "identity")
            sc = check_real(self.score, "score")
            if not 0.0 <= sc <= MAX_SCORE:
                raise ValueError(f"score: expected a number in [0, {MAX_SCORE:g}], got {sc:g}")
            object.__setattr__(self, "score", sc)
        if self.position is not None:
            if self.identity is None:
                raise ValueError(f"assignment of {self.robot}: a position without an identity")
            object.__setattr__(self, "position", _check_xy(self.position, "position"))


@dataclass(frozen=True)
class SelectionUpdate:
    """The server's selection: one :class:`Assignment` per live robot, numbered by ``seq``.

    ``seq`` increases by one per change within one server ``epoch`` (drawn when a server
    starts); ``stamp`` is the server's clock. ``alive`` lists the live robots (in the
    fleet-wide message; a message sent to one robot carries only that robot's entry).
    ``ack`` (only in a message sent to one robot) is the ``(epoch, seq)`` of that robot's
    latest report the server had accepted when it sent the message: the robot takes a
    selection only if it acknowledges a report it sent recently, so a selection recorded in
    an earlier server run (or earlier in this one) cannot be replayed to it
    (``docs/protocol.md``, trust model).
    """

    fleet: str
    seq: int
    stamp: float
    entries: tuple[Assignment, ...]
    alive: tuple[str, ...] = ()
    epoch: int = 0
    ack: tuple[int, int] | None = None

    def __post_init__(self) -> None:
        s = object.__setattr__
        s(self, "fleet", check_name(self.fleet, "fleet"))
        s(self, "seq", check_uint64(self.seq, "seq"))
        s(self, "epoch", check_uint64(self.epoch, "epoch"))
        s(self, "stamp", check_real(self.stamp, "stamp"))
        entries = tuple(self.entries)
        for i, e in enumerate(entries):
            if not isinstance(e, Assignment):
                raise TypeError(f"entries[{i}]: expected an Assignment, got {type(e).__name__}")
        robots = [e.robot for e in entries]
        if len(set(robots)) != len(robots):
            raise ValueError("entries: a robot appears more than once")
        ids = [e.identity for e in entries if e.identity is not None]
        if len(set(ids)) != len(ids):
            raise ValueError("entries: an identity selects more than one robot")
        s(self, "entries", entries)
        s(self, "alive", _check_names(self.alive, "alive", ids=True))
        if self.ack is not None:
            ack = self.ack
            if isinstance(ack, (str, bytes)) or not isinstance(ack, Sequence) or len(ack) != 2:
                raise ValueError(f"ack: expected (report epoch, report seq), got {ack!r}"[:200])
            s(self, "ack", (check_uint64(ack[0], "ack epoch"), check_uint64(ack[1], "ack seq")))

    def _by_robot(self) -> dict[str, Assignment]:
        """``robot -> entry`` (the first entry of each robot), built once per update: a server
        that publishes to 100 robots looks each of them up."""
        index = self.__dict__.get("_index")
        if index is None:
            index = {}
            for e in self.entries:
                index.setdefault(e.robot, e)
            object.__setattr__(self, "_index", index)
        return index

    def identity_of(self, robot: str) -> str | None:
        e = self._by_robot().get(robot)
        return None if e is None else e.identity

    def entry(self, robot: str) -> Assignment | None:
        return self._by_robot().get(robot)

    def as_dict(self) -> dict[str, str]:
        """``{robot: identity}`` of the selected robots."""
        return {e.robot: e.identity for e in self.entries if e.identity is not None}

    def for_robot(self, robot: str, ack: tuple[int, int] | None = None) -> SelectionUpdate:
        """The message sent to one robot: only its entry (``identity None`` if it has none),
        acknowledging ``ack`` = ``(epoch, seq)`` of the robot's latest accepted report."""
        e = self.entry(robot)
        if e is None:
            return SelectionUpdate(self.fleet, self.seq, self.stamp, (Assignment(robot, None, None),), (), self.epoch,
                                   ack)
        if ack is not None:
            ack = (check_uint64(ack[0], "ack epoch"), check_uint64(ack[1], "ack seq"))
        # the values of this (valid) update: no need to check them again
        return _trusted(SelectionUpdate, fleet=self.fleet, seq=self.seq, stamp=self.stamp, entries=(e,), alive=(),
                        epoch=self.epoch, ack=ack)

    def to_dict(self) -> dict[str, Any]:
        """The ``--json`` line of ``gazesel serve`` and the recording format."""
        out = {
            "fleet": self.fleet,
            "epoch": self.epoch,
            "seq": self.seq,
            "stamp": self.stamp,
            "selection": [_entry_dict(e) for e in self.entries],
            "alive": list(self.alive),
        }
        if self.ack is not None:
            out["ack"] = list(self.ack)
        return out

    @classmethod
    def from_dict(cls, obj: Mapping[str, Any]) -> SelectionUpdate:
        if not isinstance(obj, Mapping):
            raise TypeError(f"selection: expected a mapping, got {type(obj).__name__}")
        unknown = sorted(set(obj) - {"fleet", "epoch", "seq", "stamp", "selection", "alive", "ack"})
        if unknown:
            raise ValueError(f"selection: unknown key(s) {unknown}")
        try:
            rows = obj["selection"]
            if not isinstance(rows, (list, tuple)):
                raise TypeError("selection: 'selection' must be a list")
            entries = []
            for i, r in enumerate(rows):
                if not isinstance(r, Mapping) or not {"robot", "identity", "score"} <= set(r) <= _ENTRY_KEYS:
                    raise ValueError((f"selection[{i}]: expected {{robot, identity, score[, position]}}, "
                                      f"got {r!r}")[:200])
                entries.append(Assignment(r["robot"], r["identity"], r["score"], r.get("position")))
            alive = obj.get("alive", [])
            if not isinstance(alive, (list, tuple)):
                raise TypeError("selection: 'alive' must be a list")
            ack = obj.get("ack")
            return cls(obj["fleet"], obj["seq"], obj["stamp"], tuple(entries), tuple(alive), obj.get("epoch", 0),
                       None if ack is None else tuple(ack))
        except KeyError as exc:
            raise ValueError(f"selection: missing key {exc.args[0]!r}") from None


@dataclass(frozen=True)
class PoseMessage:
    """One robot's world pose for the fleet, numbered like its reports.

    ``pose`` is ``(x, y, yaw)`` in metres and radians (REP-103 world frame): three finite
    numbers with ``|x|`` and ``|y|`` at most :data:`~gazesel.hw.pose.MAX_POSE_COORDINATE`
    (:func:`~gazesel.hw.pose.bounded_pose`). ``epoch`` (drawn when the publisher starts) and
    ``seq`` (+1 per pose within an epoch) let a receiver refuse a replayed pose by the rule it
    refuses a replayed report with (``docs/protocol.md``); ``stamp`` is the publisher's clock
    when the pose was measured, in seconds. ``robot`` is the robot whose pose it is (a
    motion-capture bridge publishes for many). The constructor validates everything.
    """

    fleet: str
    robot: str
    seq: int
    stamp: float
    pose: tuple[float, float, float]
    epoch: int = 0

    def __post_init__(self) -> None:
        s = object.__setattr__
        _check_numbered(self)
        p = bounded_pose(check_reals(self.pose, 3, "pose", "(x, y, yaw) in metres and radians"), "pose")
        s(self, "pose", (p.x, p.y, p.yaw))

    def to_dict(self) -> dict[str, Any]:
        """A JSON-able dict (the body's fields)."""
        return {"fleet": self.fleet, "robot": self.robot, "epoch": self.epoch, "seq": self.seq, "stamp": self.stamp,
                "pose": list(self.pose)}


_ENTRY_KEYS = {"robot", "identity", "score", "position"}


def _entry_dict(e: Assignment) -> dict[str, Any]:
    d: dict[str, Any] = {"robot": e.robot, "identity": e.identity, "score": e.score}
    if e.position is not None:
        d["position"] = list(e.position)
    return d


def _trusted(cls: type[_T], **fields: Any) -> _T:
    """Build a frozen message from values the caller already validated (the server's own
    output: ids from accepted reports, scores from its mean), skipping ``__post_init__``."""
    obj = object.__new__(cls)
    obj.__dict__.update(fields)  # the frozen dataclasses keep their fields in __dict__ (no slots)
    return obj


# ---------------------------------------------------------------------------- frames


def _msgpack() -> Any:
    try:
        import msgpack
    except ImportError:  # pragma: no cover - depends on the installation
        raise ImportError("gazesel fleet messages need msgpack: pip install 'gazesel[fleet]'") from None
    return msgpack


def _tag(secret: bytes, kind: str, body: bytes) -> bytes:
    return hmac.new(secret, b"gazesel/" + kind.encode() + b"\x00" + body, hashlib.sha256).digest()


def _frame(kind: str, body: dict[str, Any], secret: bytes | None) -> bytes:
    mp = _msgpack()
    key = check_secret(secret)
    payload = mp.packb(body, use_bin_type=True)
    frame: dict[str, Any] = {"v": 1, "kind": kind, "body": payload}  # selections: version 1
    if key is not None:
        frame["hmac"] = _tag(key, kind, payload)
    return cast(bytes, mp.packb(frame, use_bin_type=True))


def _open_frame(data: Any, kind: str, secret: bytes | None, max_bytes: int) -> dict[str, Any]:
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise TypeError(f"data: expected bytes, got {type(data).__name__}")
    if type(max_bytes) is not int or max_bytes <= 0:  # the common case without a call
        max_bytes = check_count(max_bytes, "max_bytes")
    if len(data) > max_bytes:
        raise OversizedMessage(f"{kind} frame of {len(data)} bytes is over the size cap of {max_bytes} bytes")
    key = check_secret(secret)
    mp = _msgpack()
    frame = _split_frame(data, kind) if type(data) is bytes else None
    if frame is None:
        frame = _unpack_frame(mp, data, kind)
    return _open_body(frame, kind, key, mp)


def _frame_prefix(n: int, kind: str, version: int = 1) -> bytes:
    """The first bytes of a frame as :func:`_frame` and :func:`encode_report` write it, up to the
    body's bin header: a map of ``n`` entries, ``v``, ``kind``, then the key ``body``."""
    mp = _msgpack()
    return cast(bytes, _map_header(n) + mp.packb("v") + mp.packb(version) + mp.packb("kind") + mp.packb(kind)
                + mp.packb("body"))


_PREFIXES: dict[str, tuple[tuple[bytes, bool, int], ...]] = {}
_HMAC_KEY = b"\xa4hmac\xc4\x20"  # "hmac": bin 8 of 32 bytes (an HMAC-SHA256 tag)


def _split_frame(data: bytes, kind: str) -> dict[str, Any] | None:
    """The frame map of ``data`` when it has exactly the layout the encoders write (keys in
    their order, the body a bin, nothing after the 32-byte tag), without copying the body: it
    is a memoryview into ``data``. This is what unpacking would give (a map of these keys with
    these values, and nothing else); any other layout returns ``None`` and is unpacked in full."""
    pre = _PREFIXES.get(kind)
    if pre is None:
        pre = _PREFIXES[kind] = tuple((_frame_prefix(3 + signed, kind, v), bool(signed), v)
                                      for v in _VERSIONS[kind] for signed in (0, 1))
    found = next((p for p in pre if data.startswith(p[0])), None)
    if found is None:
        return None
    prefix, signed, version = found
    n = len(prefix)
    code = data[n:n + 1]
    if code == b"\xc6":
        size, off = int.from_bytes(data[n + 1:n + 5], "big"), n + 5
    elif code == b"\xc5":
        size, off = int.from_bytes(data[n + 1:n + 3], "big"), n + 3
    elif code == b"\xc4":
        size, off = data[n + 1] if len(data) > n + 1 else -1, n + 2
    else:
        return None
    end = off + size
    if size < 0 or end + (len(_HMAC_KEY) + 32 if signed else 0) != len(data):
        return None
    frame: dict[str, Any] = {"v": version, "kind": kind, "body": memoryview(data)[off:end]}
    if signed:
        if data[end:end + len(_HMAC_KEY)] != _HMAC_KEY:
            return None
        frame["hmac"] = data[end + len(_HMAC_KEY):]
    return frame


def _unpack_frame(mp: Any, data: Any, kind: str) -> dict[str, Any]:
    try:
        frame = mp.unpackb(data, raw=False, strict_map_key=True, use_list=True)
    except Exception as exc:  # msgpack raises several types for garbage
        raise MessageError(f"{kind} frame is not valid msgpack ({type(exc).__name__})") from None
    if not isinstance(frame, dict):
        raise MessageError(f"{kind} frame: expected a msgpack map, got {type(frame).__name__}")
    return frame


def _open_body(frame: dict[str, Any], kind: str, key: bytes | None, mp: Any) -> dict[str, Any]:
    """The checks of a frame map (version, keys, kind, tag) and its unpacked body."""
    version = frame.get("v")
    if isinstance(version, bool) or version not in _VERSIONS.get(kind, ()):
        raise VersionMismatch(f"{kind} frame: schema version {show_value(version)}, this gazesel reads "
                              f"{' and '.join(map(str, _VERSIONS.get(kind, ())))}")
    unknown = sorted(map(str, set(frame) - {"v", "kind", "body", "hmac"}))
    if unknown:
        raise MessageError(f"{kind} frame: unknown key(s) {unknown}")
    if frame.get("kind") != kind:
        raise MessageError(f"frame: expected kind {kind!r}, got {frame.get('kind')!r}"[:200])
    body = frame.get("body")
    if not isinstance(body, (bytes, memoryview)):  # a memoryview from _split_frame only
        raise MessageError(f"{kind} frame: 'body' must be bin, got {type(body).__name__}")
    if key is not None:
        tag = frame.get("hmac")
        if not isinstance(tag, bytes):
            raise Unauthenticated(f"{kind} frame has no HMAC tag and a secret is configured")
        if not hmac.compare_digest(tag, _tag(key, kind, body)):
            raise Unauthenticated(f"{kind} frame has a wrong HMAC tag")
    elif "hmac" in frame and not isinstance(frame["hmac"], bytes):
        raise MessageError(f"{kind} frame: 'hmac' must be bin")
    try:
        out = mp.unpackb(body, raw=False, strict_map_key=True, use_list=True)
    except Exception as exc:
        raise MessageError(f"{kind} body is not valid msgpack ({type(exc).__name__})") from None
    if not isinstance(out, dict):
        raise MessageError(f"{kind} body: expected a msgpack map, got {type(out).__name__}")
    if version == 1 and ("gaze_std" in out or "identity_confidence" in out):
        raise MessageError(f"{kind} body: a version-1 frame carries no gaze_std or identity_confidence")
    return out


def encode_report(report: ScoreReport, secret: bytes | None = None) -> bytes:
    """A report frame; with a ``secret`` it carries an HMAC-SHA256 tag over its body.

    The bytes are those of packing the body map and then the frame map with msgpack (what
    ``docs/protocol.md`` describes, key order included), assembled in one join: the score
    block is copied once, not three times.
    """
    if not isinstance(report, ScoreReport):
        raise TypeError(f"report: expected a ScoreReport, got {type(report).__name__}")
    mp = _msgpack()
    key = check_secret(secret)
    scores = np.ascontiguousarray(report.scores, dtype="<f8")
    pack = mp.Packer(use_bin_type=True).pack
    fields = (
        ("fleet", report.fleet), ("robot", report.robot), ("epoch", report.epoch), ("seq", report.seq),
        ("stamp", report.stamp), ("pose", None if report.pose is None else list(report.pose)),
        ("robots", list(report.robots)), ("identities", list(report.identities)), ("shape", list(scores.shape)),
    )
    sure = report.gaze_std is not None and report.identity_confidence is not None
    head = b"".join([_map_header(len(fields) + 1 + (report.positions is not None) + 2 * sure)]
                    + [pack(k) + pack(v) for k, v in fields] + [pack("scores"), _bin_header(scores.nbytes)])
    tail = b"" if report.positions is None else (
        pack("positions") + pack({h: list(xy) for h, xy in report.positions.items()}))
    if sure:  # a version-2 report: its observations' uncertainty, as little-endian float64
        std = np.ascontiguousarray(report.gaze_std, dtype="<f8").tobytes()
        conf = np.ascontiguousarray(report.identity_confidence, dtype="<f8").tobytes()
        tail += (pack("gaze_std") + _bin_header(len(std)) + std + pack("identity_confidence")
                 + _bin_header(len(conf)) + conf)
    frame_head = (_map_header(3 if key is None else 4) + pack("v") + pack(2 if sure else 1) + pack("kind")
                  + pack("report") + pack("body") + _bin_header(len(head) + scores.nbytes + len(tail)))
    parts = [frame_head, head, scores, tail]
    if key is not None:
        tag = hmac.new(key, b"gazesel/report\x00", hashlib.sha256)
        for part in (head, scores.data, tail):
            tag.update(part)
        parts.append(pack("hmac") + pack(tag.digest()))
    return b"".join(parts)


def _map_header(n: int) -> bytes:
    return bytes((0x80 | n,)) if n < 16 else b"\xde" + n.to_bytes(2, "big")


def _bin_header(n: int) -> bytes:
    if n < 256:
        return b"\xc4" + bytes((n,))
    if n < 65536:
        return b"\xc5" + n.to_bytes(2, "big")
    return b"\xc6" + n.to_bytes(4, "big")


def decode_report(data: Any, secret: bytes | None = None, max_bytes: int = DEFAULT_MAX_BYTES) -> ScoreReport:
    """Validate and decode a report frame; :class:`MessageError` (with a ``reason``) if it is bad."""
    return _decode_report(_open_frame(data, "report", secret, max_bytes), None)


class ReportDecoder:
    """:func:`decode_report` for a server: the same checks, in the same order, with the same errors.

    It remembers the last accepted ``robots`` and ``identities`` lists of each reporting robot
    (at most ``max_robots`` of them; the memory is cleared when more appear), so that a report
    whose lists equal the previous ones of its robot skips the per-name checks (one list
    comparison instead) and shares the previous tuples. The scores of a decoded report are a
    read-only view of the frame's own immutable bytes, checked in one vectorised pass.
    """

    def __init__(self, secret: bytes | None = None, max_bytes: int = DEFAULT_MAX_BYTES, *,
                 max_robots: int = 4096) -> None:
        self._secret = check_secret(secret)
        self.max_bytes = check_count(max_bytes, "max_bytes")
        self.max_robots = check_count(max_robots, "max_robots")
        self._names: dict[str, tuple[list[Any], tuple[str, ...], list[Any], tuple[str, ...]]] = {}

    def decode(self, data: Any) -> ScoreReport:
        """Validate and decode one report frame; :class:`MessageError` (with a ``reason``) if it is bad."""
        return _decode_report(_open_frame(data, "report", self._secret, self.max_bytes), self._names, self.max_robots)


_BODY_KEYS = frozenset({"fleet", "robot", "epoch", "seq", "stamp", "pose", "robots", "identities", "shape", "scores"})


def _decode_report(body: dict[str, Any], cache: dict[str, Any] | None, max_robots: int = 0) -> ScoreReport:
    keys = set(body)
    keys.discard("positions")
    keys.discard("gaze_std")
    keys.discard("identity_confidence")
    if keys != _BODY_KEYS:
        missing, extra = sorted(map(str, _BODY_KEYS - set(body))), sorted(map(str, set(body) - _BODY_KEYS))
        raise MessageError(f"report body: missing key(s) {missing}, unknown key(s) {extra}")
    try:
        shape = body["shape"]
        robots, identities = body["robots"], body["identities"]
        if not isinstance(robots, list) or not isinstance(identities, list):
            raise TypeError("'robots' and 'identities' must be arrays of strings")
        if not (isinstance(shape, list) and shape == [len(robots), len(identities)]):
            raise ValueError((f"shape: expected [{len(robots)}, {len(identities)}] = (robots, identities), "
                              f"got {shape!r}")[:200])
        n_r, n_h = len(robots), len(identities)
        raw = body["scores"]
        if not isinstance(raw, bytes) or len(raw) != 8 * n_r * n_h:
            got = f"{len(raw)} bytes" if isinstance(raw, bytes) else type(raw).__name__
            raise ValueError(f"scores: expected {8 * n_r * n_h} bytes of little-endian float64, got {got}")
        pose = body["pose"]
        if pose is not None and not isinstance(pose, list):
            raise TypeError(f"pose: expected an array (x, y, yaw) or nil, got {type(pose).__name__}")
        # the checks of ScoreReport.__post_init__, in its order
        fleet = check_name(body["fleet"], "fleet")
        robot = check_name(body["robot"], "robot")
        seq = check_uint64(body["seq"], "seq")
        epoch = check_uint64(body["epoch"], "epoch")
        stamp = check_real(body["stamp"], "stamp")
        known = None if cache is None else cache.get(robot)
        if known is not None and known[0] == robots:
            robots_t = known[1]
        else:
            robots_t = _check_names(tuple(robots), "robots", ids=True)
        if known is not None and known[2] == identities:
            ids_t = known[3]
        else:
            ids_t = _check_names(tuple(identities), "identities", ids=False)
        # a read-only view of the frame's immutable bytes: nothing else can change it
        scores = np.frombuffer(raw, dtype="<f8").reshape(n_r, n_h)
        if scores.dtype != np.float64:  # pragma: no cover - big-endian hosts
            scores = scores.astype(np.float64)
            scores.setflags(write=False)
        _check_score_values(scores, "scores")
        pose_t = _check_pose(pose)
        positions = _check_positions(body.get("positions"), ids_t)
        std = conf = None
        if "gaze_std" in body or "identity_confidence" in body:
            raw_std, raw_conf = body.get("gaze_std"), body.get("identity_confidence")
            for name, raw_v, n in (("gaze_std", raw_std, n_r * n_h), ("identity_confidence", raw_conf, n_h)):
                if not isinstance(raw_v, bytes) or len(raw_v) != 8 * n:
                    got = f"{len(raw_v)} bytes" if isinstance(raw_v, bytes) else type(raw_v).__name__
                    raise ValueError(f"{name}: expected {8 * n} bytes of little-endian float64, got {got}")
            std, conf = _check_uncertainty(np.frombuffer(cast(bytes, raw_std), dtype="<f8").reshape(n_r, n_h),
                                           np.frombuffer(cast(bytes, raw_conf), dtype="<f8"), (n_r, n_h))
    except (TypeError, ValueError) as exc:
        raise MessageError(f"report body: {exc}") from None
    if cache is not None and (known is None or known[1] is not robots_t or known[3] is not ids_t):
        if robot not in cache and len(cache) >= max_robots:
            cache.clear()  # a flood of made-up robot ids: forget, never grow without bound
        cache[robot] = (robots, robots_t, identities, ids_t)
    return _trusted(ScoreReport, fleet=fleet, robot=robot, seq=seq, stamp=stamp, robots=robots_t, identities=ids_t,
                    scores=scores, pose=pose_t, epoch=epoch, positions=positions, gaze_std=std,
                    identity_confidence=conf)


def encode_selection(update: SelectionUpdate, secret: bytes | None = None) -> bytes:
    """A selection frame; with a ``secret`` it carries an HMAC-SHA256 tag over its body."""
    if not isinstance(update, SelectionUpdate):
        raise TypeError(f"update: expected a SelectionUpdate, got {type(update).__name__}")
    body = {
        "fleet": update.fleet,
        "epoch": update.epoch,
        "seq": update.seq,
        "stamp": update.stamp,
        "entries": [[e.robot, e.identity, e.score] + ([] if e.position is None else [list(e.position)])
                    for e in update.entries],
        "alive": list(update.alive),
    }
    if update.ack is not None:
        body["ack"] = list(update.ack)
    return _frame("selection", body, secret)


def decode_selection(data: Any, secret: bytes | None = None, max_bytes: int = DEFAULT_MAX_BYTES) -> SelectionUpdate:
    """Validate and decode a selection frame; :class:`MessageError` (with a ``reason``) if it is bad."""
    body = _open_frame(data, "selection", secret, max_bytes)
    keys = {"fleet", "epoch", "seq", "stamp", "entries", "alive"}
    if not keys <= set(body) <= keys | {"ack"}:
        missing, extra = sorted(map(str, keys - set(body))), sorted(map(str, set(body) - keys - {"ack"}))
        raise MessageError(f"selection body: missing key(s) {missing}, unknown key(s) {extra}")
    try:
        rows = body["entries"]
        if not isinstance(rows, list):
            raise TypeError("entries: expected an array")
        entries = []
        for i, r in enumerate(rows):
            if not isinstance(r, list) or len(r) not in (3, 4):
                raise ValueError(f"entries[{i}]: expected [robot, identity|nil, score|nil(, [x, y])], got {r!r}"[:200])
            entries.append(Assignment(r[0], r[1], r[2], r[3] if len(r) == 4 else None))
        alive = body["alive"]
        if not isinstance(alive, list):
            raise TypeError("alive: expected an array of robot ids")
        ack = body.get("ack")
        if ack is not None and not isinstance(ack, list):
            raise TypeError("ack: expected an array [report epoch, report seq]")
        return SelectionUpdate(body["fleet"], body["seq"], body["stamp"], tuple(entries), tuple(alive), body["epoch"],
                               None if ack is None else tuple(ack))
    except (TypeError, ValueError) as exc:
        raise MessageError(f"selection body: {exc}") from None


def encode_pose(message: PoseMessage, secret: bytes | None = None) -> bytes:
    """A pose frame; with a ``secret`` it carries an HMAC-SHA256 tag over its body (the one
    signing scheme of every frame, ``docs/protocol.md``)."""
    if not isinstance(message, PoseMessage):
        raise TypeError(f"message: expected a PoseMessage, got {type(message).__name__}")
    return _frame("pose", message.to_dict(), secret)


_POSE_KEYS = frozenset({"fleet", "robot", "epoch", "seq", "stamp", "pose"})


def decode_pose(data: Any, secret: bytes | None = None, max_bytes: int = MAX_POSE_BYTES) -> PoseMessage:
    """Validate and decode a pose frame; :class:`MessageError` (with a ``reason``) if it is bad.

    The order of the checks is a report's: size (``max_bytes``, default
    :data:`MAX_POSE_BYTES`), frame, tag (with a ``secret``), then every field."""
    body = _open_frame(data, "pose", secret, max_bytes)
    if set(body) != _POSE_KEYS:
        missing, extra = sorted(map(str, _POSE_KEYS - set(body))), sorted(map(str, set(body) - _POSE_KEYS))
        raise MessageError(f"pose body: missing key(s) {missing}, unknown key(s) {extra}")
    try:
        return PoseMessage(body["fleet"], body["robot"], body["seq"], body["stamp"], body["pose"], body["epoch"])
    except (TypeError, ValueError) as exc:
        raise MessageError(f"pose body: {exc}") from None


def load_secret(path: str | os.PathLike[str]) -> bytes:
    """Read a shared secret file (trailing whitespace stripped); at least 16 bytes."""
    source = os.fspath(path)
    try:
        with open(path, "rb") as fh:
            raw = fh.read(65537)
    except OSError as exc:
        raise ValueError(f"{source}: cannot read the secret file: {exc.strerror or exc}") from None
    if len(raw) > 65536:
        raise ValueError(f"{source}: a secret file of more than 64 KiB is not a secret file")
    key = raw.rstrip(b" \t\r\n")
    if len(key) < MIN_SECRET_BYTES:
        raise ValueError(f"{source}: the secret must be at least {MIN_SECRET_BYTES} bytes, got {len(key)}")
    return key
