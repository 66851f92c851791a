"""The two ends of the fleet on a transport: :class:`ServerNode` and :class:`RobotNode`.

:class:`ServerNode` connects a :class:`~gazesel.fleet.server.SelectionServer` to a server
endpoint of :mod:`gazesel.fleet.transport`: it reads report frames and liveliness events,
decodes and authenticates the frames (:class:`ReportGate`), lets the server admit the
reports, and signs and publishes each change of the selection (and re-sends it every
second). :class:`RobotNode` is the robot's end: it numbers, signs and sends score reports and
takes only the fresh selections of the server run it talks to (``docs/protocol.md``).
"""

from __future__ import annotations

import dataclasses
import math
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from typing import Any, Self

import numpy as np

from .._validate import check_count, check_number, check_robot_id, check_secret, robot_ids_ok
from ..geometry import Pose2D
from ..hw.pose import PoseSource, PoseUnavailableError, StalePoseError, StampedPose
from .messages import (
    DEFAULT_MAX_BYTES,
    Assignment,
    MessageError,
    PoseMessage,
    ReportDecoder,
    ScoreReport,
    SelectionUpdate,
    check_name,
    decode_pose,
    decode_selection,
    encode_pose,
    encode_report,
    encode_selection,
)
from .server import MAX_SEQ_JUMP, REJECT_REASONS, RESYNC_AFTER, SelectionServer, new_epoch
from .transport.base import Event, pose_key

__all__ = ["ReportGate", "ServerNode", "RobotNode", "PosePublisher", "NetworkPoseSource", "replay_verdict"]


def _acked(upd: SelectionUpdate) -> int:
    """The seq of the report a fresh selection acknowledges (``RobotNode._fresh`` took only acked ones)."""
    if upd.ack is None:  # pragma: no cover - _fresh refuses a selection without an ack
        raise ValueError("selection: expected an ack of this robot's report")
    return int(upd.ack[1])


def _pose3(pose: Any) -> tuple[float, float, float]:
    """``(x, y, yaw)`` of a pose given as any 3 numbers (the report checks them)."""
    v = np.asarray(pose, dtype=float).reshape(-1)
    if v.shape != (3,):
        raise ValueError(f"pose: expected (x, y, yaw), got {v.size} numbers")
    return float(v[0]), float(v[1]), float(v[2])


def replay_verdict(last: tuple[int, int, float, float] | None, epoch: int, seq: int, stamp: float,
                   now: float) -> str | None:
    """Whether a numbered frame may follow the last one taken of its sender: ``None`` (take
    it), ``"duplicate"`` or ``"out_of_order"`` (a replay, or a forged or late frame).

    ``last`` is ``(epoch, seq, stamp, taken at)`` of the sender's last frame taken (``None``:
    none yet), ``now`` the receiver's clock. The rule of reports (``docs/protocol.md``, the
    server): within an epoch ``seq`` must rise, by at most
    :data:`~gazesel.fleet.server.MAX_SEQ_JUMP`; a lower ``seq`` is taken only when nothing was
    taken for :data:`~gazesel.fleet.server.RESYNC_AFTER` s and its ``stamp`` is newer (the
    sender's own numbering after a forged ``seq`` took its place); another epoch must not be
    older by its ``stamp`` (a late frame of an earlier run)."""
    if last is None:
        return None
    l_epoch, l_seq, l_stamp, at = last
    if epoch == l_epoch:
        if seq == l_seq:
            return "duplicate"
        if seq > l_seq + MAX_SEQ_JUMP:
            return "out_of_order"
        if seq < l_seq and not (now - at >= RESYNC_AFTER and stamp > l_stamp):
            return "out_of_order"
    elif stamp < l_stamp:
        return "out_of_order"
    return None


class _OnEndpoint:
    """A node on one transport endpoint: ``open``/``close`` (idempotent) and ``with`` open it;
    a ``transport`` the node owns (``None``: its owner's) is opened before the endpoint and
    closed after it."""

    endpoint: Any
    transport: Any = None

    def __enter__(self) -> Self:
        self.open()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def open(self) -> None:
        """Open the endpoint (and the node's own transport, if any); idempotent."""
        if self.transport is not None:
            self.transport.open()
        try:
            self.endpoint.open()
        except BaseException:
            self.close()
            raise

    def close(self) -> None:
        """Close the endpoint (and the node's own transport, if any); idempotent."""
        self.endpoint.close()
        if self.transport is not None:
            self.transport.close()


