"""Head pose: the 6-DOF pose of a face from its landmarks, and what the paper needs of it.

A :class:`HeadPoseEstimator` solves the perspective-n-point problem between a 3-D head
model and the landmarks of one face (paper section III-B), with a solver that never
returns the mirror solution behind the camera (SQPnP, or ITERATIVE seeded with a frontal
pose or the previous pose of the track). Its result, :class:`HeadPose`, gives

* ``rotation`` (head -> camera) and ``translation`` (metres, of the model origin, the
  sellion) in the camera's optical frame (x right, y down, z forward);
* ``yaw``, ``pitch``, ``roll`` (radians) in the convention of head-pose benchmarks
  (AFLW2000, BIWI): yaw positive when the face turns toward the image's left, pitch
  positive head up, roll positive clockwise in the image; this was checked against the
  AFLW2000-3D labels (see ``docs/accuracy.md``). By default they are the rotation as seen
  along the line of sight to the face, as benchmark labels are (``angles="sight"``); the
  camera-frame angles are ``HeadPose.camera_angles``;
* ``dx``, ``dy`` (metres): the face in the robot frame (REP-103; the camera at the robot
  origin looking along +x unless ``robot_from_camera`` says otherwise);
* ``theta`` (radians): the angle from the face-to-robot direction to the head's forward
  axis in the ground plane, positive counter-clockwise (as ``gazesel.geometry`` takes it).
  ``theta_exact`` computes it from the pose directly; ``theta_paper`` as the paper does,
  re-centring the face in the image and solving again.

A failed estimate is a falsy :class:`HeadPoseFailure` with a ``reason``, never numbers.

Head models are in millimetres with the origin at the sellion and the head frame x
forward (out of the face), y to the person's left, z up.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._validate import as_real_array, check_finite, check_number, check_real
from ..geometry import wrap_angle
from .camera import PinholeCamera
from .landmarks import MIRROR_68, PAPER_POINT_INDICES, PAPER_POINTS, check_landmarks68

__all__ = [
    "HeadModel",
    "HeadPose",
    "HeadPoseFailure",
    "HeadPoseEstimator",
    "GAZR_MODEL",
    "MEAN_FACE_MODEL",
    "SFM_FACE_MODEL",
    "SFM_FACE_68",
    "SFM_FACE_INDICES",
    "SFM_PITCH_TILT_DEG",
    "tilt_head_up",
    "HEAD_MODELS",
    "DEFAULT_MODEL",
    "build_mean_face",
    "euler_from_rotation",
    "rotation_from_euler",
    "line_of_sight_rotation",
    "OPTICAL_TO_ROBOT",
]

# ---------------------------------------------------------------------------------------
# head models


@dataclass(frozen=True)
class HeadModel:
    """3-D model points (mm, head frame) and how to read each one from the 68 landmarks.

    ``points``: ``(k, 3)``; ``weights``: ``(k, 68)``, each row the convex combination of
    landmarks that gives the image of that model point (e.g. the stomion is the mean of
    62 and 66).
    """

    name: str
    points: NDArray[np.float64]
    weights: NDArray[np.float64]
    description: str = ""

    def __post_init__(self) -> None:
        p = check_finite(as_real_array(self.points, "points"), "points")
        w = check_finite(as_real_array(self.weights, "weights"), "weights")
        if p.ndim != 2 or p.shape[1] != 3 or p.shape[0] < 4:
            raise ValueError(f"points: expected shape (k, 3) with k >= 4, got {p.shape}")
        if w.shape != (p.shape[0], 68):
            raise ValueError(f"weights: expected shape ({p.shape[0]}, 68), got {w.shape}")
        if not np.allclose(w.sum(axis=1), 1.0) or np.any(w < 0):
            raise ValueError("weights: each row must be non-negative and sum to 1")
        p.setflags(write=False)
        w.setflags(write=False)
        object.__setattr__(self, "points", p)
        object.__setattr__(self, "weights", w)

    @classmethod
    def from_indices(cls, name: str, points: Any, indices: Any, description: str = "") -> HeadModel:
        """A model whose point ``i`` is the mean of the landmarks ``indices[i]`` (an int or a tuple)."""
        rows = []
        for idx in indices:
            idx = (idx,) if isinstance(idx, (int, np.integer)) else tuple(idx)
            row = np.zeros(68)
            row[list(idx)] = 1.0 / len(idx)
            rows.append(row)
        return cls(name, np.asarray(points, dtype=np.float64), np.array(rows), description)

    def __len__(self) -> int:
        return int(self.points.shape[0])

    def image_points(self, landmarks68: Any) -> NDArray[np.float64]:
        """``(..., k, 2)`` image points of this model from ``(..., 68, 2)`` landmarks."""
        return np.einsum("kl,...lc->...kc", self.weights, check_landmarks68(landmarks68))


_GAZR_POINTS = {  # attention-tracker / gazr head model, mm (issue 4, paper [7])
    "sellion": (0.0, 0.0, 0.0),
    "right_eye": (-20.0, -65.5, -5.0),
    "left_eye": (-20.0, 65.5, -5.0),
    "right_ear": (-100.0, -77.5, -6.0),
    "left_ear": (-100.0, 77.5, -6.0),
    "menton": (0.0, 0.0, -133.0),
    "nose": (21.0, 0.0, -48.0),
    "stomion": (10.0, 0.0, -75.0),
}

GAZR_MODEL = HeadModel.from_indices(
    "gazr8",
    [_GAZR_POINTS[n] for n in PAPER_POINTS],
    [PAPER_POINT_INDICES[n] for n in PAPER_POINTS],
    "the paper's 8 points against the attention-tracker (gazr) head model",
)
"""The paper's 8 landmarks against the attention-tracker (gazr) head model, mm."""

