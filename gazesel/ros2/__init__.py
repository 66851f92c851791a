"""ROS 2 on the wire without a ROS installation: DDS (``cyclonedds``), ROS 2 names, QoS and types.

Install with ``pip install 'gazesel[ros2]'``. Importing :mod:`gazesel.ros2` needs nothing
beyond the standard library; :mod:`gazesel.ros2.msgs` and :mod:`gazesel.ros2.dds` objects load
``cyclonedds`` when used, and a missing extra raises an ``ImportError`` naming it.

* :mod:`gazesel.ros2.names` - ``/a/b`` -> ``rt/a/b``, ``pkg/msg/Name`` -> ``pkg::msg::dds_::Name_``,
  and :func:`ros_id`, the one rule from gazesel ids to ROS names and REP-155 ids;
* :mod:`gazesel.ros2.qos` - :data:`DEFAULT`, :data:`SENSOR_DATA`, :data:`LATCHED`;
* :mod:`gazesel.ros2.msgs` - the message types, field for field (CDR little-endian);
* :mod:`gazesel.ros2.dds` - :class:`Ros2Participant`, its ROS 2 nodes (:class:`Ros2Node`),
  publishers, subscriptions, the domain id;
* :mod:`gazesel.ros2.graph` - the node graph on ``ros_discovery_info`` (``rmw_dds_common``);
* :mod:`gazesel.ros2.typehash` - REP-2011 type hashes, written into every endpoint's user data.

Layer: imports only the standard library (and ``cyclonedds`` lazily); :mod:`gazesel.hw`
builds the ROS 2 base driver on it. See ``docs/ros2.md``.
"""

from __future__ import annotations

from typing import Any

from .names import check_topic, dds_topic, dds_type, from_ros_id, join_topic, ros_id
from .qos import DEFAULT, LATCHED, SENSOR_DATA, QosProfile

__all__ = [
    "DEFAULT",
    "LATCHED",
    "SENSOR_DATA",
    "QosProfile",
    "Ros2Node",
    "Ros2Participant",
    "check_topic",
    "dds_topic",
    "dds_type",
    "domain_id",
    "from_ros_id",
    "join_topic",
    "loopback_config",
    "require_cyclonedds",
    "ros_id",
]

_LAZY = {"Ros2Node", "Ros2Participant", "domain_id", "loopback_config", "require_cyclonedds"}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        from . import dds

        return getattr(dds, name)
    raise AttributeError(f"module 'gazesel.ros2' has no attribute {name!r}")
