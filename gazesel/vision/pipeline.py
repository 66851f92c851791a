"""``Perception``: one robot's per-frame faces with stable identities and its score report.

It composes the stages of paper section III (detection, tracking, landmarks, head pose,
identity) into one call per camera frame::

    with_camera = Perception(camera=PinholeCamera.from_fov(640, 480, math.radians(60)),
                             gallery=IdentityGallery.load("people.npz"))
    out = with_camera.process(frame, robot_pose=(0.0, 0.0, 0.0),
                              fleet_poses=[[0, 0, 0], [2, 0, math.pi]], robots=["r0", "r1"])
    for face in out.faces:  # TrackedFace: track id, identity, confirmed, box, dx, dy, theta, ...
        ...
    out.scores  # (robots, identities): Eqs 1-6, -1 for identities this robot does not track

**Fast by design** (:class:`PerceptionConfig`; the defaults are gazesel's):

* faces are re-detected only in a region around each track (its last box scaled by
  ``roi_scale``, resized so the face is about ``roi_face_px`` wide, the size dlib's HOG
  detector finds cheaply), with a full-frame detection every ``detect_every`` frames (and
  whenever nobody is tracked) to find new people;
* the 128-D identity embedding (tens of ms per face) is computed while a track fills its
  identity window, then re-verified every ``reverify_every`` frames, or at once when the
  track's box jumps by more than ``reverify_jump`` of its width in a frame; not for every
  face every frame;
* landmarks and head pose run for every detected face every frame (they are cheap and
  give θ).

``gazesel.methods.PAPER.perception`` is the paper's per-frame behaviour: a full-frame
detection and an embedding for every face in every frame.

When the robot's pose is given and the tracker's ``ego_motion`` is on, every track's box is
moved by the image shift of the robot's turn since the previous frame before association
(:func:`~gazesel.tracking.egomotion.turn_boxes` with the camera's focal length and centre).

The components are duck-typed and injectable (``detector.detect(image, roi=None)``,
``landmarks.locate(image, boxes)``, ``headpose.estimate(landmarks68)``,
``embedder.embed(image, boxes, landmarks68)``, ``gallery.names`` / ``identify`` /
``confidences``): the defaults are dlib and OpenCV backends built at construction (models
from ``face-recognition-models``; the ``vision`` extra). Timings are measured with
``time.perf_counter`` for reporting only; the tracking itself counts frames (or uses the
``timestamp`` given to :meth:`Perception.process`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Hashable, Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._validate import Range, check_label_list, check_pose, check_ranges, ranged, show_value
from ..tracking import FaceTracker, SmoothingConfig, TrackerConfig, TrackUpdate
from ..tracking.smoothing import DEFAULT_SMOOTHING, FilterFactory

__all__ = ["PerceptionConfig", "TrackedFace", "PerceptionFrame", "Perception", "IDENTITY_MODES", "FOLLOW_MODES",
           "STAGES"]

IDENTITY_MODES = ("votes", "confidences")
"""The values of :attr:`PerceptionConfig.identity_mode`."""
FOLLOW_MODES = ("detect", "refit")
"""The values of :attr:`PerceptionConfig.follow`."""
STAGES = ("detect", "roi_detect", "refit", "track", "landmarks", "headpose", "embed", "identify")
"""Names of the per-stage timings in :attr:`PerceptionFrame.timings` (seconds). With workers,
``detect`` and ``embed`` count only the main process's share (sending a job, taking a result)."""

_CHECK_FACE_PX = 80.0  # the window of dlib's HOG detector: a check region is searched at one scale


MAX_WORKERS = 16
"""Most worker processes a :class:`PerceptionConfig` (``workers``) runs: the bound of every
way of setting it (the constructor, a method file, ``--workers``)."""

_FRAMES = Range(1, 1_000_000, integer=True)  # a number of frames (at 30 fps, about 9 hours)
_SCALE = Range(0.0, 20.0, low_open=True)  # a region scaled about a face's box (its image grows as the square)