class ReportGate:
    """Where report frames enter a :class:`SelectionServer`: decoded, authenticated, matched to
    the robot whose key they came on, then admitted.

    ``secret``: the fleet's shared HMAC key; when set, frames without a valid tag are rejected
    (``unauthenticated``). ``max_bytes``: frames larger than this are dropped unread
    (``oversized``). Every refusal is counted in the server's :class:`~gazesel.fleet.server.Counters`.
    """

    def __init__(self, server: SelectionServer, *, secret: bytes | None = None,
                 max_bytes: int = DEFAULT_MAX_BYTES) -> None:
        if not isinstance(server, SelectionServer):
            raise TypeError(f"server: expected a SelectionServer, got {type(server).__name__}")
        self.server = server
        self.secret = check_secret(secret)
        self.max_bytes = check_count(max_bytes, "max_bytes")
        self._decoder = ReportDecoder(self.secret, self.max_bytes)

    def receive(self, data: Any, robot: str | None = None, now: float | None = None, *,
                defer: bool = False) -> str:
        """Decode, authenticate and admit one report frame; returns ``"accepted"`` or the reason.

        ``robot`` is the robot named by the transport (the key the frame came on); a report
        that names another robot is rejected as ``wrong_robot``. ``now`` and ``defer`` as
        :meth:`SelectionServer.submit`.
        """
        try:
            report = self._decoder.decode(data)
        except MessageError as exc:
            return self.server.count_rejection(exc.reason)
        if robot is not None and report.robot != robot:
            return self.server.count_rejection("wrong_robot")
        return self.server.submit(report, now, defer=defer)


