"""A whole robot node: camera frames in, score reports out, selections back, feedback driven.

:class:`RobotLoop` composes the library's stages for one robot of a fleet (paper III,
Fig. 1), one camera frame per :meth:`RobotLoop.step`:

1. read the world poses of every robot of the fleet from a pose source (this robot's own
   pose places the faces, Eqs 1-3; the others' poses are scored, Eqs 4-6);
2. run a :class:`~gazesel.vision.pipeline.Perception` on the frame: tracked faces with
   identities and world face poses;
3. turn its tracker update into score rows for **all** robots and the world ``(x, y)`` of
   every confirmed identity it tracks with a :class:`~gazesel.fleet.reporter.ScoreReporter`
   (by default gazesel's :class:`~gazesel.fleet.reporter.ReportingConfig`: a missed track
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
        loop.run(CaptureFrames(0), stop=stop_event)

This module is a composition layer above ``vision``, ``server`` and ``hw``; it imports
none of them at module load.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Hashable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from ..hw.pose import InvalidPoseError, bounded_pose

__all__ = [
    "PerceptionSource",
    "ReportingNode",
    "FleetPoses",
    "Feedback",
    "NameSpeaker",
    "ClockedRobot",
    "PosePublisher",
    "StepPublisher",
    "RobotStep",
    "RobotLoop",
    "FleetPoseSource",
    "CaptureFrames",
    "load_fleet_poses",
]

_log = logging.getLogger(__name__)


@runtime_checkable
class PerceptionSource(Protocol):
    """What :class:`RobotLoop` needs of a perception: :class:`~gazesel.vision.pipeline.Perception`
    (camera frames) or :class:`~gazesel.sim.SensorPerception` (the sensor model's observations)."""

    def process(self, frame: Any, *, robot_pose: Any = None, fleet_poses: Any = None,
                robots: Sequence[Hashable] | None = None, timestamp: float | None = None) -> Any:
        """One frame's :class:`~gazesel.vision.pipeline.PerceptionFrame` (``update``,
        ``identities``, ``faces``)."""
        ...


@runtime_checkable
class ReportingNode(Protocol):
    """What :class:`RobotLoop` needs of its fleet node (:class:`~gazesel.fleet.nodes.RobotNode`)."""

    robot: str

    def report(self, robots: Sequence[str], identities: Sequence[str], scores: Any, pose: Any = None,
               stamp: float | None = None, positions: Any = None, *, gaze_std: Any = None,
               identity_confidence: Any = None) -> Any:
        """Send one score report; returns the :class:`~gazesel.fleet.messages.ScoreReport`. The
        loop passes ``gaze_std`` and ``identity_confidence`` only when its reporting carries them
        (``ReportingConfig.uncertainty``)."""
        ...

    def poll(self, timeout: float = 0.0) -> Sequence[Any]:
        """The selection messages received since the last poll (``assignment`` holds the latest)."""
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
    """Speech and approach of the robot (:class:`~gazesel.hw.feedback.SelectionFeedback`)."""

    def update(self, identity: Hashable | None, *, robot_pose: Any = None, face: Any = None, person: Any = None,
               bumped: bool | None = None, now: float | None = None) -> Any:
        """One control step for the selection held; returns a :class:`~gazesel.hw.feedback.FeedbackStep`."""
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
class PosePublisher(Protocol):
    """Publishes this robot's pose for the fleet (:class:`~gazesel.hw.pose.ZenohPosePublisher`)."""

    def publish(self, pose: Any, stamp: float) -> Any:
        """Publish ``pose`` ``(x, y, yaw)`` measured at ``stamp``."""
        ...


@runtime_checkable
class StepPublisher(Protocol):
    """Publishes every :class:`RobotStep` (:class:`~gazesel.ros2.rep155.Rep155Publisher`)."""

    def publish(self, step: RobotStep) -> Any:
        """Publish what ``step`` saw and did."""
        ...


def load_fleet_poses(path: str | Path) -> dict[str, tuple[float, float, float]]:
    """Read a static poses file: ``{"robot_0": [x, y, yaw], ...}``.

    ``x``, ``y`` in metres and ``yaw`` in **radians** (REP-103 world frame, as on the pose
    network payload); an entry may also be an object ``{"x": .., "y": .., "yaw": ..}`` or
    ``{"x": .., "y": .., "yaw_deg": ..}`` (degrees, named so). Raises ``ValueError``
    naming the file and the entry when anything is wrong.
    """
    from .._json import read_json_file

    p = Path(path)
    obj = read_json_file(p, ValueError, what="poses file")
    if not isinstance(obj, dict) or not obj:
        raise ValueError(f"{p}: expected a non-empty JSON object {{robot: [x, y, yaw]}}, got {type(obj).__name__}")
    from .messages import check_name

    out: dict[str, tuple[float, float, float]] = {}
    for name, v in obj.items():
        try:
            check_name(name, "robot")
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{p}: {exc}") from None
        if isinstance(v, dict):
            keys = set(v)
            if keys == {"x", "y", "yaw"}:
                vals, deg = [v["x"], v["y"], v["yaw"]], False
            elif keys == {"x", "y", "yaw_deg"}:
                vals, deg = [v["x"], v["y"], v["yaw_deg"]], True
            else:
                raise ValueError(f"{p}: {name}: expected keys x, y and yaw (rad) or yaw_deg, got {sorted(keys)}")
        elif isinstance(v, list) and len(v) == 3:
            vals, deg = v, False
        else:
            raise ValueError(f"{p}: {name}: expected [x, y, yaw] (m, m, rad), got {v!r}"[:200])
        if not all(isinstance(a, (int, float)) and not isinstance(a, bool) and math.isfinite(a) for a in vals):
            raise ValueError(f"{p}: {name}: expected three finite numbers, got {vals!r}"[:200])
        x, y, yaw = (float(a) for a in vals)
        out[name] = (x, y, math.radians(yaw) if deg else yaw)
    return out


class FleetPoseSource:
    """Several pose sources asked in order; the first that knows a robot answers.

    E.g. ``FleetPoseSource(sim_poses, StaticPoseSource(file_poses), network_poses)``: this
    robot's live pose from its own localisation, the fixed robots from a file, the rest
    from ``gazesel/<fleet>/pose/<robot>``. Opens and closes every source it holds
    (``close`` is idempotent). When none knows the robot, the first source's error
    (:class:`~gazesel.hw.pose.PoseUnavailableError` or ``StalePoseError``) is raised.
    """

    def __init__(self, *sources: Any) -> None:
        if not sources:
            raise ValueError("sources: expected at least one pose source")
        for i, s in enumerate(sources):
            if not callable(getattr(s, "get", None)):
                raise TypeError(f"sources[{i}]: expected a pose source with get(robot), got {type(s).__name__}")
        self.sources = tuple(sources)

    def open(self) -> None:
        opened = []
        try:
            for s in self.sources:
                if callable(getattr(s, "open", None)):
                    s.open()
                opened.append(s)
        except BaseException:
            for s in reversed(opened):
                if callable(getattr(s, "close", None)):
                    s.close()
            raise

    def close(self) -> None:
        for s in reversed(self.sources):
            if callable(getattr(s, "close", None)):
                s.close()

    def __enter__(self) -> FleetPoseSource:
        self.open()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def get(self, robot: str) -> Any:
        first: LookupError | None = None
        for s in self.sources:
            try:
                return s.get(robot)
            except LookupError as exc:
                first = first or exc
        raise first if first is not None else LookupError(f"no pose for robot {robot!r}")

    def pose(self, robot: str) -> Any:
        return self.get(robot).pose


class CaptureFrames:
    """Frames of a camera (an ``int`` index) or a video file, for :meth:`RobotLoop.run`.

    Nothing opens at construction; :meth:`open` opens the OpenCV capture and reads the
    first frame (``size`` ``(width, height)``, ``fps`` are then known), iteration yields
    BGR frames ``(H, W, 3) uint8`` until the video ends or ``max_frames`` were given, and
    :meth:`close` (idempotent) releases it. A frame of another size than the first raises
    ``ValueError``.
    """

    def __init__(self, source: int | str | Path, *, max_frames: int | None = None) -> None:
        if isinstance(source, bool) or not isinstance(source, (int, str, Path)):
            raise TypeError(f"source: expected a camera index (int) or a video path, got {type(source).__name__}")
        if isinstance(source, int) and source < 0:
            raise ValueError(f"source: expected a camera index >= 0, got {source}")
        if max_frames is not None and (isinstance(max_frames, bool) or not isinstance(max_frames, int)
                                       or max_frames < 1):
            raise ValueError(f"max_frames: expected a positive integer or None, got {max_frames!r}")
        self.source = source
        self.is_camera = isinstance(source, int)
        self.max_frames = max_frames
        self.size: tuple[int, int] | None = None
        self.fps: float | None = None
        self.frames_read = 0
        self._cap: Any = None
        self._first: NDArray[np.uint8] | None = None

    def open(self) -> None:
        if self._cap is not None:
            return
        if not isinstance(self.source, int) and not Path(self.source).is_file():
            raise FileNotFoundError(f"source: no such video file {str(self.source)!r}")
        from ..vision._models import import_cv2

        cv2 = import_cv2()
        cap = cv2.VideoCapture(self.source if self.is_camera else str(self.source))
        if not cap.isOpened():
            cap.release()
            what = f"camera {self.source}" if self.is_camera else f"video {str(self.source)!r}"
            raise OSError(f"source: cannot open {what}")
        ok, frame = cap.read()
        if not ok:
            cap.release()
            raise OSError(f"source: {self.source!r} gave no frame")
        fps = cap.get(cv2.CAP_PROP_FPS)
        self.fps = float(fps) if fps and math.isfinite(fps) and fps > 0 else None
        self.size = (int(frame.shape[1]), int(frame.shape[0]))
        self._cap, self._first = cap, frame

    def close(self) -> None:
        if self._cap is not None:
            self._cap.release()
        self._cap, self._first = None, None

    def __enter__(self) -> CaptureFrames:
        self.open()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def __iter__(self) -> Iterator[NDArray[np.uint8]]:
        self.open()
        while self._cap is not None:
            if self.max_frames is not None and self.frames_read >= self.max_frames:
                return
            if self._first is not None:
                frame, self._first = self._first, None
            else:
                ok, frame = self._cap.read()
                if not ok:
                    return
            size = self.size
            if size is not None and (frame.shape[1], frame.shape[0]) != size:
                raise ValueError(f"source: frame {self.frames_read} is {frame.shape[1]}x{frame.shape[0]}, "
                                 f"the first was {size[0]}x{size[1]}")
            self.frames_read += 1
            yield frame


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
    perception: a :class:`~gazesel.vision.pipeline.Perception` (or anything with the same
        ``process(frame, robot_pose=, fleet_poses=, robots=, timestamp=)`` returning a
        :class:`~gazesel.vision.pipeline.PerceptionFrame`, e.g. the simulation's
        :class:`~gazesel.sim.SensorPerception`).
    poses: a pose source (``get(robot)`` -> a stamped pose with ``as_array()``, raising
        ``LookupError`` when unknown or stale), e.g. :class:`FleetPoseSource`. Every pose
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
        :class:`~gazesel.hw.pose.ZenohPosePublisher`): this robot's pose is published at
        every step for the other robots of the fleet.
    reporting: the :class:`~gazesel.fleet.reporter.ReportingConfig` of the robot's
        :class:`~gazesel.fleet.reporter.ScoreReporter` (default gazesel's;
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
        publisher: PosePublisher | None = None,
        reporting: Any = None,
        ros2: StepPublisher | None = None,
    ) -> None:
        from .reporter import ReportingConfig

        self.robot = str(getattr(node, "robot", ""))
        if not self.robot or not callable(getattr(node, "report", None)) or not callable(getattr(node, "poll", None)):
            raise TypeError(f"node: expected a RobotNode (robot, report(), poll()), got {type(node).__name__}")
        if not callable(getattr(perception, "process", None)):
            raise TypeError(f"perception: expected a Perception with process(), got {type(perception).__name__}")
        if not callable(getattr(poses, "get", None)):
            raise TypeError(f"poses: expected a pose source with get(robot), got {type(poses).__name__}")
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
        if feedback is not None and not callable(getattr(feedback, "update", None)):
            raise TypeError(f"feedback: expected a SelectionFeedback with update(), got {type(feedback).__name__}")
        if speaker is not None and not callable(getattr(speaker, "say", None)):
            raise TypeError(f"speaker: expected a Speaker with say(), got {type(speaker).__name__}")
        if sim is not None and not callable(getattr(sim, "step_to", None)):
            raise TypeError(f"sim: expected a SimRobot with step_to(), got {type(sim).__name__}")
        if not callable(clock):
            raise TypeError(f"clock: expected a callable returning seconds, got {type(clock).__name__}")
        if publisher is not None and not callable(getattr(publisher, "publish", None)):
            raise TypeError(f"publisher: expected an object with publish(pose, stamp), got {type(publisher).__name__}")
        if ros2 is not None and not callable(getattr(ros2, "publish", None)):
            raise TypeError(f"ros2: expected a REP-155 publisher with publish(step), got {type(ros2).__name__}")
        if reporting is None:
            reporting = ReportingConfig()
        elif not isinstance(reporting, ReportingConfig):
            raise TypeError("reporting: expected a gazesel.fleet.reporter.ReportingConfig, "
                            f"got {type(reporting).__name__}")
        self.reporting = reporting
        self.reporter: Any = None  # a ScoreReporter, made at the first step for the perception's identities
        self.node = node
        self.perception = perception
        self.poses = poses
        self.robots = names
        self.feedback = feedback
        self.speaker = speaker
        self.sim = sim
        self.clock = clock
        self.publisher = publisher
        self.ros2 = ros2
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
        if own is not None:
            out = self.perception.process(frame, robot_pose=own, fleet_poses=np.stack(rows), robots=known,
                                          timestamp=stamp)
        else:  # without our own pose no face can be placed: track only, report nothing tracked
            out = self.perception.process(frame, timestamp=stamp)
        if self.reporter is None or self.reporter.identities != tuple(out.identities):
            from .reporter import ScoreReporter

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
        a = getattr(self.node, "assignment", None)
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