# Mean 3-D face, 68 points in mm (head frame, origin at the sellion 27), fitted by
# benchmarks/accuracy.py (``fit_mean_face``, printed by ``--write-model``) on the 26 faces of
# ../shared/data/aflw2000_subset that dlib detects and whose angles are all within 99 deg: for each,
# dlib's 68 landmarks (image plane) with the depth of the dataset's fitted 3-D landmarks
# (``pt3d_68``), rotated to frontal with the labelled pose; scaled to a 90 mm outer-eye-corner
# distance (adult biocular width), mirrored and averaged, then tilted 2 rounds about the head's
# left axis until the median pitch error on those faces (f = image width, pitch as seen along the
# line of sight, the estimator's default ``angles="sight"``) is zero. Its accuracy is measured
# held-out (the fit repeated without each test image): docs/accuracy.md, "Head pose".
_MEAN_FACE_68 = np.array([
    (-90.3, -74.0, -14.8),  # 0
    (-87.3, -73.1, -33.7),  # 1
    (-84.8, -70.3, -52.6),  # 2
    (-80.1, -66.2, -71.1),  # 3
    (-70.8, -59.4, -87.6),  # 4
    (-54.8, -48.4, -101.3),  # 5
    (-35.8, -34.4, -112.1),  # 6
    (-18.8, -18.5, -120.2),  # 7
    (-12.3, 0.0, -122.6),  # 8
    (-18.8, 18.5, -120.2),  # 9
    (-35.8, 34.4, -112.1),  # 10
    (-54.8, 48.4, -101.3),  # 11
    (-70.8, 59.4, -87.6),  # 12
    (-80.1, 66.2, -71.1),  # 13
    (-84.8, 70.3, -52.6),  # 14
    (-87.3, 73.1, -33.7),  # 15
    (-90.3, 74.0, -14.8),  # 16
    (-31.1, -60.0, 8.0),  # 17
    (-19.6, -50.7, 16.8),  # 18
    (-11.7, -38.3, 20.1),  # 19
    (-6.5, -25.5, 18.8),  # 20
    (-3.6, -13.7, 14.1),  # 21
    (-3.6, 13.7, 14.1),  # 22
    (-6.5, 25.5, 18.8),  # 23
    (-11.7, 38.3, 20.1),  # 24
    (-19.6, 50.7, 16.8),  # 25
    (-31.1, 60.0, 8.0),  # 26
    (0.0, 0.0, 0.0),  # 27
    (8.8, 0.0, -11.6),  # 28
    (18.2, 0.0, -23.0),  # 29
    (21.2, 0.0, -35.4),  # 30
    (0.2, -13.6, -47.5),  # 31
    (4.5, -7.2, -49.4),  # 32
    (6.5, -0.0, -51.2),  # 33
    (4.5, 7.2, -49.4),  # 34
    (0.2, 13.6, -47.5),  # 35
    (-24.0, -44.8, -4.9),  # 36
    (-16.4, -36.8, 1.1),  # 37
    (-16.0, -26.8, 1.1),  # 38
    (-18.1, -18.0, -5.9),  # 39
    (-15.9, -27.4, -7.7),  # 40
    (-18.2, -37.4, -7.9),  # 41
    (-18.1, 18.0, -5.9),  # 42
    (-16.0, 26.8, 1.1),  # 43
    (-16.4, 36.8, 1.1),  # 44
    (-24.0, 44.8, -4.9),  # 45
    (-18.2, 37.4, -7.9),  # 46
    (-15.9, 27.4, -7.7),  # 47
    (-12.9, -27.1, -73.2),  # 48
    (-0.8, -17.0, -67.6),  # 49
    (5.6, -7.1, -64.4),  # 50
    (6.4, 0.0, -66.1),  # 51
    (5.6, 7.1, -64.4),  # 52
    (-0.8, 17.0, -67.6),  # 53
    (-12.9, 27.1, -73.2),  # 54
    (-2.4, 17.1, -80.6),  # 55
    (2.7, 7.7, -84.1),  # 56
    (3.7, 0.0, -84.7),  # 57
    (2.7, -7.7, -84.1),  # 58
    (-2.4, -17.1, -80.6),  # 59
    (-12.1, -22.8, -73.6),  # 60
    (1.0, -7.3, -71.1),  # 61
    (2.8, 0.0, -71.6),  # 62
    (1.0, 7.3, -71.1),  # 63
    (-12.1, 22.8, -73.6),  # 64
    (1.4, 7.2, -74.1),  # 65
    (2.5, -0.0, -74.8),  # 66
    (1.4, -7.2, -74.1),  # 67
])

