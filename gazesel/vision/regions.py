"""Searching a region of a frame: cut a box's surroundings out, resize, detect, map the faces back.

One function, :func:`detect_in_region`, serves both searches of following
(:mod:`gazesel.vision.follow`): a track's re-detection region and the refit's check that a
face is where its landmarks say.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["detect_in_region", "region_about", "nms"]


def region_about(box: Any, scale: float, shape: tuple[int, ...]) -> tuple[int, int, int, int]:
    """``(x0, y0, x1, y1)`` integer pixels of ``box`` scaled by ``scale`` about its centre, clipped
    to an image of ``shape`` ``(H, W, ...)``."""
    h, w = shape[:2]
    x0, y0, x1, y1 = box
    cx, cy, hw, hh = (x0 + x1) / 2, (y0 + y1) / 2, (x1 - x0) * scale / 2, (y1 - y0) * scale / 2
    rx0, ry0 = max(int(math.floor(cx - hw)), 0), max(int(math.floor(cy - hh)), 0)
    rx1, ry1 = min(int(math.ceil(cx + hw)), w), min(int(math.ceil(cy + hh)), h)
    return rx0, ry0, rx1, ry1


def detect_in_region(detector: Any, image: NDArray[np.uint8], rgb: NDArray[np.uint8] | None, box: Any,
                     scale: float, factor: float, cv2: Any, min_side: int = 2
                     ) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
    """The faces ``detector`` finds in the region of ``box`` scaled by ``scale`` (:func:`region_about`),
    resized by ``factor`` first (not when within 0.1% of 1): ``(xyxy (n, 4), scores (n,))`` in the
    frame's pixels, or ``None`` when the region is narrower or lower than ``min_side`` pixels.

    The region is cut from ``rgb`` when it is given and the detector has ``detect_rgb``, else
    from the BGR ``image``."""
    rx0, ry0, rx1, ry1 = region_about(box, scale, image.shape)
    if rx1 - rx0 < min_side or ry1 - ry0 < min_side:
        return None
    use_rgb = rgb is not None and hasattr(detector, "detect_rgb")
    region = (rgb if rgb is not None and use_rgb else image)[ry0:ry1, rx0:rx1]
    if abs(factor - 1.0) > 1e-3:
        size = (max(1, int(round(region.shape[1] * factor))), max(1, int(round(region.shape[0] * factor))))
        region = cv2.resize(region, size, interpolation=cv2.INTER_AREA if factor < 1 else cv2.INTER_LINEAR)
        fx, fy = size[0] / (rx1 - rx0), size[1] / (ry1 - ry0)
    else:
        region = np.ascontiguousarray(region)
        fx = fy = 1.0
    found = detector.detect_rgb(region) if use_rgb else detector.detect(region)
    xyxy = np.array(found.xyxy, dtype=np.float64).reshape(-1, 4)
    if xyxy.shape[0]:
        xyxy = xyxy / np.array([fx, fy, fx, fy]) + np.array([rx0, ry0, rx0, ry0])
    return xyxy, np.asarray(found.scores, dtype=np.float64).reshape(-1)


def nms(xyxy: NDArray[np.float64], scores: NDArray[np.float64], iou: float) -> NDArray[np.int64]:
    """Indices kept by greedy non-maximum suppression (highest score first), in ascending order."""
    if xyxy.shape[0] <= 1:
        return np.arange(xyxy.shape[0])
    from .detect import box_iou

    order = np.argsort(-scores, kind="stable")
    ious = box_iou(xyxy, xyxy)
    keep: list[int] = []
    for i in order.tolist():
        if all(ious[i, j] <= iou for j in keep):
            keep.append(i)
    return np.array(sorted(keep), dtype=np.int64)
