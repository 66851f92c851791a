"""Face scores (Eq 4), score rows for every robot (Eqs 5-6) and the server's mean.

Score matrices are ``scores[robot, identity]`` as in the paper's tables III-V. A score
lies in ``[0, 100]``; a *negative* entry means "this robot does not track this
identity" (the paper writes -1); 0 means "tracked, not looking". NaN and inf are bad
input, never sentinels.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from ._validate import as_real_array, check_finite, check_pose
from .geometry import _wrap, gaze_offset

__all__ = [
    "MAX_SCORE",
    "NOT_TRACKED",
    "face_score",
    "score_rows",
    "aggregate",
    "check_scores",
    "observation_std",
    "HEAD_STD_FRONTAL",
    "HEAD_STD_ANGLE",
    "HEAD_STD_SIZE",
]

MAX_SCORE = 100.0
"""The score of a face looking straight at a robot."""

NOT_TRACKED = -1.0
"""The paper's marker for a (robot, identity) pair that nobody reports."""


def face_score(theta: Any) -> Any:
    """The paper's face score ``max(100 - |theta in degrees|, 0)`` (Eq 4).

    ``theta`` is in **radians** (any shape); it is wrapped to ``(-pi, pi]`` first, so
    any number of whole turns gives the same score. The score falls by one point per
    degree and is 0 from 100 degrees on.
    """
    t = check_finite(as_real_array(theta, "theta"), "theta")
    score = np.maximum(MAX_SCORE - np.abs(np.rad2deg(_wrap(t))), 0.0)
    return score[()] if score.ndim == 0 else score


def score_rows(face_poses: Any, robot_poses: Any) -> NDArray[np.float64]:
    """Scores of every face for every robot: ``scores[robot, face]``, shape ``(R, F)``.

    ``face_poses`` is ``(F, 3)`` world face poses (yaw = gaze direction), ``robot_poses``
    is ``(R, 3)``. Each entry is ``face_score(gaze_offset(face, robot))`` (Eqs 4-6): what
    a robot that sees the faces reports for itself and for all other robots.
    """
    f = check_pose(face_poses, "face_poses")
    r = check_pose(robot_poses, "robot_poses")
    if f.ndim != 2:
        raise ValueError(f"face_poses: expected shape (F, 3), got {f.shape}")
    if r.ndim != 2:
        raise ValueError(f"robot_poses: expected shape (R, 3), got {r.shape}")
    if f.shape[0] == 0 or r.shape[0] == 0:
        return np.zeros((r.shape[0], f.shape[0]), dtype=np.float64)
    theta = gaze_offset(f[None, :, :], r[:, None, :])
    return np.asarray(face_score(theta), dtype=np.float64).reshape(r.shape[0], f.shape[0])


def check_scores(scores: Any, name: str = "scores", ndim: int | None = 2) -> NDArray[np.float64]:
    """Validate a score array: finite, at most ``MAX_SCORE``; negatives mean "not tracked"."""
    arr = check_finite(as_real_array(scores, name), name)
    if ndim is not None and arr.ndim != ndim:
        expected = {2: "(robots, identities)", 3: "(reports, robots, identities)"}.get(ndim, f"{ndim}-D")
        raise ValueError(f"{name}: expected a {ndim}-D array of shape {expected}, got shape {arr.shape}")
    if arr.size and arr.max() > MAX_SCORE:
        where = tuple(int(i) for i in np.unravel_index(int(np.argmax(arr)), arr.shape))
        raise ValueError(
            f"{name}: scores must be at most {MAX_SCORE:g} (negative = not tracked), "
            f"got {arr[where]:g} at index {where}"
        )
    return arr


def aggregate(matrices: Any) -> NDArray[np.float64]:
    """The server's score matrix: the mean of the non-negative reported scores.

    ``matrices`` holds the reports of K robots, shape ``(K, R, H)``: report ``k`` scores
    every robot ``r`` for every identity ``h``, negative where robot ``k`` does not track
    ``h``. Returns ``(R, H)``: for each pair the mean of its non-negative scores over the
    reports, and ``NOT_TRACKED`` (-1) where no report tracks the pair (paper Tables III-IV).
    """
    m = check_scores(matrices, "matrices", ndim=3)
    valid = m >= 0.0
    count = valid.sum(axis=0)
    total = np.where(valid, m, 0.0).sum(axis=0)
    out = np.full(m.shape[1:], NOT_TRACKED, dtype=np.float64)
    np.divide(total, count, out=out, where=count > 0)
    return out


# ---------------------------------------------------------------------------- uncertainty
# How far a face score's angle can be trusted, from gazesel's measurements on real data
# (docs/accuracy.md, "Head pose": `benchmarks/accuracy.py --head-pose-only`, AFLW2000-3D subset,
# meanface held-out, line of sight; "At working distance": `benchmarks/pipeline.py --head-pose
# --sizes 90 52`). The yaw error's mean is 1.13 deg on faces within 15 deg of frontal (19 faces),
# 3.05 deg at 15-30 deg (6 faces) and 10.75 deg at 30-60 deg (1 face); at 52 px it is 2.16
# deg against 1.56 at 90 px (25 paired faces).

HEAD_STD_FRONTAL = float(np.radians(1.13) * np.sqrt(np.pi / 2.0))
"""Sigma (rad) of the head-yaw estimate of a frontal face of 90 px or more (1.13 deg mean error)."""

HEAD_STD_ANGLE = float(np.radians(14.4))
"""The off-axis angle (rad) at which the head-yaw sigma has doubled: sigma grows as
``1 + (angle / HEAD_STD_ANGLE)**2`` (fitted to the 0-15 and 15-30 deg bins: ratio 2.7; it
predicts 8.5 at 45 deg, where the one face measured gives 9.5)."""

HEAD_STD_SIZE = 0.527
"""Growth of the head-yaw sigma with small faces: ``1 + HEAD_STD_SIZE * max(0, 90 / px - 1)``
(1.385 at 52 px, as measured)."""


def observation_std(theta: Any, face_px: Any, gaze_std: float, bearing_std: Any = 0.0) -> NDArray[np.float64]:
    """The standard deviation (rad, at most pi) of a face score's angle: the head-yaw estimate's
    (growing with the face's off-axis angle ``|theta|`` to the camera that sees it, rad, and with
    small faces, ``face_px`` wide; constants above), the error of the head's direction as where
    the person looks (``gaze_std``, rad), and the bearing's from the face's position error
    (``bearing_std``, rad, e.g. position sigma / distance to the robot scored), as independent
    errors: ``sqrt(gaze^2 + head^2 + bearing^2)``. Broadcasts over its arguments."""
    a = np.abs(np.asarray(theta, dtype=np.float64))
    px = np.maximum(np.asarray(face_px, dtype=np.float64), 1.0)
    small = 1.0 + HEAD_STD_SIZE * np.maximum(0.0, 90.0 / px - 1.0)
    head = HEAD_STD_FRONTAL * (1.0 + (a / HEAD_STD_ANGLE) ** 2) * small
    total = np.sqrt(gaze_std**2 + head**2 + np.asarray(bearing_std, dtype=np.float64) ** 2)
    return np.minimum(total, np.pi)
