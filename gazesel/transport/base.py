"""The transport interface: endpoints that move frames and liveliness events."""

from __future__ import annotations

import queue
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any

from ..messages import DEFAULT_MAX_BYTES, check_name

__all__ = [
    "Event",
    "NotConnected",
    "ServerEndpoint",
    "RobotEndpoint",
    "EventQueue",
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
    return f"gazesel/{check_name(fleet, 'fleet')}/robot/{check_name(robot, 'robot')}/scores"


def selection_key(fleet: str, robot: str) -> str:
    return f"gazesel/{check_name(fleet, 'fleet')}/robot/{check_name(robot, 'robot')}/selection"


def fleet_selection_key(fleet: str) -> str:
    return f"gazesel/{check_name(fleet, 'fleet')}/selection"


def alive_key(fleet: str, robot: str) -> str:
    return f"gazesel/{check_name(fleet, 'fleet')}/alive/{check_name(robot, 'robot')}"


class EventQueue:
    """A bounded, thread-safe FIFO of events; when full, new events are dropped and counted."""

    def __init__(self, maxsize: int = 100_000) -> None:
        self._q: queue.Queue[Event] = queue.Queue(maxsize)
        self.dropped = 0

    def put(self, ev: Event) -> None:
        try:
            self._q.put_nowait(ev)
        except queue.Full:
            self.dropped += 1

    def get(self, timeout: float | None) -> Event | None:
        try:
            if timeout is None:
                return self._q.get()
            if timeout <= 0:
                if not self._q.queue:  # empty: no lock, no exception (the server asks ~6000 times a second)
                    return None
                return self._q.get_nowait()
            return self._q.get(timeout=timeout)
        except queue.Empty:
            return None

    def clear(self) -> None:
        while self.get(0) is not None:
            pass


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