MEAN_FACE_INDICES = tuple(range(17, 48)) + (48, 54, 8)
"""The landmarks the mean-face model uses: brows, nose, eyes, mouth corners and menton. The
jaw line (which dlib puts on the visible silhouette, not on fixed points of the face) and the
inner lips (which move with speech) measured worse (docs/accuracy.md)."""


def build_mean_face(shapes: Any, eye_distance_mm: float = 90.0) -> NDArray[np.float64]:
    """Mean of frontal-aligned 3-D 68-point shapes ``(n, 68, 3)`` (head frame, any scale).

    Each shape is moved to its sellion (27) and scaled to ``eye_distance_mm`` between the
    outer eye corners 36 and 45; the mean of the shapes and of their left-right mirror
    images (y -> -y, points swapped by ``MIRROR_68``) is returned, ``(68, 3)`` mm.
    """
    s = check_finite(as_real_array(shapes, "shapes"), "shapes")
    if s.ndim != 3 or s.shape[1:] != (68, 3) or s.shape[0] < 1:
        raise ValueError(f"shapes: expected shape (n, 68, 3) with n >= 1, got {s.shape}")
    s = s - s[:, 27:28, :]
    scale = np.linalg.norm(s[:, 45] - s[:, 36], axis=-1)
    if np.any(scale <= 0):
        raise ValueError("shapes: the outer eye corners 36 and 45 coincide in some shape")
    s = s * (eye_distance_mm / scale)[:, None, None]
    mirrored = s[:, list(MIRROR_68), :] * np.array([1.0, -1.0, 1.0])
    return np.concatenate([s, mirrored]).mean(axis=0)


def mean_face_model(mean68: Any, name: str = "meanface", indices: Any = MEAN_FACE_INDICES) -> HeadModel:
    """A :class:`HeadModel` of the chosen landmarks of a mean face ``(68, 3)`` mm."""
    m = check_finite(as_real_array(mean68, "mean68"), "mean68")
    if m.shape != (68, 3):
        raise ValueError(f"mean68: expected shape (68, 3), got {m.shape}")
    idx = list(indices)
    return HeadModel.from_indices(name, m[idx], idx, f"{len(idx)} landmarks against a mean 3-D face")


MEAN_FACE_MODEL = mean_face_model(_MEAN_FACE_68)
"""Landmarks against the mean 3-D face fitted on AFLW2000-3D faces (see the comment above), mm."""

# Mean 3-D face "sfm68", 68 points in mm (head frame, origin at the sellion 27), made from
# INDEPENDENT data by benchmarks/fit_meanface.py (which prints this table): rigid structure from
# motion (Tomasi-Kanade factorisation, metric upgrade, robust alternating least squares under weak
# perspective) of the hand-re-annotated 2-D landmarks of AFLW2000-3D in
# ../shared/data/3ddfa/test.configs/AFLW2000-3D-Reannotated.pts68.npy, rows 64..1999 and their
# mirror images (rows 0..63, the images of aflw2000_subset that are scored or held back, are
# excluded; no pose label is used). Head frame by rule: y = the symmetric pairs' direction, x = the
# normal of the inner points' plane toward the nose, z = x cross y, the depth-reversed solution
# rejected by handedness; exactly symmetric; 90 mm between the outer eye corners 36 and 45.
_SFM_FACE_68 = np.array([
    (-72.0, -73.3, 5.3),  # 0
    (-72.9, -71.4, -14.6),  # 1
    (-74.4, -67.3, -33.2),  # 2
    (-76.0, -63.3, -50.2),  # 3
    (-74.0, -57.6, -69.2),  # 4
    (-66.0, -48.1, -85.4),  # 5
    (-54.4, -36.6, -97.1),  # 6
    (-42.0, -21.7, -107.7),  # 7
    (-36.6, 0.0, -114.2),  # 8
    (-42.0, 21.7, -107.7),  # 9
    (-54.4, 36.6, -97.1),  # 10
    (-66.0, 48.1, -85.4),  # 11
    (-74.0, 57.6, -69.2),  # 12
    (-76.0, 63.3, -50.2),  # 13
    (-74.4, 67.3, -33.2),  # 14
    (-72.9, 71.4, -14.6),  # 15
    (-72.0, 73.3, 5.3),  # 16
    (-26.5, -58.5, 20.2),  # 17
    (-14.6, -50.0, 25.8),  # 18
    (-6.9, -38.9, 27.0),  # 19
    (-2.4, -28.6, 25.2),  # 20
    (-0.4, -19.5, 22.1),  # 21
    (-0.4, 19.5, 22.1),  # 22
    (-2.4, 28.6, 25.2),  # 23
    (-6.9, 38.9, 27.0),  # 24
    (-14.6, 50.0, 25.8),  # 25
    (-26.5, 58.5, 20.2),  # 26
    (0.0, 0.0, 0.0),  # 27
    (6.8, 0.0, -14.0),  # 28
    (14.3, 0.0, -26.9),  # 29
    (15.1, 0.0, -37.9),  # 30
    (-6.9, -12.1, -44.4),  # 31
    (-3.0, -6.8, -45.7),  # 32
    (-1.4, 0.0, -47.4),  # 33
    (-3.0, 6.8, -45.7),  # 34
    (-6.9, 12.1, -44.4),  # 35
    (-21.6, -45.0, 4.0),  # 36
    (-14.1, -38.0, 7.4),  # 37
    (-13.8, -28.6, 7.2),  # 38
    (-16.2, -19.8, 2.1),  # 39
    (-14.8, -27.9, -0.2),  # 40
    (-16.8, -37.9, 0.0),  # 41
    (-16.2, 19.8, 2.1),  # 42
    (-13.8, 28.6, 7.2),  # 43
    (-14.1, 38.0, 7.4),  # 44
    (-21.6, 45.0, 4.0),  # 45
    (-16.8, 37.9, 0.0),  # 46
    (-14.8, 27.9, -0.2),  # 47
    (-24.0, -26.4, -67.6),  # 48
    (-10.8, -17.5, -63.0),  # 49
    (-3.8, -6.0, -59.6),  # 50
    (-3.3, 0.0, -60.7),  # 51
    (-3.8, 6.0, -59.6),  # 52
    (-10.8, 17.5, -63.0),  # 53
    (-24.0, 26.4, -67.6),  # 54
    (-15.9, 17.2, -75.6),  # 55
    (-12.0, 8.9, -79.9),  # 56
    (-11.0, 0.0, -80.8),  # 57
    (-12.0, -8.9, -79.9),  # 58
    (-15.9, -17.2, -75.6),  # 59
    (-23.5, -24.5, -67.4),  # 60
    (-9.7, -8.0, -66.0),  # 61
    (-7.8, 0.0, -65.8),  # 62
    (-9.7, 8.0, -66.0),  # 63
    (-23.5, 24.5, -67.4),  # 64
    (-11.7, 8.0, -71.2),  # 65
    (-10.6, 0.0, -72.0),  # 66
    (-11.7, -8.0, -71.2),  # 67
])

