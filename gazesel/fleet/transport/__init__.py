"""Transports of the fleet: one small interface, two implementations.

* :class:`InProcessBus` - deterministic, in one process, no network (tests, simulation).
* :class:`ZenohTransport` - Zenoh sessions (``eclipse-zenoh``, imported when a session opens).

Both hand out endpoints: ``transport.server(fleet)`` for the selection server,
``transport.robot(fleet, robot)`` for a robot and ``transport.poses(fleet, robots)`` for the
robots' world poses. Endpoints move *bytes* (the frames of :mod:`gazesel.fleet.messages`) and
liveliness events; they never decode. Key layout (``docs/protocol.md``)::

    gazesel/<fleet>/robot/<robot>/scores      robot -> server (score report frames)
    gazesel/<fleet>/robot/<robot>/selection   server -> robot (selection frames)
    gazesel/<fleet>/selection                 server -> anyone (the whole selection)
    gazesel/<fleet>/alive/<robot>             the robot's liveliness token
    gazesel/<fleet>/pose/<robot>              the robot's world pose (pose frames) -> anyone

A transport of your own subclasses :class:`ServerEndpoint`, :class:`RobotEndpoint` and
:class:`PoseEndpoint` and implements their ``do_*`` hooks (:class:`Endpoint` describes them);
the public methods stay the base class's.
"""

from __future__ import annotations

from typing import Any

from .base import (
    Endpoint,
    Event,
    NotConnected,
    PoseEndpoint,
    RobotEndpoint,
    ServerEndpoint,
    alive_key,
    fleet_selection_key,
    pose_key,
    scores_key,
    selection_key,
)
from .inprocess import InProcessBus

__all__ = [
    "Endpoint",
    "Event",
    "NotConnected",
    "PoseEndpoint",
    "RobotEndpoint",
    "ServerEndpoint",
    "InProcessBus",
    "ZenohConfig",
    "ZenohTransport",
    "alive_key",
    "fleet_selection_key",
    "pose_key",
    "scores_key",
    "selection_key",
]


def __getattr__(name: str) -> Any:  # the Zenoh module is loaded on first use only
    if name in ("ZenohConfig", "ZenohTransport"):
        from . import zenoh_transport

        return getattr(zenoh_transport, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
