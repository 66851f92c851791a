"""ROS 2 names on the DDS wire, and the one rule that maps gazesel ids to ROS names.

ROS 2's own mapping (the ``rmw`` layer of every stock distribution):

* a topic ``/a/b`` is the DDS topic ``rt/a/b`` (:func:`dds_topic`);
* a message type ``pkg/msg/Name`` is the DDS type ``pkg::msg::dds_::Name_`` (:func:`dds_type`).

A ROS name token (between two ``/``) is ``[A-Za-z_][A-Za-z0-9_]*`` without ``__`` and,
for the names gazesel builds, without a trailing ``_``; gazesel ids also allow ``.``,
``-`` and a leading digit. :func:`ros_id` is the single, deterministic and injective
rule from a gazesel id (a robot id, an identity name, a fleet name) to a ROS name token
and a REP-155 id:

1. an id that already is a *plain* token - ``[A-Za-z][A-Za-z0-9]*`` parts joined by single
   ``_``, not starting with ``x`` - is kept as it is (``robot_0``, ``obama``, ``r1``);
2. any other id becomes ``x`` followed by its characters, where ``A-Z a-z 0-9`` stay and
   every other byte of its UTF-8 form (``_`` included) becomes ``_`` and two lower-case hex
   digits: ``robot-1`` -> ``xrobot_2d1``, ``0`` -> ``x0``, ``lab.a`` -> ``xlab_2ea``,
   ``.`` -> ``x_2e``, ``xavier`` -> ``xxavier``.

Outputs of rule 1 never start with ``x`` and outputs of rule 2 always do, and rule 2 can
be read back (:func:`from_ros_id`), so two different ids never share a ROS name. Every
output is a valid ROS 2 name token: it starts with a letter, has no ``__`` (an escape
follows a letter or a hex digit) and does not end with ``_``.
"""

from __future__ import annotations

import re
from typing import Any

__all__ = [
    "dds_topic",
    "dds_type",
    "ros_type_of_dds",
    "check_topic",
    "join_topic",
    "check_namespace",
    "check_node_name",
    "node_fqn",
    "MAX_NODE_NAME",
    "ros_id",
    "from_ros_id",
]

_TOKEN = r"[A-Za-z_][A-Za-z0-9_]*"
_TOPIC = re.compile(rf"^/(?:{_TOKEN}(?:/{_TOKEN})*)?$")
_PLAIN = re.compile(r"^[A-Za-z][A-Za-z0-9]*(?:_[A-Za-z0-9]+)*$")
_TYPE = re.compile(r"^([A-Za-z][A-Za-z0-9_]*)/(msg|srv|action)/([A-Z][A-Za-z0-9]*)$")
_DDS_TYPE = re.compile(r"^([A-Za-z][A-Za-z0-9_]*)::(msg|srv|action)::dds_::([A-Z][A-Za-z0-9]*)_$")
_ESCAPED = re.compile(r"^x(?:[A-Za-z0-9]|_[0-9a-f]{2})+$")


def check_topic(topic: Any, name: str = "topic") -> str:
    """A fully qualified ROS 2 topic name (``/a/b``); raises ``ValueError`` naming *name*.

    Rules of ROS 2 names: starts with ``/``, tokens ``[A-Za-z_][A-Za-z0-9_]*`` (no leading
    digit), no ``//``, no trailing ``/`` (``/`` alone is a namespace, not a topic), no ``__``.
    """
    if not isinstance(topic, str) or topic == "/" or not _TOPIC.match(topic) or "__" in topic:
        raise ValueError(
            f"{name}: expected an absolute ROS 2 topic name such as /cmd_vel (tokens of letters, digits "
            f"and single '_', not starting with a digit), got {topic!r}"[:200]
        )
    return topic


def check_namespace(ns: Any, name: str = "namespace") -> str:
    """A ROS 2 namespace: ``/`` or an absolute name without a trailing ``/``."""
    if ns == "/":
        return "/"
    return check_topic(ns, name)


MAX_NODE_NAME = 255
"""The longest node name ROS 2 accepts (``rmw_validate_node_name``)."""
_NODE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