class ServerNode(_OnEndpoint):
    """A :class:`SelectionServer` on a transport endpoint (:mod:`gazesel.fleet.transport`).

    :meth:`step` handles the pending events (reports, liveliness), expires old reports and
    publishes each change: to every robot whose entry changed, its own entry on
    ``gazesel/<fleet>/robot/<robot>/selection``, and the whole update fleet-wide. Every
    ``republish`` seconds the current entries are sent again to all live robots (robots
    ignore a ``seq`` they already have), so a lost message or a reconnect heals. The re-sends
    are spread over the period in about 20 slices (a robot's turn comes every ``republish``
    seconds), not sent to the whole fleet at once: a burst of 100 messages stalled the server
    and every robot process for milliseconds once a second.

    ``secret`` and ``max_bytes`` are the :class:`ReportGate`'s (:attr:`gate`): with a secret,
    only reports with a valid HMAC tag are admitted and every selection sent is signed.
    """

    def __init__(self, server: SelectionServer, endpoint: Any, *, secret: bytes | None = None,
                 max_bytes: int = DEFAULT_MAX_BYTES, republish: float | None = 1.0, shed_above: int = 256) -> None:
        self.gate = ReportGate(server, secret=secret, max_bytes=max_bytes)
        self.server = server
        self.endpoint = endpoint
        self.shed_above = check_count(shed_above, "shed_above")
        self.republish = None if republish is None else check_number(republish, "republish")
        self._pending: list[SelectionUpdate] = []
        self._sent: dict[str, str | None] = {}  # robot -> identity last sent to it
        self._last_republish = -math.inf
        self._credit = 0.0  # re-sends due (robots), see _republish_some
        self._cursor = 0
        self._dropped = 0
        self.published = 0
        server.add_listener(self._pending.append)
        if getattr(endpoint, "tracks_liveliness", False) and not server.liveliness:
            raise ValueError("server: the endpoint tracks liveliness tokens; "
                             "build the SelectionServer with liveliness=True")

    def step(self, timeout: float = 0.05, max_events: int = 10_000,
             max_batch_bytes: int = 8 << 20) -> list[SelectionUpdate]:
        """Wait up to ``timeout`` s for an event, handle the pending ones (at most ``max_events``
        frames or ``max_batch_bytes`` of payload: the rest waits for the next step, so a flood
        never holds more than that in memory); returns the updates made.

        Load shedding: when more than ``shed_above`` report frames are waiting, only the newest
        frame of each robot is read; the older ones are counted as ``superseded`` unread (under
        normal load every frame is read, so every bad one is counted by its reason).
        """
        ev = self.endpoint.recv(timeout)
        batch = []
        size = 0
        while ev is not None:
            batch.append(ev)
            size += ev.size
            if len(batch) >= max_events or size >= max_batch_bytes:
                break
            ev = self.endpoint.recv(0.0)
        dropped = getattr(self.endpoint, "dropped", 0)  # frames the endpoint's bounds dropped unread
        if dropped > self._dropped:
            self.server.counters.received += dropped - self._dropped
            self.server.counters.superseded += dropped - self._dropped
            self._dropped = dropped
        n_reports = sum(1 for e in batch if e.kind == "report")
        if n_reports > self.shed_above:
            last = {e.robot: i for i, e in enumerate(batch) if e.kind == "report"}
            keep = set(last.values())
            for i, e in enumerate(batch):
                if e.kind == "report" and i not in keep:
                    self.server.counters.received += 1
                    self.server.counters.superseded += 1
                else:
                    self._handle(e)
        else:
            for e in batch:
                self._handle(e)
        self.server.tick()
        out, self._pending[:] = list(self._pending), []
        for upd in out:
            self._publish(upd)
        if self.republish is not None:
            self._republish_some(self.server.now())
        return out

    def _republish_some(self, now: float) -> None:
        elapsed = max(0.0, now - self._last_republish)
        self._last_republish = now
        cur = self.server.last_update  # its entries are refreshed below if sent
        n = len(cur.alive)
        if not cur.seq or not n:
            self._credit = 0.0
            return
        period = self.republish
        if period is None:  # pragma: no cover - the caller checks; kept for the type checker
            return
        self._credit = min(self._credit + n * elapsed / period, float(n))
        if self._credit < max(1.0, n / 20.0):
            return
        cur = self.server.selection
        alive = cur.alive
        k = int(self._credit)
        self._credit -= k
        for j in range(k):
            self._send(cur, alive[(self._cursor + j) % len(alive)])
        self._cursor = (self._cursor + k) % len(alive)

    def receive(self, data: Any, robot: str | None = None, now: float | None = None, *,
                defer: bool = False) -> str:
        """One report frame through the :attr:`gate` (:meth:`ReportGate.receive`)."""
        return self.gate.receive(data, robot, now, defer=defer)

    def handle(self, ev: Any) -> None:
        """Handle one endpoint event (a report is admitted *deferred*: the next :meth:`step`
        computes); for callers that drain the endpoint themselves, e.g. a lock-step simulation."""
        self._handle(ev)

    def _handle(self, ev: Any) -> None:
        # Every event is untrusted input (a liveliness token is declared by any peer, without
        # a secret): an id that breaks the id rule is counted, never passed on.
        if ev.kind in ("report", "alive", "gone") and not robot_ids_ok((ev.robot,)):
            self.server.count_rejection("invalid_id")
        elif ev.kind == "report":
            self.gate.receive(ev.payload, robot=ev.robot, defer=True)
        elif ev.kind in ("alive", "gone"):
            self.server.set_alive(ev.robot, ev.kind == "alive", defer=True)
        elif ev.kind in REJECT_REASONS:  # dropped unread by the transport (oversized)
            self.server.count_rejection(ev.kind)

    def _send(self, upd: SelectionUpdate, robot: str) -> None:
        ack = self.server.ack(robot)  # the robot's latest accepted report: its freshness proof
        self.endpoint.publish_selection(robot, encode_selection(upd.for_robot(robot, ack), self.gate.secret))
        self.published += 1

    def _publish(self, upd: SelectionUpdate) -> None:
        for r in upd.alive:
            h = upd.identity_of(r)
            if r not in self._sent or self._sent[r] != h:
                self._send(upd, r)
                self._sent[r] = h
        for r in [r for r in self._sent if r not in upd.alive]:
            self._send(upd, r)  # tell a robot that left that it holds no selection
            del self._sent[r]
        self.endpoint.publish_selection(None, encode_selection(upd, self.gate.secret))

    def run(self, stop: threading.Event, on_update: Callable[[SelectionUpdate], None] | None = None,
            poll: float = 0.05) -> None:
        """Step until ``stop`` is set, calling ``on_update`` for each change."""
        while not stop.is_set():
            for upd in self.step(poll):
                if on_update is not None:
                    on_update(upd)


