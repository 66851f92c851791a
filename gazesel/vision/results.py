"""What a perception gives per frame: :class:`PerceptionFrame` and its :class:`TrackedFace` values."""

from __future__ import annotations

import math
from collections.abc import Hashable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..tracking import TrackUpdate

__all__ = ["TrackedFace", "PerceptionFrame", "STAGES"]

STAGES = ("detect", "roi_detect", "refit", "track", "landmarks", "headpose", "embed", "identify")
"""Names of the per-stage timings in :attr:`PerceptionFrame.timings` (seconds). With workers,
``detect`` and ``embed`` count only the main process's share (sending a job, taking a result)."""


@dataclass(frozen=True, eq=False)
class TrackedFace:
    """One tracked face detected in this frame.

    ``track`` (id), ``identity`` (a gallery name or ``None``), ``confidence`` (the
    identity's share of the track's identity window, in [0, 1]), ``confirmed`` (the
    paper's "effective"), ``box`` ``(x0, y0, x1, y1)`` pixels, ``dx``/``dy`` (metres, robot
    frame, this frame's head pose) and ``theta`` (radians; smoothed if the tracker
    smooths), ``world_pose`` ``(x, y, yaw)`` when the robot's pose was given, and
    ``head_pose`` (this frame's estimate or failure, ``None`` without a camera).
    """

    track: int
    identity: Hashable | None
    confidence: float
    confirmed: bool
    box: NDArray[np.float64]
    dx: float | None
    dy: float | None
    theta: float | None
    world_pose: NDArray[np.float64] | None
    head_pose: Any = None
    embedded: bool = False

    @property
    def theta_deg(self) -> float | None:
        """``theta`` in degrees (``None`` without a head pose); computations use radians."""
        return None if self.theta is None else math.degrees(self.theta)

    def to_json(self) -> dict[str, Any]:
        """The ``gazesel track --json`` form of the face."""
        return {
            "track": self.track,
            "identity": None if self.identity is None else str(self.identity),
            "confirmed": bool(self.confirmed),
            "box": [round(float(v), 1) for v in self.box],
            "theta_deg": None if self.theta is None else round(math.degrees(self.theta), 2),
        }


@dataclass(frozen=True, eq=False)
class PerceptionFrame:
    """The outcome of one frame of a perception (:meth:`~gazesel.vision.pipeline.Perception.process`).

    ``frame``: its index (from 0); ``faces``: the tracked faces detected in this frame, by
    track id; ``update``: the tracker's :class:`~gazesel.tracking.TrackUpdate` (its tracks'
    world poses are what a robot's reporter scores, :mod:`gazesel.robot`); ``identities``: the
    identities the tracker can assign, in column order; ``full_detection``: whether a full-frame
    search joined this frame; ``embedded``: how many identity observations joined it;
    ``timings``: seconds per stage (:data:`STAGES`).
    """

    frame: int
    faces: tuple[TrackedFace, ...]
    update: TrackUpdate
    identities: tuple[Hashable, ...]
    full_detection: bool
    embedded: int
    timings: dict[str, float]

    @property
    def timestamp(self) -> float | None:
        """The frame's time in seconds as given to :meth:`~gazesel.vision.pipeline.Perception.process`
        (the tracker update's), ``None`` when none was given."""
        return self.update.timestamp

    def to_json(self) -> dict[str, Any]:
        """The ``gazesel track --json`` line of the frame: ``{"frame": I, "faces": [...]}``."""
        return {"frame": self.frame, "faces": [f.to_json() for f in self.faces]}
