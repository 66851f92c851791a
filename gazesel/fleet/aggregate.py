"""The selection server's score accumulators: :class:`ScoreAggregator`.

The server (paper III-C) averages the latest report of every robot: for each (robot,
identity) pair the mean of the non-negative scores the stored reports give it, -1 where no
report tracks it, as :func:`gazesel.scoring.aggregate` computes it (paper Tables III-IV).
:class:`ScoreAggregator` keeps that mean as two sums per cell that a stored report adds to
and takes back from (``wsum``: its non-negative scores; ``wtot``: 1 where it tracks the
cell), so a new report costs its own cells, not the whole fleet's; :meth:`~ScoreAggregator.select`
selects on the mean.

Two paths compute the same numbers. numpy is the reference; the compiled extension
``gazesel.fleet._arith`` (``gazesel/fleet/_arith.cpp``) performs the same IEEE operations in
the same order and finds the selection's candidate pairs without building the dense mean;
both select on those candidates alike. They agree bit for bit: sums, means and selections
(``tests/test_server_fast.py``). ``compiled=None`` takes the compiled
path when it is built and the compiled assignment backend is in use (so
``GAZESEL_ASSIGN_BACKEND=scipy`` runs everything on its reference path).

What a peer can cost (``docs/protocol.md``, trust model): the tables hold only the robots and
identities that stored reports name and never grow past ``max_cells``; :meth:`~ScoreAggregator.fit`
names the stored reports larger than a new one that must go (largest first) for it to fit.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any, cast

import numpy as np
from numpy.typing import NDArray

from .. import assign as _assign
from .._validate import check_count, check_int
from ..assign import ORDERS, select
from ..scoring import MAX_SCORE
from .messages import ScoreReport

__all__ = ["ScoreAggregator", "DEFAULT_MAX_CELLS", "COMPILED_AVAILABLE"]

DEFAULT_MAX_CELLS = 1_000_000
"""Most cells (robots x identities named by the stored reports) of the accumulators: two
float64 tables of at most 8 MB each (a 100-robot, 100-person fleet needs 10,000)."""

_COMPACT_FLOOR = 65_536  # cells of dead rows and columns tolerated before the tables are rebuilt
_NO_INDEX = np.zeros(0, dtype=np.intp)


def _load_arith() -> Any:
    try:
        from . import _arith  # type: ignore[attr-defined]  # a compiled extension: no source for mypy to read
    except ImportError:
        return None
    return _arith


_ARITH = _load_arith()
COMPILED_AVAILABLE = _ARITH is not None
"""Whether the compiled arithmetic ``gazesel.fleet._arith`` is built here."""

Pairs = tuple[list[str], NDArray[np.intp], NDArray[np.intp], NDArray[np.float64]]
"""A selection on the mean: ``(identities, robot positions, identity positions, mean scores)``."""


class _Entry:
    """A stored report, where its robots (rows) and identities (columns) sit in the tables,
    and its evidence (when the aggregator sums evidence)."""

    __slots__ = ("report", "rows", "cols", "counted", "evidence")

    def __init__(self, report: ScoreReport, rows: NDArray[np.intp], cols: NDArray[np.intp],
                 evidence: NDArray[np.float32] | None = None) -> None:
        self.report, self.rows, self.cols = report, rows, cols
        self.counted = False  # its scores are in the sums
        self.evidence = evidence


def _ref(names: Sequence[str], refs: dict[str, int], k: int) -> None:
    for n in names:
        v = refs.get(n, 0) + k
        if v:
            refs[n] = v
        else:
            del refs[n]


class ScoreAggregator:
    """The latest report of each robot and the mean of their scores per (robot, identity).

    A stored report is *counted* (its scores are in the mean) or held aside (a robot whose
    liveliness token has not come yet): :meth:`put` stores, :meth:`include` counts, :meth:`drop`
    removes. Small tables (at most ``exact_cells`` counted scores, 64 reports) are rebuilt
    from the stored reports after every change, in robot order, so their means are exactly
    :func:`gazesel.scoring.aggregate`'s whatever the arrival order; larger ones are updated
    incrementally and rebuilt every ``resync_every`` changes (:meth:`maybe_resync`).
    ``compiled``: ``None`` (default) the compiled path when available (see the module
    docstring), ``False`` numpy (the reference), ``True`` the compiled path or ``ValueError``.
    ``evidence``: a function of a report giving one number per cell (robots x identities, e.g.
    :func:`gazesel.fleet.belief.gaze_evidence` of its scores); when given, the counted
    reports' evidence is summed per cell as well (:meth:`evidence`).
    """

    def __init__(self, *, max_cells: int = DEFAULT_MAX_CELLS, exact_cells: int = 4096,
                 resync_every: int = 20_000, compiled: bool | None = None,
                 evidence: Callable[[ScoreReport], NDArray[np.float64]] | None = None) -> None:
        if compiled not in (None, True, False):
            raise TypeError(f"compiled: expected None, True or False, got {compiled!r}")
        if compiled and _ARITH is None:
            raise ValueError("compiled: expected None or False here: the compiled fleet arithmetic "
                             "(gazesel.fleet._arith) is not built")
        use = compiled if compiled is not None else _assign.BACKEND == "native"
        self._arith = _ARITH if use else None
        self.max_cells = check_count(max_cells, "max_cells")
        self.exact_cells = check_int(exact_cells, "exact_cells", low=0)
        self.resync_every = check_count(resync_every, "resync_every")
        self._entries: dict[str, _Entry] = {}
        self._rref: dict[str, int] = {}  # robot -> stored reports that score it
        self._cref: dict[str, int] = {}  # identity -> stored reports that list it
        self._n_positions = 0  # stored reports that carry positions
        self._evidence_of = evidence
        self._reset()

    @property
    def compiled(self) -> bool:
        """Whether the compiled path computes (else numpy, the reference)."""
        return self._arith is not None

    def __contains__(self, robot: object) -> bool:
        return robot in self._entries

    def __len__(self) -> int:
        return len(self._entries)

    def report(self, robot: str) -> ScoreReport | None:
        """The stored report of ``robot`` (``None``: none)."""
        e = self._entries.get(robot)
        return None if e is None else e.report

    @property
    def has_positions(self) -> bool:
        """Whether a stored report gives world positions of the identities it tracks."""
        return self._n_positions > 0

    def counted(self, robot: str) -> bool:
        """Whether ``robot``'s stored report is in the mean."""
        e = self._entries.get(robot)
        return e is not None and e.counted

    # ------------------------------------------------------------------ storing
    def fit(self, report: ScoreReport) -> list[str] | None:
        """Whether ``report`` fits within ``max_cells``: the robots whose stored reports must be
        evicted first (:meth:`drop`, then :meth:`resync`) for it to fit (the ones larger than it,
        largest first; ``[]``: it fits as is), or ``None`` when even that is not enough."""
        old = self._entries.get(report.robot)
        same_r = old is not None and old.report.robots == report.robots
        same_c = old is not None and old.report.identities == report.identities
        if same_r and same_c:
            return []
        rref, cref = self._rref, self._cref
        new_r = 0 if same_r else sum(1 for r in report.robots if r not in rref)
        new_c = 0 if same_c else sum(1 for h in report.identities if h not in cref)
        n_r, n_c = len(rref) + new_r, len(cref) + new_c
        if n_r * n_c <= self.max_cells:
            if (len(self._rix) + new_r) * (len(self._cix) + new_c) > self.max_cells:
                self.resync()  # names nobody reports any more take the room: drop them first
            return []
        size = report.scores.size
        bigger = sorted((e.report.scores.size, r) for r, e in self._entries.items()
                        if r != report.robot and e.report.scores.size > size)
        # what would stay if the bigger reports went, largest first (no change until it fits)
        rr, cc, victims = dict(rref), dict(cref), []
        mine_r, mine_c = set(report.robots), set(report.identities)
        while n_r * n_c > self.max_cells and bigger:
            victim = bigger.pop()[1]
            victims.append(victim)
            _ref(self._entries[victim].report.robots, rr, -1)
            _ref(self._entries[victim].report.identities, cc, -1)
            n_r = len(rr) + sum(1 for r in mine_r if r not in rr)
            n_c = len(cc) + sum(1 for h in mine_c if h not in cc)
        return None if n_r * n_c > self.max_cells else victims

    def put(self, report: ScoreReport, count: bool) -> None:
        """Store ``report`` in place of its robot's last one; in the mean when ``count``."""
        old = self._entries.pop(report.robot, None)
        same_r = old is not None and old.report.robots == report.robots
        same_c = old is not None and old.report.identities == report.identities
        if not same_r:
            _ref(report.robots, self._rref, +1)
            if old is not None:
                _ref(old.report.robots, self._rref, -1)
        if not same_c:
            _ref(report.identities, self._cref, +1)
            if old is not None:
                _ref(old.report.identities, self._cref, -1)
        rows = old.rows if same_r and old is not None else self._index(report.robots, self._rix)
        cols = old.cols if same_c and old is not None else self._index(report.identities, self._cix)
        # float32: half the memory of a stored report's evidence; the float64 sums add and take
        # back exactly the same (widened) values
        ev = None if self._evidence_of is None else self._evidence_of(report).astype(np.float32)
        new = _Entry(report, rows, cols, ev)
        self._n_positions += bool(report.positions) - (old is not None and bool(old.report.positions))
        if old is not None and old.counted and count and same_r and same_c:
            # the common case: the same robots and identities as last time -> add the difference
            self._accumulate(new, old.report.scores, 1.0)
            self._accumulate_evidence(new, old.evidence, 1.0)
            new.counted = True
        else:
            if old is not None and old.counted:
                self._apply(old, -1.0)
            if count:
                self._apply(new, +1.0)
        self._entries[report.robot] = new

    def include(self, robot: str) -> None:
        """Count ``robot``'s stored report in the mean (its liveliness token came)."""
        e = self._entries.get(robot)
        if e is not None and not e.counted:
            self._apply(e, +1.0)

    def drop(self, robot: str) -> bool:
        """Remove ``robot``'s stored report (its names and, when counted, its scores)."""
        e = self._entries.pop(robot, None)
        if e is None:
            return False
        _ref(e.report.robots, self._rref, -1)
        _ref(e.report.identities, self._cref, -1)
        self._n_positions -= bool(e.report.positions)
        if e.counted:
            self._apply(e, -1.0)
        return True

    def _apply(self, e: _Entry, sign: float) -> None:
        e.counted = sign > 0
        self._cells += int(sign) * e.report.scores.size
        self._accumulate(e, None, sign)
        self._accumulate_evidence(e, None, sign)

    def _accumulate_evidence(self, e: _Entry, old: NDArray[np.float32] | None, sign: float) -> None:
        """Add ``sign`` times the entry's evidence to its sums, or (``old`` given) the difference."""
        if e.evidence is None or not (e.rows.size and e.cols.size):
            return
        d = e.evidence.astype(np.float64)
        if old is not None:
            d -= old
        self._lsum[np.ix_(e.rows, e.cols)] += d if sign > 0 else -d

    def _accumulate(self, e: _Entry, old: NDArray[np.float64] | None, sign: float) -> None:
        """Add ``sign`` times the entry's non-negative scores and tracked cells to the sums, or
        (``old`` given) the difference to the old scores of the same cells."""
        if not (e.rows.size and e.cols.size):
            return
        self._since_resync += 1
        s = e.report.scores
        if self._arith is not None:
            self._arith.fleet_accumulate(self._wsum, self._wtot, e.rows, e.cols, s, old, sign)
            return
        w, t = np.maximum(s, 0.0), (s >= 0.0).astype(np.float64)
        if old is not None:
            w -= np.maximum(old, 0.0)
            t -= old >= 0.0
        elif sign < 0:
            w, t = -w, -t
        ix = np.ix_(e.rows, e.cols)
        self._wsum[ix] += w
        self._wtot[ix] += t

    # ------------------------------------------------------------------ the tables
    def _reset(self) -> None:
        self._rix: dict[str, int] = {}
        self._cix: dict[str, int] = {}
        self._wsum = np.zeros((0, 0))
        self._wtot = np.zeros((0, 0))
        self._lsum = np.zeros((0, 0))
        self._cells = 0  # counted scores
        self._since_resync = 0
        self._col_cache: tuple[NDArray[np.intp], list[str], dict[str, int]] | None = None
        self._rows_cache: tuple[tuple[str, ...], NDArray[np.intp]] | None = None
        self._held_cache: tuple[Any, ...] | None = None

    def _index(self, names: Sequence[str], table: dict[str, int]) -> NDArray[np.intp]:
        grew = False
        for n in names:
            if n not in table:
                table[n] = len(table)
                grew = True
        if grew:
            self._grow()
        return np.fromiter((table[n] for n in names), dtype=np.intp, count=len(names))

    def _grow(self) -> None:
        self._col_cache = self._rows_cache = None
        r, c = self._wsum.shape
        need_r, need_c = len(self._rix), len(self._cix)
        if need_r <= r and need_c <= c:
            return
        nr = max(need_r, 2 * r, 4) if need_r > r else r
        nc = max(need_c, 2 * c, 4) if need_c > c else c
        if nr * nc > self.max_cells:  # head room only within the limit (what is needed fits it)
            nr = max(need_r, min(nr, self.max_cells // max(need_c, 1)))
            nc = max(need_c, min(nc, self.max_cells // nr))
        kr, kc = min(r, nr), min(c, nc)  # rows and columns past the needed ones are unused zeros
        for name in ("_wsum", "_wtot", "_lsum"):
            new = np.zeros((nr, nc))
            new[:kr, :kc] = getattr(self, name)[:kr, :kc]
            setattr(self, name, new)

    def maybe_resync(self) -> None:
        """Rebuild when the tables are small, mostly dead rows and columns, or due."""
        small = self._cells <= self.exact_cells and len(self._entries) <= 64
        table = len(self._rix) * len(self._cix)
        dead = table > _COMPACT_FLOOR and table > 2 * len(self._rref) * len(self._cref)
        if small or dead or self._since_resync >= self.resync_every:
            self.resync()

    def resync(self) -> None:
        """Rebuild the index and the sums exactly from the stored reports, in robot order
        (which also forgets the names nobody reports any more)."""
        self._reset()
        order = sorted(self._entries)
        for r in order:
            e = self._entries[r]
            e.rows, e.cols = self._index(e.report.robots, self._rix), self._index(e.report.identities, self._cix)
        for r in order:
            if self._entries[r].counted:
                self._apply(self._entries[r], +1.0)
        self._since_resync = 0

    def _columns(self) -> tuple[NDArray[np.intp], list[str], dict[str, int]]:
        """The tables' columns in identity order, the identities, identity -> position."""
        if self._col_cache is None:
            names = sorted(self._cix)
            cols = np.fromiter((self._cix[n] for n in names), dtype=np.intp, count=len(names))
            self._col_cache = (cols, names, {h: j for j, h in enumerate(names)})
        return self._col_cache

    def _rows(self, robots: Sequence[str]) -> NDArray[np.intp]:
        """The tables' row of each of ``robots`` (-1: a robot no report scores)."""
        cache = self._rows_cache
        if cache is not None and cache[0] is robots:
            return cache[1]
        rows = np.fromiter((self._rix.get(r, -1) for r in robots), dtype=np.intp, count=len(robots))
        if isinstance(robots, tuple):
            self._rows_cache = (robots, rows)
        return rows

    # ------------------------------------------------------------------ the mean and the selection
    def mean(self, robots: Sequence[str]) -> tuple[list[str], NDArray[np.float64]]:
        """``(identities, mean)``: the mean scores of ``robots`` (rows) for every identity any
        stored report lists (columns, sorted), -1 where no counted report tracks the pair."""
        cols, names, _ = self._columns()
        rows = self._rows(robots)
        known = rows >= 0
        out = np.full((len(robots), cols.size), -1.0)
        if known.any() and cols.size:
            ix = np.ix_(rows[known], cols)
            tot, tsum = self._wtot[ix], self._wsum[ix]
            sub = np.full(tot.shape, -1.0)
            np.divide(tsum, tot, out=sub, where=tot > 1e-9)
            np.minimum(sub, MAX_SCORE, out=sub)  # rounding of the incremental sums only
            out[known] = sub
        return list(names), out

    def identities(self) -> list[str]:
        """The identities any stored report lists, sorted: the columns of :meth:`mean` and
        :meth:`evidence` (the same list object while they stay the same)."""
        return self._columns()[1]

    def mean_at(self, robots: Sequence[str], identities: Sequence[str], rows: NDArray[np.intp],
                cols: NDArray[np.intp]) -> NDArray[np.float64]:
        """:meth:`mean` at the cells ``(robots[rows[k]], identities[cols[k]])`` alone (-1 where no
        counted report tracks the pair, or the identity is not in the tables)."""
        out = np.full(rows.size, -1.0)
        if not rows.size:
            return out
        r = self._rows(robots)[rows]
        c = np.fromiter((self._cix.get(identities[j], -1) for j in cols.tolist()), np.intp, cols.size)
        ok = (r >= 0) & (c >= 0)
        if ok.any():
            tot, tsum = self._wtot[r[ok], c[ok]], self._wsum[r[ok], c[ok]]
            sub = np.full(tot.shape, -1.0)
            np.divide(tsum, tot, out=sub, where=tot > 1e-9)
            out[ok] = np.minimum(sub, MAX_SCORE)
        return out

    def evidence(self, robots: Sequence[str]) -> NDArray[np.float64]:
        """The summed evidence of the counted reports for ``robots`` (rows) and the identities of
        :meth:`mean` (columns, sorted), 0 where none; ``ValueError`` without an ``evidence`` function."""
        if self._evidence_of is None:
            raise ValueError("evidence: this aggregator was made without an evidence function")
        cols, _, _ = self._columns()
        rows = self._rows(robots)
        known = rows >= 0
        out = np.zeros((len(robots), cols.size))
        if known.any() and cols.size:
            out[known] = self._lsum[np.ix_(rows[known], cols)]
        return out

    def positions(self, identities: set[str], robots: Sequence[str]) -> dict[str, tuple[float, float]]:
        """The mean world position of each of ``identities`` over the stored reports of ``robots``
        that give one (:attr:`ScoreReport.positions`)."""
        sums: dict[str, list[float]] = {}
        if not self._n_positions:
            return {}
        for r in robots:
            e = self._entries.get(r)
            where = None if e is None else e.report.positions
            if not where:
                continue
            for h in identities.intersection(where):
                x, y = where[h]
                acc = sums.setdefault(h, [0.0, 0.0, 0.0])
                acc[0] += x
                acc[1] += y
                acc[2] += 1.0
        return {h: (a[0] / a[2], a[1] / a[2]) for h, a in sums.items()}

    def _held(self, robots: Sequence[str], held: Mapping[str, str]) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
        """The cells (row and column positions) of the pairs in ``held`` (robot -> identity);
        kept while ``robots``, ``held`` and the columns are the same objects."""
        columns = self._columns()
        cache = self._held_cache
        if cache is not None and cache[0] is robots and cache[1] is held and cache[2] is columns:
            return cache[3], cache[4]
        hpos = columns[2]
        cells = [(i, hpos[h]) for i, r in enumerate(robots) if (h := held.get(r)) is not None and h in hpos]
        brow = np.array([c[0] for c in cells], dtype=np.intp) if cells else _NO_INDEX
        bcol = np.array([c[1] for c in cells], dtype=np.intp) if cells else _NO_INDEX
        self._held_cache = (robots, held, columns, brow, bcol)
        return brow, bcol

    def select(self, robots: Sequence[str], threshold: float, order: str, hysteresis: float = 0.0,
               held: Mapping[str, str] | None = None) -> Pairs:
        """The optimal selection on the mean of ``robots``: :func:`gazesel.assign.select` with
        ``threshold`` and ``order`` on the mean, where with ``hysteresis`` > 0 every weight is
        scaled by ``c = 100 / (100 + hysteresis)`` and the ``held`` pairs (robot -> identity,
        the current selection) get ``(mean + hysteresis) * c`` (so a held pair stays admissible
        down to ``threshold - hysteresis`` and a challenger must beat it by more than
        ``hysteresis`` in total). Returns :data:`Pairs`. ``held`` is read, never changed; pass
        a new mapping when the selection changes (its cells are kept while it is the same object).

        Both paths find the candidate pairs (those :func:`select` would consider: weight > 0,
        and >= the threshold in the mask order), the reference from the dense mean, the
        compiled path from the sums without building it, and then select on the candidates
        alone (:meth:`_solve`)."""
        if order not in ORDERS:
            raise ValueError(f"order: expected one of {ORDERS}, got {order!r}")
        brow, bcol = self._held(robots, held or {}) if hysteresis > 0.0 else (_NO_INDEX, _NO_INDEX)
        c = MAX_SCORE / (MAX_SCORE + hysteresis) if hysteresis > 0.0 else 0.0
        t = threshold * c if hysteresis > 0.0 else threshold
        if self._arith is not None:
            cols, names, _ = self._columns()
            disjoint, ci, cj, cm, cw, adm = self._arith.fleet_candidates(
                self._wsum, self._wtot, self._rows(robots), cols, t, order == "paper", c, hysteresis, brow, bcol)
            return (names, *self._solve(ci, cj, cm, cw, adm, disjoint, t, order))
        names, mean = self.mean(robots)
        weights = mean
        if c and mean.size:
            weights = np.where(mean >= 0.0, mean * c, mean)
            boost = mean[brow, bcol] > 0.0
            weights[brow[boost], bcol[boost]] = (mean[brow[boost], bcol[boost]] + hysteresis) * c
            np.minimum(weights, MAX_SCORE, out=weights)
        admissible = (weights > 0.0) & (weights >= t)
        ci, cj = np.nonzero((weights > 0.0) if order == "paper" else admissible)
        disjoint = np.unique(ci).size == ci.size and np.unique(cj).size == cj.size
        return (names, *self._solve(ci, cj, mean[ci, cj], weights[ci, cj], admissible[ci, cj], disjoint, t, order))

    @staticmethod
    def _solve(ci: NDArray[np.intp], cj: NDArray[np.intp], cm: NDArray[np.float64], cw: NDArray[np.float64],
               adm: NDArray[np.bool_], disjoint: bool, t: float, order: str) -> tuple[Any, Any, Any]:
        """The selection among the candidate cells ``(ci, cj)`` (row-major order) with means
        ``cm``, weights ``cw`` and admissibility ``adm``: ``(rows, columns, means)``. When no row
        and no column has two (the common case) the admissible candidates are the selection, as
        in :func:`select`; otherwise :func:`select` solves the matrix of the candidates alone,
        which has the same candidates, in the same relative order, with the same weights as the
        dense matrix, so it takes the same branch and returns the same pairs. A robot with more
        candidates than there are robots keeps its R best (R robots): an optimal selection takes
        a robot's pair among them (at most R - 1 are another robot's), so a robot that lists
        thousands of identities costs the solver R of them, not thousands (the optimal total is
        the same; a tie among optimal selections may be broken otherwise)."""
        if disjoint:
            return ci[adm], cj[adm], cm[adm]
        ur, ri = np.unique(ci, return_inverse=True)
        if ci.size > ur.size * ur.size:
            by_row = np.lexsort((cj, -cw, ri))
            rs = ri[by_row]
            rank = np.arange(rs.size) - np.searchsorted(rs, rs, side="left")
            keep = np.sort(by_row[rank < ur.size])
            ci, cj, cm, cw = ci[keep], cj[keep], cm[keep], cw[keep]
            ur, ri = np.unique(ci, return_inverse=True)
        uc, rj = np.unique(cj, return_inverse=True)
        w = np.full((ur.size, uc.size), -1.0)
        w[ri, rj] = cw
        m = np.full((ur.size, uc.size), -1.0)
        m[ri, rj] = cm
        sel = select(w, threshold=t, order=order)
        # no labels were given: each pair's robot and identity are its integer indices
        si = np.array([cast(int, p.robot) for p in sel.pairs], dtype=np.intp)
        sj = np.array([cast(int, p.identity) for p in sel.pairs], dtype=np.intp)
        return ur[si].astype(np.intp), uc[sj].astype(np.intp), m[si, sj].astype(np.float64)
