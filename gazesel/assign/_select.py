"""Optimal selection of robots by identities: the server's step (paper III-C, Table V).

:func:`select` takes the dense score matrix, :func:`select_sparse` the candidate pairs of
a large fleet (rows, cols, scores). Both solve the same problem; beyond a small size the
graph of candidate pairs is split into connected components, each solved alone.
"""

from __future__ import annotations

import functools
from collections.abc import Hashable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from .._validate import check_int, check_label_list, check_points
from ..scoring import check_scores

__all__ = ["DEFAULT_THRESHOLD", "ORDERS", "Pair", "Selection", "select", "select_sparse", "max_weight_matching"]

DEFAULT_THRESHOLD = 80.0
"""Default minimum score of a selected pair: an aggregated gaze within 20 degrees of the robot.

The paper uses a threshold but gives no value. 80 was chosen with the simulated
experiments of paper IV-E (``gazesel demo``; ``docs/accuracy.md``, "End to end"): there
the robot next to the one looked at scores about 84 and the others about 70, a person who
looks at no robot scores 40 or less, and 60 selected robots nobody chose clearly more often
than 80. Fleets whose robots stand further apart can lower it.
"""

ORDERS = ("mask", "paper")
"""The threshold orders of :func:`select`: mask sub-threshold pairs, then solve; or solve, then reject."""


class Pair(NamedTuple):
    """One selection: ``robot`` was selected by ``identity`` with the aggregated ``score``."""

    robot: Hashable
    identity: Hashable
    score: float


_new_pair = functools.partial(tuple.__new__, Pair)  # Pair((robot, identity, score)) without a Python frame


@dataclass(frozen=True)
class Selection:
    """The outcome of :func:`select`.

    ``pairs`` are in robot order; ``unselected_robots`` and ``unselected_identities`` keep
    the input order and include the robots that track nobody and the identities nobody
    tracks. Labels are indices unless labels were given.
    """

    pairs: tuple[Pair, ...]
    unselected_robots: tuple[Hashable, ...]
    unselected_identities: tuple[Hashable, ...]
    threshold: float
    order: str

    def __iter__(self) -> Iterator[Pair]:
        return iter(self.pairs)

    def __len__(self) -> int:
        return len(self.pairs)

    def as_dict(self) -> dict[Hashable, Hashable]:
        """``{robot: identity}`` for the selected robots."""
        return {p.robot: p.identity for p in self.pairs}

    def identity_of(self, robot: Hashable) -> Hashable | None:
        """The identity that selected *robot*, or ``None``."""
        for p in self.pairs:
            if p.robot == robot:
                return p.identity
        return None

    def robot_of(self, identity: Hashable) -> Hashable | None:
        """The robot that *identity* selected, or ``None``."""
        for p in self.pairs:
            if p.identity == identity:
                return p.robot
        return None


def _check_threshold(threshold: Any) -> float:
    return check_points(threshold, "threshold")


