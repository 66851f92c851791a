"""Transports of the fleet: one small interface, two implementations.

* :class:`InProcessBus` - deterministic, in one process, no network (tests, simulation).
* :class:`ZenohTransport` - Zenoh sessions (``eclipse-zenoh``, imported when a session opens).

Both hand out endpoints: ``transport.server(fleet)`` for the selection server and
``transport.robot(fleet, robot)`` for a robot. Endpoints move *bytes* (the frames of
:mod:`gazesel.fleet.messages`) and liveliness events; they never decode. Key layout::

    gazesel/<fleet>/robot/<robot>/scores      robot -> server (score report frames)
    gazesel/<fleet>/robot/<robot>/selection   server -> robot (selection frames)
    gazesel/<fleet>/selection                 server -> anyone (the whole selection)
    gazesel/<fleet>/alive/<robot>             the robot's liveliness token
"""

from __future__ import annotations

from typing import Any

from .base import (
    Event,
    NotConnected,
    RobotEndpoint,
    ServerEndpoint,
    alive_key,
    fleet_selection_key,
    scores_key,
    selection_key,
)
from .inprocess import InProcessBus

__all__ = [
    "Event",
    "NotConnected",
    "RobotEndpoint",
    "ServerEndpoint",
    "InProcessBus",
    "ZenohConfig",
    "ZenohTransport",
    "alive_key",
    "fleet_selection_key",
    "scores_key",
    "selection_key",
]


def __getattr__(name: str) -> Any:  # the Zenoh module is loaded on first use only
    if name in ("ZenohConfig", "ZenohTransport"):
        from . import zenoh_transport

        return getattr(zenoh_transport, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
