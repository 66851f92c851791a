"""The Zenoh transport (``eclipse-zenoh`` 1.x; imported when a session opens).

Configuration is explicit (:class:`ZenohConfig`): the mode, the endpoints to listen on and
to connect to, multicast scouting off unless asked for, and a short link lease
(``transport/link/tx/lease``, 1000 ms, with 4 keep-alives per lease) so that the peers of a
hung robot drop its link - and with it its liveliness token - within about one second.
Robots connect with fast retries (100 ms growing to 500 ms) and so re-join a restarted
server on their own; Zenoh re-declares their tokens and subscribers.

Robot endpoints' Zenoh callbacks only copy the payload into the endpoint's queue (or note an
oversized frame without reading it); all work happens in the caller's thread in ``recv``.
The server endpoint receives reports without any Python callback: Zenoh puts them into a
bounded FIFO channel on its own threads, and ``recv`` takes them from there. A callback
needs the GIL for every sample, and while the server's thread holds it (up to the
interpreter's 5 ms switch interval) Zenoh's receiving thread stalls - at 3000 reports/s
that stall, not the server's work, was most of the report -> selection latency.
"""

from __future__ import annotations

import contextlib
import json
import re
import threading
import time
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

from ..._validate import check_count
from ..._zenoh import error_text
from ..messages import DEFAULT_MAX_BYTES, MAX_POSE_BYTES
from .base import (
    Event,
    NotConnected,
    PoseEndpoint,
    ReportInbox,
    RobotEndpoint,
    ServerEndpoint,
    alive_key,
    fleet_selection_key,
    pose_key,
    scores_key,
    selection_key,
)

__all__ = ["ZenohConfig", "ZenohTransport", "ZenohServerEndpoint", "ZenohRobotEndpoint", "ZenohPoseEndpoint"]

_ENDPOINT_RE = re.compile(r"[a-z][a-z0-9]*/\S+")
MODES = ("peer", "client", "router")
_RX_SLACK = 64 << 10  # bytes over the frame cap that Zenoh still assembles (then counted as oversized)


def _zenoh() -> Any:
    try:
        import zenoh
    except ImportError:  # pragma: no cover - depends on the installation
        raise ImportError("the Zenoh transport needs eclipse-zenoh: pip install 'gazesel[fleet]'") from None
    return zenoh


def _endpoints(value: Any, name: str) -> tuple[str, ...]:
    if isinstance(value, str):
        value = (value,)
    out = tuple(value)
    for e in out:
        if not isinstance(e, str) or not _ENDPOINT_RE.fullmatch(e):
            raise ValueError(f"{name}: expected Zenoh endpoints like 'tcp/127.0.0.1:7447', got {e!r}")
    return out