def _with_evidence(rep: ScoreReport) -> ScoreReport:
    """``rep`` without the identities no robot has a score ``>= 0`` for and that have no position."""
    keep = (rep.scores >= 0.0).any(axis=0)
    if rep.positions:
        keep |= np.fromiter((h in rep.positions for h in rep.identities), bool, len(rep.identities))
    if keep.all():
        return rep
    cols = np.flatnonzero(keep)
    return dataclasses.replace(rep, identities=tuple(rep.identities[j] for j in cols), scores=rep.scores[:, cols],
                               gaze_std=None if rep.gaze_std is None else rep.gaze_std[:, cols],
                               identity_confidence=None if rep.identity_confidence is None
                               else rep.identity_confidence[cols])


class RobotNode(_OnEndpoint):
    """The robot's side: numbers, signs and sends its score reports, receives its selection.

    ``endpoint`` is a robot endpoint of a transport. :meth:`report` sends one report;
    :meth:`poll` returns the new selection messages for this robot. A selection is taken
    only when it is *fresh*: its ``ack`` names this robot's epoch and a report this robot
    sent within the last ``ack_window`` seconds (so a selection recorded earlier cannot be
    replayed later). Of the fresh ones, another server epoch is taken only if it acknowledges a
    newer report than every selection taken so far (a server run that has heard from this robot
    since: a restarted server's first message is, a replayed message of the run before it is
    not), and within the current epoch a ``seq`` above the last one taken by at most
    :data:`MAX_SEQ_JUMP`; a repeated ``seq`` refreshes the selecting person's position. When
    nothing has been taken or refreshed for ``resync_after`` seconds, a lower ``seq`` of the
    current epoch is taken too (the server's periodic re-send of its current state: a robot
    that took a forged or mistaken ``seq`` resynchronises). Refused messages are counted in
    :attr:`rejected` (undecodable, unauthenticated, another fleet) and :attr:`unfresh`.
    """

    def __init__(
        self,
        robot: str,
        endpoint: Any,
        *,
        fleet: str = "default",
        secret: bytes | None = None,
        clock: Callable[[], float] = time.time,
        epoch: int | None = None,
        max_bytes: int = DEFAULT_MAX_BYTES,
        ack_window: float = 3.0,
        resync_after: float = RESYNC_AFTER,
    ) -> None:
        self.robot = check_name(robot, "robot")
        self.fleet = check_name(fleet, "fleet")
        self.endpoint = endpoint
        self._secret = check_secret(secret)
        self._clock = clock
        self.epoch = new_epoch() if epoch is None else int(epoch)
        self.max_bytes = max_bytes
        self.ack_window = check_number(ack_window, "ack_window")
        self.resync_after = check_number(resync_after, "resync_after")
        self.seq = 0
        self.assignment: Assignment | None = None
        self._last: tuple[int, int] | None = None
        self._last_time = -math.inf  # when a selection was last taken or refreshed (robot clock)
        self._last_ack = -1  # the newest of our reports a taken or refreshed selection acknowledged
        self._sent: deque[tuple[float, int]] = deque(maxlen=1 << 16)  # (time, seq) of recent reports
        self.rejected = 0
        self.unfresh = 0

    def make_report(self, robots: Sequence[str], identities: Sequence[str], scores: Any,
                    pose: Any = None, stamp: float | None = None,
                    positions: Mapping[str, Any] | None = None, *, gaze_std: Any = None,
                    identity_confidence: Any = None) -> ScoreReport:
        """The next report (``seq`` + 1), listing only the identities it has evidence for.

        An identity with no score ``>= 0`` from any robot and no position is left out: the
        report says nothing of it, exactly as its ``-1`` column said (paper III-C: the server
        averages the non-negative scores, an absent identity is one nobody tracks). So a robot
        with a large gallery reports the people it tracks, not every enrolled name, and stays
        within the server's ``max_identities`` per report.
        """
        self.seq += 1
        rep = ScoreReport(
            fleet=self.fleet, robot=self.robot, seq=self.seq, epoch=self.epoch,
            stamp=float(self._clock()) if stamp is None else stamp,
            robots=tuple(robots), identities=tuple(identities), scores=scores,
            pose=None if pose is None else _pose3(pose),
            positions=positions, gaze_std=gaze_std, identity_confidence=identity_confidence,
        )
        return _with_evidence(rep)

    def report(self, robots: Sequence[str], identities: Sequence[str], scores: Any,
               pose: Any = None, stamp: float | None = None,
               positions: Mapping[str, Any] | None = None, *, gaze_std: Any = None,
               identity_confidence: Any = None) -> ScoreReport:
        """Build the next report (``seq`` + 1), send it and return it.

        ``positions`` optionally maps the identities this robot tracks to their world
        ``(x, y)``; the server forwards the mean to the robot each person selected.
        ``gaze_std`` and ``identity_confidence``: the observations' uncertainty (both or
        neither, see :class:`~gazesel.fleet.messages.ScoreReport`)."""
        rep = self.make_report(robots, identities, scores, pose, stamp, positions, gaze_std=gaze_std,
                               identity_confidence=identity_confidence)
        self.endpoint.send_report(encode_report(rep, self._secret))
        self._sent.append((float(self._clock()), rep.seq))
        return rep

    def _fresh(self, upd: SelectionUpdate, now: float) -> bool:
        """Whether ``upd`` acknowledges a report of this robot's sent within ``ack_window``."""
        ack = upd.ack
        if ack is None or ack[0] != self.epoch or ack[1] > self.seq:
            return False
        sent = self._sent
        while sent and sent[0][0] < now - self.ack_window:
            sent.popleft()
        return bool(sent) and ack[1] >= sent[0][1]

    def poll(self, timeout: float = 0.0) -> list[SelectionUpdate]:
        """New selection messages for this robot, waiting up to ``timeout`` s for the first."""
        out = []
        ev = self.endpoint.recv(timeout)
        while ev is not None:
            if ev.kind == "oversized":
                self.rejected += 1
            elif ev.kind == "selection":
                try:
                    upd = decode_selection(ev.payload, secret=self._secret, max_bytes=self.max_bytes)
                except MessageError:
                    self.rejected += 1
                else:
                    now = float(self._clock())
                    if upd.fleet != self.fleet:
                        self.rejected += 1
                    elif not self._fresh(upd, now):
                        self.unfresh += 1
                    elif self._is_new(upd, now):
                        self._last = (upd.epoch, upd.seq)
                        self._last_time = now
                        self._last_ack = max(self._last_ack, _acked(upd))
                        self.assignment = upd.entry(self.robot) or Assignment(self.robot, None, None)
                        out.append(upd)
                    elif self._last == (upd.epoch, upd.seq):
                        # a re-sent selection (same seq): the same identity, but the selecting
                        # person's position may have moved since; keep the latest one
                        self._last_time = now
                        self._last_ack = max(self._last_ack, _acked(upd))
                        e = upd.entry(self.robot)
                        if e is not None and self.assignment is not None and e.identity == self.assignment.identity:
                            self.assignment = e
            ev = self.endpoint.recv(0.0)
        return out

    def _is_new(self, upd: SelectionUpdate, now: float) -> bool:
        if self._last is None:
            return True
        epoch, seq = self._last
        if upd.epoch != epoch:  # another server run: only one that has heard from us since
            return _acked(upd) > self._last_ack
        if seq < upd.seq <= seq + MAX_SEQ_JUMP:
            return True
        return upd.seq < seq and now - self._last_time >= self.resync_after


