"""A whole robot node: camera frames in, score reports out, selections back, feedback driven.

:class:`RobotLoop` composes the library's stages for one robot of a fleet (paper III,
Fig. 1), one camera frame per :meth:`RobotLoop.step`:

1. read the world poses of every robot of the fleet from a pose source (this robot's own
   pose places the faces, Eqs 1-3; the others' poses are scored, Eqs 4-6);
2. run a :class:`~gazesel.vision.pipeline.Perception` on the frame: tracked faces with
   identities and world face poses;
3. turn its tracker update into score rows for **all** robots and the world ``(x, y)`` of
   every confirmed identity it tracks with a :class:`~gazesel.robot.reporter.ScoreReporter`
   (by default gazesel's :class:`~gazesel.robot.reporter.ReportingConfig`: a missed track
   holds its last detected pose, one-frame jumps are ignored, each identity's pose is
   averaged over about 3 s) and send them as a
   :class:`~gazesel.fleet.messages.ScoreReport` through a :class:`~gazesel.fleet.nodes.RobotNode`
   (``positions``; the server forwards the selecting person's mean position to the
   selected robot);
4. poll the selection messages for this robot and drive the feedback
   (:class:`~gazesel.hw.feedback.SelectionFeedback`): say the name once per new
   selection, approach with the :class:`~gazesel.hw.approach.ApproachController` (the
   selecting face in view: keep it centred and drive up to the stopping distance; not in
   view: turn toward ``Assignment.position`` by Eq 7 and drive), stop when deselected.

Everything is injected (the frame source is any iterable of frames, the clock a
callable), so the loop runs in a research script, in a test with the in-process
transport and a :class:`~gazesel.hw.twin.SimRobot` on simulated time, behind
``gazesel robot --camera N | --video FILE``, and in the simulation
(:func:`gazesel.sim.run`), whose robots are this loop with the sensor model's observations
in place of camera frames (:class:`gazesel.sim.SensorPerception`): one composition.

**Step order.** Within one :meth:`RobotLoop.step` the robot reports, then takes the
selection that has reached it so far (the answer to its earlier reports; the answer to this
report arrives over the network later) and acts on it. The simulation runs every robot's step
for a frame, then the server, whose answers reach the robots before their next frame: one
frame of latency, as on a fleet whose server answers within a frame.
::

    loop = RobotLoop(node, perception, poses, robots=["robot_0", "robot_1"],
                     feedback=SelectionFeedback(robot), sim=robot)
    with node, robot:
        loop.run(CaptureFrames(0), stop=stop_event)  # gazesel.vision.CaptureFrames

Every part is checked once, at construction, against its port (:mod:`gazesel.robot.ports`);
:func:`gazesel.robot.build_robot_loop` is the one composition of a loop from a method's configs.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..hw.pose import InvalidPoseError, bounded_pose
from .ports import (
    ClockedRobot,
    Feedback,
    FleetPoses,
    NameSpeaker,
    OwnPosePublisher,
    PerceptionSource,
    ReportingNode,
    StepPublisher,
    check_port,
)
from .reporter import ReportingConfig, ScoreReporter

__all__ = ["RobotStep", "RobotLoop"]

_log = logging.getLogger(__name__)


@dataclass(frozen=True, eq=False)
class RobotStep:
    """What one :meth:`RobotLoop.step` did.

    ``time`` (the loop's clock, s); ``pose``: this robot's world pose ``(x, y, yaw)`` used
    (``None`` while unknown: then no scores were made); ``robots``: the fleet robots whose
    poses were known and were scored; ``perception``: the
    :class:`~gazesel.vision.pipeline.PerceptionFrame`; ``report``: the
    :class:`~gazesel.fleet.messages.ScoreReport` sent; ``updates``: the new selection messages
    received; ``identity`` / ``position``: this robot's current selection and the
    selecting person's forwarded world position; ``face``: that person's ``(dx, dy)`` in
    the robot frame when in view; ``feedback``: the
    :class:`~gazesel.hw.feedback.FeedbackStep` (``None`` without feedback); ``spoken``:
    what was said this step, if anything.
    """

    time: float
    pose: NDArray[np.float64] | None
    robots: tuple[str, ...]
    perception: Any
    report: Any
    updates: tuple[Any, ...]
    identity: str | None
    position: tuple[float, float] | None
    face: tuple[float, float] | None
    feedback: Any = None
    spoken: Any = None


class RobotLoop:
    """One robot's node loop: frame -> perception -> report -> selection -> feedback.

    Parameters
    ----------
    node: an open-able :class:`~gazesel.fleet.nodes.RobotNode` (the caller opens and closes it).
    perception: a :class:`~gazesel.vision.pipeline.Perception` (or any
        :class:`~gazesel.robot.ports.PerceptionSource`: ``process(frame, robot_pose=, timestamp=)``
        returning a :class:`~gazesel.vision.pipeline.PerceptionFrame`, e.g. the simulation's
        :class:`~gazesel.sim.SensorPerception`).
    poses: a pose source (``get(robot)`` -> a stamped pose with ``as_array()``, raising
        ``LookupError`` when unknown or stale), e.g. :class:`~gazesel.robot.FleetPoseSource`. Every pose
        read passes :func:`~gazesel.hw.pose.bounded_pose`: a pose that is not three finite
        numbers within :data:`~gazesel.hw.pose.MAX_POSE_COORDINATE`, or a source that raises
        ``ValueError`` or ``ArithmeticError``, makes that robot's pose unknown for the step
        (counted in ``pose_errors``, the first of each robot logged as a warning); the
        loop goes on.
    robots: the fleet's robot names to score, this robot included (default: this robot
        alone). A robot whose pose is unknown at a step is left out of that step's report.
    feedback: a :class:`~gazesel.hw.feedback.SelectionFeedback` (speech + approach of the
        robot), or ``None`` to only report and receive.
    speaker: used only without ``feedback``: a :class:`~gazesel.hw.feedback.Speaker` that
        says the name once per new selection.
    sim: a :class:`~gazesel.hw.twin.SimRobot` to advance to the loop's clock (``step_to``,
        time counted from the first step) before each step.
    clock: seconds (default :func:`time.monotonic`); the perception's tracker timestamps.
    publisher: optional object with ``publish(pose, stamp)`` (a
        :class:`~gazesel.fleet.nodes.PosePublisher`): this robot's pose is published at
        every step for the other robots of the fleet.
    reporting: the :class:`~gazesel.robot.reporter.ReportingConfig` of the robot's
        :class:`~gazesel.robot.reporter.ScoreReporter` (default gazesel's;
        ``gazesel.methods.PAPER.reporting`` reports each frame's track poses as they are, the
        paper's behaviour). The reported poses also place the selecting face for the
        approach, so a face missed for a frame is still approached.
    ros2: optional object with ``publish(step)`` (a
        :class:`~gazesel.ros2.rep155.Rep155Publisher`): every step's faces, persons, identity
        matches and face/gaze frames go out as ROS 2 REP-155 topics.
    """

    def __init__(
        self,
        node: ReportingNode,
        perception: PerceptionSource,
        poses: FleetPoses,
        *,
        robots: Sequence[str] | None = None,
        feedback: Feedback | None = None,
        speaker: NameSpeaker | None = None,
        sim: ClockedRobot | None = None,
        clock: Callable[[], float] = time.monotonic,
        publisher: OwnPosePublisher | None = None,
        reporting: Any = None,
        ros2: StepPublisher | None = None,
    ) -> None:
        check_port(node, ReportingNode, "node")
        check_port(perception, PerceptionSource, "perception")
        check_port(poses, FleetPoses, "poses")
        self.robot = str(node.robot)
        if not self.robot:
            raise ValueError("node: expected a node with a robot name, got an empty name")
        if robots is None:
            names: tuple[str, ...] = (self.robot,)
        else:
            if isinstance(robots, str) or not isinstance(robots, Iterable):
                raise TypeError(f"robots: expected a sequence of robot names, got {type(robots).__name__}")
            names = tuple(str(r) for r in robots)
            if len(set(names)) != len(names):
                raise ValueError(f"robots: expected distinct names, got {list(names)}")
            if self.robot not in names:
                raise ValueError(f"robots: expected this robot {self.robot!r} among the fleet's robots, "
                                 f"got {list(names)}")
        for value, port, what in ((feedback, Feedback, "feedback"), (speaker, NameSpeaker, "speaker"),
                                  (sim, ClockedRobot, "sim"), (publisher, OwnPosePublisher, "publisher"),
                                  (ros2, StepPublisher, "ros2")):
            if value is not None:
                check_port(value, port, what)
        if not callable(clock):
            raise TypeError(f"clock: expected a callable returning seconds, got {type(clock).__name__}")
        if reporting is None:
            reporting = ReportingConfig()
        elif not isinstance(reporting, ReportingConfig):
            raise TypeError("reporting: expected a gazesel.robot.ReportingConfig, "
                            f"got {type(reporting).__name__}")
        self.reporting = reporting
        self.reporter: Any = None  # a ScoreReporter, made at the first step for the perception's identities
        self.node, self.perception, self.poses, self.robots = node, perception, poses, names
        self.feedback, self.speaker, self.sim, self.clock = feedback, speaker, sim, clock
        self.publisher, self.ros2 = publisher, ros2
        self.steps = 0
        self.pose_errors = 0
        """Poses refused at the boundary or sources that failed (see ``poses`` above)."""
        self._pose_warned: set[str] = set()
        self._t0: float | None = None
        self._said: str | None = None
        self._last_stamp: float | None = None

    # ------------------------------------------------------------------ one frame
    def _pose(self, robot: str) -> NDArray[np.float64] | None:
        try:
            return bounded_pose(self.poses.get(robot), f"poses: the pose of {robot!r}").as_array()
        except InvalidPoseError as exc:
            self._pose_failed(robot, exc)
        except LookupError:  # PoseUnavailableError / StalePoseError: not known now
            pass
        except (ValueError, ArithmeticError) as exc:  # a pose source that failed in this step
            self._pose_failed(robot, exc)
        return None

    def _pose_failed(self, robot: str, exc: Exception) -> None:
        self.pose_errors += 1
        if robot not in self._pose_warned:
            self._pose_warned.add(robot)
            _log.warning("robot %s: the pose of %r is refused and left out of this step (%s: %s); further "
                         "refusals are counted in RobotLoop.pose_errors", self.robot, robot, type(exc).__name__,
                         str(exc)[:200])

    def step(self, frame: Any) -> RobotStep:
        """Process one frame (what the perception takes) and act on the selection; see the module docstring."""
        now = float(self.clock())
        if self._t0 is None:
            self._t0 = now
        if self.sim is not None:
            self.sim.step_to(now - self._t0)
        # the tracker needs strictly increasing timestamps; a coarse or repeated clock
        # reading (two frames within one tick) is moved a microsecond past the previous one
        stamp = now if self._last_stamp is None or now > self._last_stamp else self._last_stamp + 1e-6
        self._last_stamp = stamp
        own = self._pose(self.robot)
        known: list[str] = []
        rows: list[NDArray[np.float64]] = []
        if own is not None:
            for r in self.robots:
                p = own if r == self.robot else self._pose(r)
                if p is not None:
                    known.append(r)
                    rows.append(p)
        # without our own pose no face can be placed: track only, report nothing tracked
        out = self.perception.process(frame, robot_pose=own, timestamp=stamp)
        if self.reporter is None or self.reporter.identities != tuple(out.identities):
            self.reporter = ScoreReporter(tuple(out.identities), self.reporting)
        rep = self.reporter.update(out.update, np.stack(rows) if rows else None, stamp, robots=known)
        identities = tuple(str(h) for h in out.identities)
        scores = rep.scores
        positions = rep.positions if own is not None else {}
        sure: dict[str, Any] = {}
        if own is not None and rep.gaze_std is not None:
            sure = {"gaze_std": rep.gaze_std, "identity_confidence": rep.identity_confidence}
        report = self.node.report(tuple(known), identities, scores, pose=own, positions=positions or None, **sure)
        if self.publisher is not None and own is not None:
            self.publisher.publish(own, now)

        updates = tuple(self.node.poll(0.0))
        a = self.node.assignment
        identity = None if a is None else a.identity
        position = None if a is None or identity is None else a.position
        face = None
        if identity is not None and own is not None:
            face = next((rep.face(h, own) for h in rep.poses if str(h) == identity), None)
        if identity is not None and face is None and own is None:
            for f in out.faces:
                if f.confirmed and str(f.identity) == identity and f.dx is not None and f.dy is not None:
                    face = (float(f.dx), float(f.dy))
                    break
        fb = spoken = None
        if self.feedback is not None:
            person = position if own is not None else None  # Eq 7 needs our own pose
            fb = self.feedback.update(identity, robot_pose=own, face=face, person=person, now=stamp)
            spoken = fb.speech
        elif self.speaker is not None and identity != self._said:
            if identity is not None:
                spoken = self.speaker.say(identity)
        self._said = identity
        self.steps += 1
        step = RobotStep(now, own, tuple(known), out, report, updates, identity, position, face, fb, spoken)
        if self.ros2 is not None:
            self.ros2.publish(step)
        return step

    def halt(self) -> Any:
        """Stop the robot now (no way home, no hold); returns the feedback step, or ``None``."""
        if self.feedback is None:
            return None
        robot = getattr(self.feedback, "robot", None)
        if robot is not None and not getattr(robot, "is_connected", True):
            return None
        return self.feedback.halt()

    def run(self, frames: Iterable[Any], *, stop: Any = None, max_steps: int | None = None,
            on_step: Callable[[RobotStep], None] | None = None) -> int:
        """Step over ``frames`` until they end, ``stop`` (a ``threading.Event``) is set or
        ``max_steps`` steps were made; then stop the robot. Returns the number of steps."""
        if max_steps is not None and (isinstance(max_steps, bool) or not isinstance(max_steps, int) or max_steps < 1):
            raise ValueError(f"max_steps: expected a positive integer or None, got {max_steps!r}")
        n = 0
        try:
            for frame in frames:
                if stop is not None and stop.is_set():
                    break
                st = self.step(frame)
                n += 1
                if on_step is not None:
                    on_step(st)
                if max_steps is not None and n >= max_steps:
                    break
        finally:
            self.halt()
        return n
