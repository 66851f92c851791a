"""Annotation drawing: boxes, labels and head axes on a copy of the frame."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gazesel.vision import Detections, HeadPoseEstimator, PinholeCamera, rotation_from_euler
from gazesel.vision.draw import draw_faces
from gazesel.vision.headpose import MEAN_FACE_MODEL, HeadPoseFailure

pytest.importorskip("cv2")  # draw_faces imports OpenCV when it draws


def _pose(est, t):
    px = est.camera.project((MEAN_FACE_MODEL.points / 1000) @ rotation_from_euler(0.8, 0, 0).T + t)
    lm = np.zeros((68, 2))
    for i, row in enumerate(MEAN_FACE_MODEL.weights):
        lm[np.flatnonzero(row)] = px[i]
    return est.estimate(lm)


def test_draws_boxes_labels_and_axes_on_a_copy():
    cam = PinholeCamera.from_fov(320, 240, math.radians(60))
    est = HeadPoseEstimator(cam)
    pose = _pose(est, np.array([0.0, 0.0, 1.0]))
    img = np.zeros((240, 320, 3), np.uint8)
    dets = Detections(np.array([[130.0, 90, 190, 150], [10, 10, 40, 40]]), np.array([1.0, 0.5]))
    out = draw_faces(img, dets, ["alice", ""], [pose, HeadPoseFailure("x")], est)
    assert not img.any()  # the caller's frame is untouched
    assert out.shape == img.shape and out.dtype == np.uint8
    assert (out[90, 130:190] > 0).any() and (out[10, 10:40] > 0).any()  # both boxes
    red = (out[:, :, 2] > 200) & (out[:, :, 0] < 50) & (out[:, :, 1] < 50)
    assert red.sum() > 10  # the forward axis (red) of the face with a pose
    no_axes = draw_faces(img, dets, ["alice", ""], None, est)
    assert ((no_axes[:, :, 2] > 200) & (no_axes[:, :, 0] < 50) & (no_axes[:, :, 1] < 50)).sum() == 0


def test_checks_lengths_and_types():
    img = np.zeros((20, 20, 3), np.uint8)
    with pytest.raises(ValueError, match="labels: expected 1 entries"):
        draw_faces(img, Detections(np.array([[0.0, 0, 5, 5]]), np.array([1.0])), ["a", "b"])
    with pytest.raises(TypeError, match="detections: expected Detections"):
        draw_faces(img, [[0, 0, 5, 5]])  # type: ignore[arg-type]  # the wrong type is the point of the test