class PosePublisher(_OnEndpoint):
    """Publishes one robot's world pose on ``gazesel/<fleet>/pose/<robot>``: numbered, stamped and,
    with the fleet ``secret``, signed (:class:`~gazesel.fleet.messages.PoseMessage`).

    ``endpoint`` is a pose endpoint (``transport.poses(fleet, ())`` sends only); the fleet is
    the endpoint's. ``clock`` stamps a pose published without a stamp (default ``time.time``);
    ``epoch`` as a :class:`RobotNode`'s (default: a random one). A motion-capture bridge makes
    one publisher per robot on one endpoint (each with its own numbering). ``transport`` as
    :class:`NetworkPoseSource`'s: opened and closed with the publisher when given.
    """

    def __init__(self, robot: str, endpoint: Any, *, secret: bytes | None = None,
                 clock: Callable[[], float] = time.time, epoch: int | None = None, transport: Any = None) -> None:
        self.robot = check_name(robot, "robot")
        self.endpoint = endpoint
        self.transport = transport
        self.fleet = check_name(endpoint.fleet, "endpoint.fleet")
        self.key = pose_key(self.fleet, self.robot)
        self._secret = check_secret(secret)
        self._clock = clock
        self.epoch = new_epoch() if epoch is None else int(epoch)
        self.seq = 0

    def publish(self, pose: Any, stamp: float | None = None) -> PoseMessage:
        """Publish ``pose`` ``(x, y, yaw)`` (m, m, rad; or a :class:`~gazesel.geometry.Pose2D`)
        measured at ``stamp`` (s, this publisher's clock when not given); returns the message.
        Bad input raises ``ValueError`` naming it (nothing is sent); an endpoint that is not
        open raises :class:`~gazesel.fleet.transport.NotConnected` (a ``ConnectionError``)."""
        xyz = (pose.x, pose.y, pose.yaw) if isinstance(pose, Pose2D) else _pose3(pose)
        msg = PoseMessage(self.fleet, self.robot, self.seq + 1, float(self._clock()) if stamp is None else stamp,
                          xyz, self.epoch)
        self.endpoint.send_pose(self.robot, encode_pose(msg, self._secret))
        self.seq += 1
        return msg


