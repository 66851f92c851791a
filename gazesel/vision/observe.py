"""Identity observations: which faces are embedded in a frame, and what an embedding says.

:class:`IdentityObserver` decides which detections of a frame need an embedding (tracks still
filling their identity window, disputed ones, jumps, then the most overdue periodic
re-verifications), turns embeddings into the tracker's evidence (the gallery's top identity, or
its confidences) and keeps the bookkeeping of disputed identities. It is the same whether the
embeddings run in process or in worker processes (:mod:`gazesel.vision.scheduler`).
"""

from __future__ import annotations

from collections.abc import Hashable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .config import PerceptionConfig

__all__ = ["IdentityObserver"]


class IdentityObserver:
    """The identity side of a perception (see the module): ``gallery`` names the faces that
    ``embedder`` embeds; ``identities`` are the tracker's, ``window`` its identity window."""

    def __init__(self, config: PerceptionConfig, gallery: Any, embedder: Any, identities: tuple[Hashable, ...],
                 window: int) -> None:
        self.config = config
        self.gallery = gallery
        self.embedder = embedder
        self.identities = identities
        self.window = window
        self._index = {name: i for i, name in enumerate(identities)}
        self._last_embedded: dict[int, int] = {}
        self._disputed: dict[int, int] = {}  # track id -> consecutive disagreeing observations

    @property
    def active(self) -> bool:
        """Whether faces are embedded at all (a gallery with identities and an embedder)."""
        return self.gallery is not None and self.embedder is not None and len(self.identities) > 0

    def wanted(self, frame: int, xyxy: NDArray[np.float64], predicted: NDArray[np.int64], live: dict[int, Any],
               busy: set[int]) -> NDArray[np.bool_]:
        """Which of this frame's detections ``xyxy`` (predicted to join the tracks ``predicted``,
        -1 for a new one) to embed; ``busy``: tracks with an embedding in flight (none are wanted)."""
        cfg = self.config
        n = xyxy.shape[0]
        want = np.zeros(n, dtype=bool)
        if not self.active:
            return want
        overdue: list[tuple[int, int]] = []  # (frames since the last embedding, detection)
        for d in range(n):
            tid = int(predicted[d])
            if tid < 0:
                want[d] = True
                continue
            if tid in busy:
                continue
            tr = live[tid]
            if tr.observations < self.window or tid in self._disputed:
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
        return want

    def observe(self, embeddings: NDArray[np.float64]) -> list[Any]:
        """One observation per embedding: the index of the gallery's top identity (-1: nobody) with
        ``identity_mode="votes"``, else the row of its confidences (those at or below
        ``min_confidence`` as 0)."""
        if self.config.identity_mode == "votes":
            return [-1 if m.identity is None else self._index[m.identity] for m in self.gallery.identify(embeddings)]
        rows = np.asarray(self.gallery.confidences(embeddings), dtype=np.float64)
        rows = rows.reshape(len(embeddings), len(self.identities))
        return list(np.where(rows > self.config.min_confidence, rows, 0.0))

    def evidence(self, n: int, observations: dict[int, Any]
                 ) -> tuple[NDArray[np.int64] | None, NDArray[np.float64] | None, NDArray[np.bool_] | None]:
        """``(votes, confidences, observed)`` for the tracker's update of ``n`` detections from the
        ``observations`` by detection (``None`` each when there are none)."""
        if not observations:
            return None, None, None
        observed = np.zeros(n, dtype=bool)
        observed[list(observations)] = True
        if self.config.identity_mode == "votes":
            votes = np.full(n, -1, dtype=np.int64)
            for d, o in observations.items():
                votes[d] = int(o)
            return votes, None, observed
        confidences = np.zeros((n, len(self.identities)))
        for d, o in observations.items():
            confidences[d] = o
        return None, confidences, observed

    def embedded(self, track: int, frame: int) -> None:
        """Record that ``track`` was embedded (or sent to be) in ``frame``."""
        self._last_embedded[track] = frame

    def judge(self, update: Any, observations: dict[int, Any]) -> None:
        """After the tracker's ``update``: a track whose observation disagrees with the identity it
        holds is disputed (``reverify_disputed``) until they agree, at most a window in a row;
        removed tracks are forgotten."""
        held = {t.id: t.identity_index for t in update.tracks}
        for d, o in observations.items():
            tid = int(update.detection_track[d])
            if self.config.identity_mode == "votes":
                top = int(o)
            else:
                top = int(np.argmax(o)) if o.size and o.max() > 0 else -1
            if top == held[tid] or not self.config.reverify_disputed:
                self._disputed.pop(tid, None)
            else:
                count = self._disputed.get(tid, 0) + 1
                if count >= self.window:
                    self._disputed.pop(tid, None)  # the window is all fresh evidence now
                else:
                    self._disputed[tid] = count
        for t in update.removed:
            self._last_embedded.pop(t.id, None)
            self._disputed.pop(t.id, None)
