"""``PerceptionConfig``: every choice of the per-robot pipeline (the algorithm; a method's ``perception``).

How the pipeline runs (worker processes, waiting for them) is not a choice of the method: it is
a :class:`~gazesel.vision.runtime.PerceptionRuntime`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._validate import Range, check_ranges, ranged, show_value

__all__ = ["PerceptionConfig", "IDENTITY_MODES", "FOLLOW_MODES"]

IDENTITY_MODES = ("votes", "confidences")
"""The values of :attr:`PerceptionConfig.identity_mode`."""
FOLLOW_MODES = ("detect", "refit")
"""The values of :attr:`PerceptionConfig.follow`."""

_FRAMES = Range(1, 1_000_000, integer=True)  # a number of frames (at 30 fps, about 9 hours)
_SCALE = Range(0.0, 20.0, low_open=True)  # a region scaled about a face's box (its image grows as the square)


@dataclass(frozen=True)
class PerceptionConfig:
    """Every choice of the per-robot pipeline.

    Each number has one valid range, declared on its field and checked by the constructor (so
    also for a method file and the command line's flags): counts of frames in [1, 1,000,000]
    (``detect_every``; ``occluder_frames`` and ``reverify_every`` from 0), region scales in
    (0, 20], ``roi_face_px`` in [16, 1024] pixels, ``reverify_jump`` in (0, 1000] box widths,
    ``refit_check_scale`` in [1, 20], ``refit_check_threshold`` in [-100, 100].

    * ``detect_every`` — full-frame detection every this many frames (1: every frame, the
      paper); in between, faces are re-detected around their tracks only. A frame with
      no live track always gets a full-frame detection. This is the in-process cadence; with
      worker processes (:class:`~gazesel.vision.runtime.PerceptionRuntime`) the search runs
      whenever its worker is free.
    * ``roi_scale`` — re-detection region: the track's last box scaled by this about its
      centre (1.5; the tracker's association still uses its own ``search_scale``, 2). A
      face that moves out of its region in one frame is found again by the next
      full-frame detection.
    * ``roi_face_px`` — the region is resized so the track's face is this many pixels
      wide before detection (``None``: no resizing). 85 is just above the 80 px window
      of dlib's HOG detector, so each region is searched at its cheapest.
    * ``roi_nms_iou`` — detections from overlapping regions with a larger IoU are merged.
    * ``occluder_roi_scale`` — a detected face whose box overlaps a track that was missed
      (probably hiding it) gets a wider re-detection region, scaled by this (3), for the
      next ``occluder_frames`` (60) frames, resized so a face 20% smaller than it is still
      found, so the hidden face is found again as it comes
      out, without waiting for the next full-frame detection (``None``: off).
    * ``reverify_every`` — once a track holds an identity, embed it again every this many
      frames (1: every face every frame, the paper; 0: never again); until then it is embedded
      every frame. Its window fills with these re-verifications: a name needs no more
      (``min_identity_confidence``, a clear match), and embedding named faces at camera rate
      would keep an embedding worker busy, making a new face's first embedding wait and the
      search share its core.
    * ``max_reverify_per_frame`` — at most this many periodic re-verifications per frame
      (the most overdue first), so they spread over frames instead of piling up; embeddings
      of tracks still filling their window and of jumps are not limited.
    * ``reverify_disputed`` — when a track's latest identity observation disagrees with the
      identity it holds (e.g. after two people crossed and their tracks swapped), embed it
      again in the following frames until they agree, at most ``tracker.window`` frames in
      a row; so a wrong identity is corrected as fast as by the naive pipeline.
    * ``reverify_jump`` — embed at once when a track's box centre moved more than this
      fraction of its width since its previous box (``None``: never for this reason).
    * ``identity_mode`` — ``"votes"`` (the gallery's top identity per face, the paper's
      counts) or ``"confidences"`` (the gallery's confidence per identity; in neither
      preset: no better on the identity benchmark, docs/accuracy.md "Identity").
    * ``min_confidence`` — with ``"confidences"``, a gallery confidence at or below this
      counts as 0 (0.5: the gallery's own acceptance), so a stranger's faint similarity to
      everyone never earns them a leftover identity.
    * ``follow`` — how a tracked face is found between full-frame detections: ``"refit"``
      (default) fits the 68 landmarks in its last box (moved by the latest search with workers,
      :class:`~gazesel.vision.runtime.PerceptionRuntime`), takes the box those landmarks give
      (:func:`~gazesel.vision.landmarks.box_from_landmarks`) and checks that a face is there
      with one HOG pass over that box scaled by ``refit_check_scale``, resized so the face is
      80 px wide (the detector's window), at ``refit_check_threshold``; only when the check
      fails (and for the ``occluder_roi_scale`` regions) is the region re-detected as with
      ``"detect"``, which re-detects every face in its region every frame. The landmarks of
      the fit are the face's landmarks for head pose and identity, so a followed face costs
      one landmark fit and a small HOG pass. Without landmarks (no camera, gallery or
      landmarks component) there is nothing to refit and faces are followed by ``"detect"``.
    * ``search_first_pass`` — with worker processes, each full-frame search with an upsampling
      HOG detector first searches the frame as it is (faces from about 80 px, a quarter of the
      cost) and hands those faces over at once, then searches the upsampled frame for the
      small ones (:meth:`~gazesel.vision.detect.HogFaceDetector.first_pass`); so a near face
      that steps into view is found in tens of milliseconds instead of a whole search. In
      process (``workers=0``) a frame holds its own search and this is not used.
    * ``clear_match_margin`` — with ``identity_mode="votes"``, an embedding whose nearest
      identity is at least this much closer than the gallery's acceptance threshold, while
      every other identity is beyond the threshold, is a *clear match* and counts as
      ``clear_match_votes`` votes (``None``: every vote counts 1, the paper's). With the
      default threshold 0.50 a clear match is a distance of at most 0.40: genuine faces are
      there in most frames (median 0.35-0.37, native and 45 px), no stranger or other person
      came closer than 0.52 on the held-out sets (docs/accuracy.md "Identity"). Three votes
      is what the tracker's ``min_identity_confidence`` (2) needs, so a clear match names a
      track with its first embedding, where three ordinary votes need three.
    """

    detect_every: int = ranged(10, _FRAMES)
    roi_scale: float = ranged(1.5, _SCALE)
    roi_face_px: float | None = ranged(85.0, Range(16.0, 1024.0, none=True, unit="pixels"))
    roi_nms_iou: float = ranged(0.3, Range(0.0, 1.0, low_open=True))
    occluder_roi_scale: float | None = ranged(3.0, Range(0.0, 20.0, low_open=True, none=True))
    occluder_frames: int = ranged(60, Range(0, 1_000_000, integer=True))
    reverify_every: int = ranged(30, Range(0, 1_000_000, integer=True))
    max_reverify_per_frame: int = ranged(1, Range(0, 10**9, integer=True))
    reverify_jump: float | None = ranged(0.5, Range(0.0, 1000.0, low_open=True, none=True))
    reverify_disputed: bool = True
    identity_mode: str = "votes"
    min_confidence: float = ranged(0.5, Range(0.0, 1.0, high_open=True))
    follow: str = "refit"
    refit_check_scale: float = ranged(1.25, Range(1.0, 20.0))
    refit_check_threshold: float = ranged(0.0, Range(-100.0, 100.0))
    search_first_pass: bool = True
    clear_match_margin: float | None = ranged(0.10, Range(0.0, 10.0, none=True))
    clear_match_votes: float = ranged(3.0, Range(1.0, 1e6))

    def __post_init__(self) -> None:
        check_ranges(self)
        for name in ("reverify_disputed", "search_first_pass"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise TypeError(f"{name}: expected a bool, got {type(getattr(self, name)).__name__}")
        if self.identity_mode not in IDENTITY_MODES:
            raise ValueError(f"identity_mode: expected one of {IDENTITY_MODES}, got {show_value(self.identity_mode)}")
        if self.follow not in FOLLOW_MODES:
            raise ValueError(f"follow: expected one of {FOLLOW_MODES}, got {show_value(self.follow)}")