@dataclass(frozen=True)
class ZenohConfig:
    """The Zenoh session settings of one node.

    ``mode`` is ``"peer"`` (the server: it listens), ``"client"`` (a robot: it connects to
    the server) or ``"router"``. ``config_file`` is an optional full Zenoh JSON5 file (for
    TLS or access control, see ``docs/protocol.md``); the fields here are inserted over it,
    and ``extra`` = ``((key, json5 value), ...)`` last of all.
    """

    mode: str = "peer"
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    multicast_scouting: bool = False
    lease_ms: int = 1000
    keep_alive: int = 4
    retry_init_ms: int = 100
    retry_max_ms: int = 500
    connect_timeout_ms: int = 500
    config_file: str | None = None
    extra: tuple[tuple[str, str], ...] = field(default=())

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"mode: expected one of {MODES}, got {self.mode!r}")
        object.__setattr__(self, "listen", _endpoints(self.listen, "listen"))
        object.__setattr__(self, "connect", _endpoints(self.connect, "connect"))
        for name in ("lease_ms", "keep_alive", "retry_init_ms", "retry_max_ms", "connect_timeout_ms"):
            check_count(getattr(self, name), name)
        if self.mode == "client" and not self.connect:
            raise ValueError("connect: a client needs at least one endpoint to connect to (e.g. 'tcp/127.0.0.1:7447')")
        object.__setattr__(self, "extra", tuple((str(k), str(v)) for k, v in self.extra))

    @classmethod
    def for_server(cls, listen: Any = "tcp/127.0.0.1:7447", **kw: Any) -> ZenohConfig:
        return cls(mode="peer", listen=_endpoints(listen, "listen"), **kw)

    @classmethod
    def for_robot(cls, connect: Any, **kw: Any) -> ZenohConfig:
        return cls(mode="client", connect=_endpoints(connect, "connect"), **kw)

    def items(self) -> list[tuple[str, str]]:
        """The ``(key, json5)`` pairs inserted into the Zenoh configuration, in order."""
        out = [
            ("mode", json.dumps(self.mode)),
            ("scouting/multicast/enabled", json.dumps(self.multicast_scouting)),
            ("transport/link/tx/lease", str(self.lease_ms)),
            ("transport/link/tx/keep_alive", str(self.keep_alive)),
        ]
        if self.listen:
            out.append(("listen/endpoints", json.dumps(list(self.listen))))
        if self.connect:
            out += [
                ("connect/endpoints", json.dumps(list(self.connect))),
                ("connect/timeout_ms", str(self.connect_timeout_ms)),
                ("connect/exit_on_failure", "false"),
                ("connect/retry", json.dumps({
                    "period_init_ms": self.retry_init_ms, "period_max_ms": self.retry_max_ms,
                    "period_increase_factor": 1.5,
                })),
            ]
        return out + list(self.extra)

    def to_zenoh(self) -> Any:
        zenoh = _zenoh()
        if self.config_file:
            from ..._json import check_json5_file

            try:  # Zenoh's parser dies with SIGSEGV on deep nesting: refused here in one line
                check_json5_file(self.config_file)
            except ValueError as exc:
                raise ValueError(f"config_file: cannot use {exc}") from None
            try:
                conf = zenoh.Config.from_file(self.config_file)
            except Exception as exc:  # ZError for a missing file or bad JSON5
                raise ValueError(f"config_file: cannot use {self.config_file}: {error_text(exc)}") from None
        else:
            conf = zenoh.Config()
        for key, value in self.items():
            try:
                conf.insert_json5(key, value)
            except Exception as exc:
                raise ValueError(f"Zenoh configuration {key} = {value}: {error_text(exc)}") from None
        return conf


class ZenohTransport:
    """One Zenoh session; hands out endpoints that share it (one process, many robots is fine).

    ``open(wait)`` retries for up to ``wait`` seconds (``None``: until it succeeds) while
    nothing listens at a client's endpoints yet, so robots may start before the server.
    """

    def __init__(self, config: ZenohConfig, max_bytes: int = DEFAULT_MAX_BYTES) -> None:
        if not isinstance(config, ZenohConfig):
            raise TypeError(f"config: expected a ZenohConfig, got {type(config).__name__}")
        self.config = config
        self.max_bytes = max_bytes
        self._session: Any = None
        self._endpoints: list[Any] = []

    @property
    def session(self) -> Any:
        if self._session is None:
            raise NotConnected("the Zenoh session is not open; call open() first")
        return self._session

    @property
    def is_open(self) -> bool:
        return self._session is not None

    def open(self, wait: float | None = 10.0, stop: threading.Event | None = None) -> None:
        if self._session is not None:
            return
        zenoh = _zenoh()
        conf_items = self.config  # validate early, build a fresh zenoh.Config per attempt
        deadline = None if wait is None else time.monotonic() + wait
        while True:
            try:
                conf = conf_items.to_zenoh()
                # Zenoh itself drops, unassembled, any message well over the frame cap (its
                # default is 1 GiB): a peer cannot make this process hold huge payloads
                conf.insert_json5("transport/link/rx/max_message_size", str(self.max_bytes + _RX_SLACK))
                self._session = zenoh.open(conf)
                return
            except zenoh.ZError as exc:
                if self.config.mode != "client" or (deadline is not None and time.monotonic() >= deadline):
                    where = ", ".join(self.config.connect or self.config.listen) or "-"
                    raise NotConnected(f"cannot open a Zenoh {self.config.mode} session ({where}): "
                                       f"{error_text(exc)}") from None
                if stop is not None and stop.wait(0.1):
                    raise NotConnected("stopped while waiting for the Zenoh server") from None
                if stop is None:
                    time.sleep(0.1)

    def close(self) -> None:
        for ep in list(self._endpoints):
            ep.close()
        self._endpoints.clear()
        if self._session is not None:
            s, self._session = self._session, None
            with contextlib.suppress(Exception):  # closing twice or while Zenoh shuts down
                s.close()

    def __enter__(self) -> ZenohTransport:
        self.open()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def server(self, fleet: str = "default", *, capacity: int = 256, poll: float = 0.0005) -> ZenohServerEndpoint:
        """The server's endpoint; ``capacity`` and ``poll`` as :class:`ZenohServerEndpoint`."""
        ep = ZenohServerEndpoint(self, fleet, self.max_bytes, capacity=capacity, poll=poll)
        self._endpoints.append(ep)
        return ep

    def robot(self, fleet: str, robot: str) -> ZenohRobotEndpoint:
        """``robot``'s endpoint in ``fleet`` (its liveliness token, reports, its selections)."""
        ep = ZenohRobotEndpoint(self, fleet, robot, self.max_bytes)
        self._endpoints.append(ep)
        return ep

    def poses(self, fleet: str, robots: Iterable[str] | None = None, *,
              max_bytes: int = MAX_POSE_BYTES) -> ZenohPoseEndpoint:
        """A pose endpoint of ``fleet`` on this session, receiving the poses of ``robots``
        (``None``: every robot, ``()``: none: an endpoint that only sends)."""
        ep = ZenohPoseEndpoint(self, fleet, robots, max_bytes)
        self._endpoints.append(ep)
        return ep


