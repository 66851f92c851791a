"""The transport interface: endpoints that move frames and liveliness events.

:class:`Endpoint` is the template every endpoint follows (python-can's ``BusABC`` style): its
public methods keep the state and check it, and a transport implements the ``do_*`` hooks and
calls :meth:`Endpoint.deliver` when something arrives. :class:`ServerEndpoint`,
:class:`RobotEndpoint` and :class:`PoseEndpoint` are the three kinds; a transport hands them
out as ``transport.server(fleet)``, ``transport.robot(fleet, robot)`` and
``transport.poses(fleet, robots)``.
"""

from __future__ import annotations

import contextlib
import queue
import threading
import time
from abc import ABC, abstractmethod
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

from ..._validate import check_count
from ..messages import DEFAULT_MAX_BYTES, MAX_POSE_BYTES, check_name

__all__ = [
    "Event",
    "NotConnected",
    "Endpoint",
    "ServerEndpoint",
    "RobotEndpoint",
    "PoseEndpoint",
    "EventQueue",
    "ReportInbox",
    "scores_key",
    "selection_key",
    "fleet_selection_key",
    "alive_key",
    "pose_key",
]

EVENT_KINDS = ("report", "selection", "pose", "alive", "gone", "oversized")


class NotConnected(ConnectionError):
    """An endpoint was used before ``open()`` or after ``close()``."""


@dataclass(frozen=True)
class Event:
    """What an endpoint received.

    ``kind`` is ``"report"`` (server side; ``payload`` is a report frame from ``robot``),
    ``"selection"`` (robot side), ``"pose"`` (a pose frame on ``robot``'s pose key),
    ``"alive"`` / ``"gone"`` (a liveliness token of ``robot`` appeared / went) or
    ``"oversized"`` (a frame over the size cap, dropped unread: ``payload`` is empty, ``size``
    is its length).
    """

    kind: str
    robot: str
    payload: bytes = b""
    size: int = 0


def scores_key(fleet: str, robot: str) -> str:
    """The key ``robot`` sends its score reports on: ``gazesel/<fleet>/robot/<robot>/scores``."""
    return f"gazesel/{check_name(fleet, 'fleet')}/robot/{check_name(robot, 'robot')}/scores"


def selection_key(fleet: str, robot: str) -> str:
    """The key the server sends ``robot`` its selection on: ``gazesel/<fleet>/robot/<robot>/selection``."""
    return f"gazesel/{check_name(fleet, 'fleet')}/robot/{check_name(robot, 'robot')}/selection"


def fleet_selection_key(fleet: str) -> str:
    """The key of the whole fleet's selection: ``gazesel/<fleet>/selection``."""
    return f"gazesel/{check_name(fleet, 'fleet')}/selection"


def alive_key(fleet: str, robot: str) -> str:
    """The liveliness token of ``robot``: ``gazesel/<fleet>/alive/<robot>``."""
    return f"gazesel/{check_name(fleet, 'fleet')}/alive/{check_name(robot, 'robot')}"


def pose_key(fleet: str, robot: str) -> str:
    """The key of ``robot``'s world pose (pose frames): ``gazesel/<fleet>/pose/<robot>``."""
    return f"gazesel/{check_name(fleet, 'fleet')}/pose/{check_name(robot, 'robot')}"


class EventQueue:
    """A bounded, thread-safe FIFO of events: at most ``maxsize`` events and ``max_bytes`` of
    payload (a flood cannot grow a node's memory); when full, new events are dropped and
    counted in :attr:`dropped`."""

    def __init__(self, maxsize: int = 100_000, max_bytes: int = 64 << 20) -> None:
        self._q: queue.Queue[Event] = queue.Queue(maxsize)
        self.max_bytes = max_bytes
        self._bytes = 0
        self._lock = threading.Lock()
        self.dropped = 0

    def put(self, ev: Event) -> None:
        n = len(ev.payload)
        with self._lock:
            if self._bytes + n > self.max_bytes:
                self.dropped += 1
                return
            self._bytes += n
        try:
            self._q.put_nowait(ev)
        except queue.Full:
            with self._lock:
                self._bytes -= n
            self.dropped += 1

    def get(self, timeout: float | None) -> Event | None:
        try:
            if timeout is None:
                ev = self._q.get()
            elif timeout <= 0:
                if not self._q.queue:  # empty: no lock, no exception (the server asks ~6000 times a second)
                    return None
                ev = self._q.get_nowait()
            else:
                ev = self._q.get(timeout=timeout)
        except queue.Empty:
            return None
        if ev.payload:
            with self._lock:
                self._bytes -= len(ev.payload)
        return ev

    def clear(self) -> None:
        while self.get(0) is not None:
            pass


