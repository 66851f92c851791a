"""``Perception``: one robot's per-frame faces with stable identities.

It composes the stages of paper section III (detection, tracking, landmarks, head pose,
identity) into one call per camera frame::

    perception = Perception(camera=PinholeCamera.from_fov(640, 480, math.radians(60)),
                            gallery=IdentityGallery.load("people.npz"))
    out = perception.process(frame, robot_pose=(0.0, 0.0, 0.0), timestamp=t)
    for face in out.faces:  # TrackedFace: track id, identity, confirmed, box, dx, dy, theta, ...
        ...
    out.update  # the tracker's TrackUpdate: what a robot's reporter scores (gazesel.robot)

A frame goes through the same order whatever runs the heavy stages (:meth:`Perception.process`):

1. the search (:mod:`~gazesel.vision.scheduler`): this frame's full-frame boxes, or none and
   the tracked faces are followed (:mod:`~gazesel.vision.follow`);
2. which faces to embed (:mod:`~gazesel.vision.observe`);
3. landmarks for every face, 4. head pose, 5. the identity observations that join this frame;
6. the tracker's update, then the wanted faces are embedded or sent to be.

**Fast by design** (:class:`~gazesel.vision.config.PerceptionConfig`; the defaults are gazesel's):

* faces are re-detected only in a region around each track (its last box scaled by
  ``roi_scale``, resized so the face is about ``roi_face_px`` wide, the size dlib's HOG
  detector finds cheaply), with a full-frame detection every ``detect_every`` frames (and
  whenever nobody is tracked) to find new people;
* the 128-D identity embedding (about 125 ms per face) is computed every frame until a track
  holds an identity (a clear match, ``clear_match_margin``, names it at once), then re-verified
  every ``reverify_every`` frames, or at once when the track's box jumps by more than
  ``reverify_jump`` of its width in a frame or an embedding disputes its identity; not for
  every face every frame;
* landmarks and head pose run for every detected face every frame (they are cheap and
  give θ).

How it runs (worker processes for the search and the embeddings, or everything in process) is
a :class:`~gazesel.vision.runtime.PerceptionRuntime`. ``gazesel.methods.PAPER.perception`` is
the paper's per-frame behaviour: a full-frame detection and an embedding for every face in
every frame. A single photo is :func:`gazesel.vision.faces_in_image`'s.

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

import time
from collections.abc import Hashable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._validate import check_pose
from ..tracking import FaceTracker, SmoothingConfig, TrackerConfig, TrackUpdate
from ..tracking.smoothing import DEFAULT_SMOOTHING, FilterFactory
from ._models import import_cv2
from .config import FOLLOW_MODES, IDENTITY_MODES, PerceptionConfig
from .follow import Follower, locate
from .observe import IdentityObserver
from .results import STAGES, PerceptionFrame, TrackedFace
from .runtime import IN_PROCESS, MAX_WORKERS, PerceptionRuntime
from .scheduler import scheduler_for

__all__ = ["PerceptionConfig", "PerceptionRuntime", "TrackedFace", "PerceptionFrame", "Perception",
           "IDENTITY_MODES", "FOLLOW_MODES", "STAGES", "IN_PROCESS", "MAX_WORKERS"]

_COMPONENTS = (("detector", "detect"), ("roi_detector", "detect"), ("landmarks", "locate"),
               ("headpose", "estimate"), ("embedder", "embed"))


def _components(camera: Any, gallery: Any, config: PerceptionConfig, given: dict[str, Any]) -> dict[str, Any]:
    """The stages' components: those ``given`` (not ``None``), the default backends for the rest
    (``check_detector``: the refit's check, the ROI detector when that was given)."""
    out = dict(given)
    from .detect import HogFaceDetector

    if out["detector"] is None:
        out["detector"] = HogFaceDetector(upsample=1)
    out["check_detector"] = out["roi_detector"]
    if out["roi_detector"] is None:
        out["roi_detector"] = HogFaceDetector(upsample=0 if config.roi_face_px is not None else 1)
        out["check_detector"] = HogFaceDetector(upsample=0, threshold=config.refit_check_threshold)
    if out["landmarks"] is None and (camera is not None or out["headpose"] is not None or gallery is not None):
        from .landmarks import LandmarkDetector

        out["landmarks"] = LandmarkDetector()
    if out["headpose"] is None and camera is not None:
        from .headpose import HeadPoseEstimator

        out["headpose"] = HeadPoseEstimator(camera)
    if out["embedder"] is None and gallery is not None:
        from .identity import FaceEmbedder

        out["embedder"] = FaceEmbedder()
    for name, method in _COMPONENTS:
        comp = out[name]
        if comp is not None and not callable(getattr(comp, method, None)):
            raise TypeError(f"{name}: expected an object with a {method}() method, got {type(comp).__name__}")
    return out


class Perception:
    """One robot's perception: frames in, tracked faces out (see the module).

    ``camera`` (a :class:`~gazesel.vision.PinholeCamera`) enables head pose (dx, dy, θ);
    without it faces are tracked and identified only. ``gallery`` (an
    :class:`~gazesel.vision.IdentityGallery`) enables identities; its names are the
    identities of the tracker (and so the columns of a robot's score report). ``config`` is a
    :class:`~gazesel.vision.config.PerceptionConfig`, ``tracker`` the
    :class:`~gazesel.tracking.TrackerConfig` and ``smoothing`` the tracks' Kalman filter
    (:class:`~gazesel.tracking.SmoothingConfig`, ``None``: none); all default to gazesel's
    (``gazesel.methods.GAZESEL``). ``runtime`` is how it runs, a
    :class:`~gazesel.vision.runtime.PerceptionRuntime` (default:
    :meth:`PerceptionRuntime.default_for(config) <gazesel.vision.runtime.PerceptionRuntime.default_for>`,
    2 worker processes, in process for a config that searches every frame).
    ``filter_factory`` replaces ``smoothing`` with any filter (see
    :mod:`gazesel.tracking.smoothing`). Any component may be given to replace the default
    backend: ``detector`` (full frame), ``roi_detector`` (re-detection in regions),
    ``landmarks``, ``headpose``, ``embedder``. A context manager (:meth:`start`, :meth:`close`).
    """

    def __init__(
        self,
        camera: Any = None,
        gallery: Any = None,
        config: PerceptionConfig | None = None,
        *,
        runtime: PerceptionRuntime | None = None,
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
        if runtime is None:
            runtime = PerceptionRuntime.default_for(config)
        elif not isinstance(runtime, PerceptionRuntime):
            raise TypeError(f"runtime: expected a PerceptionRuntime or None, got {type(runtime).__name__}")
        if tracker is not None and not isinstance(tracker, TrackerConfig):
            raise TypeError(f"tracker: expected a TrackerConfig or None, got {type(tracker).__name__}")
        self.config = config
        self.runtime = runtime
        self.camera = camera
        self.gallery = gallery
        identities: tuple[Hashable, ...] = () if gallery is None else tuple(gallery.names)
        parts = _components(camera, gallery, config, {"detector": detector, "roi_detector": roi_detector,
                                                      "landmarks": landmarks, "headpose": headpose,
                                                      "embedder": embedder})
        self.detector = parts["detector"]
        self.roi_detector = parts["roi_detector"]
        self.landmarks = parts["landmarks"]
        self.headpose = parts["headpose"]
        self.embedder = parts["embedder"]
        self.tracker = FaceTracker(identities, tracker, smoothing=smoothing, filter_factory=filter_factory)
        self._follower = Follower(config, self.tracker, self.roi_detector, parts["check_detector"], self.landmarks)
        self._observer = IdentityObserver(config, gallery, self.embedder, identities, self.tracker.config.window)
        self._scheduler = scheduler_for(runtime, self.detector, self.tracker, self._follower, self._observer,
                                        config.detect_every)
        self._frame = 0

    @property
    def identities(self) -> tuple[Hashable, ...]:
        """The identities the tracker can assign (the gallery's names), in score-column order."""
        return self.tracker.identities

    @property
    def frame_count(self) -> int:
        """How many frames :meth:`process` has been given."""
        return self._frame

    # ------------------------------------------------------------------ running
    @property
    def workers(self) -> Any:
        """The running :class:`~gazesel.vision.workers.PerceptionWorkers`, or ``None`` (``workers=0``,
        not started yet, or closed)."""
        return self._scheduler.workers

    @property
    def searches(self) -> int:
        """How many full-frame searches have joined the tracker so far."""
        return self._scheduler.searches

    def start(self) -> Perception:
        """Start the worker processes (``runtime.workers >= 1``) and wait until their models are loaded.

        :meth:`process` starts them itself on the first frame; calling this first keeps that
        start-up (seconds) out of the first frame. Nothing to do with ``workers=0``. Idempotent.
        """
        self._scheduler.start()
        return self

    def close(self) -> None:
        """Stop the worker processes (idempotent; a later :meth:`process` starts new ones)."""
        self._scheduler.close()

    def __enter__(self) -> Perception:
        return self.start()

    def __exit__(self, *exc: Any) -> None:
        self.close()

    # ------------------------------------------------------------------ one frame
    def process(self, image: Any, *, robot_pose: Any = None, timestamp: float | None = None) -> PerceptionFrame:
        """Process one BGR frame ``(H, W, 3) uint8``.

        ``robot_pose`` ``(x, y, yaw)`` is this robot's world pose (enables the faces' world
        poses and, with the tracker's ``ego_motion``, moves the tracks by the robot's turn).
        ``timestamp`` (seconds) is passed to the tracker.
        """
        img, own = self._checked(image, robot_pose)
        timings = dict.fromkeys(STAGES, 0.0)
        frame = self._frame
        if own is not None and self.camera is not None:  # ego-motion: the turn since the previous frame
            self.tracker.follow_turn(float(own[2]), focal=float(self.camera.fx), centre=float(self.camera.cx))
        cv2 = import_cv2()
        rgb = cv2.cvtColor(np.ascontiguousarray(img), cv2.COLOR_BGR2RGB)  # one conversion, shared by every stage

        # 1. this frame's faces: the search's, or the tracked faces followed
        xyxy, known_lm, full = self._faces_found(frame, img, rgb, timings)
        n = xyxy.shape[0]
        # 2. which detections need an embedding
        t0 = time.perf_counter()
        predicted = self.tracker.match(xyxy)
        live = {t.id: t for t in self.tracker.tracks}
        timings["track"] += time.perf_counter() - t0
        want = self._observer.wanted(frame, xyxy, predicted, live, self._scheduler.busy())
        # 3. landmarks (every face: head pose needs them, and they align the embedding), 4. head pose
        lm = self._landmarks(img, rgb, xyxy, known_lm, timings)
        head, thetas, poses = self._head_poses(lm, n, own, timings)
        # 5. identity observations
        observations = self._scheduler.observations(frame, img, xyxy, lm, want, predicted, timings)
        # 6. tracker update; the wanted faces are embedded or sent to be
        t0 = time.perf_counter()
        votes, confidences, observed = self._observer.evidence(n, observations)
        update = self.tracker.update(
            xyxy, votes=votes, confidences=confidences, observed=observed,
            poses=poses if self.headpose is not None and own is not None else None,
            thetas=thetas if self.headpose is not None else None, payloads=head, timestamp=timestamp,
        )
        self._scheduler.dispatch(frame, img, xyxy, lm, want, update, timings)
        self._observer.judge(update, observations)
        self._follower.after_update(update, frame)
        timings["track"] += time.perf_counter() - t0

        self._frame += 1
        return PerceptionFrame(frame=frame, faces=self._tracked_faces(update, head, own, observations),
                               update=update, identities=self.identities, full_detection=bool(full),
                               embedded=len(observations), timings=timings)

    def _checked(self, image: Any, robot_pose: Any) -> tuple[NDArray[np.uint8], NDArray[np.float64] | None]:
        from .detect import check_image

        img = check_image(image)
        if self.camera is not None and hasattr(self.camera, "check_image"):
            self.camera.check_image(img)
        own = None if robot_pose is None else check_pose(robot_pose, "robot_pose")
        if own is not None and own.shape != (3,):
            raise ValueError(f"robot_pose: expected one pose (x, y, yaw) of shape (3,), got {own.shape}")
        return img, own

    def _faces_found(self, frame: int, img: NDArray[np.uint8], rgb: NDArray[np.uint8], timings: dict[str, float]
                     ) -> tuple[NDArray[np.float64], NDArray[np.float64] | None, bool]:
        """``(xyxy, landmarks or None, searched)``: the search's boxes, or the followed faces."""
        boxes, searched = self._scheduler.search(frame, img, rgb, timings)
        if boxes is not None:
            return boxes, None, searched
        t0 = time.perf_counter()
        xyxy, known_lm = self._follower.follow(img, rgb, frame)
        timings["refit" if self._follower.refitting else "roi_detect"] = time.perf_counter() - t0
        return xyxy, known_lm, searched

    def _landmarks(self, img: NDArray[np.uint8], rgb: NDArray[np.uint8], xyxy: NDArray[np.float64],
                   known: NDArray[np.float64] | None, timings: dict[str, float]) -> NDArray[np.float64] | None:
        """The 68 landmarks of every face: those fitted while following, the rest fitted now."""
        if self.landmarks is None or not xyxy.shape[0]:
            return None
        t0 = time.perf_counter()
        if known is None:
            lm = locate(self.landmarks, img, rgb, xyxy)
        else:
            lm = known.copy()
            missing = np.flatnonzero(np.isnan(lm[:, 0, 0]))
            if missing.size:
                lm[missing] = locate(self.landmarks, img, rgb, xyxy[missing])
        timings["landmarks"] = time.perf_counter() - t0
        return lm

    def _head_poses(self, lm: NDArray[np.float64] | None, n: int, own: NDArray[np.float64] | None,
                    timings: dict[str, float]) -> tuple[list[Any], list[Any], list[Any]]:
        """``(head poses, thetas, world poses)`` per detection (``None`` where there is none)."""
        head: list[Any] = [None] * n
        thetas: list[Any] = [None] * n
        poses: list[Any] = [None] * n
        if self.headpose is None or lm is None:
            return head, thetas, poses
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
        return head, thetas, poses

    @staticmethod
    def _tracked_faces(update: TrackUpdate, head: list[Any], own: NDArray[np.float64] | None,
                       observations: dict[int, Any]) -> tuple[TrackedFace, ...]:
        faces = []
        for t in update.tracks:
            if t.detection is None:
                continue
            hp = head[t.detection]
            faces.append(TrackedFace(
                track=t.id, identity=t.identity, confidence=t.identity_share, confirmed=t.confirmed, box=t.box,
                dx=float(hp.dx) if hp else None, dy=float(hp.dy) if hp else None,
                theta=t.theta if hp else None, world_pose=t.pose if (hp and own is not None) else None,
                head_pose=hp, embedded=t.detection in observations,
            ))
        return tuple(faces)

    def __repr__(self) -> str:
        return f"Perception(config={self.config!r}, runtime={self.runtime!r}, identities={len(self.identities)})"