SFM_FACE_INDICES = tuple(range(17, 60)) + (8,)
"""The landmarks the "sfm68" model uses: brows, nose, eyes, outer lips and the menton; not the jaw
contour 0..16 (it slides over the face with yaw) nor the inner lips 60..67 (they move with speech)."""

SFM_PITCH_TILT_DEG = 12.3
"""The one calibrated constant of "sfm68": the face plane (the frame rule above) is not the frontal
direction of the AFLW2000-3D labels; the model is turned head-up by this angle about its left axis
(y), the median pitch error (2 rounds; pitch as seen along the line of sight, the default
``angles="sight"``) of the 26 detected faces of ../shared/data/aflw2000_subset with |yaw| <= 60 deg
at f = image width (``benchmarks/accuracy.py --write-model`` prints it). Its accuracy is reported
with this constant refitted leave-one-out (docs/accuracy.md, "Head pose")."""


def tilt_head_up(points_mm: Any, angle: float) -> NDArray[np.float64]:
    """Head-frame points ``(k, 3)`` turned head-up by ``angle`` (radians) about the left axis (y),
    about the sellion (the origin): a pose estimated against the result has ``angle`` less pitch."""
    p = check_finite(as_real_array(points_mm, "points_mm"), "points_mm")
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"points_mm: expected shape (k, 3), got {p.shape}")
    c, s = math.cos(angle), math.sin(angle)
    r = np.array([[c, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, c]])  # Ry(-angle)
    return p @ r.T


SFM_FACE_68 = tilt_head_up(_SFM_FACE_68, math.radians(SFM_PITCH_TILT_DEG))
"""The "sfm68" 68-point face as used (the fitted shape turned by :data:`SFM_PITCH_TILT_DEG`), mm."""
SFM_FACE_68.setflags(write=False)

SFM_FACE_MODEL = mean_face_model(SFM_FACE_68, name="sfm68", indices=SFM_FACE_INDICES)
"""Landmarks :data:`SFM_FACE_INDICES` against the "sfm68" face :data:`SFM_FACE_68`, mm."""

HEAD_MODELS = {"gazr8": GAZR_MODEL, "meanface": MEAN_FACE_MODEL, "sfm68": SFM_FACE_MODEL}
"""Built-in head models by name."""

DEFAULT_MODEL = "meanface"
"""The model with the lower measured error on real data (docs/accuracy.md, "Head pose")."""

# ---------------------------------------------------------------------------------------
# angles

# head frame (x fwd, y left, z up) <- benchmark head frame (x = person's left, y up, z fwd)
_G = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
# benchmark view frame (x right, y up, z toward the viewer) <- optical frame
_D = np.diag([1.0, -1.0, -1.0])

OPTICAL_TO_ROBOT = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
"""Rotation from the camera's optical frame (x right, y down, z forward) to REP-103
(x forward, y left, z up): the default ``robot_from_camera`` rotation."""


