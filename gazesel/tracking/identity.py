"""Identity windows and the optimal matching of tracks to identities (paper III-A, Tables I-II).

Each track keeps a window of its last ``window`` identity observations (5 in the paper).
An observation is either

* a **vote**, the index of the identity the classifier ranked first for the face (the
  paper's count: the observation adds 1 to that identity), or ``-1`` for "unknown" (the
  classifier was below its threshold: the observation occupies a slot of the window and
  adds nothing), or
* a **confidence row** ``(K,)`` of non-negative confidences, one per identity (e.g. from a
  gallery), added as it is.

Summing a track's window gives its row of the *confidence matrix* (Table I: with votes,
how many of the last five frames the classifier named each identity). Every frame the
tracks and identities are matched with the Hungarian algorithm maximising the total
confidence, so two tracks never hold the same identity (Table II).
"""

from __future__ import annotations

from collections import deque
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._validate import as_real_array, check_finite, check_number

__all__ = ["IdentityWindow", "match_identities", "check_confidence_matrix"]


class IdentityWindow:
    """The last ``size`` identity observations of one track, over ``n_identities`` identities."""

    __slots__ = ("_rows", "_n", "_total")

    def __init__(self, size: int, n_identities: int) -> None:
        self._rows: deque[NDArray[np.float64]] = deque(maxlen=size)
        self._n = n_identities
        self._total = np.zeros(n_identities, dtype=np.float64)

    def add_vote(self, identity: int) -> None:
        """One observation naming ``identity`` (``-1``: unknown)."""
        row = np.zeros(self._n, dtype=np.float64)
        if identity >= 0:
            row[identity] = 1.0
        self.add_confidences(row)

    def add_confidences(self, row: NDArray[np.float64]) -> None:
        """One observation with a confidence per identity (already validated, not kept by reference)."""
        self._rows.append(np.array(row, dtype=np.float64, copy=True))
        # Re-summing (at most `size` rows) avoids drift from subtracting what leaves the window.
        self._total = np.sum(self._rows, axis=0) if self._rows else np.zeros(self._n)

    def __len__(self) -> int:
        return len(self._rows)

    @property
    def total(self) -> NDArray[np.float64]:
        """The track's row of the confidence matrix: the sum over the window (a copy)."""
        return self._total.copy()


def check_confidence_matrix(confidence: Any, name: str = "confidence") -> NDArray[np.float64]:
    """A ``(tracks, identities)`` matrix of finite, non-negative confidences, as float64."""
    c = check_finite(as_real_array(confidence, name), name)
    if c.ndim != 2:
        raise ValueError(f"{name}: expected a 2-D array of shape (tracks, identities), got shape {c.shape}")
    if c.size and c.min() < 0.0:
        where = tuple(int(i) for i in np.unravel_index(int(np.argmin(c)), c.shape))
        raise ValueError(f"{name}: expected non-negative confidences, got {c[where]:g} at index {where}")
    return c


def match_identities(
    confidence: Any,
    min_confidence: float = 0.0,
    previous: Any = None,
    hysteresis: float = 0.0,
) -> NDArray[np.int64]:
    """Optimal identity of every track: an ``(T,)`` array of identity indices, ``-1`` for none.

    ``confidence[t, k]`` is track ``t``'s confidence in identity ``k`` (Table I). A pair is
    *admissible* when its confidence exceeds ``min_confidence`` (so a track is never given
    an identity it has no evidence for). Among admissible pairs the Hungarian algorithm
    maximises the total confidence; each identity goes to at most one track and each track
    gets at most one identity (Table II). Any numbers of tracks and identities work.

    ``previous`` (``(T,)`` identity indices, ``-1`` for none) and ``hysteresis`` (>= 0) add
    ``hysteresis`` to each track's confidence in its previous identity before solving, so
    near-ties do not flip identities between frames. ``hysteresis=0`` (default) is the
    paper's plain matching.
    """
    from ..assign import linear_sum_assignment

    c = check_confidence_matrix(confidence)
    n_t, n_k = c.shape
    mc = check_number(min_confidence, "min_confidence", allow_zero=True)
    h = check_number(hysteresis, "hysteresis", allow_zero=True)
    out = np.full(n_t, -1, dtype=np.int64)
    admissible = c > mc
    if not admissible.any():
        return out
    w = np.where(admissible, c, 0.0)
    if previous is not None:
        prev = as_real_array(previous, "previous")
        if prev.shape != (n_t,) or np.any(prev != np.round(prev)) or np.any((prev < -1) | (prev >= n_k)):
            raise ValueError(
                (f"previous: expected {n_t} identity indices in [-1, {n_k - 1}], "
                 f"got {np.asarray(previous).tolist()!r}")[:200]
            )
        prev_i = prev.astype(np.int64)
        rows = np.flatnonzero(prev_i >= 0)
        cols = prev_i[rows]
        keep = admissible[rows, cols]
        w[rows[keep], cols[keep]] += h
    rows_keep = np.flatnonzero(admissible.any(axis=1))
    cols_keep = np.flatnonzero(admissible.any(axis=0))
    sub = w[np.ix_(rows_keep, cols_keep)]
    r, k = linear_sum_assignment(sub, maximize=True)
    ok = admissible[rows_keep[r], cols_keep[k]]
    out[rows_keep[r[ok]]] = cols_keep[k[ok]]
    return out


