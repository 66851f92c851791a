"""``PerceptionRuntime``: how a :class:`~gazesel.vision.pipeline.Perception` runs, apart from what it computes.

The algorithm's choices are a :class:`~gazesel.vision.config.PerceptionConfig` (part of a
method, :mod:`gazesel.methods`); the process details are this value, given as
``Perception(..., runtime=...)``: how many worker processes run the full-frame search and the
embeddings, how they are started and at which niceness, and how long a frame read from a file
may wait for them. ``PerceptionRuntime(workers=0)`` (:data:`IN_PROCESS`) runs everything in the
calling process, in order, frame-exact.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

from .._validate import Range, check_ranges, ranged, show_value

__all__ = ["PerceptionRuntime", "IN_PROCESS", "MAX_WORKERS", "RUNTIME_FIELDS", "check_no_runtime_fields"]

MAX_WORKERS = 16
"""Most worker processes a :class:`PerceptionRuntime` (``workers``) runs: the bound of every
way of setting it (the constructor and ``--workers``)."""

RUNTIME_FIELDS = ("workers", "worker_start", "worker_nice", "file_wait")
"""The fields of :class:`PerceptionRuntime`: process details, not part of a method's perception."""


@dataclass(frozen=True)
class PerceptionRuntime:
    """How a perception runs: worker processes and waiting (the defaults are a live camera's).

    Each number has one valid range, checked by the constructor: ``workers`` in
    [0, :data:`MAX_WORKERS`], ``worker_nice`` in [0, 19], ``file_wait`` in [0, 3600] s.

    * ``workers`` — ``n >= 1`` (default 2): ``n`` worker processes
      (:class:`~gazesel.vision.workers.PerceptionWorkers`) run the full-frame search and the
      embeddings while the frames go on; the search runs whenever its worker is free (the
      config's ``detect_every`` is then not used), its boxes join the tracker when they arrive,
      moved to the current frame (a box that matches a track as it was in the searched frame
      corrects that track's box by the same amount; any other is a new face, refitted in the
      current frame); an embedding's identity observation joins its track when it arrives. No
      frame waits for a worker: a job is submitted only when a worker is free, so a frame's new
      faces and identities are those of searches and embeddings that finished before it (the
      first frames of a run have no faces yet), except with ``file_wait``.
      ``0``: everything runs in this process, in order, deterministically (one frame holds its
      full-frame search, every ``detect_every`` frames, and its embeddings); the paper's method
      and the tests use it, and so should an offline evaluation counted in frames. A single
      photo needs no tracker at all: :func:`gazesel.vision.faces_in_image` (a track needs
      several frames to be confirmed and named). On a live camera the workers are what keeps
      every frame at camera rate (docs/performance.md "Accuracy: by a live camera's clock").
    * ``worker_start`` — the workers' start method, ``"spawn"`` (default) or ``"forkserver"``
      (never fork: the caller may run threads).
    * ``worker_nice`` — the workers' niceness increment (5); the search worker runs 5 nicer still.
    * ``file_wait`` — for frames read from a file, faster than a camera gives them (0, default:
      a camera's frames, never wait; :meth:`for_file` sets 1): with workers, a frame waits (at
      most this many seconds) for the search in flight while nobody is tracked or once it was
      sent 10 times the config's ``detect_every`` frames before
      (:data:`~gazesel.vision.scheduler.FILE_SEARCH_AGE`), and for the embeddings of tracks that
      hold no identity yet while their window fills, so a clip's faces and a new face's identity
      come about as many frames after they appear as in process, whatever the machine's speed.
      The periodic re-verifications never wait.
    """

    workers: int = ranged(2, Range(0, MAX_WORKERS, integer=True))
    worker_start: str = "spawn"
    worker_nice: int = ranged(5, Range(0, 19, integer=True))
    file_wait: float = ranged(0.0, Range(0.0, 3600.0, unit="seconds"))

    def __post_init__(self) -> None:
        check_ranges(self)
        from .workers import START_METHODS

        if self.worker_start not in START_METHODS:
            raise ValueError(f"worker_start: expected one of {START_METHODS}, got {show_value(self.worker_start)}")

    @classmethod
    def default_for(cls, config: Any) -> PerceptionRuntime:
        """The runtime a perception with ``config`` (a :class:`~gazesel.vision.config.PerceptionConfig`)
        gets when none is given: :data:`IN_PROCESS` when it asks for a full-frame search every frame
        (``detect_every=1``, the paper's method: only the in-process order gives every frame its own
        search), else the defaults (2 workers)."""
        return IN_PROCESS if getattr(config, "detect_every", None) == 1 else cls()

    def for_file(self) -> PerceptionRuntime:
        """This runtime for frames read from a file, faster than a camera gives them: with workers
        and no ``file_wait`` set, ``file_wait=1`` (see the field); otherwise unchanged."""
        if self.workers and self.file_wait == 0.0:
            return replace(self, file_wait=1.0)
        return self


IN_PROCESS = PerceptionRuntime(workers=0)
"""Everything in the calling process, in order: each frame's answer is for that frame."""


def check_no_runtime_fields(given: Any, where: str) -> None:
    """Raise a ``ValueError`` naming ``where`` when the mapping ``given`` (a perception's fields,
    e.g. from a method file) names a field of :class:`PerceptionRuntime`, saying where it went."""
    moved = sorted(k for k in given if k in RUNTIME_FIELDS) if isinstance(given, dict) else []
    if moved:
        raise ValueError(f"{where}.{moved[0]}: not a perception field: {', '.join(RUNTIME_FIELDS)} are process "
                         f"details of gazesel.vision.PerceptionRuntime (Perception(runtime=...), "
                         f"Method.build_perception(runtime=...), the --workers flag), not of a method")
