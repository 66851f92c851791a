"""Optimal assignment: a drop-in ``linear_sum_assignment`` and the server's ``select``.

``linear_sum_assignment(cost, maximize=False)`` has the signature, return values and
error messages of ``scipy.optimize.linear_sum_assignment`` and returns an optimal
assignment; where several assignments are optimal (ties, e.g. equal costs), the compiled
solver may return another one than scipy, of the same total cost (compare costs, not
assignments). It is the function of the backend chosen at import (``BACKEND`` names it):
the compiled ``native`` solver when it is built, else ``scipy``.
``GAZESEL_ASSIGN_BACKEND=scipy`` forces the fallback. The compiled functions carry text
signatures (``inspect.signature`` works on them).

``linear_sum_assignment_batch(costs, maximize=False)`` solves a stack ``(B, n, m)`` in
one call and returns ``(rows, cols)`` of shape ``(B, min(n, m))``; a problem that is
infeasible or holds invalid numbers raises ``ValueError`` naming its index
(``"problems[3]: cost matrix is infeasible"``). ``select`` (dense scores) and
``select_sparse`` (the candidate pairs of a large fleet) are the server's selection;
``max_weight_matching`` is the component-wise solver beneath them.
"""

from __future__ import annotations

from ._backends import ENV_VAR, PREFERENCE, Backend, available_backends, choose_backend, load_backend
from ._select import DEFAULT_THRESHOLD, ORDERS, Pair, Selection, max_weight_matching, select, select_sparse

__all__ = [
    "BACKEND",
    "DEFAULT_THRESHOLD",
    "ORDERS",
    "Pair",
    "Selection",
    "linear_sum_assignment",
    "linear_sum_assignment_batch",
    "select",
    "select_sparse",
    "max_weight_matching",
    "available_backends",
    "load_backend",
    "Backend",
    "ENV_VAR",
    "PREFERENCE",
]

_backend = choose_backend()

BACKEND: str = _backend.name
"""Name of the solver in use: ``"native"`` or ``"scipy"``."""

linear_sum_assignment = _backend.linear_sum_assignment
linear_sum_assignment_batch = _backend.linear_sum_assignment_batch