@dataclass(frozen=True)
class PerceptionConfig:
    """Every choice of the per-robot pipeline.

    Each number has one valid range, declared on its field and checked by the constructor (so
    also for a method file and the command line's flags): counts of frames in [1, 1,000,000]
    (``detect_every``; ``occluder_frames`` and ``reverify_every`` from 0), region scales in
    (0, 20], ``roi_face_px`` in [16, 1024] pixels, ``reverify_jump`` in (0, 1000] box widths,
    ``refit_check_scale`` in [1, 20], ``refit_check_threshold`` in [-100, 100], ``workers``
    in [0, :data:`MAX_WORKERS`], ``worker_nice`` in [0, 19], ``file_wait`` in [0, 3600] s.

    * ``detect_every`` — full-frame detection every this many frames (1: every frame, the
      paper); in between, faces are re-detected around their tracks only. A frame with
      no live track always gets a full-frame detection.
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
    * ``reverify_every`` — once a track's identity window is full, embed it again every
      this many frames (1: every face every frame, the paper; 0: never again).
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
      (default) fits the 68 landmarks in its last box (moved by the latest search, see
      ``workers``), takes the box those landmarks give
      (:func:`~gazesel.vision.landmarks.box_from_landmarks`) and checks that a face is there
      with one HOG pass over that box scaled by ``refit_check_scale``, resized so the face is
      80 px wide (the detector's window), at ``refit_check_threshold``; only when the check
      fails (and for the ``occluder_roi_scale`` regions) is the region re-detected as with
      ``"detect"``, which re-detects every face in its region every frame. The landmarks of
      the fit are the face's landmarks for head pose and identity, so a followed face costs
      one landmark fit and a small HOG pass. Without landmarks (no camera, gallery or
      landmarks component) there is nothing to refit and faces are followed by ``"detect"``.
    * ``workers`` — ``n >= 1`` (default 2): ``n`` worker processes
      (:class:`~gazesel.vision.workers.PerceptionWorkers`, started with ``worker_start``,
      niceness ``worker_nice``, the search worker 5 more) run the full-frame search and the
      embeddings while the frames go on; the search runs whenever its worker is free,
      its boxes join the tracker when they arrive, moved to the current frame (a box that
      matches a track as it was in the searched frame corrects that track's box by the same
      amount; any other is a new face, refitted in the current frame); an embedding's
      identity observation joins its track when it arrives. No frame waits for a worker: a
      job is submitted only when a worker is free, so a frame's new faces and identities are
      those of searches and embeddings that finished before it (the first frames of a run have
      no faces yet), except with ``file_wait``.
      ``0``: everything runs in this process, in order, deterministically (one frame holds
      its full-frame search and its embeddings); the paper's preset and the tests use it,
      and so should a run that needs each frame's answer for that frame (a single image, an
      offline evaluation in frames). On a live camera the workers are what keeps every frame
      at camera rate, with frame success by the camera's clock within the noise of the
      in-process pipeline's (docs/performance.md "Accuracy: by a live camera's clock").
    * ``file_wait`` — for frames read from a file, faster than a camera gives them (0, default:
      a camera's frames, never wait; :meth:`for_file` and ``gazesel track FILE`` set 1): with
      workers, a frame waits (at most this many seconds) for the search in flight while nobody
      is tracked, and for the embeddings of tracks that hold no identity yet while their window
      fills, so a clip's first faces and a new face's identity come about as many frames after
      they appear as in process. A face that enters while others are tracked is found one
      search later, which on a file read faster than a camera is more frames than in process
      (docs/performance.md "Accuracy"); the periodic re-verifications never wait.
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
    workers: int = ranged(2, Range(0, MAX_WORKERS, integer=True))
    worker_start: str = "spawn"
    worker_nice: int = ranged(5, Range(0, 19, integer=True))
    file_wait: float = ranged(0.0, Range(0.0, 3600.0, unit="seconds"))

    def __post_init__(self) -> None:
        check_ranges(self)
        if not isinstance(self.reverify_disputed, (bool, np.bool_)):
            raise TypeError(f"reverify_disputed: expected a bool, got {type(self.reverify_disputed).__name__}")
        if self.identity_mode not in IDENTITY_MODES:
            raise ValueError(f"identity_mode: expected one of {IDENTITY_MODES}, got {show_value(self.identity_mode)}")
        if self.follow not in FOLLOW_MODES:
            raise ValueError(f"follow: expected one of {FOLLOW_MODES}, got {show_value(self.follow)}")
        from .workers import START_METHODS

        if self.worker_start not in START_METHODS:
            raise ValueError(f"worker_start: expected one of {START_METHODS}, got {show_value(self.worker_start)}")

    def for_file(self) -> PerceptionConfig:
        """These choices for frames read from a file, faster than a camera gives them: with workers
        and no ``file_wait`` set, ``file_wait=1`` (see the field); otherwise unchanged."""
        if self.workers and self.file_wait == 0.0:
            from dataclasses import replace

            return replace(self, file_wait=1.0)
        return self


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
    """The outcome of one frame of a perception (:meth:`Perception.process`).

    ``faces``: the tracked faces detected in this frame, by track id; ``update``: the
    tracker's :class:`~gazesel.tracking.TrackUpdate`. ``robots`` / ``fleet_poses``: the
    robots to score and their world poses ``(R, 3)`` (``None`` when no robot pose was
    given). ``timings``: seconds per stage (:data:`STAGES`).
    """

    frame: int
    faces: tuple[TrackedFace, ...]
    update: TrackUpdate
    robots: tuple[Hashable, ...]
    identities: tuple[Hashable, ...]
    full_detection: bool
    embedded: int
    timings: dict[str, float]
    fleet_poses: NDArray[np.float64] | None = None

    @cached_property
    def scores(self) -> NDArray[np.float64] | None:
        """``(len(robots), len(identities))`` face scores (Eqs 1-6) of this frame's confirmed
        tracks that hold an identity and a world pose, ``-1`` for identities not tracked;
        ``None`` without robot poses. Computed when first read (a robot's reporter scores
        the poses it reports itself: :class:`~gazesel.fleet.reporter.ScoreReporter`)."""
        if self.fleet_poses is None:
            return None
        from ..scoring import NOT_TRACKED, score_rows

        out = np.full((self.fleet_poses.shape[0], len(self.identities)), NOT_TRACKED)
        cols = [(t.identity_index, t.pose) for t in self.update.tracks
                if t.confirmed and t.identity_index >= 0 and t.pose is not None]
        if cols:
            rows = score_rows(np.stack([p for _, p in cols]), self.fleet_poses)  # (R, F)
            for j, (k, _) in enumerate(cols):
                out[:, k] = rows[:, j]
        return out

    def to_json(self) -> dict[str, Any]:
        """The ``gazesel track --json`` line of the frame: ``{"frame": I, "faces": [...]}``."""
        return {"frame": self.frame, "faces": [f.to_json() for f in self.faces]}


def _nms(xyxy: NDArray[np.float64], scores: NDArray[np.float64], iou: float) -> NDArray[np.int64]:
    """Indices kept by greedy non-maximum suppression (highest score first)."""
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


class Perception:
    """One robot's perception: frames in, tracked faces and the robot's score report out.

    ``camera`` (a :class:`~gazesel.vision.PinholeCamera`) enables head pose (dx, dy, θ);
    without it faces are tracked and identified only. ``gallery`` (an
    :class:`~gazesel.vision.IdentityGallery`) enables identities; its names are the
    identities of the tracker and of the score report. ``config`` is a
    :class:`PerceptionConfig`, ``tracker`` the :class:`~gazesel.tracking.TrackerConfig` and
    ``smoothing`` the tracks' Kalman filter (:class:`~gazesel.tracking.SmoothingConfig`,
    ``None``: none); all default to gazesel's (``gazesel.methods.GAZESEL``).
    ``filter_factory`` replaces ``smoothing`` with any filter (see
    :mod:`gazesel.tracking.smoothing`). Any component may be given to replace the default
    backend: ``detector`` (full frame), ``roi_detector`` (re-detection in regions),
    ``landmarks``, ``headpose``, ``embedder``.
    """

    def __init__(
        self,
        camera: Any = None,
        gallery: Any = None,
        config: PerceptionConfig | None = None,
        *,
        detector: Any = None,
        roi_detector: Any = None,
        landmarks: Any = None,
        headpose: Any = None,
        embedder: Any = None,
        tracker: TrackerConfig | None = None,
        smoothing: SmoothingConfig | None = DEFAULT_SMOOTHING,
        filter_factory: FilterFactory | None = None,
    ) -> None:
        if config is None:
            config = PerceptionConfig()
        elif not isinstance(config, PerceptionConfig):
            raise TypeError(f"config: expected a PerceptionConfig, got {type(config).__name__}")
        if tracker is not None and not isinstance(tracker, TrackerConfig):
            raise TypeError(f"tracker: expected a TrackerConfig or None, got {type(tracker).__name__}")
        self.config = config
        self.camera = camera
        self.gallery = gallery
        identities: tuple[Hashable, ...] = () if gallery is None else tuple(gallery.names)
        if detector is None:
            from .detect import HogFaceDetector

            detector = HogFaceDetector(upsample=1)
        check_detector = None
        if roi_detector is None:
            from .detect import HogFaceDetector

            roi_detector = HogFaceDetector(upsample=0 if config.roi_face_px is not None else 1)
            check_detector = HogFaceDetector(upsample=0, threshold=config.refit_check_threshold)
        need_landmarks = camera is not None or headpose is not None or gallery is not None
        if landmarks is None and need_landmarks:
            from .landmarks import LandmarkDetector

            landmarks = LandmarkDetector()
        if headpose is None and camera is not None:
            from .headpose import HeadPoseEstimator

            headpose = HeadPoseEstimator(camera)
        if embedder is None and gallery is not None:
            from .identity import FaceEmbedder

            embedder = FaceEmbedder()
        for name, comp, method in (
            ("detector", detector, "detect"),
            ("roi_detector", roi_detector, "detect"),
            ("landmarks", landmarks, "locate"),
            ("headpose", headpose, "estimate"),
            ("embedder", embedder, "embed"),
        ):
            if comp is not None and not callable(getattr(comp, method, None)):
                raise TypeError(f"{name}: expected an object with a {method}() method, got {type(comp).__name__}")
        self.detector = detector
        self.roi_detector = roi_detector
        self.landmarks = landmarks
        self.headpose = headpose
        self.embedder = embedder
        # without landmarks (no camera, gallery or landmarks component) there is nothing to refit
        self._refitting = config.follow == "refit" and landmarks is not None
        self._check_detector = roi_detector if check_detector is None else check_detector
        self.tracker = FaceTracker(identities, tracker, smoothing=smoothing, filter_factory=filter_factory)
        self._workers: Any = None
        self._history: dict[int, dict[int, NDArray[np.float64]]] = {}  # frame -> {track: box} (with workers)
        self._anchors: dict[int, NDArray[np.float64]] = {}  # track -> box correction from a search
        self._stale: list[tuple[int, NDArray[np.float64]]] = []  # (frame searched, box): a search's new faces
        self._arrived: dict[int, tuple[int, Any]] = {}  # track -> (frame embedded, observation)
        self._inflight: set[int] = set()  # tracks with an embedding job in a worker
        self._searches = 0
        self._embed_waiting = False  # faces wanted an embedding and no worker was free
        self._frame = 0
        self._last_embedded: dict[int, int] = {}
        self._disputed: dict[int, int] = {}  # track id -> consecutive disagreeing observations
        self._occluders: dict[int, int] = {}  # track id -> last frame its region is widened
        self._cv2: Any = None

    @property
    def identities(self) -> tuple[Hashable, ...]:
        """The identities the tracker can assign (the gallery's names), in score-column order."""
        return self.tracker.identities

    @property
    def frame_count(self) -> int:
        """How many frames :meth:`process` has been given."""
        return self._frame

    # ------------------------------------------------------------------ workers
    @property
    def workers(self) -> Any:
        """The running :class:`~gazesel.vision.workers.PerceptionWorkers`, or ``None`` (``workers=0``,
        not started yet, or closed)."""
        return self._workers

    @property
    def searches(self) -> int:
        """How many full-frame searches have joined the tracker so far."""
        return self._searches

    def start(self) -> Perception:
        """Start the worker processes (``config.workers >= 1``) and wait until their models are loaded.

        :meth:`process` starts them itself on the first frame; calling this first keeps that
        start-up (seconds) out of the first frame. Nothing to do with ``workers=0``. Idempotent.
        """
        if self.config.workers and self._workers is None:
            from .workers import PerceptionWorkers

            need_embed = self.gallery is not None and self.embedder is not None and len(self.identities) > 0
            self._workers = PerceptionWorkers(self.config.workers, self.detector,
                                              self.embedder if need_embed else None,
                                              start_method=self.config.worker_start,
                                              nice=self.config.worker_nice).start()
        return self

    def close(self) -> None:
        """Stop the worker processes (idempotent; a later :meth:`process` starts new ones)."""
        workers, self._workers = self._workers, None
        if workers is not None:
            workers.close()
        self._inflight.clear()
        self._stale.clear()

    def __enter__(self) -> Perception:
        return self.start()

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def _collect(self, frame: int) -> bool:
        """Take the workers' finished jobs; ``True`` when a search joined this frame.

        With ``file_wait`` > 0 this waits (at most that long in all) while :meth:`_late` says a
        result this frame should have is still in flight."""
        searched = False
        wait = self.config.file_wait
        deadline = time.perf_counter() + wait
        results = self._workers.results()
        while True:
            for r in results:
                if r.kind == "search":
                    searched = True
                    self._searches += 1
                    self._join_search(r.frame, *r.value)
                else:
                    self._join_embeddings(r.frame, r.job, r.value)
            if wait <= 0 or time.perf_counter() >= deadline or not self._late():
                return searched
            results = self._workers.results(wait=min(0.01, max(deadline - time.perf_counter(), 0.0)))

    def _late(self) -> bool:
        """Whether a result that this frame of a file should have is still in flight: the
        search while nobody is tracked; an embedding of a track that holds no identity yet while
        its window fills (as the in-process pipeline has them, but the search and the other
        frames run meanwhile)."""
        if not self.tracker.track_ids and not self._stale and not self._workers.search_free():
            return True
        if not self._inflight:
            return False
        window = self.tracker.config.window
        return any(t.id in self._inflight and t.id not in self._arrived and t.identity is None
                   and t.observations < window for t in self.tracker.tracks)

    def _join_search(self, at: int, xyxy: NDArray[np.float64], scores: NDArray[np.float64]) -> None:
        from .detect import box_iou

        then = self._history.get(at, {})
        live = set(self.tracker.track_ids)
        tids = [t for t in then if t in live]
        boxes = np.stack([then[t] for t in tids]) if tids else np.zeros((0, 4))
        ious = box_iou(xyxy, boxes) if len(tids) else np.zeros((xyxy.shape[0], 0))
        for d in np.argsort(-scores, kind="stable").tolist():
            j = int(np.argmax(ious[d])) if ious.shape[1] else -1
            if j >= 0 and ious[d, j] > self.config.roi_nms_iou:
                self._anchors[tids[j]] = xyxy[d] - boxes[j]  # the track's box, corrected as the search saw it
                ious[:, j] = -1.0
            else:
                self._stale.append((at, xyxy[d].copy()))
        for f in [f for f in self._history if f <= at]:
            del self._history[f]

    def _join_embeddings(self, at: int, tids: list[int], emb: NDArray[np.float64]) -> None:
        k = len(self.identities)
        live = set(self.tracker.track_ids)
        for tid in tids:
            self._inflight.discard(tid)
        keep = [i for i, t in enumerate(tids) if t in live]
        if not keep:
            return
        emb = emb[keep]
        if self.config.identity_mode == "votes":
            index = {name: i for i, name in enumerate(self.identities)}
            obs = [-1 if m.identity is None else index[m.identity] for m in self.gallery.identify(emb)]
        else:
            got = np.asarray(self.gallery.confidences(emb), dtype=np.float64).reshape(len(keep), k)
            obs = list(np.where(got > self.config.min_confidence, got, 0.0))
        for i, o in zip(keep, obs, strict=True):
            self._arrived[tids[i]] = (at, o)

    def _submit_embeddings(self, frame: int, img: NDArray[np.uint8], xyxy: NDArray[np.float64],
                           lm: NDArray[np.float64] | None, dets: list[int], tids: list[int]) -> bool:
        """Send the faces ``dets`` (of tracks ``tids``) to the free embedding workers, each cut out
        with a margin; the faces are shared out among the free workers, which embed them side by side."""
        free = self._workers.embed_free_count()
        if not dets or not free:
            return False
        h, w = img.shape[:2]
        crops, boxes, lms = [], [], []
        for d in dets:
            x0, y0, x1, y1 = xyxy[d]
            m = max(x1 - x0, y1 - y0) + 2.0  # >= the margin FaceEmbedder cuts around a small face
            ox, oy = max(int(math.floor(x0 - m)), 0), max(int(math.floor(y0 - m)), 0)
            ex, ey = min(int(math.ceil(x1 + m)), w), min(int(math.ceil(y1 + m)), h)
            crops.append(img[oy:ey, ox:ex])
            boxes.append(xyxy[d] - np.array([ox, oy, ox, oy], dtype=np.float64))
            lms.append(None if lm is None else lm[d] - np.array([ox, oy], dtype=np.float64))
        parts = min(free, len(dets))
        for k in range(parts):
            idx = list(range(k, len(dets), parts))
            job = [tids[i] for i in idx]
            if not self._workers.submit_embed(frame, job, [crops[i] for i in idx], [boxes[i] for i in idx],
                                              [lms[i] for i in idx]):
                return False
            self._inflight.update(job)
            for t in job:
                self._last_embedded[t] = frame
        return True

    # ------------------------------------------------------------------ following faces
    def _locate(self, img: NDArray[np.uint8], rgb: NDArray[np.uint8] | None, boxes: NDArray[np.float64]
                ) -> NDArray[np.float64]:
        if rgb is not None and hasattr(self.landmarks, "locate_rgb"):
            return np.asarray(self.landmarks.locate_rgb(rgb, boxes), dtype=np.float64)
        return np.asarray(self.landmarks.locate(img, boxes), dtype=np.float64)

    def _check(self, img: NDArray[np.uint8], rgb: NDArray[np.uint8] | None, box: NDArray[np.float64]) -> bool:
        """Whether a face is found in ``box`` scaled by ``refit_check_scale``, searched at one scale."""
        from .detect import box_iou

        h, w = img.shape[:2]
        x0, y0, x1, y1 = box
        k = self.config.refit_check_scale
        cx, cy, hw, hh = (x0 + x1) / 2, (y0 + y1) / 2, (x1 - x0) * k / 2, (y1 - y0) * k / 2
        rx0, ry0 = max(int(math.floor(cx - hw)), 0), max(int(math.floor(cy - hh)), 0)
        rx1, ry1 = min(int(math.ceil(cx + hw)), w), min(int(math.ceil(cy + hh)), h)
        if rx1 - rx0 < 8 or ry1 - ry0 < 8:
            return False
        det = self._check_detector
        use_rgb = rgb is not None and hasattr(det, "detect_rgb")
        region = (rgb if rgb is not None and use_rgb else img)[ry0:ry1, rx0:rx1]
        f = _CHECK_FACE_PX / max(x1 - x0, 1.0)
        cv2 = self._cv2_module()
        size = (max(1, int(round(region.shape[1] * f))), max(1, int(round(region.shape[0] * f))))
        region = cv2.resize(region, size, interpolation=cv2.INTER_AREA if f < 1 else cv2.INTER_LINEAR)
        found = det.detect_rgb(region) if use_rgb else det.detect(region)
        if not len(found.xyxy):
            return False
        fx, fy = size[0] / (rx1 - rx0), size[1] / (ry1 - ry0)
        back = np.array(found.xyxy, dtype=np.float64) / np.array([fx, fy, fx, fy]) + np.array([rx0, ry0, rx0, ry0])
        return bool(box_iou(back, box).max() >= 0.3)

    def _refit(self, img: NDArray[np.uint8], rgb: NDArray[np.uint8] | None, boxes: NDArray[np.float64]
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
        lm = self._locate(img, rgb, boxes[inside])
        fitted = box_from_landmarks(lm)
        for j, i in enumerate(inside.tolist()):
            b = fitted[j]
            if b[2] <= 0 or b[3] <= 0 or b[0] >= w or b[1] >= h or b[2] - b[0] < 4:
                continue
            if self._check(img, rgb, b):
                ok[i], new[i], lms[i] = True, b, lm[j]
        return ok, new, lms

    def _follow(self, img: NDArray[np.uint8], rgb: NDArray[np.uint8] | None, frame: int
                ) -> tuple[NDArray[np.float64], NDArray[np.float64] | None]:
        """This frame's faces from the live tracks (and a search's new faces): ``(xyxy, landmarks)``,
        ``landmarks`` with NaN rows where a box was re-detected and has none yet."""
        from .detect import box_iou

        cfg = self.config
        tracks = self.tracker.tracks
        cands: list[tuple[NDArray[np.float64], NDArray[np.float64] | None]] = []
        if self._refitting and tracks:
            prior = np.stack([t.box + self._anchors.pop(t.id, np.zeros(4)) for t in tracks])
            ok, fitted, lms = self._refit(img, rgb, prior)
            good = np.flatnonzero(ok)
            if good.size > 1:  # two tracks fitted to one face (one hides the other): ambiguous, re-detect both
                ious = box_iou(fitted[good], fitted[good])
                np.fill_diagonal(ious, 0.0)
                ok[good[(ious > cfg.roi_nms_iou).any(axis=1)]] = False
                good = np.flatnonzero(ok)
            agree = np.array([box_iou(fitted[i], prior[i])[0, 0] for i in good.tolist()])
            for i in good[np.argsort(-agree, kind="stable")].tolist():
                cands.append((fitted[i], lms[i]))
            wide = cfg.occluder_roi_scale
            again = [i for i, t in enumerate(tracks)
                     if not ok[i] or (wide is not None and self._occluders.get(t.id, -1) >= frame)]
            if again:
                xy, _ = self._roi_boxes(img, rgb, [tracks[i] for i in again], prior[again])
                cands.extend((b, None) for b in xy)
        elif tracks:
            prior = np.stack([t.box + self._anchors.pop(t.id, np.zeros(4)) for t in tracks])
            xy, _ = self._roi_boxes(img, rgb, list(tracks), prior)
            cands.extend((b, None) for b in xy)
        stale, self._stale = self._stale, []
        # a search's new faces: those of this frame as they are, those of an earlier one moved to this one
        cands.extend((b, None) for f, b in stale if f == frame)
        older = [b for f, b in stale if f != frame]
        if older:
            boxes = np.stack(older)
            if self.landmarks is not None:
                ok, fitted, lms = self._refit(img, rgb, boxes)
                cands.extend((fitted[i], lms[i]) for i in np.flatnonzero(ok).tolist())
            else:
                xy, _ = self._roi_boxes(img, rgb, [None] * len(boxes), boxes)
                cands.extend((b, None) for b in xy)
        kept: list[tuple[NDArray[np.float64], NDArray[np.float64] | None]] = []
        for b, lm in cands:  # in order of priority: followed faces, re-detections, new faces
            if not kept or box_iou(b, np.stack([k for k, _ in kept])).max() <= cfg.roi_nms_iou:
                kept.append((b, lm))
        if not kept:
            return np.zeros((0, 4)), None
        xyxy = np.stack([b for b, _ in kept])
        if all(lm is None for _, lm in kept):
            return xyxy, None
        return xyxy, np.stack([np.full((68, 2), np.nan) if lm is None else lm for _, lm in kept])

    def _cv2_module(self) -> Any:
        if self._cv2 is None:
            from ._models import import_cv2

            self._cv2 = import_cv2()
        return self._cv2

    # ------------------------------------------------------------------ detection
    def _roi_boxes(self, image: NDArray[np.uint8], rgb: NDArray[np.uint8] | None = None, tracks: Any = None,
                   around: Any = None) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Faces re-detected in the regions of ``tracks`` (default: every live track; ``None``
        entries for boxes of no track), around their ``around`` boxes (default: their last box)."""
        h, w = image.shape[:2]
        boxes: list[NDArray[np.float64]] = []
        scores: list[NDArray[np.float64]] = []
        s = self.config.roi_scale
        target = self.config.roi_face_px
        wide = self.config.occluder_roi_scale
        if tracks is None:
            tracks = self.tracker.tracks
        use_rgb = rgb is not None and hasattr(self.roi_detector, "detect_rgb")
        source = rgb if rgb is not None and use_rgb else image
        for i, t in enumerate(tracks):
            x0, y0, x1, y1 = t.box if around is None else around[i]
            k = max(s, wide) if (wide is not None and t is not None
                                 and self._occluders.get(t.id, -1) >= self._frame) else s
            cx, cy, hw, hh = (x0 + x1) / 2, (y0 + y1) / 2, (x1 - x0) * k / 2, (y1 - y0) * k / 2
            rx0, ry0 = max(int(math.floor(cx - hw)), 0), max(int(math.floor(cy - hh)), 0)
            rx1, ry1 = min(int(math.ceil(cx + hw)), w), min(int(math.ceil(cy + hh)), h)
            if rx1 - rx0 < 2 or ry1 - ry0 < 2:
                continue
            region = source[ry0:ry1, rx0:rx1]
            f = 1.0 if target is None else target / max(x1 - x0, 1.0)
            if k != s:
                f *= 1.25  # a face coming out from behind may be smaller than the one in front
            if abs(f - 1.0) > 1e-3:
                if self._cv2 is None:
                    from ._models import import_cv2

                    self._cv2 = import_cv2()
                cv2 = self._cv2
                size = (max(1, int(round(region.shape[1] * f))), max(1, int(round(region.shape[0] * f))))
                interp = cv2.INTER_AREA if f < 1 else cv2.INTER_LINEAR
                region = cv2.resize(region, size, interpolation=interp)
                fx, fy = size[0] / (rx1 - rx0), size[1] / (ry1 - ry0)
            else:
                region = np.ascontiguousarray(region)
                fx = fy = 1.0
            found = self.roi_detector.detect_rgb(region) if use_rgb else self.roi_detector.detect(region)
            if len(found.xyxy):
                b = np.array(found.xyxy, dtype=np.float64) / np.array([fx, fy, fx, fy]) + np.array([rx0, ry0, rx0, ry0])
                boxes.append(b)
                scores.append(np.asarray(found.scores, dtype=np.float64))
        if not boxes:
            return np.zeros((0, 4)), np.zeros(0)
        xyxy, sc = np.concatenate(boxes), np.concatenate(scores)
        keep = _nms(xyxy, sc, self.config.roi_nms_iou)
        return xyxy[keep], sc[keep]

    # ------------------------------------------------------------------ main
    def process(
        self,
        image: Any,
        *,
        robot_pose: Any = None,
        fleet_poses: Any = None,
        robots: Sequence[Hashable] | None = None,
        timestamp: float | None = None,
    ) -> PerceptionFrame:
        """Process one BGR frame ``(H, W, 3) uint8``.

        ``robot_pose`` ``(x, y, yaw)`` is this robot's world pose (enables world face poses
        and scores). ``fleet_poses`` ``(R, 3)`` are the poses of all robots to score (this
        one included; default: this robot alone) and ``robots`` their labels (default
        indices). ``timestamp`` (seconds) is passed to the tracker.
        """
        from .detect import check_image

        img = check_image(image)
        if self.camera is not None and hasattr(self.camera, "check_image"):
            self.camera.check_image(img)
        own = None if robot_pose is None else check_pose(robot_pose, "robot_pose")
        if own is not None and own.shape != (3,):
            raise ValueError(f"robot_pose: expected one pose (x, y, yaw) of shape (3,), got {own.shape}")
        fleet = None
        labels: tuple[Hashable, ...] = ()
        if fleet_poses is not None:
            if own is None:
                raise ValueError("fleet_poses: given without robot_pose; this robot's pose is needed to place faces")
            fleet = check_pose(fleet_poses, "fleet_poses")
            if fleet.ndim != 2:
                raise ValueError(f"fleet_poses: expected shape (R, 3), got {fleet.shape}")
        elif own is not None:
            fleet = own[None, :]
        if fleet is not None:
            labels = tuple(range(fleet.shape[0])) if robots is None else tuple(
                check_label_list(robots, fleet.shape[0], "robots")
            )
        elif robots is not None:
            raise ValueError("robots: given without robot_pose and fleet_poses")

        cfg = self.config
        timings = {k: 0.0 for k in STAGES}
        frame = self._frame
        self._turn(own)

        # 1. detection: one colour conversion per frame, shared by every stage
        t0 = time.perf_counter()
        rgb = self._cv2_module().cvtColor(np.ascontiguousarray(img), self._cv2.COLOR_BGR2RGB)
        known_lm = None  # landmarks already fitted while following (NaN rows: none yet)
        follow_stage = "refit" if self._refitting else "roi_detect"
        if cfg.workers:
            self.start()
            # one worker for both: embeddings that wait go first (else a search would always take it)
            if self._workers.search_free() and not (cfg.workers == 1 and self._embed_waiting):
                self._workers.submit_search(frame, img)
            full = self._collect(frame)
            timings["detect"] = time.perf_counter() - t0
            t0 = time.perf_counter()
            xyxy, known_lm = self._follow(img, rgb, frame)
            timings[follow_stage] = time.perf_counter() - t0
        else:
            full = (frame % cfg.detect_every == 0) or not self.tracker.track_ids
            if full:
                self._anchors.clear()
                if hasattr(self.detector, "detect_rgb"):
                    det = self.detector.detect_rgb(rgb)
                else:
                    det = self.detector.detect(img)
                xyxy = np.array(det.xyxy, dtype=np.float64).reshape(-1, 4)
                self._searches += 1
                timings["detect"] = time.perf_counter() - t0
            elif not self._refitting:
                xyxy, _ = self._roi_boxes(img, rgb)
                timings["roi_detect"] = time.perf_counter() - t0
            else:
                xyxy, known_lm = self._follow(img, rgb, frame)
                timings["refit"] = time.perf_counter() - t0
        n = xyxy.shape[0]

        # 2. which detections need an embedding
        t0 = time.perf_counter()
        predicted = self.tracker.match(xyxy)
        live = {t.id: t for t in self.tracker.tracks}
        timings["track"] += time.perf_counter() - t0
        want = np.zeros(n, dtype=bool)
        arrived: dict[int, Any] = {}  # detection -> an observation that a worker computed for its track
        if self._arrived:
            for d in range(n):
                got = self._arrived.pop(int(predicted[d]), None) if predicted[d] >= 0 else None
                if got is not None:
                    arrived[d] = got[1]
            for tid in [t for t in self._arrived if t not in live]:
                del self._arrived[tid]
        if self.gallery is not None and self.embedder is not None and len(self.identities):
            overdue: list[tuple[int, int]] = []  # (frames since the last embedding, detection)
            for d in range(n):
                tid = int(predicted[d])
                if tid < 0:
                    want[d] = True
                    continue
                if tid in self._inflight:
                    continue
                tr = live[tid]
                if tr.observations < self.tracker.config.window or tid in self._disputed:
                    want[d] = True
                    continue
                if cfg.reverify_jump is not None:
                    w_prev = tr.box[2] - tr.box[0]
                    c_prev = (tr.box[:2] + tr.box[2:]) / 2
                    c_now = (xyxy[d, :2] + xyxy[d, 2:]) / 2
                    if np.hypot(*(c_now - c_prev)) > cfg.reverify_jump * w_prev:
                        want[d] = True
                        continue
                if cfg.reverify_every:
                    age = frame - self._last_embedded.get(tid, -(10**9))
                    if age >= cfg.reverify_every:
                        overdue.append((age, d))
            overdue.sort(key=lambda x: (-x[0], x[1]))
            for _, d in overdue[: cfg.max_reverify_per_frame]:
                want[d] = True

        # 3. landmarks (every face: head pose needs them, and they align the embedding)
        lm = None
        if self.landmarks is not None and n:
            t0 = time.perf_counter()
            if known_lm is None:
                lm = self._locate(img, rgb, xyxy)
            else:
                lm = known_lm.copy()
                missing = np.flatnonzero(np.isnan(lm[:, 0, 0]))
                if missing.size:
                    lm[missing] = self._locate(img, rgb, xyxy[missing])
            timings["landmarks"] = time.perf_counter() - t0

        # 4. head pose
        poses: list[Any] = [None] * n
        thetas: list[Any] = [None] * n
        head: list[Any] = [None] * n
        if self.headpose is not None and lm is not None:
            t0 = time.perf_counter()
            from ..geometry import face_world_pose

            for d in range(n):
                hp = self.headpose.estimate(lm[d])
                head[d] = hp
                if hp:
                    thetas[d] = float(hp.theta)
                    if own is not None and (hp.dx != 0.0 or hp.dy != 0.0):
                        poses[d] = face_world_pose(own, hp.dx, hp.dy, hp.theta)
            timings["headpose"] = time.perf_counter() - t0

        # 5. identity observations
        votes = confidences = observed = None
        if self._workers is not None:
            # the observations that arrived join now; the faces wanted go to the worker after the update
            k = len(self.identities)
            if arrived:
                observed = np.zeros(n, dtype=bool)
                observed[list(arrived)] = True
                if cfg.identity_mode == "votes":
                    votes = np.full(n, -1, dtype=np.int64)
                    for d, o in arrived.items():
                        votes[d] = int(o)
                else:
                    confidences = np.zeros((n, k))
                    for d, o in arrived.items():
                        confidences[d] = o
        elif want.any():
            t0 = time.perf_counter()
            idx = np.flatnonzero(want)
            emb = self.embedder.embed(img, xyxy[idx], None if lm is None else lm[idx])
            timings["embed"] = time.perf_counter() - t0
            t0 = time.perf_counter()
            k = len(self.identities)
            observed = want.copy()
            if cfg.identity_mode == "votes":
                index = {name: i for i, name in enumerate(self.identities)}
                v = np.full(n, -1, dtype=np.int64)
                for d, match in zip(idx.tolist(), self.gallery.identify(emb), strict=True):
                    if match.identity is not None:
                        v[d] = index[match.identity]
                votes = v
            else:
                c = np.zeros((n, k))
                rows = np.asarray(self.gallery.confidences(emb), dtype=np.float64).reshape(len(idx), k)
                c[idx] = np.where(rows > cfg.min_confidence, rows, 0.0)
                confidences = c
            timings["identify"] = time.perf_counter() - t0

        # 6. tracker update
        t0 = time.perf_counter()
        update = self.tracker.update(
            xyxy,
            votes=votes,
            confidences=confidences,
            observed=observed,
            poses=poses if self.headpose is not None and own is not None else None,
            thetas=thetas if self.headpose is not None else None,
            payloads=head,
            timestamp=timestamp,
        )
        held = {t.id: t.identity_index for t in update.tracks}
        if self._workers is not None:
            t1 = time.perf_counter()
            dets = [d for d in np.flatnonzero(want).tolist()]
            sent = self._submit_embeddings(frame, img, xyxy, lm, dets, [int(update.detection_track[d]) for d in dets])
            self._embed_waiting = bool(dets) and not sent
            self._history[frame] = {t.id: t.box.copy() for t in update.tracks if t.detection is not None}
            for f in [f for f in self._history if f < frame - 300]:
                del self._history[f]
            timings["embed"] = time.perf_counter() - t1
            judged = list(arrived)
        else:
            judged = np.flatnonzero(want).tolist()
        for d in judged:
            tid = int(update.detection_track[d])
            if self._workers is None:
                self._last_embedded[tid] = frame
            if votes is not None:
                top = int(votes[d])
            else:
                assert confidences is not None  # an embedding gave votes or confidences
                row = confidences[d]
                top = int(np.argmax(row)) if row.size and row.max() > 0 else -1
            if top == held[tid] or not cfg.reverify_disputed:
                self._disputed.pop(tid, None)
            else:
                count = self._disputed.get(tid, 0) + 1
                if count >= self.tracker.config.window:
                    self._disputed.pop(tid, None)  # the window is all fresh evidence now
                else:
                    self._disputed[tid] = count
        for t in update.removed:
            self._last_embedded.pop(t.id, None)
            self._disputed.pop(t.id, None)
            self._occluders.pop(t.id, None)
            self._anchors.pop(t.id, None)
            self._arrived.pop(t.id, None)
        if cfg.occluder_roi_scale is not None:
            seen = [t for t in update.tracks if t.detection is not None]
            for lost in update.tracks:
                if lost.detection is not None:
                    continue
                for t in seen:  # a face detected over a missed one is probably hiding it
                    b, o = t.box, lost.box
                    if min(b[2], o[2]) > max(b[0], o[0]) and min(b[3], o[3]) > max(b[1], o[1]):
                        self._occluders[t.id] = frame + cfg.occluder_frames
            for tid in [k for k, until in self._occluders.items() if until < frame]:
                del self._occluders[tid]
        timings["track"] += time.perf_counter() - t0

        faces = []
        for t in update.tracks:
            if t.detection is None:
                continue
            hp = head[t.detection]
            frac = 0.0
            if t.identity is not None and t.observations:
                frac = float(t.identity_confidence) / float(t.observations)
            faces.append(
                TrackedFace(
                    track=t.id,
                    identity=t.identity,
                    confidence=frac,
                    confirmed=t.confirmed,
                    box=t.box,
                    dx=float(hp.dx) if hp else None,
                    dy=float(hp.dy) if hp else None,
                    theta=t.theta if hp else None,
                    world_pose=t.pose if (hp and own is not None) else None,
                    head_pose=hp,
                    embedded=bool(want[t.detection]) if self._workers is None else t.detection in arrived,
                )
            )

        self._frame += 1
        return PerceptionFrame(
            frame=frame,
            faces=tuple(faces),
            update=update,
            robots=labels,
            identities=self.identities,
            full_detection=bool(full),
            embedded=int(want.sum()) if self._workers is None else len(arrived),
            timings=timings,
            fleet_poses=fleet,
        )

    def _turn(self, own: NDArray[np.float64] | None) -> None:
        """Move the tracks' boxes by the robot's turn since the previous frame (``ego_motion``)."""
        if own is not None and self.camera is not None:
            self.tracker.follow_turn(float(own[2]), focal=float(self.camera.fx), centre=float(self.camera.cx))

    def __repr__(self) -> str:
        return f"Perception(config={self.config!r}, identities={len(self.identities)})"