def euler_from_rotation(rotation: Any) -> tuple[float, float, float]:
    """``(yaw, pitch, roll)`` radians of a head->camera(optical) rotation, benchmark convention.

    With the view frame V (x right, y up, z toward the viewer) and the benchmark head frame
    H (x to the person's left, y up, z forward; H = V for a frontal face), the head's
    rotation in V is ``Rx(-pitch) Ry(-yaw) Rz(-roll)``: the AFLW2000-3D ``Pose_Para``
    convention (verified on its 3-D landmarks). Inverse of :func:`rotation_from_euler`.
    """
    r = check_finite(as_real_array(rotation, "rotation"), "rotation")
    if r.shape != (3, 3):
        raise ValueError(f"rotation: expected shape (3, 3), got {r.shape}")
    m = (_D @ r @ _G).T  # = Rz(roll) Ry(yaw) Rx(pitch)
    pitch = math.atan2(m[2, 1], m[2, 2])
    yaw = math.atan2(-m[2, 0], math.hypot(m[2, 1], m[2, 2]))
    roll = math.atan2(m[1, 0], m[0, 0])
    return yaw, pitch, roll


def rotation_from_euler(yaw: float, pitch: float, roll: float) -> NDArray[np.float64]:
    """The head->camera(optical) rotation of benchmark angles (radians); see :func:`euler_from_rotation`."""
    def rx(a: float) -> NDArray[np.float64]:
        c, s = math.cos(a), math.sin(a)
        return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])

    def ry(a: float) -> NDArray[np.float64]:
        c, s = math.cos(a), math.sin(a)
        return np.array([[c, 0, s], [0, 1.0, 0], [-s, 0, c]])

    def rz(a: float) -> NDArray[np.float64]:
        c, s = math.cos(a), math.sin(a)
        return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])

    yaw, pitch, roll = (check_real(v, name, unit="radians") for name, v in (("yaw", yaw), ("pitch", pitch),
                                                                            ("roll", roll)))
    r_view = rx(-pitch) @ ry(-yaw) @ rz(-roll)
    return _D @ r_view @ _G.T


def line_of_sight_rotation(rotation: Any, point: Any) -> NDArray[np.float64]:
    """A head->camera(optical) rotation re-expressed as seen along the line of sight to ``point``.

    ``point``: a point of the head in the optical frame (metres, any scale). The result is
    ``Q @ rotation`` with ``Q`` the smallest rotation taking the direction of ``point`` to the
    optical axis: the rotation a camera centred on the face would measure. Weak-perspective labels
    (AFLW2000-3D's ``Pose_Para``) are of this kind; for a face off the optical axis they differ from
    the camera-frame angles by the viewing angle (docs/accuracy.md, "Head pose").
    """
    r = check_finite(as_real_array(rotation, "rotation"), "rotation")
    if r.shape != (3, 3):
        raise ValueError(f"rotation: expected shape (3, 3), got {r.shape}")
    a = check_finite(as_real_array(point, "point"), "point")
    if a.shape != (3,) or a[2] <= 0:
        raise ValueError(f"point: expected a point (3,) in front of the camera (z > 0), got {a.tolist()}")
    a = a / np.linalg.norm(a)
    v = np.cross(a, [0.0, 0.0, 1.0])
    s, c = float(np.linalg.norm(v)), float(a[2])
    if s < 1e-15:
        return r.copy()
    vx = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    q = np.eye(3) + vx + vx @ vx * ((1.0 - c) / s**2)
    return q @ r


# ---------------------------------------------------------------------------------------
# results


class HeadPoseFailure:
    """A failed head-pose estimate: falsy, with a ``reason``; it carries no numbers."""

    __slots__ = ("reason",)

    def __init__(self, reason: str) -> None:
        self.reason = reason

    def __bool__(self) -> bool:
        return False

    def __getattr__(self, name: str) -> Any:
        raise AttributeError(f"a failed head-pose estimate has no {name!r} ({self.reason})")

    def __repr__(self) -> str:
        return f"HeadPoseFailure({self.reason!r})"