def select(
    scores: Any,
    threshold: float = DEFAULT_THRESHOLD,
    order: str = "mask",
    robots: Sequence[Hashable] | None = None,
    identities: Sequence[Hashable] | None = None,
) -> Selection:
    """Assign each robot at most one identity and each identity at most one robot.

    ``scores[robot, identity]`` is the server's aggregated matrix (Table IV): values in
    ``[0, 100]``, negative where nobody tracks the pair. A pair is *admissible* when its
    score is positive and at least ``threshold``. Robots that track nobody and identities
    nobody tracks are dropped first, so any numbers of robots and identities work.

    ``order="mask"`` (default) removes inadmissible pairs and then maximises the total
    score over admissible pairs, so a weak pair can never push a strong one out.
    ``order="paper"`` is the paper's order: solve the assignment on all tracked scores,
    then reject selected pairs below the threshold.

    ``robots`` and ``identities`` label the rows and columns (default: indices).
    Small or dense problems are one dense assignment; larger sparse ones (more than
    ``DENSE_LIMIT`` entries once empty rows and columns are dropped, fewer than one
    candidate pair in ``DENSE_FILL``) are split into the connected components of the
    candidate pairs (see :func:`max_weight_matching`). Where several
    selections have the same optimal total, which one is returned may depend on the path.
    """
    s = check_scores(scores, "scores")
    t = _check_threshold(threshold)
    if order not in ORDERS:
        raise ValueError(f"order: expected one of {ORDERS}, got {order!r}")
    n_r, n_h = s.shape
    r_labels: list[Hashable] = list(range(n_r)) if robots is None else check_label_list(robots, n_r, "robots")
    h_labels: list[Hashable] = (list(range(n_h)) if identities is None
                                else check_label_list(identities, n_h, "identities"))

    admissible = (s > 0.0) & (s >= t)
    candidate = admissible if order == "mask" else (s > 0.0)  # a tracked 0 never adds to the total
    per_r = np.count_nonzero(candidate, axis=1)
    per_h = np.count_nonzero(candidate, axis=0)
    keep_r = np.flatnonzero(per_r)
    keep_h = np.flatnonzero(per_h)
    n_cand = int(keep_r.size and per_r.sum())
    size = keep_r.size * keep_h.size
    if n_cand == keep_r.size == keep_h.size:
        # No robot and no identity has two candidate pairs (the common case: each person looks
        # at one robot): the candidate pairs are a matching already, and with positive weights
        # the only maximum-weight one. No solver needed.
        chosen_r, chosen_h = np.nonzero(candidate)
    elif size <= DENSE_LIMIT or n_cand * DENSE_FILL >= size:  # small or dense: one assignment
        chosen_r, chosen_h = _solve_dense(s, candidate, keep_r, keep_h)
    else:
        rows, cols = np.nonzero(candidate)
        e = _matching(n_r, n_h, rows, cols, s[rows, cols])
        chosen_r, chosen_h = rows[e], cols[e]
    ok = admissible[chosen_r, chosen_h]
    return _selection(s[chosen_r[ok], chosen_h[ok]], chosen_r[ok], chosen_h[ok], n_r, n_h, r_labels, h_labels, t,
                      order, robots is None, identities is None)


def select_sparse(
    rows: Any,
    cols: Any,
    scores: Any,
    shape: tuple[int, int],
    threshold: float = DEFAULT_THRESHOLD,
    order: str = "mask",
    robots: Sequence[Hashable] | None = None,
    identities: Sequence[Hashable] | None = None,
) -> Selection:
    """:func:`select` for a large fleet, from its candidate pairs only.

    ``scores[e]`` is the aggregated score of robot ``rows[e]`` for identity ``cols[e]``;
    every pair not listed is "not tracked" (as a negative entry of the dense matrix).
    ``shape = (n_robots, n_identities)``. No pair may be listed twice. The result equals
    ``select`` on the dense matrix with -1 everywhere else (same optimal total; among
    equal totals the chosen pairs may differ). Solved by connected components.

    The result lists every unselected robot and identity, so its size grows with the
    shape, not with the entries. A shape far beyond the entries is refused with a
    ``ValueError``: without ``robots`` labels, ``n_robots`` may exceed the number of
    entries by at most :data:`SPARSE_SPARE`, and likewise ``n_identities`` without
    ``identities`` labels (labels given are the caller's own list of that length, so their
    length is the limit).
    """
    n_r, n_h = _check_shape(shape)
    n_e = np.size(scores)
    for n, labels, what in ((n_r, robots, "n_robots"), (n_h, identities, "n_identities")):
        if labels is None and n > n_e + SPARSE_SPARE:
            raise ValueError(
                f"shape: {what} = {n} is far beyond the {n_e} entries given (at most entries + "
                f"{SPARSE_SPARE} without labels; pass labels for more), got shape {tuple(shape)}"[:300]
            )
    r = _check_index(rows, n_r, "rows")
    c = _check_index(cols, n_h, "cols")
    s = check_scores(scores, "scores", ndim=1)
    if not (r.size == c.size == s.size):
        raise ValueError(f"rows, cols, scores: expected three arrays of one length, got {r.size}, {c.size}, {s.size}")
    t = _check_threshold(threshold)
    if order not in ORDERS:
        raise ValueError(f"order: expected one of {ORDERS}, got {order!r}")
    r_labels: list[Hashable] = list(range(n_r)) if robots is None else check_label_list(robots, n_r, "robots")
    h_labels: list[Hashable] = (list(range(n_h)) if identities is None
                                else check_label_list(identities, n_h, "identities"))
    if r.size > 1:
        _check_unique_pairs(r, c, n_r, n_h)
    admissible = (s > 0.0) & (s >= t)
    candidate = np.flatnonzero(admissible if order == "mask" else (s > 0.0))
    e = candidate[_matching(n_r, n_h, r[candidate], c[candidate], s[candidate])]
    e = e[admissible[e]]
    return _selection(s[e], r[e], c[e], n_r, n_h, r_labels, h_labels, t, order, robots is None, identities is None)


