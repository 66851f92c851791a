"""The paper's plane geometry (Eqs 1-3, 5-7), vectorised over leading axes.

Conventions (ROS REP-103, see ``docs/conventions.md``):

* a pose is an array of shape ``(..., 3)`` = ``(x, y, yaw)``: metres and radians in the
  world frame, x forward, y left, yaw counter-clockwise from +x;
* a *face* pose's yaw is the direction the face looks (its gaze, projected on the ground);
* every returned angle is wrapped to ``(-pi, pi]``, the radian form of the paper's
  "-179 to 180 degrees" (Eq 6).

Broadcasting: every function broadcasts the *leading* axes of its arguments with numpy's
rules (the last axis is the coordinate axis and is not broadcast). Faces of shape
``(F, 1, 3)`` against robots of shape ``(1, R, 3)`` therefore give ``(F, R)`` results.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ._validate import as_real_array, check_finite, check_point, check_pose

__all__ = [
    "Pose2D",
    "wrap_angle",
    "face_world_pose",
    "gaze_offset",
    "bearing",
    "relative_position",
]

_TWO_PI = 2.0 * np.pi


def _angles(value: Any, name: str) -> NDArray[np.float64]:
    return check_finite(as_real_array(value, name), name)


def _out(arr: NDArray[np.float64]) -> Any:
    """0-d results come back as numpy float64 scalars (a ``float`` subclass)."""
    return arr[()] if arr.ndim == 0 else arr


def _leading(**shapes: tuple[int, ...]) -> tuple[int, ...]:
    """The broadcast of the arguments' leading shapes, or a ``ValueError`` naming them.

    numpy's own message ("operands could not be broadcast together with shapes (3,) (2,)")
    names neither the arguments nor the fact that the last (coordinate) axis is excluded.
    """
    try:
        return np.broadcast_shapes(*shapes.values())
    except ValueError:
        given = ", ".join(f"{k} {v}" for k, v in shapes.items())
        raise ValueError(f"{', '.join(shapes)}: leading shapes do not broadcast: {given} "
                         "(the last axis is the coordinate axis and is not broadcast)") from None


def _wrap(a: NDArray[np.float64]) -> NDArray[np.float64]:
    """Wrap a fresh float64 array to ``(-pi, pi]`` *in place* and return it.

    Only the values outside the interval are touched (the inside ones stay bit-for-bit);
    those become ``pi - ((pi - a) mod 2 pi)``. Callers own *a* (never a user's array).
    """
    outside = ~((a > -np.pi) & (a <= np.pi))
    if outside.any():
        out = np.pi - np.mod(np.pi - a[outside], _TWO_PI)
        # np.mod can round a tiny negative remainder up to 2*pi, which would land on -pi.
        out[out <= -np.pi] = np.pi
        a[outside] = out
    return a


def wrap_angle(a: Any) -> Any:
    """Wrap angles (radians) to ``(-pi, pi]``, for any number of turns (Eq 6).

    ``-pi`` maps to ``pi``; values already inside the interval are returned unchanged
    (bit for bit), the others become ``pi - ((pi - a) mod 2 pi)``, exact but for rounding
    ``pi - a`` and the period being float(2 pi) (``k`` turns out: at most ``k * 2.5e-16``
    rad). A scalar gives a ``numpy.float64`` (a ``float``), an array a new float64 array of
    the same shape; the input is never modified. Raises ``ValueError`` on NaN or inf,
    ``TypeError`` on anything that is not real numbers.
    """
    if isinstance(a, float) and -math.pi < a <= math.pi:  # the common scalar case, fast
        return np.float64(a)
    if isinstance(a, float) and math.isfinite(a):
        w = math.pi - (math.pi - a) % _TWO_PI  # Python's float % is numpy's np.mod
        return np.float64(math.pi if w <= -math.pi else w)
    return _out(_wrap(_angles(a, "a")))


def face_world_pose(robot_pose: Any, dx: Any, dy: Any, theta: Any) -> NDArray[np.float64]:
    """World pose ``(x1, y1, yaw1)`` of a face seen by a robot (Eqs 1-3).

    ``robot_pose`` is ``(..., 3)``; ``dx``, ``dy`` (metres) are the face's position in the
    robot frame and ``theta`` (radians) the angle from the face-to-robot direction to the
    face's gaze (positive counter-clockwise, as in Fig. 7). Leading axes broadcast; the
    result has shape ``broadcast(...) + (3,)``. A face at the robot origin (``dx = dy = 0``)
    has no defined direction to the robot and is rejected.
    """
    p = check_pose(robot_pose, "robot_pose")
    dx = _angles(dx, "dx")
    dy = _angles(dy, "dy")
    theta = _angles(theta, "theta")
    _leading(robot_pose=p.shape[:-1], dx=dx.shape, dy=dy.shape, theta=theta.shape)
    if np.any((dx == 0.0) & (dy == 0.0)):
        raise ValueError("dx, dy: a face at the robot origin (0, 0) has no direction to the robot")
    x0, y0, yaw0 = p[..., 0], p[..., 1], p[..., 2]
    c, s = np.cos(yaw0), np.sin(yaw0)
    x1 = x0 + dx * c - dy * s  # Eq 1
    y1 = y0 + dx * s + dy * c  # Eq 2
    yaw1 = _wrap(np.asarray(yaw0 + theta + np.arctan2(dy, dx) + np.pi))  # Eq 3
    x1, y1, yaw1 = np.broadcast_arrays(x1, y1, yaw1)
    return np.stack([x1, y1, yaw1], axis=-1)


def gaze_offset(face_pose: Any, robot_pose: Any) -> Any:
    """Angle ``theta`` (radians) from a face's direction to a robot to its gaze (Eqs 5-6).

    ``theta = wrap(yaw1 - atan2(y0 - y1, x0 - x1))``: zero when the face looks straight at
    the robot, positive when its gaze is counter-clockwise of the face-to-robot ray.
    ``face_pose`` and ``robot_pose`` are ``(..., 3)``; their leading axes broadcast, so
    faces ``(F, 1, 3)`` against robots ``(1, R, 3)`` give ``(F, R)``. A face exactly at a
    robot's position has no direction to it and is rejected.
    """
    f = check_pose(face_pose, "face_pose")
    r = check_pose(robot_pose, "robot_pose")
    _leading(face_pose=f.shape[:-1], robot_pose=r.shape[:-1])
    ddx = r[..., 0] - f[..., 0]
    ddy = r[..., 1] - f[..., 1]
    if np.any((ddx == 0.0) & (ddy == 0.0)):
        raise ValueError("face_pose, robot_pose: a face exactly at a robot's position has no direction to it")
    theta = f[..., 2] - np.arctan2(ddy, ddx)  # Eq 5
    return _out(_wrap(np.asarray(theta)))  # Eq 6


def bearing(robot_pose: Any, point: Any) -> Any:
    """Angle ``alpha`` (radians) from a robot's heading to a world point (Eq 7).

    ``alpha = wrap(atan2(y1 - y0, x1 - x0) - yaw0)``; positive means the point is to the
    robot's left (turn counter-clockwise). ``point`` is ``(..., 2)`` or a pose ``(..., 3)``
    whose yaw is ignored; leading axes broadcast. A point at the robot's own position has no
    bearing and is rejected.
    """
    r = check_pose(robot_pose, "robot_pose")
    q = check_point(point, "point")
    _leading(robot_pose=r.shape[:-1], point=q.shape[:-1])
    ddx = q[..., 0] - r[..., 0]
    ddy = q[..., 1] - r[..., 1]
    if np.any((ddx == 0.0) & (ddy == 0.0)):
        raise ValueError("robot_pose, point: a point at the robot's own position has no bearing")
    return _out(_wrap(np.asarray(np.arctan2(ddy, ddx) - r[..., 2])))  # Eq 7


def relative_position(robot_pose: Any, point: Any) -> tuple[Any, Any]:
    """``(dx, dy)`` of a world point in the robot frame: the inverse of Eqs 1-2.

    ``point`` is ``(..., 2)`` or a pose ``(..., 3)`` whose yaw is ignored; leading axes
    broadcast. Returns a tuple of two arrays (or scalars) of the broadcast shape.
    """
    r = check_pose(robot_pose, "robot_pose")
    q = check_point(point, "point")
    _leading(robot_pose=r.shape[:-1], point=q.shape[:-1])
    ex = q[..., 0] - r[..., 0]
    ey = q[..., 1] - r[..., 1]
    c, s = np.cos(r[..., 2]), np.sin(r[..., 2])
    dx = np.asarray(ex * c + ey * s)
    dy = np.asarray(-ex * s + ey * c)
    return _out(dx), _out(dy)


@dataclass(frozen=True)
class Pose2D:
    """A single ground-plane pose, for readability: ``x``, ``y`` in metres, ``yaw`` in radians.

    Every function of this module also takes plain ``(..., 3)`` arrays; ``Pose2D`` converts
    to one with ``np.asarray(pose)``.
    """

    x: float
    y: float
    yaw: float

    def __post_init__(self) -> None:
        arr = check_pose([self.x, self.y, self.yaw], "Pose2D")
        object.__setattr__(self, "x", float(arr[0]))
        object.__setattr__(self, "y", float(arr[1]))
        object.__setattr__(self, "yaw", float(arr[2]))

    @classmethod
    def from_degrees(cls, x: float, y: float, yaw_deg: float) -> Pose2D:
        """A pose whose yaw is given in degrees (the unit is in the name)."""
        return cls(x, y, float(np.deg2rad(yaw_deg)))

    @classmethod
    def from_array(cls, pose: Any) -> Pose2D:
        arr = check_pose(pose, "pose")
        if arr.shape != (3,):
            raise ValueError(f"pose: expected one pose of shape (3,), got shape {arr.shape}")
        return cls(float(arr[0]), float(arr[1]), float(arr[2]))

    def as_array(self) -> NDArray[np.float64]:
        return np.array([self.x, self.y, self.yaw], dtype=np.float64)

    def __array__(self, dtype: Any = None, copy: Any = None) -> NDArray[Any]:
        arr = self.as_array()
        return arr if dtype is None else arr.astype(dtype)

    def __iter__(self) -> Iterator[float]:
        return iter((self.x, self.y, self.yaw))
