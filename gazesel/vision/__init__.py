"""Perception: faces, landmarks, head pose and identities from OpenCV camera frames.

Paper sections III-A and III-B as small pluggable backends. Images are OpenCV's
``(H, W, 3) uint8 BGR``; pixels are x right, y down. Importing this package loads neither
dlib nor OpenCV: models load from the ``face-recognition-models`` package when a backend
object is built (``pip install "gazesel[vision]"``).

- :mod:`~gazesel.vision.camera`: :class:`PinholeCamera` (intrinsics, distortion, OpenCV
  calibration files, ``from_fov``);
- :mod:`~gazesel.vision.detect`: :class:`Detections`, :class:`FaceDetector`,
  :class:`HogFaceDetector` (default), :class:`CnnFaceDetector`;
- :mod:`~gazesel.vision.landmarks`: :class:`LandmarkDetector` (dlib 68 points) and the
  paper's 8 points (:func:`paper_points`);
- :mod:`~gazesel.vision.headpose`: :class:`HeadPoseEstimator` -> :class:`HeadPose`
  (rotation, translation, yaw/pitch/roll, robot-frame ``dx, dy`` and θ);
- :mod:`~gazesel.vision.identity`: :class:`FaceEmbedder`, :class:`IdentityGallery`,
  :class:`IdentityMatch` (loaded lazily on first use);
- :mod:`~gazesel.vision.pipeline`: :class:`Perception` composes all of them with the
  face tracker into per-frame :class:`PerceptionFrame` values (:class:`TrackedFace` per face),
  configured by a :class:`PerceptionConfig` (the method's choices) and run as a
  :class:`PerceptionRuntime` says (worker processes or in process); its parts are
  :mod:`~gazesel.vision.scheduler` (where the search and the embeddings run),
  :mod:`~gazesel.vision.follow` (following faces between searches) and
  :mod:`~gazesel.vision.observe` (identity observations) (loaded lazily on first use);
- :mod:`~gazesel.vision.still`: :func:`faces_in_image`, the faces of one photo with their head
  poses and identities, without a tracker (loaded lazily on first use);
- :mod:`~gazesel.vision.capture`: :class:`CaptureFrames`, the frames of a camera or a video file
  (OpenCV, opened on use).
"""

from __future__ import annotations

from typing import Any

from .camera import PinholeCamera
from .detect import CnnFaceDetector, Detections, FaceDetector, HogFaceDetector, box_iou
from .headpose import (
    DEFAULT_MODEL,
    GAZR_MODEL,
    HEAD_MODELS,
    MEAN_FACE_MODEL,
    SFM_FACE_MODEL,
    HeadModel,
    HeadPose,
    HeadPoseEstimator,
    HeadPoseFailure,
    euler_from_rotation,
    line_of_sight_rotation,
    rotation_from_euler,
)
from .landmarks import PAPER_POINTS, LandmarkDetector, normalized_mean_error, paper_points

_LAZY = {
    "FaceEmbedder": "identity",
    "IdentityGallery": "identity",
    "IdentityMatch": "identity",
    "Perception": "pipeline",
    "PerceptionConfig": "config",
    "PerceptionFrame": "results",
    "PerceptionRuntime": "runtime",
    "TrackedFace": "results",
    "FaceInImage": "still",
    "faces_in_image": "still",
    "CaptureFrames": "capture",
}

__all__ = [
    "PinholeCamera",
    "Detections",
    "FaceDetector",
    "HogFaceDetector",
    "CnnFaceDetector",
    "box_iou",
    "LandmarkDetector",
    "PAPER_POINTS",
    "paper_points",
    "normalized_mean_error",
    "HeadModel",
    "HeadPose",
    "HeadPoseFailure",
    "HeadPoseEstimator",
    "GAZR_MODEL",
    "MEAN_FACE_MODEL",
    "SFM_FACE_MODEL",
    "HEAD_MODELS",
    "DEFAULT_MODEL",
    "euler_from_rotation",
    "line_of_sight_rotation",
    "rotation_from_euler",
    *sorted(_LAZY),
]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(f"{__name__}.{_LAZY[name]}"), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