def _undeclare(*objs: Any) -> None:
    for o in objs:
        if o is not None:
            with contextlib.suppress(Exception):  # the session may be closed already
                o.undeclare()


class ZenohServerEndpoint(ServerEndpoint):
    """The server's end over Zenoh.

    Reports wait in a Zenoh FIFO channel of ``capacity`` frames (when it is full, Zenoh stops
    reading the robots' links: the robots, not the server, shed load beyond that; with Zenoh's
    message size capped at the frame cap, the channel holds at most about ``capacity`` MiB).
    ``recv`` moves what the channel holds into a
    :class:`~gazesel.fleet.transport.base.ReportInbox` (an oversized frame is dropped unread: an
    ``oversized`` event) and takes one frame of each waiting robot in turn, so a peer that
    floods does not make the other robots' reports wait behind its own. Liveliness events come
    through a callback into the event queue and are returned first. ``recv(timeout)`` polls,
    sleeping from 50 us up to ``poll`` seconds between empty polls. Frames the inbox dropped
    are counted in :attr:`dropped` (the server counts them as ``superseded``).
    """

    tracks_liveliness = True

    def __init__(self, transport: ZenohTransport, fleet: str, max_bytes: int, *, capacity: int = 256,
                 poll: float = 0.0005) -> None:
        super().__init__(fleet, max_bytes)
        self._t = transport
        self._subs: list[Any] = []
        self._pubs: dict[str | None, Any] = {}
        self.capacity = check_count(capacity, "capacity")
        if isinstance(poll, bool) or not isinstance(poll, (int, float)) or not 0.0 < poll <= 0.1:
            raise ValueError(f"poll: expected seconds in (0, 0.1], got {poll!r}")
        self.poll = float(poll)
        self._fifo: Any = None
        self._reports = ReportInbox()

    @property
    def dropped(self) -> int:
        """Report frames dropped unread by the inbox's bounds."""
        return self._reports.dropped

    def do_open(self) -> None:
        s = self._t.session
        zenoh = _zenoh()
        self._fifo = s.declare_subscriber(f"gazesel/{self.fleet}/robot/*/scores",
                                          zenoh.handlers.FifoChannel(self.capacity))
        self._subs.append(self._fifo)
        self._subs.append(
            s.liveliness().declare_subscriber(f"gazesel/{self.fleet}/alive/*", self._on_alive, history=True)
        )

    def do_recv(self, timeout: float | None) -> Event | None:
        """The next event (liveliness first, then reports, one robot's at a time), waiting up
        to ``timeout`` seconds (``None``: forever); ``None`` if there is none."""
        deadline = None if timeout is None else time.monotonic() + max(0.0, float(timeout))
        pause = 5e-5
        while True:
            ev = self._inbox.get(0)
            if ev is not None:
                return ev
            fifo = self._fifo
            if fifo is None:  # closed (by another thread) while waiting
                return None
            for _ in range(self.capacity):  # what the channel holds, into the fair inbox
                try:
                    sample = fifo.try_recv()
                except Exception:  # the subscriber was undeclared under us (Zenoh raises ZError)
                    if not self._open:
                        return None
                    raise
                if sample is None:
                    break
                self._take(sample)
            ev = self._inbox.get(0) or self._reports.get(0)
            if ev is not None:
                return ev
            if deadline is None:
                wait = pause
            else:
                wait = min(pause, deadline - time.monotonic())
                if wait <= 0.0:
                    return None
            time.sleep(wait)
            pause = min(2.0 * pause, self.poll)

    def _take(self, sample: Any) -> None:
        parts = str(sample.key_expr).split("/")
        robot = parts[3] if len(parts) == 5 else "?"
        payload = sample.payload
        n = len(payload)
        if n > self.max_bytes:  # dropped unread
            self._inbox.put(Event("oversized", robot, b"", n))
        else:
            self._reports.put(Event("report", robot, payload.to_bytes(), n))

    def _on_alive(self, sample: Any) -> None:
        zenoh = _zenoh()
        robot = str(sample.key_expr).rsplit("/", 1)[-1]
        self.deliver("gone" if sample.kind == zenoh.SampleKind.DELETE else "alive", robot)

    def do_publish_selection(self, robot: str | None, payload: bytes) -> None:
        pub = self._pubs.get(robot)
        if pub is None:
            key = fleet_selection_key(self.fleet) if robot is None else selection_key(self.fleet, robot)
            pub = self._pubs[robot] = self._t.session.declare_publisher(key, express=True)
        pub.put(payload)

    def do_close(self) -> None:
        _undeclare(*self._subs, *self._pubs.values())
        self._subs.clear()
        self._pubs.clear()
        self._fifo = None
        self._reports.clear()


