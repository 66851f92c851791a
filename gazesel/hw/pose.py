"""Where each robot is: the pose types, the one pose boundary, static and simulated pose sources.

In the paper a Vicon motion capture system gives every robot's world pose ``(x0, y0,
yaw0)``; any localisation system can take its place. A :class:`PoseSource` answers
:meth:`PoseSource.get` with a :class:`StampedPose` or raises:
:class:`PoseUnavailableError` (nothing known about that robot) or
:class:`StalePoseError` (the newest pose is older than ``max_age`` seconds).

Every pose a robot uses passes one boundary, :func:`bounded_pose`: three finite numbers whose
``|x|`` and ``|y|`` are at most :data:`MAX_POSE_COORDINATE` (100 km). A pose beyond it
(e.g. a hostile ``/odom`` publisher's ``1.7e308``, finite but meaningless) raises
:class:`InvalidPoseError`, a :class:`PoseUnavailableError`: the robot is treated as one whose
pose is not known in that step, never as a place in the world.

Sources:

* :class:`StaticPoseSource` - fixed poses (a robot that does not move, tests);
* :class:`SimPoseSource` - the truth of :class:`~gazesel.hw.twin.SimRobot` objects plus
  Gaussian noise from a seeded generator (per instance), stamped in simulated time;
* the odometry of a driver (:class:`~gazesel.hw.ros2_base.OdomPoseSource`).

The robots' poses on the network are the fleet's: pose frames on the fleet transport
(:class:`gazesel.fleet.nodes.NetworkPoseSource` and :class:`~gazesel.fleet.nodes.PosePublisher`,
``docs/protocol.md``), a :class:`PoseSource` like these.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Self

import numpy as np

from .._validate import check_number, check_pose
from ..geometry import Pose2D, wrap_angle

__all__ = [
    "StampedPose",
    "PoseUnavailableError",
    "StalePoseError",
    "InvalidPoseError",
    "MAX_POSE_COORDINATE",
    "bounded_pose",
    "PoseSource",
    "StaticPoseSource",
    "SimPoseSource",
]


@dataclass(frozen=True)
class StampedPose:
    """A pose with its time: ``stamp`` (the source's clock, s) and ``age`` (s, when read)."""

    pose: Pose2D
    stamp: float | None
    age: float

    def as_array(self) -> np.ndarray:
        """The pose as a new ``(3,)`` array ``(x, y, yaw)`` (m, m, rad)."""
        return self.pose.as_array()


class PoseUnavailableError(LookupError):
    """No pose is known for the robot."""


class StalePoseError(PoseUnavailableError):
    """The newest pose of the robot is older than the source's ``max_age``."""


class InvalidPoseError(PoseUnavailableError, ValueError):
    """A pose came, but it is no usable world pose: not three finite numbers, or ``|x|`` or
    ``|y|`` beyond the bound (:func:`bounded_pose`). Also a ``ValueError``, as bad input is."""


MAX_POSE_COORDINATE = 1e5
"""The default bound (m) on ``|x|`` and ``|y|`` of a world or odometry pose: 100 km, far past
any room or campus a fleet shares, and small enough that the face and score arithmetic built
on a pose (squares, rotations, Kalman innovations) stays finite."""


def bounded_pose(pose: Any, name: str, limit: float = MAX_POSE_COORDINATE) -> Pose2D:
    """``pose`` (a :class:`~gazesel.geometry.Pose2D`, a :class:`StampedPose` or three numbers
    ``(x, y, yaw)``) as a :class:`~gazesel.geometry.Pose2D` (``yaw`` as given).

    Raises :class:`InvalidPoseError` naming ``name``, the bound and the value when it is not
    three finite numbers or ``|x|`` or ``|y|`` exceeds ``limit`` (m)."""
    if isinstance(pose, StampedPose):
        pose = pose.pose
    try:
        if isinstance(pose, Pose2D):
            x, y, yaw = pose.x, pose.y, pose.yaw
        else:
            arr = np.asarray(pose.as_array() if hasattr(pose, "as_array") else pose, dtype=np.float64).reshape(-1)
            if arr.shape != (3,):
                raise InvalidPoseError(f"{name}: expected one pose (x, y, yaw), got shape {arr.shape}")
            x, y, yaw = (float(v) for v in arr)
    except (TypeError, ValueError, OverflowError) as exc:
        if isinstance(exc, InvalidPoseError):
            raise
        raise InvalidPoseError(f"{name}: expected three numbers (x, y, yaw), got {pose!r}"[:200]) from None
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(yaw)):
        raise InvalidPoseError(f"{name}: expected finite numbers (x, y, yaw), got ({x!r}, {y!r}, {yaw!r})")
    if abs(x) > limit or abs(y) > limit:
        raise InvalidPoseError(f"{name}: expected |x| and |y| at most {limit:g} m, got ({x:.6g}, {y:.6g})")
    return Pose2D(x, y, yaw)


