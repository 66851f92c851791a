"""The backend seam of :mod:`gazesel.assign`.

A backend is a named set of solver functions with scipy's semantics (arguments, return
values, error messages; where several assignments are optimal, ties may be broken
differently, at the same total cost). The public
``gazesel.assign.linear_sum_assignment`` *is* the chosen backend's function (no wrapper
in between, so a compiled backend keeps its speed); each backend validates its own input
exactly as ``scipy.optimize.linear_sum_assignment`` does.

Choice at import: ``GAZESEL_ASSIGN_BACKEND`` = ``auto`` (default: the first backend of
``PREFERENCE`` that imports), or a backend name to force it (``scipy`` forces the
fallback; naming one that cannot be loaded raises ``ImportError``).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["Backend", "PREFERENCE", "ENV_VAR", "load_backend", "available_backends", "choose_backend"]

ENV_VAR = "GAZESEL_ASSIGN_BACKEND"
"""The environment variable that picks the backend at import (``auto`` or a backend name)."""

LSA = Callable[..., tuple[np.ndarray, np.ndarray]]


SparseMatching = Callable[[int, int, Any, Any, Any], np.ndarray]

Components = Callable[[int, int, Any, Any], tuple[int, np.ndarray]]


@dataclass(frozen=True)
class Backend:
    """One solver implementation.

    ``linear_sum_assignment(cost, maximize=False)`` is a drop-in for scipy's (an optimal
    assignment; among several optimal ones it may pick another than scipy).
    ``linear_sum_assignment_batch(costs, maximize=False)`` solves a stack ``(B, n, m)``
    and returns ``(rows, cols)`` of shapes ``(B, k)`` with ``k = min(n, m)``; a problem
    that is infeasible or holds invalid numbers raises ``ValueError`` naming its index
    (``"problems[3]: cost matrix is infeasible"``).
    ``sparse_max_weight_matching(n_rows, n_cols, indptr, indices, weights)`` finds a
    maximum-weight matching of a bipartite graph given in CSR form (int64 ``indptr`` and
    ``indices`` without repeated columns in a row, finite float64 ``weights``); rows may
    stay unmatched. It returns the column of each row (int64, -1 = unmatched).
    ``bipartite_components(n_rows, n_cols, rows, cols)`` returns ``(n_components, labels)``
    of the bipartite graph with edges ``(rows[e], cols[e])``: ``labels[i]`` for row ``i``,
    ``labels[n_rows + j]`` for column ``j``, numbered in the order of each component's
    smallest node (as ``scipy.sparse.csgraph.connected_components`` numbers them); ``None``
    means scipy's (see :func:`scipy_bipartite_components`).
    """

    name: str
    linear_sum_assignment: LSA
    linear_sum_assignment_batch: LSA
    sparse_max_weight_matching: SparseMatching | None = None
    bipartite_components: Components | None = None


def _scipy_batch(costs: Any, maximize: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """``linear_sum_assignment_batch`` of the scipy backend: one scipy call per problem."""
    from scipy.optimize import linear_sum_assignment

    arr = np.asarray(costs)
    if arr.ndim != 3:
        raise ValueError(f"expected a stack of matrices (3-D array), got a {arr.ndim}-D array")
    b, n, m = arr.shape
    k = min(n, m)
    rows = np.empty((b, k), dtype=np.int64)
    cols = np.empty((b, k), dtype=np.int64)
    for i in range(b):
        try:
            r, c = linear_sum_assignment(arr[i], maximize=maximize)
        except ValueError as exc:
            raise ValueError(f"problems[{i}]: {exc}") from exc
        rows[i], cols[i] = r, c
    return rows, cols


def scipy_bipartite_components(n_rows: int, n_cols: int, rows: Any, cols: Any) -> tuple[int, np.ndarray]:
    """``bipartite_components`` by ``scipy.sparse.csgraph.connected_components`` (rows are
    nodes ``0..n_rows-1``, columns ``n_rows..n_rows+n_cols-1``)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    rows = np.asarray(rows, dtype=np.int64)
    cols = np.asarray(cols, dtype=np.int64)
    n = n_rows + n_cols
    graph = coo_matrix((np.ones(rows.size, dtype=np.int8), (rows, n_rows + cols)), shape=(n, n))
    n_comp, label = connected_components(graph, directed=False)
    return int(n_comp), label.astype(np.int64, copy=False)