class ZenohRobotEndpoint(RobotEndpoint):
    """A robot's end over Zenoh (its session is the :class:`ZenohTransport`'s)."""

    def __init__(self, transport: ZenohTransport, fleet: str, robot: str, max_bytes: int) -> None:
        super().__init__(fleet, robot, max_bytes)
        self._t = transport
        self._token: Any = None
        self._sub: Any = None
        self._pub: Any = None

    def do_open(self) -> None:
        s = self._t.session
        self._sub = s.declare_subscriber(selection_key(self.fleet, self.robot), self._on_selection)
        self._pub = s.declare_publisher(scores_key(self.fleet, self.robot), express=True)
        self._token = s.liveliness().declare_token(alive_key(self.fleet, self.robot))

    def _on_selection(self, sample: Any) -> None:
        _deliver_sample(self, "selection", self.robot, sample.payload)

    def do_send_report(self, payload: bytes) -> None:
        self._pub.put(payload)

    def do_close(self) -> None:
        _undeclare(self._token, self._sub, self._pub)
        self._token = self._sub = self._pub = None


class ZenohPoseEndpoint(PoseEndpoint):
    """A pose endpoint over Zenoh: subscribes to :func:`~gazesel.fleet.transport.base.pose_key`
    of each of ``robots`` (or ``gazesel/<fleet>/pose/*`` for all) and publishes pose frames
    on the key of the robot they are for. A sample's size is checked before its bytes are
    copied; a key whose last segment breaks the id rule is passed on as it is (the receiver
    refuses it, naming the rule)."""

    def __init__(self, transport: ZenohTransport, fleet: str, robots: Iterable[str] | None, max_bytes: int) -> None:
        super().__init__(fleet, robots, max_bytes)
        self._t = transport
        self._subs: list[Any] = []
        self._pubs: dict[str, Any] = {}

    def do_open(self) -> None:
        s = self._t.session
        robots = self.robots
        keys = [f"gazesel/{self.fleet}/pose/*"] if robots is None else [pose_key(self.fleet, r) for r in robots]
        for k in keys:
            self._subs.append(s.declare_subscriber(k, self._on_pose))

    def _on_pose(self, sample: Any) -> None:
        _deliver_sample(self, "pose", str(sample.key_expr).rsplit("/", 1)[-1], sample.payload)

    def do_send_pose(self, robot: str, payload: bytes) -> None:
        pub = self._pubs.get(robot)
        if pub is None:
            if len(self._pubs) >= 4096:  # a bridge of many robots: publishers are declared anew
                _undeclare(*self._pubs.values())
                self._pubs.clear()
            pub = self._pubs[robot] = self._t.session.declare_publisher(pose_key(self.fleet, robot), express=True)
        pub.put(payload)

    def do_close(self) -> None:
        _undeclare(*self._subs, *self._pubs.values())
        self._subs.clear()
        self._pubs.clear()


def _deliver_sample(ep: Any, kind: str, robot: str, payload: Any) -> None:
    """A Zenoh sample's payload to ``ep.deliver``: an oversized one without copying its bytes."""
    n = len(payload)
    ep.deliver(kind, robot, _Unread(n) if n > ep.max_bytes else payload.to_bytes())


class _Unread:
    """Stands for a payload too large to copy: only its length is read."""

    def __init__(self, n: int) -> None:
        self.n = n

    def __len__(self) -> int:
        return self.n