def _as_pose2d(pose: Any, name: str) -> Pose2D:
    if isinstance(pose, Pose2D):
        return bounded_pose(pose, name)
    p = check_pose(pose, name)
    if p.shape != (3,):
        raise ValueError(f"{name}: expected one pose (x, y, yaw), got shape {p.shape}")
    return bounded_pose(p, name)


class PoseSource(ABC):
    """World poses of robots by name."""

    def open(self) -> None:  # noqa: B027  a deliberate no-op default: only network sources override it
        """Start receiving (network sources); a no-op for local sources."""

    def close(self) -> None:  # noqa: B027  a deliberate no-op default: only network sources override it
        """Stop receiving; idempotent."""

    def __enter__(self) -> Self:
        self.open()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    @abstractmethod
    def get(self, robot: str) -> StampedPose:
        """The newest pose of *robot*; raises PoseUnavailableError or StalePoseError."""

    def pose(self, robot: str) -> Pose2D:
        """Shortcut for ``get(robot).pose``."""
        return self.get(robot).pose


class StaticPoseSource(PoseSource):
    """Fixed poses, never stale: ``StaticPoseSource({"r1": (0, 0, 0)})``."""

    def __init__(self, poses: Mapping[str, Any]) -> None:
        if not isinstance(poses, Mapping):
            raise TypeError(f"poses: expected a mapping robot -> (x, y, yaw), got {type(poses).__name__}")
        self._poses = {str(k): _as_pose2d(v, f"poses[{k!r}]") for k, v in poses.items()}

    def set(self, robot: str, pose: Any) -> None:
        """Set (or move) ``robot``'s fixed pose ``(x, y, yaw)`` (m, m, rad) or :class:`Pose2D`."""
        self._poses[str(robot)] = _as_pose2d(pose, "pose")

    def get(self, robot: str) -> StampedPose:
        try:
            return StampedPose(self._poses[robot], None, 0.0)
        except KeyError:
            raise PoseUnavailableError(f"no pose for robot {robot!r} (known: {sorted(self._poses)})") from None


class SimPoseSource(PoseSource):
    """Simulated localisation: each robot's true pose plus zero-mean Gaussian noise.

    ``robots`` maps names to objects with ``pose_array()`` and ``time`` (a
    :class:`~gazesel.hw.twin.SimRobot`). ``noise_xy`` (m) and ``noise_yaw`` (rad) are
    standard deviations; ``seed`` makes the noise reproducible. ``stamp`` is the robot's
    simulated time, and a pose is never stale (the truth is always current).
    """

    def __init__(self, robots: Mapping[str, Any], noise_xy: float = 0.0, noise_yaw: float = 0.0,
                 seed: int | None = None) -> None:
        if not isinstance(robots, Mapping):
            raise TypeError(f"robots: expected a mapping name -> SimRobot, got {type(robots).__name__}")
        for name, r in robots.items():
            if not hasattr(r, "pose_array"):
                raise TypeError(f"robots[{name!r}]: expected a SimRobot (with pose_array()), got {type(r).__name__}")
        self._robots = dict(robots)
        self.noise_xy = check_number(noise_xy, "noise_xy", allow_zero=True, unit="metres")
        self.noise_yaw = check_number(noise_yaw, "noise_yaw", allow_zero=True, unit="radians")
        self._rng = np.random.default_rng(seed)

    def get(self, robot: str) -> StampedPose:
        try:
            r = self._robots[robot]
        except KeyError:
            raise PoseUnavailableError(f"no simulated robot {robot!r} (known: {sorted(self._robots)})") from None
        p = np.asarray(r.pose_array(), dtype=np.float64)
        noise = self._rng.normal(0.0, 1.0, 3) * np.array([self.noise_xy, self.noise_xy, self.noise_yaw])
        x, y, yaw = p + noise
        yaw = float(wrap_angle(yaw))
        return StampedPose(Pose2D(float(x), float(y), yaw), float(getattr(r, "time", 0.0)), 0.0)
