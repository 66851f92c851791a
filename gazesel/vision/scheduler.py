"""Where a perception's heavy stages run: in this process, or in worker processes, behind one interface.

The full-frame search for new faces and the identity embeddings are the two heavy stages of
:class:`~gazesel.vision.pipeline.Perception`. A :class:`Scheduler` runs them; the perception's
frame order calls it at three points, the same for both kinds:

1. :meth:`Scheduler.search` — at the start of a frame: this frame's full-frame boxes, or
   ``None`` when the tracked faces are to be followed (a search that finished in a worker joins
   the follower instead);
2. :meth:`Scheduler.observations` — once this frame's detections and the faces to embed are
   known: the identity observations that join this frame's update, by detection;
3. :meth:`Scheduler.dispatch` — after the tracker's update: the faces to embed are recorded as
   embedded (in process) or sent to the workers (with the tracks they now belong to).

:class:`InProcess` (``PerceptionRuntime(workers=0)``) runs everything at once, in order: a
frame holds its own search (every ``detect_every`` frames, and whenever nobody is tracked) and
its own embeddings. :class:`InWorkers` runs them in a
:class:`~gazesel.vision.workers.PerceptionWorkers` pool while the frames go on (see
:class:`~gazesel.vision.runtime.PerceptionRuntime`). :func:`scheduler_for` picks one.
"""

from __future__ import annotations

import math
import time
from abc import ABC, abstractmethod
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .follow import Follower
from .observe import IdentityObserver
from .runtime import PerceptionRuntime

__all__ = ["Scheduler", "InProcess", "InWorkers", "scheduler_for"]

_HISTORY_FRAMES = 300  # the tracks' boxes are kept this many frames back, for a search that joins late

QUICK_EVERY = 3
"""With workers and ``search_first_pass``, a free embedding worker runs a quick search (the
detector's first pass: faces from about 80 px, about 20 ms) of the current frame at most every
this many frames while no embedding waits and no face is being named (a track without an identity
is embedded every frame until its window is full: the worker is its), so a near face that steps
into view is found within a few frames, not half a full search's period later."""

FILE_SEARCH_AGE = 10
"""With ``file_wait``, a frame waits for the search in flight once it was sent this many times
``detect_every`` frames before (100 by default: about a second of a file read at 100 fps), so a
new face in a file is found within a bounded number of frames however slow the search is beside
a frame loop that runs flat out, and a file read at 100-200 fps rarely waits for it."""


class Scheduler(ABC):
    """Runs a perception's full-frame search and embeddings (see the module).

    ``tracker`` is the perception's :class:`~gazesel.tracking.FaceTracker`, ``follower`` its
    :class:`~gazesel.vision.follow.Follower` and ``observer`` its
    :class:`~gazesel.vision.observe.IdentityObserver`; ``detector`` searches the full frame.
    """

    def __init__(self, detector: Any, tracker: Any, follower: Follower, observer: IdentityObserver) -> None:
        self.detector = detector
        self.tracker = tracker
        self.follower = follower
        self.observer = observer
        self.searches = 0

    @property
    def workers(self) -> Any:
        """The running :class:`~gazesel.vision.workers.PerceptionWorkers`, or ``None``."""
        return None

    def start(self) -> None:  # noqa: B027 - nothing to start in process
        """Start what runs the stages (idempotent)."""

    def close(self) -> None:  # noqa: B027 - nothing to stop in process
        """Stop what runs the stages (idempotent)."""

    def busy(self) -> set[int]:
        """The tracks with an embedding in flight (not to be embedded again meanwhile)."""
        return set()

    @abstractmethod
    def search(self, frame: int, img: NDArray[np.uint8], rgb: NDArray[np.uint8], timings: dict[str, float]
               ) -> tuple[NDArray[np.float64] | None, bool]:
        """``(boxes, searched)``: this frame's full-frame boxes (``None``: follow the tracks) and
        whether a full-frame search joined this frame."""

    @abstractmethod
    def observations(self, frame: int, img: NDArray[np.uint8], xyxy: NDArray[np.float64],
                     landmarks: NDArray[np.float64] | None, want: NDArray[np.bool_], predicted: NDArray[np.int64],
                     timings: dict[str, float]) -> dict[int, Any]:
        """The identity observations (:meth:`IdentityObserver.observe`) joining this frame, by detection."""

    @abstractmethod
    def dispatch(self, frame: int, img: NDArray[np.uint8], xyxy: NDArray[np.float64],
                 landmarks: NDArray[np.float64] | None, want: NDArray[np.bool_], update: Any,
                 timings: dict[str, float]) -> None:
        """After the tracker's ``update``: the wanted faces are embedded, or sent to be."""


