"""The simulated camera as a robot's perception: sensor observations in, tracked faces out.

:class:`SensorPerception` is the measurement seam of the simulation. A real robot's
:class:`~gazesel.vision.pipeline.Perception` turns camera frames into face boxes, identity
votes and head poses (detection, landmarks, head pose, embeddings); here the sensor model
(:class:`~gazesel.sim.sensor.SensorModel`) gives those measurements directly, one
:class:`~gazesel.sim.sensor.Observation` per frame. What follows is the robot's own code, the
same as on a real robot: ego-motion (:func:`~gazesel.tracking.egomotion.turn_boxes` with the
sensor's pinhole camera), the :class:`~gazesel.tracking.FaceTracker` with its smoothing, and
the :class:`~gazesel.vision.pipeline.PerceptionFrame` that :class:`~gazesel.robot.loop.RobotLoop`
reports from.
"""

from __future__ import annotations

from collections.abc import Hashable, Sequence
from typing import Any

import numpy as np

from .._validate import check_pose
from ..geometry import face_world_pose
from ..methods import GAZESEL, Method
from ..vision.pipeline import PerceptionFrame, TrackedFace
from .sensor import Observation, SensorModel

__all__ = ["SensorPerception"]


class SensorPerception:
    """One simulated robot's perception: :meth:`process` takes the sensor model's
    :class:`~gazesel.sim.sensor.Observation` where :class:`~gazesel.vision.pipeline.Perception`
    takes a camera frame, with the same keyword arguments and the same result.

    ``sensor`` is the run's :class:`~gazesel.sim.sensor.SensorModel` (its camera model places
    the boxes for ego-motion), ``identities`` the tracker's identity labels (the votes index
    them), ``method`` the :class:`~gazesel.methods.Method` whose tracker and smoothing it runs
    (:meth:`~gazesel.methods.Method.build_tracker`; default :data:`~gazesel.methods.GAZESEL`).
    """

    def __init__(self, sensor: SensorModel, identities: Sequence[Hashable], method: Method = GAZESEL) -> None:
        if not isinstance(sensor, SensorModel):
            raise TypeError(f"sensor: expected a gazesel.sim.SensorModel, got {type(sensor).__name__}")
        if not isinstance(method, Method):
            raise TypeError(f"method: expected a gazesel.methods.Method, got {type(method).__name__}")
        self.sensor = sensor
        self.tracker = method.build_tracker(identities)
        self._frame = 0

    @property
    def identities(self) -> tuple[Hashable, ...]:
        """The identities the tracker can assign, in score-column order."""
        return self.tracker.identities

    def process(self, observation: Observation, *, robot_pose: Any = None,
                timestamp: float | None = None) -> PerceptionFrame:
        """Track one frame's observations; see :meth:`gazesel.vision.pipeline.Perception.process`."""
        if not isinstance(observation, Observation):
            raise TypeError(f"observation: expected a gazesel.sim.sensor.Observation, got {type(observation).__name__}")
        own = None if robot_pose is None else check_pose(robot_pose, "robot_pose").reshape(3)
        if own is not None:
            self.tracker.follow_turn(float(own[2]), focal=self.sensor.focal, centre=self.sensor.width / 2.0)
        obs = observation
        world = None
        if own is not None:
            world = face_world_pose(own, obs.dx, obs.dy, obs.theta) if len(obs) else np.zeros((0, 3))
        update = self.tracker.update(obs.boxes, votes=obs.votes, observed=obs.observed, poses=world, thetas=obs.theta,
                                     timestamp=timestamp)
        faces = []
        for t in update.tracks:
            if t.detection is None:
                continue
            d = t.detection
            faces.append(TrackedFace(track=t.id, identity=t.identity, confidence=t.identity_share,
                                     confirmed=t.confirmed, box=t.box, dx=float(obs.dx[d]), dy=float(obs.dy[d]),
                                     theta=t.theta,
                                     world_pose=t.pose if own is not None else None))
        frame = self._frame
        self._frame += 1
        return PerceptionFrame(frame=frame, faces=tuple(faces), update=update,
                               identities=self.identities, full_detection=True, embedded=0, timings={})

    def __repr__(self) -> str:
        return f"SensorPerception(identities={len(self.identities)}, tracker={self.tracker.config!r})"