SPARSE_SPARE = 1 << 20
"""How far :func:`select_sparse`'s ``n_robots`` or ``n_identities`` may exceed the number of
entries without labels: robots and identities without any entry (1,048,576)."""


def _check_unique_pairs(r: NDArray[np.int64], c: NDArray[np.int64], n_r: int, n_h: int) -> None:
    if n_r * max(n_h, 1) < 2**63:  # one int64 key per pair
        key = r * np.int64(max(n_h, 1)) + c
        uniq, counts = np.unique(key, return_counts=True)
        if uniq.size == key.size:
            return
        dup = int(uniq[np.argmax(counts > 1)])
        first, second, times = dup // max(n_h, 1), dup % max(n_h, 1), int(counts.max())
    else:  # a shape whose pairs do not fit one int64 (labels given for a huge side)
        order = np.lexsort((c, r))
        same = (r[order][1:] == r[order][:-1]) & (c[order][1:] == c[order][:-1])
        if not same.any():
            return
        k = order[int(np.argmax(same))]
        first, second = int(r[k]), int(c[k])
        times = int(np.count_nonzero((r == first) & (c == second)))
    raise ValueError(f"rows, cols: each pair may appear once, ({first}, {second}) appears {times} times")


def _check_shape(shape: Any) -> tuple[int, int]:
    try:
        n_r, n_h = shape
        ok = all(isinstance(x, (int, np.integer)) and not isinstance(x, (bool, np.bool_)) and x >= 0
                 for x in (n_r, n_h))
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise ValueError(f"shape: expected (n_robots, n_identities), two non-negative integers, got {shape!r}"[:200])
    return int(n_r), int(n_h)


def _check_index(value: Any, n: int, name: str) -> NDArray[np.int64]:
    arr = np.asarray(value)
    if arr.ndim != 1:
        raise ValueError(f"{name}: expected a 1-D array of indices, got shape {arr.shape}")
    if arr.size == 0:
        return np.zeros(0, dtype=np.int64)
    if arr.dtype.kind not in "iu":
        raise TypeError(f"{name}: expected integer indices, got dtype {arr.dtype}")
    if arr.min() < 0 or arr.max() >= n:
        bad = arr[(arr < 0) | (arr >= n)][0]
        raise ValueError(f"{name}: expected indices in [0, {n}), got {bad}")
    return arr.astype(np.int64)


def _solve_dense(s: NDArray[np.float64], candidate: NDArray[np.bool_], keep_r: NDArray[np.intp],
                 keep_h: NDArray[np.intp]) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """One dense assignment on the candidate pairs (others weigh 0 and are dropped after)."""
    from . import linear_sum_assignment  # the backend chosen at import

    if keep_r.size == 0 or keep_h.size == 0:
        empty = np.zeros(0, dtype=np.intp)
        return empty, empty
    weights = np.where(candidate, s, 0.0)[np.ix_(keep_r, keep_h)]
    a, b = linear_sum_assignment(weights, maximize=True)
    r, h = keep_r[a], keep_h[b]
    hit = candidate[r, h]
    return r[hit], h[hit]


def _selection(score: NDArray[np.float64], r: NDArray[np.integer], h: NDArray[np.integer], n_r: int, n_h: int,
               r_labels: list[Hashable], h_labels: list[Hashable], threshold: float, order: str,
               r_default: bool, h_default: bool) -> Selection:
    by_robot = np.argsort(r, kind="stable")
    r, h, score = r[by_robot], h[by_robot], score[by_robot]
    rl = r.tolist() if r_default else [r_labels[a] for a in r.tolist()]
    hl = h.tolist() if h_default else [h_labels[b] for b in h.tolist()]
    pairs = tuple(map(_new_pair, zip(rl, hl, score.tolist(), strict=True)))
    free_r = np.ones(n_r, dtype=bool)
    free_r[r] = False
    free_h = np.ones(n_h, dtype=bool)
    free_h[h] = False
    fr = np.flatnonzero(free_r).tolist()
    fh = np.flatnonzero(free_h).tolist()
    return Selection(
        pairs=pairs,
        unselected_robots=tuple(fr) if r_default else tuple(r_labels[i] for i in fr),
        unselected_identities=tuple(fh) if h_default else tuple(h_labels[i] for i in fh),
        threshold=threshold,
        order=order,
    )