class ReportInbox:
    """Report frames waiting for the server, per robot key, read round-robin over the robots.

    Bounded three ways, so that no peer can grow the server's memory or make the others wait:
    at most ``per_robot`` frames of one robot (its oldest is dropped first), ``max_robots`` keys
    with frames waiting (a new key's frame is dropped when full) and ``max_bytes`` of payload
    in all (the robot holding the most bytes loses its oldest frame first). Reading takes one
    frame of each waiting robot in turn, so a robot that floods is served as often as one that
    sends a frame a second. Dropped frames are counted in :attr:`dropped`.
    """

    def __init__(self, max_bytes: int = 16 << 20, per_robot: int = 256, max_robots: int = 4096) -> None:
        self.max_bytes, self.per_robot, self.max_robots = max_bytes, per_robot, max_robots
        self._cv = threading.Condition()
        self._q: dict[str, deque[Event]] = {}
        self._size: dict[str, int] = {}
        self._order: deque[str] = deque()  # robots with frames waiting, in turn
        self._bytes = 0
        self.dropped = 0

    def __len__(self) -> int:
        with self._cv:
            return sum(map(len, self._q.values()))

    def put(self, ev: Event) -> None:
        with self._cv:
            r = ev.robot
            dq = self._q.get(r)
            if dq is None:
                if len(self._q) >= self.max_robots:
                    self.dropped += 1
                    return
                dq = self._q[r] = deque()
                self._size[r] = 0
                self._order.append(r)
            dq.append(ev)
            self._size[r] += ev.size
            self._bytes += ev.size
            if len(dq) > self.per_robot:
                self._drop_oldest(r)
            while self._bytes > self.max_bytes:
                self._drop_oldest(max(self._size, key=self._size.__getitem__))
            self._cv.notify()

    def _drop_oldest(self, r: str) -> None:
        ev = self._q[r].popleft()
        self._size[r] -= ev.size
        self._bytes -= ev.size
        self.dropped += 1
        if not self._q[r]:
            del self._q[r], self._size[r]
            self._order.remove(r)

    def get(self, timeout: float | None = 0.0) -> Event | None:
        with self._cv:
            if not self._order:
                if timeout is not None and timeout <= 0:
                    return None
                deadline = None if timeout is None else time.monotonic() + timeout
                while not self._order:
                    left = None if deadline is None else deadline - time.monotonic()
                    if left is not None and left <= 0:
                        return None
                    self._cv.wait(left)
            r = self._order.popleft()
            dq = self._q[r]
            ev = dq.popleft()
            self._size[r] -= ev.size
            self._bytes -= ev.size
            if dq:
                self._order.append(r)
            else:
                del self._q[r], self._size[r]
            return ev

    def clear(self) -> None:
        with self._cv:
            self._q.clear()
            self._size.clear()
            self._order.clear()
            self._bytes = 0


_TEMPLATES = {"open": "do_open", "close": "do_close", "recv": "do_recv", "send_report": "do_send_report",
              "publish_selection": "do_publish_selection", "send_pose": "do_send_pose"}


