"""Faces in one still image: box, landmarks, head pose and identity, without a tracker.

:func:`faces_in_image` is what ``gazesel faces`` does for each photo. A
:class:`~gazesel.vision.pipeline.Perception` is for frame sequences: its tracker confirms and
names a face only after several frames, so one frame gives no identity.
"""

from __future__ import annotations

import math
from collections.abc import Hashable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["FaceInImage", "faces_in_image", "DEFAULT_HFOV_DEG", "default_detector"]

DEFAULT_HFOV_DEG = 60.0
"""The horizontal field of view (degrees) assumed for an image when no camera is given (a typical webcam)."""


@dataclass(frozen=True, eq=False)
class FaceInImage:
    """One face found in a still image.

    ``box`` ``(x0, y0, x1, y1)`` pixels and ``score`` the detector's; ``landmarks`` its 68
    points ``(68, 2)``; ``head_pose`` a :class:`~gazesel.vision.HeadPose` (``dx``, ``dy``,
    ``theta``, yaw/pitch/roll, distance) or a :class:`~gazesel.vision.HeadPoseFailure` (false
    in a boolean test); ``match`` the gallery's :class:`~gazesel.vision.IdentityMatch`
    (``None`` without a gallery).
    """

    box: NDArray[np.float64]
    score: float
    landmarks: NDArray[np.float64]
    head_pose: Any
    match: Any = None

    @property
    def identity(self) -> Hashable | None:
        """The matched gallery name, ``None`` for unknown or without a gallery."""
        return None if self.match is None else self.match.identity

    @property
    def confidence(self) -> float | None:
        """The confidence of the match's outcome (see :class:`~gazesel.vision.IdentityMatch`),
        ``None`` without a gallery."""
        return None if self.match is None else float(self.match.confidence)

    def to_json(self) -> dict[str, Any]:
        """The ``gazesel faces --json`` form: box, identity, confidence, yaw/pitch/roll/theta in
        degrees, distance and the robot-frame ``dx_m``/``dy_m`` (``None`` where there is none)."""
        pose = self.head_pose
        return {
            "box": [round(float(v), 1) for v in self.box],
            "identity": self.identity,
            "confidence": None if self.match is None else round(float(self.match.confidence), 3),
            "yaw_deg": round(math.degrees(pose.yaw), 2) if pose else None,
            "pitch_deg": round(math.degrees(pose.pitch), 2) if pose else None,
            "roll_deg": round(math.degrees(pose.roll), 2) if pose else None,
            "theta_deg": round(math.degrees(pose.theta), 2) if pose else None,
            "distance_m": round(pose.distance, 3) if pose else None,
            # the face in the robot frame (REP-103; camera at the robot origin along +x):
            # with theta, what a robot feeds to Eqs 1-3 (gazesel.face_world_pose)
            "dx_m": round(pose.dx, 3) if pose else None,
            "dy_m": round(pose.dy, 3) if pose else None,
        }


def default_detector(image: Any) -> Any:
    """The HOG detector ``gazesel faces`` uses for ``image``: upsampled once below 1000 px (its
    longer side), not at all above (such photos already show small faces at 40 px or more)."""
    from .detect import HogFaceDetector

    return HogFaceDetector(0 if max(image.shape[:2]) >= 1000 else 1)


def faces_in_image(image: Any, camera: Any = None, gallery: Any = None, *, detector: Any = None,
                   landmarks: Any = None, headpose: Any = None, embedder: Any = None) -> tuple[FaceInImage, ...]:
    """The faces of one BGR image ``(H, W, 3) uint8``: detected, their 68 landmarks, head pose
    and, with ``gallery`` (an :class:`~gazesel.vision.IdentityGallery`), identity.

    ``camera``: the :class:`~gazesel.vision.PinholeCamera` that took it (default: one with a
    :data:`DEFAULT_HFOV_DEG` horizontal field of view for the image's size; distances and theta
    depend on it). The components default to dlib's: ``detector`` (:func:`default_detector`),
    ``landmarks`` (:class:`~gazesel.vision.LandmarkDetector`), ``headpose``
    (:class:`~gazesel.vision.HeadPoseEstimator` of ``camera``, ignoring ``camera`` when given)
    and ``embedder`` (:class:`~gazesel.vision.FaceEmbedder`, only with a gallery; faces are
    aligned by its own 5 points, as the gallery was enrolled). Pass them to reuse their loaded
    models over many images. The faces come in the detector's order.
    """
    from .detect import check_image

    img = check_image(image)
    if headpose is None:
        from .camera import PinholeCamera
        from .headpose import HeadPoseEstimator

        if camera is None:
            h, w = img.shape[:2]
            camera = PinholeCamera.from_fov(w, h, math.radians(DEFAULT_HFOV_DEG))
        headpose = HeadPoseEstimator(camera)
    if landmarks is None:
        from .landmarks import LandmarkDetector

        landmarks = LandmarkDetector()
    dets = (default_detector(img) if detector is None else detector).detect(img)
    boxes = np.array(dets.xyxy, dtype=np.float64).reshape(-1, 4)
    scores = np.asarray(dets.scores, dtype=np.float64).reshape(-1)
    if not boxes.shape[0]:
        return ()
    points = np.asarray(landmarks.locate(img, dets), dtype=np.float64).reshape(-1, 68, 2)
    matches: list[Any] = [None] * boxes.shape[0]
    if gallery is not None:
        if embedder is None:
            from .identity import FaceEmbedder

            embedder = FaceEmbedder()
        matches = list(gallery.identify(embedder.embed(img, boxes)))
    return tuple(FaceInImage(box=boxes[i], score=float(scores[i]), landmarks=points[i],
                             head_pose=headpose.estimate(points[i]), match=matches[i]) for i in range(boxes.shape[0]))
