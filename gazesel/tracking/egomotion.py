"""Where tracked faces appear after the robot's own turn (ego-motion, before association).

A robot that turns moves every face across its image by the turn, faster than a face
moves by itself: at 1.5 rad/s and 10 fps a face shifts by about a tenth of a 60 degree
image per frame, past the tracker's search area. :func:`turn_boxes` maps the tracks'
boxes through the camera's pinhole model to where the faces will be after a yaw change, for
:meth:`gazesel.tracking.FaceTracker.move_boxes` (:attr:`TrackerConfig.ego_motion`).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._validate import check_number

__all__ = ["turn_boxes"]

_MAX_BEARING = math.radians(85.0)


def turn_boxes(boxes: Any, dyaw: float, *, focal: float, centre: float) -> NDArray[np.float64]:
    """Boxes ``(n, 4)`` ``xyxy`` (pixels) after the camera turns by ``dyaw`` (rad, REP-103: positive left).

    The camera is a pinhole looking along the robot's x axis, ``u = centre - focal *
    tan(bearing)`` with ``focal`` and ``centre`` (the principal point's column) in pixels.
    Each box centre's bearing decreases by ``dyaw``, its size scales with the change of the
    face's forward distance (the cosine of the bearing), and a box whose new bearing would
    be beyond 85 degrees keeps its place. Rows (``v``) are unchanged. Returns a new array.
    """
    b = np.array(boxes, dtype=np.float64, copy=True).reshape(-1, 4)
    d = float(dyaw)
    if not math.isfinite(d):
        raise ValueError(f"dyaw: expected a finite angle in radians, got {dyaw!r}")
    f = check_number(focal, "focal")
    c = float(centre)
    if not math.isfinite(c):
        raise ValueError(f"centre: expected a finite column in pixels, got {centre!r}")
    if b.shape[0] == 0 or d == 0.0:
        return b
    cu, cv = (b[:, 0] + b[:, 2]) * 0.5, (b[:, 1] + b[:, 3]) * 0.5
    hw, hh = (b[:, 2] - b[:, 0]) * 0.5, (b[:, 3] - b[:, 1]) * 0.5
    brg = np.arctan((c - cu) / f)
    new = brg - d
    ok = np.abs(new) < _MAX_BEARING
    scale = np.where(ok, np.cos(brg) / np.cos(np.where(ok, new, 0.0)), 1.0)
    u = np.where(ok, c - f * np.tan(np.where(ok, new, 0.0)), cu)
    return np.column_stack([u - hw * scale, cv - hh * scale, u + hw * scale, cv + hh * scale])
