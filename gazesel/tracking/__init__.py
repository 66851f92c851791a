"""Face tracking with stable identities: the paper's section III-A.

:class:`FaceTracker` turns per-frame face detections (boxes, plus optional identity
observations, world poses, gaze offsets and payloads) into tracks with ids that persist,
a confirmed ("effective") flag, and identities matched optimally so that no identity is
held by two tracks. Optional smoothing of each track's pose and gaze offset is swappable
(:class:`NoFilterFactory`, the paper's behaviour, or :class:`KalmanFilterFactory`, whose
numbers are a :class:`SmoothingConfig`).

Only numpy and the assignment solver are needed.
"""

from __future__ import annotations

from .association import as_boxes, associate, association_cost, box_centres, in_search_area, search_area
from .identity import IdentityWindow, check_confidence_matrix, match_identities
from .smoothing import FilterFactory, KalmanFilterFactory, NoFilter, NoFilterFactory, PoseFilter, SmoothingConfig
from .tracker import FaceTracker, Track, TrackerConfig, TrackUpdate

__all__ = [
    "FaceTracker",
    "FilterFactory",
    "IdentityWindow",
    "KalmanFilterFactory",
    "NoFilter",
    "NoFilterFactory",
    "PoseFilter",
    "SmoothingConfig",
    "Track",
    "TrackUpdate",
    "TrackerConfig",
    "as_boxes",
    "associate",
    "association_cost",
    "box_centres",
    "check_confidence_matrix",
    "in_search_area",
    "match_identities",
    "search_area",
]
