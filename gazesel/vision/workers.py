"""Worker processes for the heavy stages of :class:`~gazesel.vision.pipeline.Perception`.

The full-frame search for new faces (a HOG pass over the whole frame, about 100 ms at
upsample 1) and the 128-D face embeddings (about 100 ms per face) run in worker processes,
so the frame loop tracks every frame meanwhile. dlib holds the GIL, so threads would not
help; the workers are processes started with ``spawn`` (or ``forkserver``), never ``fork``,
since the parent may run Zenoh or other threads.

* Worker 0 runs the searches; with two or more workers the others run the embeddings and,
  when free, quick searches (:meth:`PerceptionWorkers.submit_quick`: the detector's first pass);
  with one worker it runs both (the caller decides the order by what it submits). Every worker
  builds the detector; the embedding workers build the embedder.
* Each worker has at most one job in flight: :meth:`PerceptionWorkers.submit_search` and
  :meth:`~PerceptionWorkers.submit_embed` return ``False`` at once when no worker of that
  kind is free, so nothing queues and no frame waits. The jobs go out through one sender
  thread per worker (a frame is about 1 MB; a pipe write of that size would otherwise make
  the frame loop wait for the worker to read it).
* Results come back stamped with the frame index and job id they were submitted with
  (:meth:`~PerceptionWorkers.results`, non-blocking).
* The workers ignore SIGINT (the parent stops them), exit when the parent closes the pool
  or dies (their pipe ends), and :meth:`~PerceptionWorkers.close` is idempotent: it asks
  each worker to stop, waits ``join_timeout`` seconds, then terminates it.

The workers never re-import the parent's ``__main__`` module (multiprocessing's ``spawn`` and
``forkserver`` would, running a script's top-level code again in every worker), so a script
that builds a :class:`~gazesel.vision.pipeline.Perception` with workers needs no
``if __name__ == "__main__":`` guard: the worker's code lives in this module.

The detector and the embedder are sent to the workers as build specifications (dlib
models are not picklable): :class:`~gazesel.vision.detect.HogFaceDetector`,
:class:`~gazesel.vision.detect.CnnFaceDetector` and
:class:`~gazesel.vision.identity.FaceEmbedder` by their parameters, any other component
by pickling it (it must then be picklable, e.g. a module-level class).
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import pickle
import queue
import signal
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from .._validate import check_count, check_int, check_number

__all__ = ["PerceptionWorkers", "WorkerResult", "WorkerError", "START_METHODS"]

SEARCH_NICE_OFFSET = 5
"""With two or more workers, the search worker's niceness is the embedding workers' plus this (at most 19)."""

START_METHODS = ("spawn", "forkserver")
"""The multiprocessing start methods a :class:`PerceptionWorkers` pool may use (never fork)."""


class WorkerError(RuntimeError):
    """A perception worker failed to start, died, or raised while running a job."""


@dataclass(frozen=True)
class WorkerResult:
    """One finished job: ``kind`` (``"search"`` or ``"embed"``), the ``frame`` index and
    ``job`` id it was submitted with, and its ``value``: ``(xyxy (n, 4), scores (n,))`` for
    a search, the embeddings ``(m, 128)`` of its ``m`` faces for an embedding job.
    ``partial``: the first pass of a search submitted with ``first_pass=True`` (its large
    faces; the search itself follows, with every face)."""

    kind: str
    frame: int
    job: Any
    value: Any
    partial: bool = False


def _boxes(det: Any) -> tuple[np.ndarray, np.ndarray]:
    return (np.array(det.xyxy, dtype=np.float64).reshape(-1, 4), np.array(det.scores, dtype=np.float64).reshape(-1))


def _spec(component: Any) -> Any:
    """A picklable recipe that rebuilds ``component`` in a worker."""
    if component is None:
        return None
    from .detect import CnnFaceDetector, HogFaceDetector
    from .identity import FaceEmbedder

    if type(component) is HogFaceDetector:
        return ("hog", {"upsample": component.upsample, "threshold": component.threshold})
    if type(component) is CnnFaceDetector:
        return ("cnn", {"upsample": component.upsample})
    if type(component) is FaceEmbedder:
        return ("embedder", {"jitter": component.jitter, "min_face_px": component.min_face_px,
                             "model_path": component.model_path, "landmarks_path": component.landmarks_path})
    try:
        return ("pickle", pickle.dumps(component))
    except Exception as exc:  # noqa: BLE001 - any pickling failure means the same thing here
        raise TypeError(f"{type(component).__name__} cannot be sent to a worker process: it is not one of "
                        f"gazesel's backends and it cannot be pickled ({exc}); make it picklable or run the "
                        f"pipeline in process (PerceptionRuntime(workers=0))") from None


def _build(spec: Any) -> Any:
    if spec is None:
        return None
    kind, args = spec
    if kind == "hog":
        from .detect import HogFaceDetector

        return HogFaceDetector(**args)
    if kind == "cnn":
        from .detect import CnnFaceDetector

        return CnnFaceDetector(**args)
    if kind == "embedder":
        from .identity import FaceEmbedder

        return FaceEmbedder(args["jitter"], min_face_px=args["min_face_px"], model_path=args["model_path"],
                            landmarks_path=args["landmarks_path"])
    return pickle.loads(args)


def _worker_main(conn: Any, detector_spec: Any, embedder_spec: Any, nice: int) -> None:
    """A worker's loop: build the components, then run jobs until told to stop or the pipe ends."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent stops the workers
    if nice and hasattr(os, "nice"):  # POSIX; elsewhere the workers run at the parent's priority
        with contextlib.suppress(OSError):
            os.nice(nice)
    try:
        detector = _build(detector_spec)
        embedder = _build(embedder_spec)
    except Exception as exc:  # noqa: BLE001 - reported to the parent, which raises
        conn.send(("failed", f"{type(exc).__name__}: {exc}"))
        return
    conn.send(("ready", None))
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return
        if msg is None:
            return
        kind, frame, job, payload = msg
        try:
            value: Any
            if kind == "search":
                image, first_pass = payload
                coarse = detector.first_pass() if first_pass and hasattr(detector, "first_pass") else None
                if coarse is not None:
                    conn.send(("partial", (kind, frame, job, _boxes(coarse.detect(image)))))
                value = _boxes(detector.detect(image))
            elif kind == "quick":
                coarse = detector.first_pass() if hasattr(detector, "first_pass") else None
                value = _boxes((coarse or detector).detect(payload))
            else:
                value = np.concatenate([np.asarray(embedder.embed(image, boxes, landmarks), dtype=np.float64)
                                        for image, boxes, landmarks in payload]).reshape(len(payload), -1)
            conn.send(("done", (kind, frame, job, value)))
        except (EOFError, OSError, BrokenPipeError):
            return
        except Exception as exc:  # noqa: BLE001 - reported to the parent, which raises
            try:
                conn.send(("error", f"{kind} job of frame {frame}: {type(exc).__name__}: {exc}"))
            except (EOFError, OSError):
                return


