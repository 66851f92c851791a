"""Identity observations: which faces are embedded in a frame, and what an embedding says.

:class:`IdentityObserver` decides which detections of a frame need an embedding (tracks without
an identity, disputed ones, jumps, then the most overdue periodic re-verifications of named
tracks), turns embeddings into the
tracker's evidence (the gallery's top identity, or its confidences) and keeps the bookkeeping of
disputed identities. It is the same whether the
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
            if tid in self._disputed or (tr.identity is None and tr.observations < self.window):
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
        """One observation per embedding. With ``identity_mode="votes"`` a vote ``(index, weight)``:
        the index of the gallery's top identity (-1: nobody) and how many votes it counts, 1, or
        ``clear_match_votes`` for a clear match (:meth:`clear`); else the row of its confidences
        (those at or below ``min_confidence`` as 0)."""
        if self.config.identity_mode == "votes":
            matches = self.gallery.identify(embeddings)
            clear = self.clear(embeddings, matches)
            heavy = float(self.config.clear_match_votes)
            return [(-1, 1.0) if m.identity is None else (self._index[m.identity], heavy if c else 1.0)
                    for m, c in zip(matches, clear, strict=True)]
        rows = np.asarray(self.gallery.confidences(embeddings), dtype=np.float64)
        rows = rows.reshape(len(embeddings), len(self.identities))
        return list(np.where(rows > self.config.min_confidence, rows, 0.0))

    def clear(self, embeddings: NDArray[np.float64], matches: list[Any]) -> list[bool]:
        """Which of the accepted ``matches`` (of ``embeddings``) are clear matches: the nearest
        identity at least ``clear_match_margin`` inside the gallery's threshold and every other
        identity beyond it. All ``False`` when the margin is ``None`` or the gallery gives no
        per-identity ``distances``."""
        margin = self.config.clear_match_margin
        distances = getattr(self.gallery, "distances", None)
        if margin is None or distances is None or not any(m.identity is not None for m in matches):
            return [False] * len(matches)
        threshold = float(self.gallery.threshold)
        d = np.sort(np.asarray(distances(embeddings), dtype=np.float64).reshape(len(matches), -1), axis=1)
        rival = d[:, 1] if d.shape[1] > 1 else np.full(d.shape[0], np.inf)
        return [m.identity is not None and bool(d[i, 0] <= threshold - margin and rival[i] > threshold)
                for i, m in enumerate(matches)]

    def evidence(self, n: int, observations: dict[int, Any]
                 ) -> tuple[NDArray[np.int64] | None, NDArray[np.float64] | None, NDArray[np.bool_] | None]:
        """``(votes, confidences, observed)`` for the tracker's update of ``n`` detections from the
        ``observations`` by detection (``None`` each when there are none). Votes that all count 1
        go to the tracker as votes; a clear match's weight needs its row (the vote times its
        weight), so a frame with one sends every vote as a row."""
        if not observations:
            return None, None, None
        observed = np.zeros(n, dtype=bool)
        observed[list(observations)] = True
        if self.config.identity_mode == "votes":
            if all(w == 1.0 for _, w in observations.values()):
                votes = np.full(n, -1, dtype=np.int64)
                for d, (k, _) in observations.items():
                    votes[d] = k
                return votes, None, observed
            rows = np.zeros((n, len(self.identities)))
            for d, (k, w) in observations.items():
                if k >= 0:
                    rows[d, k] = w
            return None, rows, observed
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
                top = int(o[0])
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