class NetworkPoseSource(_OnEndpoint, PoseSource):
    """The robots' world poses as received on a pose endpoint: a
    :class:`~gazesel.hw.pose.PoseSource` of the poses on ``gazesel/<fleet>/pose/<robot>``.

    ``endpoint`` is a pose endpoint (``transport.poses(fleet)`` for every robot,
    ``transport.poses(fleet, robots)`` for some); :meth:`open` opens it and takes its events
    as they arrive (in the transport's thread). A frame is taken when it decodes
    (:func:`~gazesel.fleet.messages.decode_pose`: size, frame, with ``secret`` the tag, then
    the fields, the pose within :func:`~gazesel.hw.pose.bounded_pose`), is of the endpoint's
    fleet and of the robot of the key it came on, and follows that robot's last pose taken by
    :func:`replay_verdict` (a replayed pose is refused); at most ``max_robots`` robots are
    held. Everything refused is counted in :attr:`rejected` (the last reason in
    :attr:`last_error`) and never stored.

    Ages are this side's ``clock`` (monotonic) since a pose arrived, so the clocks of
    different machines need not agree: :meth:`get` raises
    :class:`~gazesel.hw.pose.StalePoseError` for a pose older than ``max_age`` seconds
    (default 0.5 s; the paper's loop runs above 6 Hz) and
    :class:`~gazesel.hw.pose.PoseUnavailableError` for a robot never heard.

    ``transport``: the transport of ``endpoint`` when this source is its only user (e.g. a
    :class:`~gazesel.fleet.transport.ZenohTransport` of its own): opened before the endpoint
    and closed after it. Without it, the transport is its owner's to open and close.
    """

    def __init__(self, endpoint: Any, *, max_age: float = 0.5, secret: bytes | None = None,
                 clock: Callable[[], float] = time.monotonic, max_robots: int = 1024,
                 transport: Any = None) -> None:
        self.endpoint = endpoint
        self.transport = transport
        self.fleet = check_name(endpoint.fleet, "endpoint.fleet")
        self._secret = check_secret(secret)
        self.max_robots = check_count(max_robots, "max_robots")
        self.max_age = check_number(max_age, "max_age", allow_inf=True, unit="seconds")
        self._clock = clock
        self._lock = threading.Lock()
        self._latest: dict[str, tuple[Pose2D, float, float]] = {}  # robot -> (pose, stamp, arrived)
        self._order: dict[str, tuple[int, int, float, float]] = {}  # robot -> (epoch, seq, stamp, taken at)
        self.rejected = 0
        self.last_error: str | None = None

    @property
    def robots(self) -> tuple[str, ...] | None:
        """The robots received (the endpoint's; ``None``: every robot of the fleet)."""
        robots: tuple[str, ...] | None = self.endpoint.robots
        return robots

    @property
    def is_open(self) -> bool:
        """True while the endpoint is open."""
        return bool(self.endpoint.is_open)

    def open(self) -> None:
        """Open the endpoint (and ``transport``, if given) and take its pose events as they
        arrive; idempotent."""
        self.endpoint.handler = self._on_event
        super().open()

    def __enter__(self) -> Self:  # one definition for both bases (they agree)
        self.open()
        return self

    def _on_event(self, ev: Event) -> None:
        """The endpoint's handler (the transport's thread): never raises; what it refuses it counts."""
        try:
            if ev.kind == "oversized":
                raise MessageError(f"pose frame of {ev.size} bytes is over the size cap of "
                                   f"{self.endpoint.max_bytes} bytes", "oversized")
            if ev.kind != "pose":
                raise ValueError(f"expected a pose event, got {ev.kind!r}")
            self._take(ev.robot, ev.payload)
        except ValueError as exc:
            with self._lock:
                self.rejected += 1
                self.last_error = f"gazesel/{self.fleet}/pose/{ev.robot}: {exc}"[:300]

    def _take(self, robot: str, frame: bytes) -> None:
        if not robot_ids_ok((robot,)):
            check_robot_id(robot, "robot")  # raises, naming the rule
        msg = decode_pose(frame, self._secret, self.endpoint.max_bytes)
        if msg.fleet != self.fleet:
            raise ValueError(f"pose of robot {robot!r}: of fleet {msg.fleet!r}, not {self.fleet!r}")
        if msg.robot != robot:
            raise ValueError(f"pose frame on the key of {robot!r} names robot {msg.robot!r}")
        now = self._clock()
        with self._lock:
            if robot not in self._latest and len(self._latest) >= self.max_robots:
                raise ValueError(f"pose of robot {robot!r}: already holding the poses of {self.max_robots} robots")
            verdict = replay_verdict(self._order.get(robot), msg.epoch, msg.seq, msg.stamp, now)
            if verdict is not None:
                raise ValueError(f"pose of robot {robot!r}: epoch {msg.epoch} seq {msg.seq} (stamp {msg.stamp}) "
                                 f"after seq {self._order[robot][1]}: {verdict.replace('_', ' ')}, a replayed pose")
            self._order[robot] = (msg.epoch, msg.seq, msg.stamp, now)
            self._latest[robot] = (Pose2D(*msg.pose), msg.stamp, now)

    def feed(self, robot: str, frame: bytes) -> None:
        """Take a pose frame as if it had arrived now on ``robot``'s key (for bridges that get
        frames another way); ``ValueError`` (a :class:`~gazesel.fleet.messages.MessageError`
        when it does not decode) when it would be refused from the network."""
        if len(frame) > self.endpoint.max_bytes:  # before any copy
            raise MessageError(f"pose frame of {len(frame)} bytes is over the size cap of "
                               f"{self.endpoint.max_bytes} bytes", "oversized")
        self._take(robot, bytes(frame))

    def known_robots(self) -> list[str]:
        """The robots a pose has been taken from so far (sorted), stale or not."""
        with self._lock:
            return sorted(self._latest)

    def get(self, robot: str) -> StampedPose:
        """The newest pose of ``robot``; ``PoseUnavailableError`` or ``StalePoseError``."""
        with self._lock:
            entry = self._latest.get(robot)
        if entry is None:
            raise PoseUnavailableError(f"no pose received for robot {robot!r} on gazesel/{self.fleet}/pose/{robot}"
                                       [:300])
        pose, stamp, received = entry
        age = self._clock() - received
        if age > self.max_age:
            raise StalePoseError(f"pose of robot {robot!r} is {age:.3f} s old (max_age {self.max_age:g} s)")
        return StampedPose(pose, stamp, age)
