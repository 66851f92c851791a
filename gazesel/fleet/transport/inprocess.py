"""The in-process transport: deterministic delivery in call order, no threads, no network.

An :class:`InProcessBus` is the shared medium (like python-can's ``VirtualBus``): every
endpoint it hands out exchanges frames through it. Delivery is synchronous into the
receiver's FIFO inbox, so the order of events is exactly the order of the calls, and a
receiver reads them with ``recv(0)``. A robot endpoint holds a liveliness token while it
is open; a server endpoint that opens later is told about the robots already present
(like a Zenoh liveliness subscriber with history).
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from ..messages import DEFAULT_MAX_BYTES, MAX_POSE_BYTES
from .base import NotConnected, PoseEndpoint, RobotEndpoint, ServerEndpoint

__all__ = ["InProcessBus", "InProcessServerEndpoint", "InProcessRobotEndpoint", "InProcessPoseEndpoint"]


class InProcessBus:
    """A medium for in-process endpoints. State lives in the instance; make one per test."""

    def __init__(self, max_bytes: int = DEFAULT_MAX_BYTES) -> None:
        self.max_bytes = max_bytes
        self._servers: list[InProcessServerEndpoint] = []
        self._robots: dict[tuple[str, str], InProcessRobotEndpoint] = {}
        self._poses: list[InProcessPoseEndpoint] = []
        self.fleet_messages: list[tuple[str, bytes]] = []  # (fleet, frame) on the fleet-wide key
        self.keep_fleet_messages = False

    def server(self, fleet: str = "default") -> InProcessServerEndpoint:
        """The selection server's endpoint of ``fleet``."""
        return InProcessServerEndpoint(self, fleet, self.max_bytes)

    def robot(self, fleet: str, robot: str) -> InProcessRobotEndpoint:
        """``robot``'s endpoint in ``fleet`` (one open at a time per robot)."""
        return InProcessRobotEndpoint(self, fleet, robot, self.max_bytes)

    def poses(self, fleet: str, robots: Iterable[str] | None = None, *,
              max_bytes: int = MAX_POSE_BYTES) -> InProcessPoseEndpoint:
        """A pose endpoint of ``fleet`` receiving the poses of ``robots`` (``None``: all, ``()``: none)."""
        return InProcessPoseEndpoint(self, fleet, robots, max_bytes)

    # used by the endpoints
    def _robots_of(self, fleet: str) -> list[str]:
        return [r for (f, r) in self._robots if f == fleet]

    def _to_servers(self, fleet: str, kind: str, robot: str, payload: bytes) -> None:
        for s in self._servers:
            if s.fleet == fleet:
                s.deliver(kind, robot, payload)

    def open(self) -> None:
        """Nothing to connect (present for symmetry with :class:`ZenohTransport`)."""

    def close(self) -> None:
        for ep in [*self._servers, *self._robots.values(), *self._poses]:
            ep.close()

    def __enter__(self) -> InProcessBus:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


class InProcessServerEndpoint(ServerEndpoint):
    """The server's end on an :class:`InProcessBus`."""

    tracks_liveliness = True

    def __init__(self, bus: InProcessBus, fleet: str, max_bytes: int) -> None:
        super().__init__(fleet, max_bytes)
        self._bus = bus

    def do_open(self) -> None:
        self._bus._servers.append(self)
        for r in self._bus._robots_of(self.fleet):  # history, like Zenoh's liveliness subscriber
            self.deliver("alive", r, b"")

    def do_close(self) -> None:
        if self in self._bus._servers:
            self._bus._servers.remove(self)

    def do_publish_selection(self, robot: str | None, payload: bytes) -> None:
        if robot is None:
            if self._bus.keep_fleet_messages:
                self._bus.fleet_messages.append((self.fleet, bytes(payload)))
            return
        ep = self._bus._robots.get((self.fleet, robot))
        if ep is not None:
            ep.deliver("selection", robot, payload)


class InProcessRobotEndpoint(RobotEndpoint):
    """A robot's end on an :class:`InProcessBus`."""

    def __init__(self, bus: InProcessBus, fleet: str, robot: str, max_bytes: int) -> None:
        super().__init__(fleet, robot, max_bytes)
        self._bus = bus

    def do_open(self) -> None:
        key = (self.fleet, self.robot)
        if key in self._bus._robots:
            raise NotConnected(f"robot {self.robot!r} of fleet {self.fleet!r} already has an open endpoint on this bus")
        self._bus._robots[key] = self
        self._bus._to_servers(self.fleet, "alive", self.robot, b"")

    def do_close(self) -> None:
        key = (self.fleet, self.robot)
        if self._bus._robots.get(key) is self:
            del self._bus._robots[key]
            self._bus._to_servers(self.fleet, "gone", self.robot, b"")

    def do_send_report(self, payload: bytes) -> None:
        self._bus._to_servers(self.fleet, "report", self.robot, payload)


class InProcessPoseEndpoint(PoseEndpoint):
    """A pose endpoint on an :class:`InProcessBus`: a pose sent reaches every open pose endpoint
    of the fleet that receives that robot (the sender's own included, as on Zenoh)."""

    def __init__(self, bus: InProcessBus, fleet: str, robots: Iterable[str] | None, max_bytes: int) -> None:
        super().__init__(fleet, robots, max_bytes)
        self._bus = bus

    def do_open(self) -> None:
        self._bus._poses.append(self)

    def do_close(self) -> None:
        if self in self._bus._poses:
            self._bus._poses.remove(self)

    def do_send_pose(self, robot: str, payload: bytes) -> None:
        for ep in list(self._bus._poses):
            if ep.fleet == self.fleet and (ep.robots is None or robot in ep.robots):
                ep.deliver("pose", robot, payload)
