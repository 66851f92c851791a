"""The transport interface: endpoints that move frames and liveliness events."""

from __future__ import annotations

import queue
import threading
import time
from abc import ABC, abstractmethod
from collections import deque
from dataclasses import dataclass
from typing import Any

from ..messages import DEFAULT_MAX_BYTES, check_name

__all__ = [
    "Event",
    "NotConnected",
    "ServerEndpoint",
    "RobotEndpoint",
    "EventQueue",
    "ReportInbox",
    "scores_key",
    "selection_key",
    "fleet_selection_key",
    "alive_key",
]

EVENT_KINDS = ("report", "selection", "alive", "gone", "oversized")


class NotConnected(ConnectionError):
    """An endpoint was used before ``open()`` or after ``close()``."""


@dataclass(frozen=True)
class Event:
    """What an endpoint received.

    ``kind`` is ``"report"`` (server side; ``payload`` is a report frame from ``robot``),
    ``"selection"`` (robot side), ``"alive"`` / ``"gone"`` (a liveliness token of
    ``robot`` appeared / went) or ``"oversized"`` (a frame over the size cap, dropped unread:
    ``payload`` is empty, ``size`` is its length).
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


class _Endpoint(ABC):
    def __init__(self, fleet: str, max_bytes: int = DEFAULT_MAX_BYTES) -> None:
        self.fleet = check_name(fleet, "fleet")
        if isinstance(max_bytes, bool) or not isinstance(max_bytes, int) or max_bytes <= 0:
            raise ValueError(f"max_bytes: expected a positive integer, got {max_bytes!r}")
        self.max_bytes = max_bytes
        self._inbox = EventQueue()
        self._open = False

    @property
    def is_open(self) -> bool:
        return self._open

    def _check_open(self) -> None:
        if not self._open:
            raise NotConnected(f"{type(self).__name__} of fleet {self.fleet!r} is not open; call open() first")

    def recv(self, timeout: float | None = 0.0) -> Event | None:
        """The next event, waiting up to ``timeout`` seconds (``None``: forever); ``None`` if none."""
        self._check_open()
        return self._inbox.get(timeout)

    def _deliver(self, kind: str, robot: str, payload: Any) -> None:
        """Queue a received frame (called from transport threads: short, never raises)."""
        n = len(payload)
        if n > self.max_bytes:
            self._inbox.put(Event("oversized", robot, b"", n))
        else:
            self._inbox.put(Event(kind, robot, bytes(payload), n))

    def __enter__(self) -> Any:
        self.open()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    @abstractmethod
    def open(self) -> None: ...

    @abstractmethod
    def close(self) -> None:
        """Idempotent."""


class ServerEndpoint(_Endpoint):
    """The server's end: receives report frames and liveliness, publishes selection frames."""

    tracks_liveliness = False

    @abstractmethod
    def publish_selection(self, robot: str | None, payload: bytes) -> None:
        """Send a selection frame to ``robot`` (``None``: on the fleet-wide key)."""


class RobotEndpoint(_Endpoint):
    """A robot's end: holds its liveliness token, sends report frames, receives selections."""

    def __init__(self, fleet: str, robot: str, max_bytes: int = DEFAULT_MAX_BYTES) -> None:
        super().__init__(fleet, max_bytes)
        self.robot = check_name(robot, "robot")

    @abstractmethod
    def send_report(self, payload: bytes) -> None: ...
