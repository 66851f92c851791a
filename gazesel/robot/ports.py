"""The ports of a robot's step: what :class:`~gazesel.robot.RobotLoop` needs of each part it drives.

Each port is a :class:`typing.Protocol` that lists every member the loop reads. The loop checks
each part it is given once, at construction, with :func:`check_port`: a part that lacks a member
is a ``TypeError`` naming the port, the part's type and the missing members, never a failure
later in the middle of a step. A user's own camera pipeline, fleet bus, pose source, base or
speaker plugs in by having these members; no subclassing is needed (docs/embedding.md).

- :class:`PerceptionSource`: ``process(frame, *, robot_pose, timestamp)``; gazesel's
  :class:`~gazesel.vision.pipeline.Perception` and the simulation's :class:`~gazesel.sim.SensorPerception`;
- :class:`ReportingNode`: ``robot``, ``assignment``, ``report(...)``, ``poll(timeout)``;
  :class:`~gazesel.fleet.nodes.RobotNode`;
- :class:`FleetPoses`: ``get(robot)``; :class:`~gazesel.robot.FleetPoseSource` and every
  :class:`~gazesel.hw.pose.PoseSource`;
- :class:`Feedback`: ``update(identity, ...)``, ``halt()``; :class:`~gazesel.hw.feedback.SelectionFeedback`;
- :class:`NameSpeaker`: ``say(text)``; :class:`~gazesel.hw.feedback.Speaker`;
- :class:`ClockedRobot`: ``step_to(t)``; :class:`~gazesel.hw.twin.SimRobot`;
- :class:`OwnPosePublisher`: ``publish(pose, stamp)``; :class:`~gazesel.fleet.nodes.PosePublisher`;
- :class:`StepPublisher`: ``publish(step)``; :class:`~gazesel.ros2.rep155.Rep155Publisher`.
"""

from __future__ import annotations

from collections.abc import Hashable, Sequence
from typing import Any, Protocol, runtime_checkable

__all__ = [
    "PerceptionSource",
    "ReportingNode",
    "FleetPoses",
    "Feedback",
    "NameSpeaker",
    "ClockedRobot",
    "OwnPosePublisher",
    "StepPublisher",
    "port_members",
    "check_port",
]


@runtime_checkable
class PerceptionSource(Protocol):
    """A robot's perception: :class:`~gazesel.vision.pipeline.Perception` (camera frames) or
    :class:`~gazesel.sim.SensorPerception` (the sensor model's observations)."""

    def process(self, frame: Any, *, robot_pose: Any = None, timestamp: float | None = None) -> Any:
        """One frame's :class:`~gazesel.vision.pipeline.PerceptionFrame`: the loop reads its
        ``identities`` (the gallery's, in order), ``update`` (the tracker's
        :class:`~gazesel.tracking.TrackerUpdate`) and ``faces``. ``robot_pose`` is this robot's
        world pose ``(x, y, yaw)`` (``None`` while unknown: track only) and ``timestamp`` the
        frame's time in seconds (strictly increasing)."""
        ...


@runtime_checkable
class ReportingNode(Protocol):
    """This robot's end of the fleet (:class:`~gazesel.fleet.nodes.RobotNode`)."""

    robot: str
    """This robot's name."""

    assignment: Any
    """The latest selection for this robot (an :class:`~gazesel.fleet.messages.Assignment` with
    ``identity`` and ``position``), or ``None`` before any arrived."""

    def report(self, robots: Sequence[str], identities: Sequence[str], scores: Any, pose: Any = None,
               stamp: float | None = None, positions: Any = None, *, gaze_std: Any = None,
               identity_confidence: Any = None) -> Any:
        """Send one score report; returns the :class:`~gazesel.fleet.messages.ScoreReport`. The
        loop passes ``gaze_std`` and ``identity_confidence`` only when its reporting carries them
        (``ReportingConfig.uncertainty``)."""
        ...

    def poll(self, timeout: float = 0.0) -> Sequence[Any]:
        """The selection messages received since the last poll; ``assignment`` then holds the latest."""
        ...


@runtime_checkable
class FleetPoses(Protocol):
    """A pose source: ``get(robot)`` is a stamped pose (``as_array()``) or an ``(x, y, yaw)``
    array, raising ``LookupError`` when unknown or stale (:class:`~gazesel.hw.pose.PoseSource`)."""

    def get(self, robot: str) -> Any:
        """The pose of ``robot``."""
        ...


@runtime_checkable
class Feedback(Protocol):
    """Speech and approach of the robot (:class:`~gazesel.hw.feedback.SelectionFeedback`).
    When it has a ``robot`` attribute whose ``is_connected`` is false, the loop's ``halt`` does
    not call :meth:`halt` (there is nothing to stop)."""

    def update(self, identity: Hashable | None, *, robot_pose: Any = None, face: Any = None, person: Any = None,
               bumped: bool | None = None, now: float | None = None) -> Any:
        """One control step for the selection held; returns a :class:`~gazesel.hw.feedback.FeedbackStep`
        (the loop reads its ``speech``)."""
        ...

    def halt(self) -> Any:
        """Stop the robot now."""
        ...


@runtime_checkable
class NameSpeaker(Protocol):
    """Says a name (:class:`~gazesel.hw.feedback.Speaker`)."""

    def say(self, text: str) -> Any:
        """Say ``text``; returns a :class:`~gazesel.hw.feedback.SpeechResult`."""
        ...


@runtime_checkable
class ClockedRobot(Protocol):
    """A simulated robot advanced to the loop's clock (:class:`~gazesel.hw.twin.SimRobot`)."""

    def step_to(self, t: float) -> Any:
        """Advance the simulation to ``t`` seconds."""
        ...


@runtime_checkable
class OwnPosePublisher(Protocol):
    """Publishes this robot's own pose for the rest of the fleet (:class:`~gazesel.fleet.nodes.PosePublisher`)."""

    def publish(self, pose: Any, stamp: float) -> Any:
        """Publish ``pose`` ``(x, y, yaw)`` measured at ``stamp``."""
        ...


@runtime_checkable
class StepPublisher(Protocol):
    """Publishes every :class:`~gazesel.robot.RobotStep` (:class:`~gazesel.ros2.rep155.Rep155Publisher`)."""

    def publish(self, step: Any) -> Any:
        """Publish what ``step`` saw and did."""
        ...


def port_members(port: type) -> dict[str, bool]:
    """The members a port requires: ``{name: True for a method, False for an attribute}``."""
    out: dict[str, bool] = {}
    for klass in reversed(port.__mro__):
        if klass in (object, Protocol) or not getattr(klass, "_is_protocol", False):
            continue
        for name in getattr(klass, "__annotations__", {}):
            if not name.startswith("_"):
                out[name] = False
        for name, value in vars(klass).items():
            if not name.startswith("_") and callable(value):
                out[name] = True
    return out


def check_port(value: Any, port: type, name: str) -> Any:
    """``value`` when it has every member of ``port`` (a method is callable); otherwise a
    ``TypeError`` that names the argument, the port, the value's type and what is missing."""
    missing = []
    for member, is_method in port_members(port).items():
        try:
            attr = getattr(value, member)
        except AttributeError:
            missing.append(f"{member}()" if is_method else member)
            continue
        if is_method and not callable(attr):
            missing.append(f"{member}() (not callable)")
    if missing:
        raise TypeError(f"{name}: expected a {port.__name__} ({', '.join(_signature(port))}), got "
                        f"{type(value).__name__} without {', '.join(missing)}")
    return value


def _signature(port: type) -> list[str]:
    return [f"{m}()" if is_method else m for m, is_method in port_members(port).items()]