class InProcess(Scheduler):
    """Both stages in this process, in order (``workers=0``): deterministic, frame-exact."""

    def __init__(self, detector: Any, tracker: Any, follower: Follower, observer: IdentityObserver,
                 detect_every: int) -> None:
        super().__init__(detector, tracker, follower, observer)
        self.detect_every = detect_every

    def search(self, frame: int, img: NDArray[np.uint8], rgb: NDArray[np.uint8], timings: dict[str, float]
               ) -> tuple[NDArray[np.float64] | None, bool]:
        if frame % self.detect_every != 0 and self.tracker.track_ids:
            return None, False
        t0 = time.perf_counter()
        self.follower.anchors.clear()
        det = self.detector.detect_rgb(rgb) if hasattr(self.detector, "detect_rgb") else self.detector.detect(img)
        self.searches += 1
        timings["detect"] += time.perf_counter() - t0
        return np.array(det.xyxy, dtype=np.float64).reshape(-1, 4), True

    def observations(self, frame: int, img: NDArray[np.uint8], xyxy: NDArray[np.float64],
                     landmarks: NDArray[np.float64] | None, want: NDArray[np.bool_], predicted: NDArray[np.int64],
                     timings: dict[str, float]) -> dict[int, Any]:
        if not want.any():
            return {}
        t0 = time.perf_counter()
        idx = np.flatnonzero(want)
        emb = self.observer.embedder.embed(img, xyxy[idx], None if landmarks is None else landmarks[idx])
        timings["embed"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        out = dict(zip(idx.tolist(), self.observer.observe(emb), strict=True))
        timings["identify"] = time.perf_counter() - t0
        return out

    def dispatch(self, frame: int, img: NDArray[np.uint8], xyxy: NDArray[np.float64],
                 landmarks: NDArray[np.float64] | None, want: NDArray[np.bool_], update: Any,
                 timings: dict[str, float]) -> None:
        for d in np.flatnonzero(want).tolist():
            self.observer.embedded(int(update.detection_track[d]), frame)


class InWorkers(Scheduler):
    """Both stages in worker processes while the frames go on (``workers >= 1``; see
    :class:`~gazesel.vision.runtime.PerceptionRuntime`)."""

    def __init__(self, detector: Any, tracker: Any, follower: Follower, observer: IdentityObserver,
                 runtime: PerceptionRuntime) -> None:
        super().__init__(detector, tracker, follower, observer)
        self.runtime = runtime
        self._pool: Any = None
        self._history: dict[int, dict[int, NDArray[np.float64]]] = {}  # frame -> {track: box}
        self._arrived: dict[int, tuple[int, Any]] = {}  # track -> (frame embedded, observation)
        self._inflight: set[int] = set()  # tracks with an embedding job in a worker
        self._embed_waiting = False  # faces wanted an embedding and no worker was free
        self._searching: int | None = None  # the frame of the search in flight
        self._quick = -(10**9)  # the frame of the last quick search sent
        self._quick_pending: int | None = None  # the frame of the quick search in flight

    @property
    def workers(self) -> Any:
        return self._pool

    def start(self) -> None:
        if self._pool is None:
            from .workers import PerceptionWorkers

            embedder = self.observer.embedder if self.observer.active else None
            self._pool = PerceptionWorkers(self.runtime.workers, self.detector, embedder,
                                           start_method=self.runtime.worker_start,
                                           nice=self.runtime.worker_nice).start()

    def close(self) -> None:
        pool, self._pool = self._pool, None
        if pool is not None:
            pool.close()
        self._inflight.clear()
        self._searching = self._quick_pending = None
        self.follower.new_faces.clear()

    def busy(self) -> set[int]:
        return self._inflight | set(self._arrived)  # in a worker, or back and about to join this frame

    # ------------------------------------------------------------------ the frame's three points
    def search(self, frame: int, img: NDArray[np.uint8], rgb: NDArray[np.uint8], timings: dict[str, float]
               ) -> tuple[NDArray[np.float64] | None, bool]:
        t0 = time.perf_counter()
        self.start()
        # one worker for both: embeddings that wait go first (else a search would always take it)
        if self._pool.search_free() and not (self.runtime.workers == 1 and self._embed_waiting):
            self._pool.submit_search(frame, img, first_pass=self.follower.config.search_first_pass)
            self._searching = frame
        searched = self._collect(frame)
        timings["detect"] += time.perf_counter() - t0
        return None, searched

    def observations(self, frame: int, img: NDArray[np.uint8], xyxy: NDArray[np.float64],
                     landmarks: NDArray[np.float64] | None, want: NDArray[np.bool_], predicted: NDArray[np.int64],
                     timings: dict[str, float]) -> dict[int, Any]:
        out: dict[int, Any] = {}
        if not self._arrived:
            return out
        for d in range(xyxy.shape[0]):
            got = self._arrived.pop(int(predicted[d]), None) if predicted[d] >= 0 else None
            if got is not None:
                out[d] = got[1]
        live = set(self.tracker.track_ids)
        for tid in [t for t in self._arrived if t not in live]:
            del self._arrived[tid]
        return out

    def dispatch(self, frame: int, img: NDArray[np.uint8], xyxy: NDArray[np.float64],
                 landmarks: NDArray[np.float64] | None, want: NDArray[np.bool_], update: Any,
                 timings: dict[str, float]) -> None:
        t0 = time.perf_counter()
        tracks = {t.id: t for t in update.tracks}
        window = self.tracker.config.window
        dets = np.flatnonzero(want).tolist()
        tids = [int(update.detection_track[d]) for d in dets]
        # a face without a name first (the one that has waited longest), then the others as they came
        order = sorted(range(len(dets)), key=lambda i: (tracks[tids[i]].identity is not None,
                                                        tracks[tids[i]].observations, tids[i]))
        sent = self._submit(frame, img, xyxy, landmarks, [dets[i] for i in order], [tids[i] for i in order])
        self._embed_waiting = bool(dets) and not sent
        self._history[frame] = {t.id: t.box.copy() for t in update.tracks if t.detection is not None}
        naming = any(t.identity is None and t.observations < window for t in update.tracks)  # embedded each frame
        if (not dets and not naming and self.follower.config.search_first_pass and frame - self._quick >= QUICK_EVERY
                and self._pool.submit_quick(frame, img)):
            self._quick = self._quick_pending = frame
        for f in [f for f in self._history if f < frame - _HISTORY_FRAMES]:
            del self._history[f]
        for t in update.removed:
            self._arrived.pop(t.id, None)
        timings["embed"] = time.perf_counter() - t0

    # ------------------------------------------------------------------ results
    def _collect(self, frame: int) -> bool:
        """Take the workers' finished jobs; ``True`` when a search joined this frame.

        With ``file_wait`` > 0 this waits (at most that long in all) while :meth:`_late` says a
        result this frame should have is still in flight."""
        searched = False
        wait = self.runtime.file_wait
        deadline = time.perf_counter() + wait
        results = self._pool.results()
        while True:
            for r in results:
                if r.kind == "quick":  # its large faces join as a search's first pass does
                    self.follower.join_search(r.frame, self._history.get(r.frame, {}), *r.value)
                    self._quick_pending = None
                elif r.kind == "search":
                    self.follower.join_search(r.frame, self._history.get(r.frame, {}), *r.value)
                    if not r.partial:  # a search's first pass: the rest of it follows
                        searched = True
                        self.searches += 1
                        self._searching = None
                else:
                    self._join_embeddings(r.frame, r.job, r.value)
            self._prune()
            if wait <= 0 or time.perf_counter() >= deadline or not self._late(frame):
                return searched
            results = self._pool.results(wait=min(0.01, max(deadline - time.perf_counter(), 0.0)))

    def _prune(self) -> None:
        """Forget the tracks' boxes of frames that no search in flight was sent with."""
        pending = [f for f in (self._searching, self._quick_pending) if f is not None]
        for f in [f for f in self._history if not pending or f < min(pending)]:
            del self._history[f]

    def _late(self, frame: int) -> bool:
        """Whether a result that this frame of a file should have is still in flight: the
        search while nobody is tracked, or once it was sent :data:`FILE_SEARCH_AGE` times
        ``detect_every`` frames ago; an embedding of a track that holds no identity yet while its
        window fills (as the in-process pipeline has them, but the search and the other frames
        run meanwhile)."""
        if self._searching is not None and (
                frame - self._searching >= FILE_SEARCH_AGE * self.follower.config.detect_every):
            return True
        if not self.tracker.track_ids and not self.follower.new_faces and not self._pool.search_free():
            return True
        if not self._inflight:
            return False
        window = self.tracker.config.window
        return any(t.id in self._inflight and t.id not in self._arrived and t.identity is None
                   and t.observations < window for t in self.tracker.tracks)

    def _join_embeddings(self, at: int, tids: list[int], emb: NDArray[np.float64]) -> None:
        live = set(self.tracker.track_ids)
        for tid in tids:
            self._inflight.discard(tid)
        keep = [i for i, t in enumerate(tids) if t in live]
        if keep:
            for i, o in zip(keep, self.observer.observe(emb[keep]), strict=True):
                self._arrived[tids[i]] = (at, o)

    def _submit(self, frame: int, img: NDArray[np.uint8], xyxy: NDArray[np.float64],
                lm: NDArray[np.float64] | None, dets: list[int], tids: list[int]) -> bool:
        """Send the first faces of ``dets`` (of tracks ``tids``, in order of urgency) to the free
        embedding workers, one face per worker, each cut out with a margin. One face per job keeps
        a job short (about 100 ms), so a face that appears waits for at most one face's embedding
        before its own; the faces not sent are wanted again by the next frame."""
        free = self._pool.embed_free_count()
        if not dets or not free:
            return False
        dets, tids = dets[:free], tids[:free]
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
        for i in range(len(dets)):
            job = [tids[i]]
            if not self._pool.submit_embed(frame, job, [crops[i]], [boxes[i]], [lms[i]]):
                return False
            self._inflight.update(job)
            for t in job:
                self.observer.embedded(t, frame)
        return True


def scheduler_for(runtime: PerceptionRuntime, detector: Any, tracker: Any, follower: Follower,
                  observer: IdentityObserver, detect_every: int) -> Scheduler:
    """:class:`InProcess` for ``runtime.workers == 0``, else :class:`InWorkers`."""
    if runtime.workers == 0:
        return InProcess(detector, tracker, follower, observer, detect_every)
    return InWorkers(detector, tracker, follower, observer, runtime)
