"""Selections into ROS 2: ``/gazesel/selection`` and each robot's ``/<robot>/gazesel/assignment``.

:class:`SelectionPublisher` publishes every :class:`~gazesel.fleet.messages.SelectionUpdate` the
server makes as a ``gazesel_msgs/Selection`` on ``/gazesel/selection`` and each live robot's
entry as a ``gazesel_msgs/AssignmentStamped`` on ``/<ros_id(robot)>/gazesel/assignment``, all
reliable and transient-local with keep-last 1, so a subscriber that joins late (a behaviour
tree, a Nav2 goal sender) with a transient-local reader gets the current state. A robot
that leaves the live set gets one last "not selected" assignment, so nothing stays latched
that the server no longer says. The messages carry gazesel's ids unchanged; only the topic
names use :func:`~gazesel.ros2.names.ros_id`. Nothing is read from ROS 2: the selection is the
server's alone.

In the ROS 2 graph the writers belong to the node ``/gazesel_server`` (:data:`SERVER_NODE` in
``/``; ``node_name`` and ``node_namespace`` choose another), which :meth:`SelectionPublisher.open`
adds to the participant and :meth:`SelectionPublisher.close` takes away.
"""

from __future__ import annotations

import contextlib
import math
from typing import Any

from .names import check_namespace, check_node_name, check_topic, join_topic, ros_id
from .qos import LATCHED

__all__ = ["SelectionPublisher", "SELECTION_TOPIC", "SERVER_NODE", "assignment_topic"]

SERVER_NODE = "gazesel_server"
"""The ROS 2 node name of the selection publisher (``/gazesel_server`` at the root)."""

SELECTION_TOPIC = "/gazesel/selection"
"""The topic of the fleet's whole selection (``gazesel_msgs/msg/Selection``, latched)."""


def assignment_topic(robot: str) -> str:
    """``/<ros_id(robot)>/gazesel/assignment``."""
    return join_topic("/" + ros_id(robot, "robot"), "gazesel", "assignment")


def _time(msgs: Any, t: float) -> Any:
    if not math.isfinite(t) or t < 0:
        t = 0.0
    sec = int(math.floor(t))
    return msgs.Time(min(sec, 2**31 - 1), min(int((t - sec) * 1e9), 999_999_999))


class SelectionPublisher:
    """Publishes selection updates (see the module docstring); ``frame_id`` names the world frame.

    ``participant`` is an open :class:`~gazesel.ros2.Ros2Participant` (not closed here), on
    which :meth:`open` makes the node ``node_name`` in ``node_namespace``.
    """

    def __init__(self, participant: Any, *, frame_id: str = "map", topic: str = SELECTION_TOPIC,
                 node_name: str = SERVER_NODE, node_namespace: str = "/") -> None:
        if not isinstance(frame_id, str) or not frame_id or frame_id.startswith("/"):
            raise ValueError(f"frame_id: expected a tf frame name without a leading '/', got {frame_id!r}")
        self.frame_id = frame_id
        self.topic = check_topic(topic, "topic")
        self.node_name = check_node_name(node_name, "node_name")
        self.node_namespace = check_namespace(node_namespace, "node_namespace")
        self._participant = participant
        self._dp: Any = None  # the node, between open() and close()
        self._selection: Any = None
        self._robots: dict[str, Any] = {}
        self._live: set[str] = set()
        self.published = 0

    def open(self) -> None:
        """Add the node to the participant and declare ``/gazesel/selection``; idempotent."""
        from . import msgs

        if self._selection is None:
            if self._dp is None:
                self._dp = self._participant.node(self.node_name, self.node_namespace)
            self._selection = self._dp.publisher(self.topic, msgs.Selection, LATCHED)

    @staticmethod
    def assignment(entry: Any) -> Any:
        """The ``gazesel_msgs/Assignment`` of one :class:`~gazesel.fleet.messages.Assignment`."""
        from . import msgs

        selected = entry.identity is not None
        pos = getattr(entry, "position", None)
        return msgs.Assignment(
            robot=entry.robot, selected=selected, identity=entry.identity or "",
            score=float(entry.score) if selected else 0.0, has_position=pos is not None,
            x=float(pos[0]) if pos is not None else 0.0, y=float(pos[1]) if pos is not None else 0.0)

    def publish(self, upd: Any) -> None:
        """Publish one update: the whole selection, then each robot's own entry."""
        from . import msgs

        if self._selection is None:
            raise ConnectionError("SelectionPublisher: not open; call open() first")
        header = msgs.Header(_time(msgs, float(upd.stamp)), self.frame_id)
        entries = [self.assignment(e) for e in upd.entries]
        self._selection.publish(msgs.Selection(header, upd.fleet, int(upd.epoch), int(upd.seq),
                                               list(upd.alive), entries))
        self.published += 1
        seen = set()
        for e in entries:
            seen.add(e.robot)
            self._robot_pub(e.robot).publish(msgs.AssignmentStamped(header, upd.fleet, int(upd.epoch), int(upd.seq), e))
            self.published += 1
        for robot in sorted(self._live - seen):  # left the live set: one "not selected", latched
            self._robots[robot].publish(msgs.AssignmentStamped(header, upd.fleet, int(upd.epoch), int(upd.seq),
                                                               msgs.Assignment(robot=robot)))
            self.published += 1
        self._live = seen

    def _robot_pub(self, robot: str) -> Any:
        from . import msgs

        p = self._robots.get(robot)
        if p is None:
            p = self._robots[robot] = self._dp.publisher(assignment_topic(robot), msgs.AssignmentStamped, LATCHED)
        return p

    def close(self) -> None:
        """Delete the writers and the node (the participant stays open); idempotent."""
        for p in [self._selection, *self._robots.values()]:
            if p is not None:
                with contextlib.suppress(Exception):
                    p.close()
        node, self._dp = self._dp, None
        if node is not None:
            with contextlib.suppress(Exception):
                node.close()
        self._selection = None
        self._robots.clear()
        self._live = set()