class Endpoint(ABC):
    """One end of a transport: what every endpoint does, and the hooks a transport implements.

    The public methods are templates that keep the endpoint's state and check it; a transport
    (in process, Zenoh, or your own) implements only the hooks:

    * :meth:`do_open` - connect: declare subscriptions, publishers, tokens (called by
      :meth:`open`, once, with :attr:`is_open` already true, so that frames arriving while
      it runs are kept). When it raises, :meth:`do_close` is called to undo what it did,
      :attr:`is_open` is false again and the error propagates;
    * :meth:`do_close` - undeclare what :meth:`do_open` declared (called by :meth:`close`,
      once per open, with :attr:`is_open` already false; the inbox is cleared after it);
    * :meth:`do_recv` - optional: the next event (the default takes it from the inbox that
      :meth:`deliver` fills, which suits any transport that pushes frames from callbacks);
    * the sending hook of the endpoint's kind: :meth:`RobotEndpoint.do_send_report`,
      :meth:`ServerEndpoint.do_publish_selection`, :meth:`PoseEndpoint.do_send_pose`.

    When a frame or a liveliness change arrives, the transport calls :meth:`deliver` (from any
    thread). The templates themselves (``open``, ``close``, ``recv`` and the sending methods)
    are not to be overridden: a subclass that defines one raises ``TypeError`` when the class
    is made, naming the hook to implement instead.
    """

    def __init__(self, fleet: str, max_bytes: int = DEFAULT_MAX_BYTES) -> None:
        self.fleet = check_name(fleet, "fleet")
        self.max_bytes = check_count(max_bytes, "max_bytes")
        self._inbox = EventQueue()
        self._open = False
        self._opened = False  # opened at least once: a closed endpoint is told so, not "call open() first"

    def __init_subclass__(cls, **kw: Any) -> None:
        super().__init_subclass__(**kw)
        for name, hook in _TEMPLATES.items():
            if name in cls.__dict__ and any(name in base.__dict__ for base in cls.__mro__[1:]):
                raise TypeError(f"{cls.__name__}: {name}() is the endpoint's template and is not overridden; "
                                f"implement the hook {hook}() instead (gazesel.fleet.transport.Endpoint)")

    @property
    def is_open(self) -> bool:
        """True between :meth:`open` and :meth:`close`."""
        return self._open

    def _check_open(self) -> None:
        if not self._open:
            if self._opened:
                raise NotConnected(f"{type(self).__name__} of fleet {self.fleet!r} is closed; "
                                   "open() it again to use it")
            raise NotConnected(f"{type(self).__name__} of fleet {self.fleet!r} is not open; call open() first")

    def open(self) -> None:
        """Connect (the hook :meth:`do_open`); idempotent."""
        if self._open:
            return
        self._open = True
        try:
            self.do_open()
        except BaseException:
            self._open = False
            with contextlib.suppress(Exception):
                self.do_close()
            self._inbox.clear()
            raise
        self._opened = True

    def close(self) -> None:
        """Disconnect (the hook :meth:`do_close`) and drop what is waiting; idempotent."""
        if not self._open:
            return
        self._open = False
        try:
            self.do_close()
        finally:
            self._inbox.clear()

    def recv(self, timeout: float | None = 0.0) -> Event | None:
        """The next event, waiting up to ``timeout`` seconds (``None``: forever); ``None`` if none.

        ``NotConnected`` when the endpoint is not open (the hook :meth:`do_recv` does the rest)."""
        self._check_open()
        return self.do_recv(timeout)

    def deliver(self, kind: str, robot: str, payload: Any = b"") -> None:
        """Hand a received frame (``kind`` as :class:`Event`, from ``robot``) or a liveliness change
        (``"alive"``/``"gone"``, no payload) to the endpoint: what a transport calls from its
        receiving thread. Short and never raises; a frame over :attr:`max_bytes` becomes an
        ``"oversized"`` event without its bytes; nothing is kept while the endpoint is closed."""
        if not self._open:
            return
        n = len(payload)
        if n > self.max_bytes:
            self._put(Event("oversized", robot, b"", n))
        else:
            self._put(Event(kind, robot, bytes(payload), n))

    def _put(self, ev: Event) -> None:
        self._inbox.put(ev)

    def __enter__(self) -> Any:
        self.open()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    @abstractmethod
    def do_open(self) -> None:
        """Hook: connect the endpoint (see the class docstring); called by :meth:`open`."""

    @abstractmethod
    def do_close(self) -> None:
        """Hook: release what :meth:`do_open` made, tolerating a partial :meth:`do_open`; called by
        :meth:`close` and when :meth:`do_open` fails."""

    def do_recv(self, timeout: float | None) -> Event | None:
        """Hook: the next event within ``timeout`` seconds (``None``: forever), or ``None``.
        The default takes it from the inbox that :meth:`deliver` fills."""
        return self._inbox.get(timeout)