@dataclass(frozen=True)
class HeadPose:
    """A successful estimate (truthy). Angles in radians, lengths in metres.

    ``yaw``, ``pitch``, ``roll`` are of the kind ``angles`` names: ``"sight"``, the rotation as
    seen along ``line_of_sight`` (optical frame, metres: the centroid of the model points), or
    ``"camera"``, the rotation in the camera frame; :attr:`sight_angles` and
    :attr:`camera_angles` give both whichever was chosen. Signs follow head-pose benchmarks:
    yaw + = face turned toward the image's left, pitch + = head up, roll + = clockwise in
    the image.

    The fields the rest of gazesel uses:

    * ``dx``, ``dy`` (m): the face (the model origin, the sellion) in the *robot* frame
      (REP-103: x forward, y left), through the estimator's ``robot_from_camera``; the
      inputs of Eqs 1-2 (:func:`gazesel.geometry.face_world_pose`).
    * ``theta`` (rad, ``(-pi, pi]``): the paper's θ (Fig. 7), the angle in the ground plane
      from the face-to-robot direction to the head's forward axis, positive
      counter-clockwise seen from above, 0 = looking at the robot; the input of Eq 3.
      It is ``theta_exact`` (from the full pose and the face's position) or, with the
      estimator's ``theta="paper"``, ``theta_paper`` (the paper's re-centred solve; ``None``
      when that solve failed).
    * ``rotation`` (3x3, head -> optical frame; its first column is the head's forward axis,
      :attr:`forward`) and ``translation`` (m, the model origin in the optical frame,
      x right, y down, z forward); ``rvec`` is the same rotation as an OpenCV Rodrigues vector.
    * ``reprojection_error``: RMS distance (pixels) between the landmarks and the fitted
      model's projection; ``model``: the head model's name.
    """

    rotation: NDArray[np.float64]
    translation: NDArray[np.float64]
    yaw: float
    pitch: float
    roll: float
    dx: float
    dy: float
    theta: float
    theta_exact: float
    theta_paper: float | None
    reprojection_error: float
    model: str
    rvec: NDArray[np.float64] = field(repr=False, default_factory=lambda: np.zeros(3))
    angles: str = "camera"
    line_of_sight: NDArray[np.float64] | None = field(repr=False, default=None)

    @property
    def camera_angles(self) -> tuple[float, float, float]:
        """``(yaw, pitch, roll)`` radians of :attr:`rotation`, in the camera frame."""
        return euler_from_rotation(self.rotation)

    @property
    def sight_angles(self) -> tuple[float, float, float]:
        """``(yaw, pitch, roll)`` radians as seen along :attr:`line_of_sight` (see
        :func:`line_of_sight_rotation`); the camera-frame angles when no line of sight is known."""
        if self.line_of_sight is None:
            return self.camera_angles
        return euler_from_rotation(line_of_sight_rotation(self.rotation, self.line_of_sight))

    def __bool__(self) -> bool:
        return True

    @property
    def distance(self) -> float:
        """Distance from the camera to the model origin (sellion), metres."""
        return float(np.linalg.norm(self.translation))

    @property
    def yaw_deg(self) -> float:
        """``yaw`` in degrees (for display and reports; computations use radians)."""
        return math.degrees(self.yaw)

    @property
    def pitch_deg(self) -> float:
        """``pitch`` in degrees (for display and reports; computations use radians)."""
        return math.degrees(self.pitch)

    @property
    def roll_deg(self) -> float:
        """``roll`` in degrees (for display and reports; computations use radians)."""
        return math.degrees(self.roll)

    @property
    def theta_deg(self) -> float:
        """``theta`` in degrees (for display and reports; computations use radians)."""
        return math.degrees(self.theta)

    @property
    def forward(self) -> NDArray[np.float64]:
        """The head's forward axis in the camera's optical frame."""
        return self.rotation[:, 0].copy()


# ---------------------------------------------------------------------------------------
# estimation


def _check_rigid(value: Any, name: str) -> NDArray[np.float64]:
    m = check_finite(as_real_array(value, name), name)
    if m.shape == (3, 3):
        full = np.eye(4)
        full[:3, :3] = m
        m = full
    if m.shape != (4, 4):
        raise ValueError(f"{name}: expected a 4x4 rigid transform (or a 3x3 rotation), got shape {m.shape}")
    r = m[:3, :3]
    if not np.allclose(r @ r.T, np.eye(3), atol=1e-6) or not np.isclose(np.linalg.det(r), 1.0, atol=1e-6):
        raise ValueError(f"{name}: the upper-left 3x3 block is not a rotation matrix")
    if not np.allclose(m[3], [0, 0, 0, 1]):
        raise ValueError(f"{name}: expected a last row of (0, 0, 0, 1), got {m[3].tolist()}")
    return m