@contextlib.contextmanager
def _main_not_reimported() -> Iterator[None]:
    """While it is held, a process started with ``spawn``/``forkserver`` does not import ``__main__``.

    multiprocessing records ``__main__.__spec__`` / ``__file__`` when a process starts and the
    child runs that module again (as ``__mp_main__``) so that functions defined there can be
    unpickled. A worker's target and arguments live in gazesel, so that import is not needed, and
    it would run an unguarded script's top-level code again (building another pipeline, which
    fails in a child that is still starting)."""
    main = sys.modules.get("__main__")
    saved = {k: main.__dict__[k] for k in ("__spec__", "__file__") if main is not None and k in main.__dict__}
    try:
        if main is not None:
            main.__dict__["__spec__"] = None
            main.__dict__.pop("__file__", None)
        yield
    finally:
        if main is not None:
            for k in ("__spec__", "__file__"):
                if k in saved:
                    main.__dict__[k] = saved[k]
                else:
                    main.__dict__.pop(k, None)


class _Worker:
    def __init__(self, ctx: Any, index: int, detector_spec: Any, embedder_spec: Any, nice: int) -> None:
        self.index = index
        self.conn, child = ctx.Pipe(duplex=True)
        self.process = ctx.Process(target=_worker_main, args=(child, detector_spec, embedder_spec, nice),
                                   name=f"gazesel-perception-{index}", daemon=True)
        with _main_not_reimported():
            self.process.start()
        child.close()
        self.busy = False
        self.jobs = 0
        self._outbox: queue.Queue[Any] = queue.Queue(maxsize=1)
        self._sender = threading.Thread(target=self._send_loop, name=f"gazesel-perception-send-{index}", daemon=True)
        self._sender.start()

    def _send_loop(self) -> None:
        while True:
            msg = self._outbox.get()
            try:
                self.conn.send(msg)
            except (OSError, ValueError, BrokenPipeError):
                return
            if msg is None:
                return

    def submit(self, msg: Any) -> None:
        self.busy = True
        self.jobs += 1
        self._outbox.put_nowait(msg)  # at most one job in flight: the box is always empty here

    def stop(self) -> None:
        with contextlib.suppress(queue.Full):
            self._outbox.put(None, timeout=1.0)