# ---------------------------------------------------------------------------------------
# Fleet scale: the graph of candidate pairs, split into connected components.

DENSE_LIMIT = 4096
"""Problems of at most this many (robot, identity) entries, after dropping the robots and
identities without a candidate pair, are solved as one dense assignment; larger ones are
split into connected components (see :func:`max_weight_matching`)."""


DENSE_FILL = 8
"""A large component with at least one candidate pair in this many of its entries is
solved as a dense assignment (the dense solver beats the sparse one there)."""


def max_weight_matching(
    n_robots: int, n_identities: int, rows: NDArray[np.int64], cols: NDArray[np.int64], weights: NDArray[np.float64],
    backend: Any = None,
) -> NDArray[np.int64]:
    """Indices of the edges of a maximum-weight matching of a bipartite graph.

    ``rows[e], cols[e], weights[e]`` is edge ``e`` (no pair repeated, weights positive).
    The graph is split into connected components and each is solved alone: a component
    with a single robot or a single identity (the common case: most people look at one
    robot) takes its heaviest edge, without a solver; a large dense component (see
    ``DENSE_FILL``) is one dense assignment; the others go to the backend's sparse solver
    (the compiled one solves them all in one call: its searches never leave a component)
    or, on the scipy fallback, one dense assignment per small component and scipy's sparse
    LAPJVsp for large ones. Returns the chosen edge indices, sorted.

    Raises ``ValueError`` naming the argument for edges of different lengths, an index out of
    ``range(n_robots)`` or ``range(n_identities)``, or a weight that is not finite and positive.
    """
    n_robots = check_int(n_robots, "n_robots", low=0)
    n_identities = check_int(n_identities, "n_identities", low=0)
    rows, cols = np.asarray(rows), np.asarray(cols)
    weights = np.asarray(weights, dtype=np.float64)
    for name, arr in (("rows", rows), ("cols", cols), ("weights", weights)):
        if arr.ndim != 1 or arr.shape != rows.shape[:1]:
            raise ValueError(f"{name}: expected a 1-D array of {rows.shape[:1]} edges, got shape {arr.shape}")
    for name, arr, n in (("rows", rows, n_robots), ("cols", cols, n_identities)):
        if arr.size and (arr.dtype.kind not in "iu" or arr.min() < 0 or arr.max() >= n):
            raise ValueError(f"{name}: expected integer indices in range({n}), got {arr.dtype} "
                             f"in [{arr.min()}, {arr.max()}]")
    if weights.size and not (np.all(np.isfinite(weights)) and weights.min() > 0):
        bad = float(weights[~(np.isfinite(weights) & (weights > 0))][0])
        raise ValueError(f"weights: expected finite positive weights, got {bad!r}")
    return _matching(n_robots, n_identities, rows.astype(np.int64, copy=False), cols.astype(np.int64, copy=False),
                     weights, backend)


