"""Annotated frames: face boxes, names and head axes drawn on a copy of the image.

The head axes are the head frame's x (forward, red), y (the person's left, green) and
z (up, blue) projected from the sellion under the estimated pose (OpenCV colours are BGR).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .detect import Detections, check_image
from .headpose import HeadPose, HeadPoseEstimator

__all__ = ["draw_faces"]

_AXIS_COLOURS = ((0, 0, 255), (0, 200, 0), (255, 0, 0))  # x forward red, y left green, z up blue


def draw_faces(
    image: Any,
    detections: Detections,
    labels: Sequence[str] | None = None,
    poses: Sequence[HeadPose | Any] | None = None,
    estimator: HeadPoseEstimator | None = None,
    axis_mm: float = 80.0,
) -> NDArray[np.uint8]:
    """A copy of ``image`` (BGR) with each face's box and label, and its head axes when
    ``poses[i]`` is a successful :class:`HeadPose` and ``estimator`` (which projects) is given."""
    from ._models import import_cv2

    cv2 = import_cv2()
    out = check_image(image).copy()
    if not isinstance(detections, Detections):
        raise TypeError(f"detections: expected Detections, got {type(detections).__name__}")
    n = len(detections)
    for name, seq in (("labels", labels), ("poses", poses)):
        if seq is not None and len(seq) != n:
            raise ValueError(f"{name}: expected {n} entries (one per detection), got {len(seq)}")
    scale = max(out.shape[:2]) / 640.0
    thick = max(1, int(round(2 * scale)))
    for i in range(n):
        x0, y0, x1, y1 = (int(round(v)) for v in detections.xyxy[i])
        cv2.rectangle(out, (x0, y0), (x1 - 1, y1 - 1), (0, 255, 255), thick)
        if labels is not None and labels[i]:
            cv2.putText(out, str(labels[i]), (x0, max(y0 - 4 * thick, 10)), cv2.FONT_HERSHEY_SIMPLEX,
                        0.5 * scale, (0, 255, 255), thick, cv2.LINE_AA)
        pose = poses[i] if poses is not None else None
        if pose and estimator is not None:
            pts = np.array([[0.0, 0, 0], [axis_mm, 0, 0], [0, axis_mm, 0], [0, 0, axis_mm]])
            px = estimator.project(pose, pts)
            if np.all(np.isfinite(px)) and np.all(np.abs(px) < 1e6):
                o = tuple(int(round(v)) for v in px[0])
                for k in range(3):
                    cv2.line(out, o, tuple(int(round(v)) for v in px[k + 1]), _AXIS_COLOURS[k], thick, cv2.LINE_AA)
    return out
