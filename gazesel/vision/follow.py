"""Following tracked faces between full-frame searches.

Between searches a :class:`~gazesel.vision.pipeline.Perception` finds each tracked face again
near where it was (:class:`Follower`): by refitting its landmarks in its box and checking that
a face is there (``follow="refit"``), else by re-detecting faces in a region about its box
(``"detect"``, and for the faces the refit lost). The regions of faces that a missed track was
probably hidden behind are widened for a while (``occluder_roi_scale``). A search that ran in a
worker process on an earlier frame joins here: a box that matches a track as it was then
corrects that track's box (an anchor), any other is a new face, refitted in the current frame.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from ._models import import_cv2
from .config import PerceptionConfig
from .regions import detect_in_region, nms

__all__ = ["Follower", "locate"]

CHECK_FACE_PX = 80.0
"""The window of dlib's HOG detector: a refit's check region is resized so the face is this wide."""

_Candidate = tuple[NDArray[np.float64], NDArray[np.float64] | None]  # (box, landmarks or None)


def locate(landmarks: Any, img: NDArray[np.uint8], rgb: NDArray[np.uint8] | None, boxes: NDArray[np.float64]
           ) -> NDArray[np.float64]:
    """The 68 landmarks ``landmarks`` fits in ``boxes`` (from ``rgb`` when it takes RGB frames)."""
    if rgb is not None and hasattr(landmarks, "locate_rgb"):
        return np.asarray(landmarks.locate_rgb(rgb, boxes), dtype=np.float64)
    return np.asarray(landmarks.locate(img, boxes), dtype=np.float64)


class Follower:
    """Finds the tracker's faces in a new frame between full-frame searches (see the module).

    ``tracker``: the :class:`~gazesel.tracking.FaceTracker` whose tracks are followed;
    ``roi_detector`` re-detects in regions, ``check_detector`` makes the refit's check;
    ``landmarks`` (or ``None``: no refit) fits the 68 points.
    """

    def __init__(self, config: PerceptionConfig, tracker: Any, roi_detector: Any, check_detector: Any,
                 landmarks: Any) -> None:
        self.config = config
        self.tracker = tracker
        self.roi_detector = roi_detector
        self.check_detector = check_detector
        self.landmarks = landmarks
        self.refitting = config.follow == "refit" and landmarks is not None
        self.anchors: dict[int, NDArray[np.float64]] = {}  # track -> box correction from a search
        self.new_faces: list[tuple[int, NDArray[np.float64]]] = []  # (frame searched, box): a search's new faces
        self.occluders: dict[int, int] = {}  # track id -> last frame its region is widened

    # ------------------------------------------------------------------ searches that join
    def join_search(self, at: int, then: dict[int, NDArray[np.float64]], xyxy: NDArray[np.float64],
                    scores: NDArray[np.float64]) -> None:
        """A search of frame ``at`` (``xyxy``, ``scores``) joins: ``then`` holds the tracks' boxes
        in that frame; a box that matches one (of a live track) anchors it, any other is a new face."""
        from .detect import box_iou

        live = set(self.tracker.track_ids)
        tids = [t for t in then if t in live]
        boxes = np.stack([then[t] for t in tids]) if tids else np.zeros((0, 4))
        ious = box_iou(xyxy, boxes) if len(tids) else np.zeros((xyxy.shape[0], 0))
        for d in np.argsort(-scores, kind="stable").tolist():
            j = int(np.argmax(ious[d])) if ious.shape[1] else -1
            if j >= 0 and ious[d, j] > self.config.roi_nms_iou:
                self.anchors[tids[j]] = xyxy[d] - boxes[j]  # the track's box, corrected as the search saw it
                ious[:, j] = -1.0
            else:
                self.new_faces.append((at, xyxy[d].copy()))

    def after_update(self, update: Any, frame: int) -> None:
        """Widen the regions of faces detected over a track that was missed (``occluder_roi_scale``)
        and forget the removed tracks."""
        for t in update.removed:
            self.anchors.pop(t.id, None)
            self.occluders.pop(t.id, None)
        cfg = self.config
        if cfg.occluder_roi_scale is None:
            return
        seen = [t for t in update.tracks if t.detection is not None]
        for lost in update.tracks:
            if lost.detection is not None:
                continue
            for t in seen:  # a face detected over a missed one is probably hiding it
                b, o = t.box, lost.box
                if min(b[2], o[2]) > max(b[0], o[0]) and min(b[3], o[3]) > max(b[1], o[1]):
                    self.occluders[t.id] = frame + cfg.occluder_frames
        for tid in [k for k, until in self.occluders.items() if until < frame]:
            del self.occluders[tid]

    # ------------------------------------------------------------------ this frame's faces
    def follow(self, img: NDArray[np.uint8], rgb: NDArray[np.uint8] | None, frame: int
               ) -> tuple[NDArray[np.float64], NDArray[np.float64] | None]:
        """This frame's faces from the live tracks (and a search's new faces): ``(xyxy, landmarks)``,
        ``landmarks`` with NaN rows where a box was re-detected and has none yet (``None``: none)."""
        from .detect import box_iou

        cands = self._followed(img, rgb, frame) if self.tracker.tracks else []
        cands.extend(self._new(img, rgb, frame))
        kept: list[_Candidate] = []
        for b, lm in cands:  # in order of priority: followed faces, re-detections, new faces
            if not kept or box_iou(b, np.stack([k for k, _ in kept])).max() <= self.config.roi_nms_iou:
                kept.append((b, lm))
        if not kept:
            return np.zeros((0, 4)), None
        xyxy = np.stack([b for b, _ in kept])
        if all(lm is None for _, lm in kept):
            return xyxy, None
        return xyxy, np.stack([np.full((68, 2), np.nan) if lm is None else lm for _, lm in kept])

    def _followed(self, img: NDArray[np.uint8], rgb: NDArray[np.uint8] | None, frame: int) -> list[_Candidate]:
        """The live tracks' faces: refitted (best agreement first), then re-detected in regions."""
        from .detect import box_iou

        tracks = self.tracker.tracks
        prior = np.stack([t.box + self.anchors.pop(t.id, np.zeros(4)) for t in tracks])
        if not self.refitting:
            return [(b, None) for b in self.regions(img, rgb, frame, list(tracks), prior)[0]]
        ok, fitted, lms = self.refit(img, rgb, prior)
        good = np.flatnonzero(ok)
        if good.size > 1:  # two tracks fitted to one face (one hides the other): ambiguous, re-detect both
            ious = box_iou(fitted[good], fitted[good])
            np.fill_diagonal(ious, 0.0)
            ok[good[(ious > self.config.roi_nms_iou).any(axis=1)]] = False
            good = np.flatnonzero(ok)
        agree = np.array([box_iou(fitted[i], prior[i])[0, 0] for i in good.tolist()])
        cands: list[_Candidate] = [(fitted[i], lms[i]) for i in good[np.argsort(-agree, kind="stable")].tolist()]
        wide = self.config.occluder_roi_scale
        again = [i for i, t in enumerate(tracks)
                 if not ok[i] or (wide is not None and self.occluders.get(t.id, -1) >= frame)]
        if again:
            xy, _ = self.regions(img, rgb, frame, [tracks[i] for i in again], prior[again])
            cands.extend((b, None) for b in xy)
        return cands

    def _new(self, img: NDArray[np.uint8], rgb: NDArray[np.uint8] | None, frame: int) -> list[_Candidate]:
        """A search's new faces: those of this frame as they are, those of an earlier one moved to this one."""
        new, self.new_faces = self.new_faces, []
        cands: list[_Candidate] = [(b, None) for f, b in new if f == frame]
        older = [b for f, b in new if f != frame]
        if older:
            boxes = np.stack(older)
            if self.landmarks is not None:
                ok, fitted, lms = self.refit(img, rgb, boxes)
                cands.extend((fitted[i], lms[i]) for i in np.flatnonzero(ok).tolist())
            else:
                xy, _ = self.regions(img, rgb, frame, [None] * len(boxes), boxes)
                cands.extend((b, None) for b in xy)
        return cands

    # ------------------------------------------------------------------ the two searches of a region
    def regions(self, img: NDArray[np.uint8], rgb: NDArray[np.uint8] | None, frame: int, tracks: Any = None,
                around: Any = None) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Faces re-detected in the regions of ``tracks`` (default: every live track; ``None``
        entries for boxes of no track), around their ``around`` boxes (default: their last box)."""
        cfg = self.config
        s, target, wide = cfg.roi_scale, cfg.roi_face_px, cfg.occluder_roi_scale
        if tracks is None:
            tracks = self.tracker.tracks
        boxes: list[NDArray[np.float64]] = []
        scores: list[NDArray[np.float64]] = []
        cv2 = import_cv2()
        for i, t in enumerate(tracks):
            box = t.box if around is None else around[i]
            k = s
            if wide is not None and t is not None and self.occluders.get(t.id, -1) >= frame:
                k = max(s, wide)
            f = 1.0 if target is None else target / max(box[2] - box[0], 1.0)
            if k != s:
                f *= 1.25  # a face coming out from behind may be smaller than the one in front
            found = detect_in_region(self.roi_detector, img, rgb, box, k, f, cv2)
            if found is not None and found[0].shape[0]:
                boxes.append(found[0])
                scores.append(found[1])
        if not boxes:
            return np.zeros((0, 4)), np.zeros(0)
        xyxy, sc = np.concatenate(boxes), np.concatenate(scores)
        keep = nms(xyxy, sc, cfg.roi_nms_iou)
        return xyxy[keep], sc[keep]

    def check(self, img: NDArray[np.uint8], rgb: NDArray[np.uint8] | None, box: NDArray[np.float64]) -> bool:
        """Whether a face is found in ``box`` scaled by ``refit_check_scale``, searched at one scale."""
        from .detect import box_iou

        f = CHECK_FACE_PX / max(box[2] - box[0], 1.0)
        found = detect_in_region(self.check_detector, img, rgb, box, self.config.refit_check_scale, f,
                                 import_cv2(), min_side=8)
        if found is None or not found[0].shape[0]:
            return False
        return bool(box_iou(found[0], box).max() >= 0.3)

    def refit(self, img: NDArray[np.uint8], rgb: NDArray[np.uint8] | None, boxes: NDArray[np.float64]
              ) -> tuple[NDArray[np.bool_], NDArray[np.float64], NDArray[np.float64]]:
        """``(ok, boxes, landmarks)``: the landmarks fitted in each box, the box they give, and
        whether the check found a face there."""
        from .landmarks import box_from_landmarks

        h, w = img.shape[:2]
        n = boxes.shape[0]
        ok = np.zeros(n, dtype=bool)
        new = boxes.copy()
        lms = np.zeros((n, 68, 2))
        inside = np.flatnonzero((boxes[:, 2] > 0) & (boxes[:, 3] > 0) & (boxes[:, 0] < w) & (boxes[:, 1] < h)
                                & (boxes[:, 2] - boxes[:, 0] >= 4) & (boxes[:, 3] - boxes[:, 1] >= 4))
        if inside.size == 0:
            return ok, new, lms
        lm = locate(self.landmarks, img, rgb, boxes[inside])
        fitted = box_from_landmarks(lm)
        for j, i in enumerate(inside.tolist()):
            b = fitted[j]
            if b[2] <= 0 or b[3] <= 0 or b[0] >= w or b[1] >= h or b[2] - b[0] < 4:
                continue
            if self.check(img, rgb, b):
                ok[i], new[i], lms[i] = True, b, lm[j]
        return ok, new, lms