def _matching(
    n_robots: int, n_identities: int, rows: NDArray[np.int64], cols: NDArray[np.int64], weights: NDArray[np.float64],
    backend: Any = None,
) -> NDArray[np.int64]:
    """:func:`max_weight_matching` on edges already checked (the selection's own path)."""
    if backend is None:
        from . import _backend as backend
    if rows.size == 0:
        return np.zeros(0, dtype=np.int64)
    used_r, r_i = np.unique(rows, return_inverse=True)
    used_c, c_i = np.unique(cols, return_inverse=True)
    nr, nc = used_r.size, used_c.size
    from ._backends import scipy_bipartite_components

    components = getattr(backend, "bipartite_components", None) or scipy_bipartite_components  # scipy's by default
    n_comp, label = components(nr, nc, r_i, c_i)
    comp = label[r_i]
    robots_in = np.bincount(label[:nr], minlength=n_comp)
    people_in = np.bincount(label[nr:], minlength=n_comp)
    star = (robots_in[comp] == 1) | (people_in[comp] == 1)

    chosen = []
    e = np.flatnonzero(star)
    if e.size:
        e = e[np.argsort(-weights[e], kind="stable")]
        e = e[np.argsort(comp[e], kind="stable")]  # by component, heaviest first
        first = np.ones(e.size, dtype=bool)
        first[1:] = comp[e[1:]] != comp[e[:-1]]
        chosen.append(e[first])
    rest = np.flatnonzero(~star)
    if rest.size:
        # A component goes to a dense assignment when it is large and dense (at least one
        # candidate pair in DENSE_FILL of its entries), or, on a backend without a compiled
        # sparse solver, when it is small; the others go to the sparse solver.
        size = robots_in.astype(np.int64) * people_in
        n_edges = np.bincount(comp, minlength=n_comp)
        compiled = backend.name == "native"
        dense = (size > DENSE_LIMIT) & (n_edges * DENSE_FILL >= size)
        if not compiled:
            dense |= size <= DENSE_LIMIT
        to_dense = dense[comp[rest]]
        if to_dense.any():
            chosen.append(_solve_by_component(backend, rest[to_dense], comp, r_i, c_i, weights, nr, nc))
        sparse = rest[~to_dense]
        if sparse.size:
            if compiled:  # one call: the compiled solver's searches never leave a component
                chosen.append(_solve_sparse(backend, sparse, r_i, c_i, weights, nr, nc))
            else:
                chosen.append(_solve_by_component(backend, sparse, comp, r_i, c_i, weights, nr, nc))
    out = np.concatenate(chosen) if chosen else np.zeros(0, dtype=np.int64)
    out.sort()
    return out.astype(np.int64, copy=False)


def _solve_sparse(backend: Any, edges: NDArray[np.int64], r_i: NDArray[np.int64], c_i: NDArray[np.int64],
                  weights: NDArray[np.float64], nr: int, nc: int) -> NDArray[np.int64]:
    """One call of the backend's sparse solver on ``edges``; returns the chosen edges."""
    er, ec = r_i[edges].astype(np.int64), c_i[edges].astype(np.int64)
    key = er * np.int64(nc) + ec  # unique: no pair is repeated
    order = np.argsort(key, kind="stable")
    edges, er, ec, key = edges[order], er[order], ec[order], key[order]
    indptr = np.zeros(nr + 1, dtype=np.int64)
    np.cumsum(np.bincount(er, minlength=nr), out=indptr[1:])
    col_of_row = backend.sparse_max_weight_matching(nr, nc, indptr, ec, weights[edges])
    matched = np.flatnonzero(col_of_row >= 0)
    pos = np.searchsorted(key, matched.astype(np.int64) * np.int64(nc) + col_of_row[matched])
    chosen: NDArray[np.int64] = edges[pos]
    return chosen


def _solve_by_component(backend: Any, edges: NDArray[np.int64], comp: NDArray[np.int64], r_i: NDArray[np.int64],
                        c_i: NDArray[np.int64], weights: NDArray[np.float64], nr: int, nc: int) -> NDArray[np.int64]:
    """Each component alone: a dense assignment when small or dense, else the sparse solver."""
    edges = edges[np.argsort(comp[edges], kind="stable")]
    bounds = np.flatnonzero(np.diff(comp[edges])) + 1
    chosen = []
    for part in np.split(edges, bounds):
        ur, pr = np.unique(r_i[part], return_inverse=True)
        uc, pc = np.unique(c_i[part], return_inverse=True)
        if ur.size * uc.size <= DENSE_LIMIT or part.size * DENSE_FILL >= ur.size * uc.size:
            dense = np.zeros((ur.size, uc.size))
            edge_at = np.full((ur.size, uc.size), -1, dtype=np.int64)
            dense[pr, pc] = weights[part]
            edge_at[pr, pc] = part
            a, b = backend.linear_sum_assignment(dense, maximize=True)
            hit = edge_at[a, b]
            chosen.append(hit[hit >= 0])
        else:
            sub_r, sub_c = np.zeros(nr, dtype=np.int64), np.zeros(nc, dtype=np.int64)
            sub_r[ur], sub_c[uc] = np.arange(ur.size), np.arange(uc.size)
            chosen.append(_solve_sparse(backend, part, sub_r[r_i], sub_c[c_i], weights, ur.size, uc.size))
    return np.concatenate(chosen) if chosen else np.zeros(0, dtype=np.int64)