class PerceptionWorkers:
    """``n`` worker processes for the full-frame search (``detector``) and the embeddings (``embedder``).

    ``start_method``: ``"spawn"`` (default) or ``"forkserver"``. ``nice``: the workers'
    niceness increment (10: the frame loop comes first on a shared machine; 0: none). With two
    or more workers the search worker runs :data:`SEARCH_NICE_OFFSET` steps nicer still, so
    where the workers share a core (two cores: the frame loop has the other) the embeddings of
    new tracks, which their identities wait for, come before the next search.
    :meth:`start` launches them and waits up to ``ready_timeout`` seconds until every
    worker has built its models (a start-up cost, not a frame's). A context manager.
    """

    def __init__(self, n: int, detector: Any, embedder: Any = None, *, start_method: str = "spawn",
                 nice: int = 10, ready_timeout: float = 120.0, join_timeout: float = 5.0) -> None:
        n = check_count(n, "n")  # worker processes
        if start_method not in START_METHODS:
            raise ValueError(f"start_method: expected one of {START_METHODS} (never fork: the parent may run "
                             f"threads), got {start_method!r}")
        nice = check_int(nice, "nice", 0, 19)  # a niceness increment
        if detector is None:
            raise ValueError("detector: the search worker needs a detector, got None")
        self.n = n
        self.start_method = start_method
        self.nice = nice
        self.ready_timeout = check_number(ready_timeout, "ready_timeout", unit="seconds")
        self.join_timeout = check_number(join_timeout, "join_timeout", unit="seconds")
        self._detector_spec = _spec(detector)
        self._embedder_spec = _spec(embedder)
        self._workers: list[_Worker] = []
        self._closed = False

    # ------------------------------------------------------------------ life cycle
    @property
    def started(self) -> bool:
        return bool(self._workers)

    def start(self) -> PerceptionWorkers:
        """Launch the workers and wait until each is ready; idempotent."""
        if self._closed:
            raise WorkerError("the perception workers were closed; build new ones")
        if self._workers:
            return self
        ctx = mp.get_context(self.start_method)
        try:
            for i in range(self.n):
                embedder = self._embedder_spec if (i > 0 or self.n == 1) else None
                detector = self._detector_spec  # the embedding workers run quick searches (submit_quick)
                nice = min(self.nice + SEARCH_NICE_OFFSET, 19) if (i == 0 and self.n > 1) else self.nice
                self._workers.append(_Worker(ctx, i, detector, embedder, nice))
            deadline = time.monotonic() + self.ready_timeout
            for w in self._workers:
                left = deadline - time.monotonic()
                if left <= 0 or not w.conn.poll(left):
                    raise WorkerError(f"perception worker {w.index} was not ready within {self.ready_timeout:g} s")
                try:
                    status, detail = w.conn.recv()
                except (EOFError, OSError):
                    raise WorkerError(f"perception worker {w.index} exited while starting "
                                      f"(exit code {w.process.exitcode})") from None
                if status != "ready":
                    raise WorkerError(f"perception worker {w.index} could not build its models: {detail}")
        except BaseException:
            self.close()
            raise
        return self

    def close(self) -> None:
        """Stop every worker (idempotent): ask, wait ``join_timeout`` s, then terminate."""
        self._closed = True
        workers, self._workers = self._workers, []
        for w in workers:
            w.stop()
        deadline = time.monotonic() + self.join_timeout
        for w in workers:
            w.process.join(max(deadline - time.monotonic(), 0.0))
            if w.process.is_alive():
                w.process.terminate()
                w.process.join(1.0)
            if w.process.is_alive():
                w.process.kill()
                w.process.join(1.0)
            w.conn.close()

    def __enter__(self) -> PerceptionWorkers:
        return self.start()

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def __del__(self) -> None:  # a pool dropped without close() still stops its processes
        try:  # noqa: SIM105  at interpreter shutdown module globals such as contextlib may already be gone
            self.close()
        except Exception:  # noqa: BLE001 - interpreter shutdown
            pass

    @property
    def pids(self) -> tuple[int, ...]:
        """The worker processes' ids (empty before :meth:`start` and after :meth:`close`)."""
        return tuple(int(w.process.pid) for w in self._workers)

    # ------------------------------------------------------------------ jobs
    def _pool(self, kind: str) -> list[_Worker]:
        """The workers that run jobs of ``kind``: worker 0 the searches, the others the embeddings
        (with one worker, it runs both)."""
        if not self._workers:
            raise WorkerError("the perception workers are not running (call start(); close() stops them)")
        return self._workers[:1] if kind == "search" else self._workers[1:] if self.n > 1 else self._workers

    def _free(self, kind: str) -> _Worker | None:
        return next((w for w in self._pool(kind) if not w.busy), None)

    def search_free(self) -> bool:
        """Whether a search can be submitted now."""
        return self._free("search") is not None

    def embed_free(self) -> bool:
        """Whether an embedding job can be submitted now."""
        return self._free("embed") is not None

    def embed_free_count(self) -> int:
        """How many embedding jobs can be submitted now (one per free embedding worker)."""
        return sum(not w.busy for w in self._pool("embed"))

    def submit_search(self, frame: int, image: np.ndarray, *, first_pass: bool = False) -> bool:
        """Search ``image`` (BGR, copied) for faces; ``False`` (nothing sent) when the search worker is busy.

        ``first_pass``: when the detector has a cheaper first pass (``detector.first_pass()``,
        e.g. :meth:`~gazesel.vision.detect.HogFaceDetector.first_pass`), its faces come first, as a
        ``partial`` result, and the search's own result after it."""
        w = self._free("search")
        if w is None:
            return False
        w.submit(("search", int(frame), None, (np.array(image, copy=True), bool(first_pass))))
        return True

    def submit_quick(self, frame: int, image: np.ndarray) -> bool:
        """Search ``image`` (BGR, copied) with the detector's first pass only (its large faces; the
        whole detector when it has none) on a free embedding worker (with two or more workers);
        ``False`` (nothing sent) when none is free or there is no embedding worker. The result's
        kind is ``"quick"``."""
        if self.n < 2:
            return False
        w = self._free("embed")
        if w is None:
            return False
        w.submit(("quick", int(frame), None, np.array(image, copy=True)))
        return True

    def submit_embed(self, frame: int, job: Any, images: list[np.ndarray], boxes: list[np.ndarray],
                     landmarks: list[np.ndarray | None]) -> bool:
        """Embed faces: face ``i`` at ``boxes[i]`` (4,) with ``landmarks[i]`` ((68, 2) or ``None``) in
        ``images[i]`` (BGR, e.g. a cut-out around it; copied). The result is ``(len(images), 128)``.
        ``False`` (nothing sent) when no embedding worker is free."""
        if not (len(images) == len(boxes) == len(landmarks)):
            raise ValueError(f"images, boxes, landmarks: expected one of each per face, got {len(images)}, "
                             f"{len(boxes)}, {len(landmarks)}")
        w = self._free("embed")
        if w is None:
            return False
        faces = [(np.array(img, copy=True), np.array(b, dtype=np.float64).reshape(1, 4),
                  None if lm is None else np.array(lm, dtype=np.float64).reshape(1, 68, 2))
                 for img, b, lm in zip(images, boxes, landmarks, strict=True)]
        w.submit(("embed", int(frame), job, faces))
        return True

    def results(self, wait: float = 0.0) -> list[WorkerResult]:
        """The jobs finished since the last call (waiting at most ``wait`` s for a first one)."""
        if not self._workers:
            return []
        out: list[WorkerResult] = []
        for w in self._workers:
            if not w.busy:
                continue
            try:
                ready = w.conn.poll(wait if not out else 0.0)
            except (EOFError, OSError):
                ready = True
            if not ready:
                if not w.process.is_alive():
                    raise WorkerError(f"perception worker {w.index} died (exit code {w.process.exitcode})")
                continue
            try:
                status, detail = w.conn.recv()
            except (EOFError, OSError):
                raise WorkerError(f"perception worker {w.index} died (exit code {w.process.exitcode})") from None
            if status not in ("done", "partial"):
                w.busy = False
                raise WorkerError(f"perception worker {w.index} failed: {detail}")
            w.busy = status == "partial"  # a search's first pass: the search goes on
            kind, frame, job, value = detail
            out.append(WorkerResult(kind, frame, job, value, partial=status == "partial"))
        return out

    def drain(self, timeout: float) -> list[WorkerResult]:
        """Every result still in flight, waiting at most ``timeout`` s in all (for the end of a run)."""
        out: list[WorkerResult] = []
        deadline = time.monotonic() + timeout
        while any(w.busy for w in self._workers) and time.monotonic() < deadline:
            out.extend(self.results(wait=min(0.05, max(deadline - time.monotonic(), 0.0))))
        return out

    def __repr__(self) -> str:
        return f"PerceptionWorkers(n={self.n}, start_method={self.start_method!r}, running={len(self._workers)})"