def _scipy_sparse_max_weight_matching(n_rows: int, n_cols: int, indptr: Any, indices: Any, weights: Any) -> np.ndarray:
    """``sparse_max_weight_matching`` of the scipy backend.

    Every row gets a private extra column ("stays unmatched"); with the cost
    ``K - w`` on the edges and ``K`` on the private columns (``K`` above every weight, so
    all costs are positive), a full matching of the rows of minimum cost is a matching of
    maximum weight. scipy's ``min_weight_full_bipartite_matching`` (LAPJVsp) solves it.
    """
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import min_weight_full_bipartite_matching

    indptr = np.asarray(indptr, dtype=np.int64)
    indices = np.asarray(indices, dtype=np.int64)
    w = np.asarray(weights, dtype=np.float64)
    out = np.full(n_rows, -1, dtype=np.int64)
    if n_rows == 0 or w.size == 0:
        return out
    k = float(np.max(np.abs(w))) * 2.0 + 1.0
    counts = np.diff(indptr)
    own = np.arange(n_rows, dtype=np.int64)
    # each row: its edges, then its private column n_cols + i
    new_ptr = np.concatenate([[0], np.cumsum(counts + 1)])
    new_idx = np.empty(w.size + n_rows, dtype=np.int64)
    new_w = np.empty(w.size + n_rows, dtype=np.float64)
    pos_private = new_ptr[1:] - 1
    mask = np.ones(new_idx.size, dtype=bool)
    mask[pos_private] = False
    new_idx[mask] = indices
    new_w[mask] = k - w
    new_idx[pos_private] = n_cols + own
    new_w[pos_private] = k
    graph = csr_matrix((new_w, new_idx, new_ptr), shape=(n_rows, n_cols + n_rows))
    _, col = min_weight_full_bipartite_matching(graph)
    col = col.astype(np.int64)
    out[:] = np.where(col < n_cols, col, -1)
    return out


def _load_scipy() -> Backend:
    from scipy.optimize import linear_sum_assignment

    return Backend("scipy", linear_sum_assignment, _scipy_batch, _scipy_sparse_max_weight_matching,
                   scipy_bipartite_components)


def _load_native() -> Backend:
    # The compiled extension is optional: building it is part of the package's own build.
    from . import _native  # type: ignore[attr-defined]  # a compiled extension: no source for mypy to read

    return Backend(
        "native",
        _native.linear_sum_assignment,
        _native.linear_sum_assignment_batch,
        _native.sparse_max_weight_matching,
        # an extension built before it had the function falls back to scipy's
        getattr(_native, "bipartite_components", None),
    )


_LOADERS: dict[str, Callable[[], Backend]] = {"native": _load_native, "scipy": _load_scipy}

PREFERENCE = ("native", "scipy")
"""Backends tried in this order when ``GAZESEL_ASSIGN_BACKEND`` is unset or ``auto``."""


def load_backend(name: str) -> Backend:
    """Load the backend called *name*; ``ImportError`` if it is not available here."""
    try:
        loader = _LOADERS[name]
    except KeyError:
        raise ValueError(f"backend: expected one of {sorted(_LOADERS)}, got {name!r}") from None
    try:
        return loader()
    except ImportError as exc:
        raise ImportError(f"gazesel.assign backend {name!r} is not available: {exc}") from exc


def available_backends() -> list[str]:
    """Names of the backends that load on this machine, in order of preference."""
    names = []
    for name in PREFERENCE:
        try:
            load_backend(name)
        except ImportError:
            continue
        names.append(name)
    return names


def choose_backend(env: Mapping[str, str] | None = None) -> Backend:
    """The backend picked by ``GAZESEL_ASSIGN_BACKEND`` (see the module docstring)."""
    source: Mapping[str, str] = os.environ if env is None else env
    want = source.get(ENV_VAR, "auto").strip().lower() or "auto"
    if want == "auto":
        for name in PREFERENCE:
            try:
                return load_backend(name)
            except ImportError:
                continue
        raise ImportError("no gazesel.assign backend could be loaded")  # pragma: no cover
    if want not in _LOADERS:
        raise ValueError(f"{ENV_VAR}: expected 'auto' or one of {sorted(_LOADERS)}, got {want!r}")
    return load_backend(want)