def check_node_name(name: Any, what: str = "node name") -> str:
    """A ROS 2 node name: one token ``[A-Za-z_][A-Za-z0-9_]*`` (no leading digit, no ``/``),
    without ``__`` and at most 255 characters; raises ``ValueError`` naming *what*."""
    if not isinstance(name, str) or not _NODE.match(name) or "__" in name or len(name) > MAX_NODE_NAME:
        raise ValueError(f"{what}: expected a ROS 2 node name (letters, digits and single '_', not starting "
                         f"with a digit, at most {MAX_NODE_NAME} characters), got {name!r}"[:200])
    return name


def node_fqn(namespace: str, name: str) -> str:
    """The fully qualified name of a node: ``node_fqn("/robot_0", "gazesel_robot")`` ->
    ``/robot_0/gazesel_robot``, ``node_fqn("/", "gazesel_server")`` -> ``/gazesel_server`` (checked)."""
    ns = check_namespace(namespace)
    return ("" if ns == "/" else ns) + "/" + check_node_name(name)


def join_topic(namespace: str, *tokens: str) -> str:
    """``join_topic("/robot_0", "humans", "faces")`` -> ``/robot_0/humans/faces`` (checked)."""
    ns = check_namespace(namespace)
    head = "" if ns == "/" else ns
    return check_topic(head + "".join("/" + t for t in tokens), "topic")


def dds_topic(topic: str) -> str:
    """The DDS topic of a ROS 2 topic: ``/cmd_vel`` -> ``rt/cmd_vel``."""
    return "rt" + check_topic(topic)


def dds_type(ros_type: str) -> str:
    """The DDS type of a ROS 2 type: ``geometry_msgs/msg/Twist`` -> ``geometry_msgs::msg::dds_::Twist_``."""
    m = _TYPE.match(ros_type) if isinstance(ros_type, str) else None
    if m is None:
        raise ValueError(f"ros_type: expected pkg/msg/Name, got {ros_type!r}")
    pkg, kind, base = m.groups()
    return f"{pkg}::{kind}::dds_::{base}_"


def ros_type_of_dds(name: str) -> str:
    """The inverse of :func:`dds_type`: ``std_msgs::msg::dds_::String_`` -> ``std_msgs/msg/String``."""
    m = _DDS_TYPE.match(name) if isinstance(name, str) else None
    if m is None:
        raise ValueError(f"dds type: expected pkg::msg::dds_::Name_, got {name!r}")
    pkg, kind, base = m.groups()
    return f"{pkg}/{kind}/{base}"


def ros_id(value: Any, name: str = "id") -> str:
    """The ROS name token and REP-155 id of a gazesel id (the rule in the module docstring)."""
    if not isinstance(value, str) or not value:
        raise ValueError(f"{name}: expected a non-empty string, got {value!r}"[:200])
    if _PLAIN.match(value) and not value.startswith("x"):
        return value
    out = ["x"]
    for ch in value:
        if ch.isascii() and ch.isalnum():
            out.append(ch)
        else:
            out.extend(f"_{b:02x}" for b in ch.encode("utf-8"))
    return "".join(out)


def from_ros_id(token: Any) -> str:
    """The gazesel id that :func:`ros_id` maps to *token*; raises ``ValueError`` for a token it never makes."""
    if not isinstance(token, str):
        raise ValueError(f"token: expected a string, got {type(token).__name__}")
    if _PLAIN.match(token) and not token.startswith("x"):
        return token
    if not _ESCAPED.match(token):
        raise ValueError(f"token: {token!r} is not an output of gazesel.ros2.ros_id"[:200])
    raw = bytearray()
    i = 1
    while i < len(token):
        if token[i] == "_":
            raw.append(int(token[i + 1:i + 3], 16))
            i += 3
        else:
            raw += token[i].encode("ascii")
            i += 1
    try:
        out = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise ValueError(f"token: {token!r} does not decode to UTF-8") from None
    if ros_id(out) != token:  # e.g. xrobot_30 is not how ros_id writes "robot0"
        raise ValueError(f"token: {token!r} is not an output of gazesel.ros2.ros_id"[:200])
    return out