class ServerEndpoint(Endpoint):
    """The server's end: receives report frames and liveliness, publishes selection frames.

    A transport implements :meth:`do_open`, :meth:`do_close` and :meth:`do_publish_selection`,
    and calls :meth:`deliver` with ``"report"`` frames (the ``robot`` of the key they came on)
    and ``"alive"``/``"gone"`` changes. ``tracks_liveliness``: whether it reports liveliness
    (then the server must run with ``liveliness=True``)."""

    tracks_liveliness = False

    def publish_selection(self, robot: str | None, payload: bytes) -> None:
        """Send a selection frame to ``robot`` (``None``: on the fleet-wide key)."""
        self._check_open()
        self.do_publish_selection(robot, payload)

    @abstractmethod
    def do_publish_selection(self, robot: str | None, payload: bytes) -> None:
        """Hook: send ``payload`` on :func:`selection_key` of ``robot`` (``None``: :func:`fleet_selection_key`)."""


class RobotEndpoint(Endpoint):
    """A robot's end: holds its liveliness token, sends report frames, receives selections.

    A transport implements :meth:`do_open` (declare the liveliness token of :func:`alive_key`
    and subscribe to :func:`selection_key`), :meth:`do_close` and :meth:`do_send_report`, and
    calls :meth:`deliver` with each ``"selection"`` frame."""

    def __init__(self, fleet: str, robot: str, max_bytes: int = DEFAULT_MAX_BYTES) -> None:
        super().__init__(fleet, max_bytes)
        self.robot = check_name(robot, "robot")

    def send_report(self, payload: bytes) -> None:
        """Send a report frame on :func:`scores_key` of this robot."""
        self._check_open()
        self.do_send_report(payload)

    @abstractmethod
    def do_send_report(self, payload: bytes) -> None:
        """Hook: send ``payload`` on :func:`scores_key` of :attr:`robot`."""


class PoseEndpoint(Endpoint):
    """Robots' world poses: sends pose frames for any robot, receives those of ``robots``.

    ``robots``: the robots whose poses are received (``None``: every robot of the fleet, ``()``:
    none, a sending-only endpoint such as a robot's own publisher or a motion-capture bridge).
    Frames are capped at ``max_bytes`` (default :data:`~gazesel.fleet.messages.MAX_POSE_BYTES`).
    A transport implements :meth:`do_open` (subscribe to :func:`pose_key` of each of ``robots``,
    or of every robot), :meth:`do_close` and :meth:`do_send_pose`, and calls :meth:`deliver`
    with ``"pose"`` frames and the ``robot`` of the key they came on.

    Received events go to :attr:`handler` when one is set (called in the transport's thread:
    a pose is judged when it arrives, so that nothing waits in a queue a flood could fill),
    else into the inbox that :meth:`recv` reads.
    """

    def __init__(self, fleet: str, robots: Iterable[str] | None = None, max_bytes: int = MAX_POSE_BYTES) -> None:
        super().__init__(fleet, max_bytes)
        if isinstance(robots, str):
            raise TypeError(f"robots: expected robot ids (a sequence) or None, got the string {robots!r}")
        self.robots = None if robots is None else tuple(check_name(r, f"robots[{i}]") for i, r in enumerate(robots))
        self.handler: Callable[[Event], None] | None = None

    def _put(self, ev: Event) -> None:
        handler = self.handler
        if handler is None:
            self._inbox.put(ev)
        else:
            handler(ev)

    def send_pose(self, robot: str, payload: bytes) -> None:
        """Send a pose frame on :func:`pose_key` of ``robot``."""
        self._check_open()
        self.do_send_pose(check_name(robot, "robot"), payload)

    @abstractmethod
    def do_send_pose(self, robot: str, payload: bytes) -> None:
        """Hook: send ``payload`` on :func:`pose_key` of ``robot``."""