class HeadPoseEstimator:
    """Head pose of faces seen by one camera.

    ``camera``: a :class:`PinholeCamera` (required: no focal length is assumed).
    ``model``: a :class:`HeadModel` or the name of a built-in one (``"meanface"``, the
    default, ``"gazr8"``, the paper's 8 points, or ``"sfm68"``, a mean face from independent
    hand annotations). ``solver``: ``"sqpnp"`` (default) or
    ``"iterative"`` (Levenberg-Marquardt seeded with the previous pose, else a frontal
    pose at the distance the face size implies). ``theta``: which θ is :attr:`HeadPose.theta`,
    ``"exact"`` (default) or ``"paper"``. ``robot_from_camera``: 4x4 transform from the
    optical frame to the robot frame (default :data:`OPTICAL_TO_ROBOT`, no offset).
    ``max_reprojection_error``: RMS reprojection error allowed, as a fraction of the
    face's size in the image (the model's extent), beyond which the estimate fails.
    ``angles``: what :attr:`HeadPose.yaw`, ``pitch`` and ``roll`` measure: ``"sight"`` (default)
    the head's rotation as seen along the line of sight from the camera to the face (the centroid
    of the model points), what head-pose benchmarks label (AFLW2000-3D's weak-perspective fits)
    and what "the face is turned 20 degrees from the camera" means; ``"camera"`` the rotation in
    the camera frame, which differs by the viewing angle for a face off the optical axis. Both are
    always available (:attr:`HeadPose.sight_angles`, :attr:`HeadPose.camera_angles`);
    :attr:`HeadPose.rotation` and θ do not depend on this choice.
    """

    def __init__(self, camera: PinholeCamera, model: HeadModel | str = "meanface", *,
                 solver: str = "sqpnp", theta: str = "exact", robot_from_camera: Any = None,
                 max_reprojection_error: float = 0.1, angles: str = "sight") -> None:
        from ._models import import_cv2

        if not isinstance(camera, PinholeCamera):
            raise TypeError(f"camera: expected a PinholeCamera, got {type(camera).__name__}")
        if isinstance(model, str):
            if model not in HEAD_MODELS:
                raise ValueError(f"model: expected a HeadModel or one of {sorted(HEAD_MODELS)}, got {model!r}")
            model = HEAD_MODELS[model]
        if not isinstance(model, HeadModel):
            raise TypeError(f"model: expected a HeadModel or a name, got {type(model).__name__}")
        if solver not in ("sqpnp", "iterative"):
            raise ValueError(f"solver: expected 'sqpnp' or 'iterative', got {solver!r}")
        if theta not in ("exact", "paper"):
            raise ValueError(f"theta: expected 'exact' or 'paper', got {theta!r}")
        if angles not in ("sight", "camera"):
            raise ValueError(f"angles: expected 'sight' or 'camera', got {angles!r}")
        e = check_number(max_reprojection_error, "max_reprojection_error")
        self.camera = camera
        self.model = model
        self.solver = solver
        self.theta_method = theta
        self.angles = angles
        self.max_reprojection_error = e
        self.robot_from_camera = (
            _check_rigid(OPTICAL_TO_ROBOT, "robot_from_camera") if robot_from_camera is None
            else _check_rigid(robot_from_camera, "robot_from_camera")
        )
        self._cv2 = import_cv2()
        self._k = camera.matrix
        self._dist = camera.distortion_coefficients
        self._obj = np.ascontiguousarray(model.points / 1000.0)  # metres
        self._extent = float(np.linalg.norm(np.ptp(self._obj, axis=0)))
        self._centroid = self._obj.mean(axis=0)

    # -- public -----------------------------------------------------------------------
    def estimate(self, landmarks68: Any, previous: HeadPose | None = None) -> HeadPose | HeadPoseFailure:
        """Pose of one face from its ``(68, 2)`` landmarks (pixels, distorted as seen).

        ``previous``: the track's last pose, the seed of the ``"iterative"`` solver.
        """
        lm = check_landmarks68(landmarks68)
        if lm.shape != (68, 2):
            raise ValueError(f"landmarks68: expected the landmarks of one face, shape (68, 2), got {lm.shape}")
        if previous is not None and not isinstance(previous, HeadPose):
            raise TypeError(f"previous: expected a HeadPose or None, got {type(previous).__name__}")
        img = self.model.image_points(lm)
        solved = self._solve(img, self._k, self._dist, previous)
        if isinstance(solved, HeadPoseFailure):
            return solved
        rvec, tvec, rot, err = solved
        t_rc = self.robot_from_camera
        r_rc = t_rc[:3, :3]
        p_r = r_rc @ tvec + t_rc[:3, 3]
        f_r = r_rc @ rot[:, 0]
        if math.hypot(p_r[0], p_r[1]) == 0.0 or math.hypot(f_r[0], f_r[1]) < 1e-9:
            return HeadPoseFailure("the face is above or below the robot origin: no ground-plane angle")
        theta_exact = float(wrap_angle(math.atan2(f_r[1], f_r[0]) - math.atan2(-p_r[1], -p_r[0])))
        theta_paper = self._theta_paper(img, r_rc)
        if self.theta_method == "paper" and theta_paper is None:
            return HeadPoseFailure("the re-centred solve of the paper's theta failed")
        sight = rot @ self._centroid + tvec
        yaw, pitch, roll = euler_from_rotation(
            line_of_sight_rotation(rot, sight) if self.angles == "sight" else rot)
        for arr in (rot, tvec, rvec, sight):
            arr.setflags(write=False)
        return HeadPose(
            rotation=rot, translation=tvec, yaw=yaw, pitch=pitch, roll=roll,
            dx=float(p_r[0]), dy=float(p_r[1]),
            theta=theta_exact if self.theta_method == "exact" or theta_paper is None else float(theta_paper),
            theta_exact=theta_exact, theta_paper=theta_paper,
            reprojection_error=err, model=self.model.name, rvec=rvec,
            angles=self.angles, line_of_sight=sight,
        )

    def estimate_many(self, landmarks68: Any) -> list[HeadPose | HeadPoseFailure]:
        """:meth:`estimate` for each face of ``(n, 68, 2)`` landmarks."""
        lm = check_landmarks68(landmarks68)
        if lm.ndim != 3:
            raise ValueError(f"landmarks68: expected shape (n, 68, 2), got {lm.shape}")
        return [self.estimate(x) for x in lm]

    def project(self, pose: HeadPose, points_mm: Any = None) -> NDArray[np.float64]:
        """Pixels of head-frame points (mm; default the model's) under ``pose``."""
        if points_mm is None:
            pts = self.model.points
        else:
            pts = check_finite(as_real_array(points_mm, "points_mm"), "points_mm")
        px, _ = self._cv2.projectPoints(np.asarray(pts, dtype=np.float64).reshape(-1, 3) / 1000.0,
                                        pose.rvec, pose.translation, self._k, self._dist)
        return px.reshape(-1, 2)

    # -- internals ----------------------------------------------------------------------
    def _seed(self, img: NDArray[np.float64],
              k: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """A frontal pose at the depth the face's image size implies."""
        rot = rotation_from_euler(0.0, 0.0, 0.0)
        rvec, _ = self._cv2.Rodrigues(rot)
        obj_extent = np.linalg.norm(np.ptp(self._obj[:, 1:], axis=0))  # y-z extent (frontal)
        img_extent = max(float(np.linalg.norm(np.ptp(img, axis=0))), 1e-6)
        z = k[0, 0] * obj_extent / img_extent
        centre = img.mean(axis=0)
        obj_centre_cam = rot @ self._obj.mean(axis=0)
        x = (centre[0] - k[0, 2]) * z / k[0, 0] - obj_centre_cam[0]
        y = (centre[1] - k[1, 2]) * z / k[1, 1] - obj_centre_cam[1]
        return rvec.ravel(), np.array([x, y, z])

    def _solve(self, img: NDArray[np.float64], k: NDArray[np.float64], dist: NDArray[np.float64],
               previous: HeadPose | None) -> Any:
        cv2 = self._cv2
        obj = self._obj
        pts = np.ascontiguousarray(img, dtype=np.float64)
        try:
            if self.solver == "sqpnp":
                ok, rvec, tvec = cv2.solvePnP(obj, pts, k, dist, flags=cv2.SOLVEPNP_SQPNP)
            else:
                if previous is not None:
                    r0, t0 = previous.rvec.copy(), previous.translation.copy()
                else:
                    r0, t0 = self._seed(pts if not np.any(dist) else self.camera.undistort(pts), k)
                ok, rvec, tvec = cv2.solvePnP(obj, pts, k, dist, r0.reshape(3, 1).copy(),
                                              t0.reshape(3, 1).copy(), True, cv2.SOLVEPNP_ITERATIVE)
        except cv2.error as exc:
            return HeadPoseFailure(f"solvePnP failed: {str(exc).strip().splitlines()[-1]}")
        if not ok:
            return HeadPoseFailure("solvePnP found no pose")
        rvec = rvec.ravel().astype(np.float64)
        tvec = tvec.ravel().astype(np.float64)
        if not (np.all(np.isfinite(rvec)) and np.all(np.isfinite(tvec))):
            return HeadPoseFailure("solvePnP returned non-finite numbers")
        rot, _ = cv2.Rodrigues(rvec)
        cam_pts = obj @ rot.T + tvec
        if np.any(cam_pts[:, 2] <= 0):
            return HeadPoseFailure("the solution puts the head behind the camera (mirror solution)")
        to_camera = -tvec / np.linalg.norm(tvec)
        if float(rot[:, 0] @ to_camera) < math.cos(math.radians(100.0)):
            return HeadPoseFailure("the solution faces away from the camera (mirror solution)")
        proj, _ = cv2.projectPoints(obj, rvec, tvec, k, dist)
        err = float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - pts) ** 2, axis=1))))
        size = float(np.linalg.norm(np.ptp(pts, axis=0)))
        if size <= 0 or err > self.max_reprojection_error * size:
            return HeadPoseFailure(f"the model does not fit the landmarks (RMS reprojection error {err:.1f} px)")
        return rvec, tvec, rot, err

    def _theta_paper(self, img: NDArray[np.float64], r_rc: NDArray[np.float64]) -> float | None:
        """Paper III-B: move the face to the image centre, solve again, angle of the new pose."""
        pts = self.camera.undistort(img) if np.any(self._dist) else img
        centred = pts - pts.mean(axis=0) + np.array([self._k[0, 2], self._k[1, 2]])
        solved = self._solve(centred, self._k, np.zeros(4), None)
        if isinstance(solved, HeadPoseFailure):
            return None
        rot = solved[2]
        f_r = r_rc @ rot[:, 0]
        l_r = -(r_rc @ np.array([0.0, 0.0, 1.0]))  # face -> camera along the optical axis
        if math.hypot(f_r[0], f_r[1]) < 1e-9 or math.hypot(l_r[0], l_r[1]) < 1e-9:
            return None
        return float(wrap_angle(math.atan2(f_r[1], f_r[0]) - math.atan2(l_r[1], l_r[0])))

    def __repr__(self) -> str:
        return (f"HeadPoseEstimator({self.camera!r}, model={self.model.name!r}, solver={self.solver!r}, "
                f"theta={self.theta_method!r}, angles={self.angles!r})")
