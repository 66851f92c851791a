"""The central server of the paper (III-C): :class:`SelectionServer`.

:class:`SelectionServer` is pure logic with an injectable clock and no I/O: it keeps the
latest report of each live robot, ignores stale, duplicate and out-of-order reports,
expires a report after ``ttl`` seconds, averages the non-negative scores (the paper's
mean), selects robots by identities (:func:`gazesel.assign.select`), optionally holds the
current selection with hysteresis, and calls its listeners on every change. The simulation
drives it directly with simulated time; :class:`~gazesel.fleet.nodes.ServerNode` connects it
to a transport endpoint (:mod:`gazesel.fleet.transport`) for real fleets.

Liveness (decision, see ``docs/protocol.md``): a robot is *alive* while it has a report
received less than ``ttl`` seconds ago and, when the transport tracks liveliness tokens,
while its token is present. Only reports of live robots are averaged and only live robots'
rows enter the assignment: a robot that is not alive is never selected, even if other
robots still report scores for it.

In process, with simulated time (what :mod:`gazesel.sim` does)::

    t = [0.0]
    server = SelectionServer("lab", clock=lambda: t[0], ttl=1.0)
    server.add_listener(print)                      # every change of the selection
    server.submit(ScoreReport("lab", "robot_0", seq=1, stamp=t[0], robots=("robot_0",),
                              identities=("Mary",), scores=[[95.0]]))
    t[0] += 2.0
    server.tick()                                   # robot_0's report expired: deselected
"""

from __future__ import annotations

import math
import os
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np
from numpy.typing import NDArray

from .. import assign as _assign
from ..assign import DEFAULT_THRESHOLD, ORDERS, select
from .messages import (
    DECODE_REASONS,
    DEFAULT_MAX_BYTES,
    Assignment,
    MessageError,
    ReportDecoder,
    _trusted,
    ScoreReport,
    SelectionUpdate,
    check_name,
)
from .._validate import check_secret
from ..scoring import MAX_SCORE

__all__ = [
    "DEFAULT_TTL",
    "REJECT_REASONS",
    "Counters",
    "SelectionServer",
    "new_epoch",
    "MAX_SEQ_JUMP",
    "RESYNC_AFTER",
    "DEFAULT_MAX_IDENTITIES",
    "DEFAULT_MAX_ROBOTS",
    "DEFAULT_MAX_CELLS",
]

DEFAULT_TTL = 1.0
"""Seconds after which a robot's report expires (and the robot stops being alive)."""

REJECT_REASONS = DECODE_REASONS + ("wrong_fleet", "wrong_robot", "stale", "future", "duplicate", "out_of_order",
                                   "over_limit", "invalid_id")
"""Why a report (or a liveliness token) can be rejected; :attr:`Counters.rejected` counts each.
``over_limit``: a report or token beyond the server's limits (``max_identities``, ``max_robots``,
``max_cells``); ``invalid_id``: a liveliness token or key whose robot id breaks the id rule."""

DEFAULT_MAX_IDENTITIES = 1024
"""Most identities one report may list (the server keeps one report per robot)."""

DEFAULT_MAX_ROBOTS = 1024
"""Most robots one report may score, and most robots (reports and tokens) the server holds."""

DEFAULT_MAX_CELLS = 1_000_000
"""Most cells (robots x identities named by the stored reports) of the server's accumulators:
two float64 tables of at most 8 MB each (a 100-robot, 100-person fleet needs 10,000)."""

MAX_SEQ_JUMP = 1 << 32
"""Largest step of a ``seq`` over the last one taken that a server (reports) or a robot
(selections) believes; a larger jump (e.g. a forged ``2**64 - 1``) is refused."""

RESYNC_AFTER = 2.0
"""Seconds without a frame taken after which a lower ``seq`` of the same epoch is taken again
(the sender's own numbering, after a forged ``seq`` took its place)."""

_COMPACT_FLOOR = 65_536  # cells of dead rows and columns tolerated before the tables are rebuilt

ACCEPTED = "accepted"


def _native_fleet() -> Any:
    """The compiled extension when it is the backend in use and has the server's functions
    (``fleet_accumulate``, ``fleet_candidates``), else ``None``: then the server's numpy path
    (``GAZESEL_ASSIGN_BACKEND=scipy`` runs it). Both give the same sums and selections."""
    if _assign.BACKEND != "native":
        return None
    from ..assign import _native  # type: ignore[attr-defined]

    return _native if hasattr(_native, "fleet_candidates") and hasattr(_native, "fleet_accumulate") else None


_NATIVE = _native_fleet()
_NO_INDEX = np.zeros(0, dtype=np.intp)


def new_epoch() -> int:
    """A random 63-bit epoch for a node that starts (distinguishes restarts from replays)."""
    return int.from_bytes(os.urandom(8), "little") >> 1


def _count(value: Any, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"{name}: expected a positive integer, got {value!r}")
    return int(value)


def _real(value: Any, name: str, lo: float, hi: float = math.inf, lo_open: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise TypeError(f"{name}: expected a number, got {type(value).__name__}")
    v = float(value)
    ok = (v > lo if lo_open else v >= lo) and v <= hi and not math.isnan(v)
    if not ok:
        interval = f"{'(' if lo_open else '['}{lo:g}, {hi:g}]"
        raise ValueError(f"{name}: expected a number in {interval}, got {value!r}")
    return v


@dataclass
class Counters:
    """What a server has done. ``compute_*`` is the wall time of aggregation + selection;
    ``superseded`` counts frames skipped unread under overload because a newer frame of the
    same robot was waiting (see :meth:`ServerNode.step`)."""

    received: int = 0
    accepted: int = 0
    rejected: dict[str, int] = field(default_factory=lambda: {r: 0 for r in REJECT_REASONS})
    updates: int = 0
    expired: int = 0
    superseded: int = 0
    evicted: int = 0
    computes: int = 0
    compute_total_s: float = 0.0
    compute_max_s: float = 0.0
    compute_recent_s: deque = field(default_factory=lambda: deque(maxlen=4096))

    @property
    def rejected_total(self) -> int:
        return sum(self.rejected.values())

    def compute_median_s(self) -> float:
        return float(np.median(self.compute_recent_s)) if self.compute_recent_s else 0.0

    def as_dict(self) -> dict[str, Any]:
        return {
            "received": self.received,
            "accepted": self.accepted,
            "rejected": dict(self.rejected),
            "updates": self.updates,
            "expired": self.expired,
            "superseded": self.superseded,
            "evicted": self.evicted,
            "computes": self.computes,
            "compute_mean_ms": 1e3 * self.compute_total_s / self.computes if self.computes else 0.0,
            "compute_median_ms": 1e3 * self.compute_median_s(),
            "compute_max_ms": 1e3 * self.compute_max_s,
        }


@dataclass
class _Stored:
    report: ScoreReport
    received_at: float
    rows: NDArray[np.intp]
    cols: NDArray[np.intp]
    wsum: NDArray[np.float64] | None  # weight * score where tracked, else 0 (numpy path only)
    tracked: NDArray[np.bool_] | None  # score >= 0 (numpy path only)
    counted: bool = False
    row_slice: slice | None = None  # rows / cols as slices when they are contiguous
    col_slice: slice | None = None

    @property
    def wtot(self) -> NDArray[np.float64]:
        """Weight where tracked, else 0 (built when needed: the common update never needs it)."""
        return (self.report.scores >= 0.0 if self.tracked is None else self.tracked).astype(np.float64)

    def index(self, rows: NDArray[np.intp], cols: NDArray[np.intp]) -> None:
        self.rows, self.cols = rows, cols
        self.row_slice, self.col_slice = _as_slice(rows), _as_slice(cols)


def _as_slice(idx: NDArray[np.intp]) -> slice | None:
    """``idx`` as a slice when it is a run of consecutive indices, else ``None``."""
    n = idx.size
    if n == 0:
        return None
    first, last = int(idx[0]), int(idx[-1])
    if last - first == n - 1 and (n < 3 or bool(np.all(np.diff(idx) == 1))):
        return slice(first, last + 1)
    return None


class SelectionServer:
    """The central server of the paper (III-C): latest reports -> mean -> optimal selection.

    Parameters
    ----------
    fleet: the fleet id; reports of another fleet are rejected (``wrong_fleet``).
    ttl: seconds after which a robot's last report expires (default 1 s).
    threshold, order: as :func:`gazesel.assign.select`.
    hysteresis: score points by which a currently selected pair is favoured: it stays
        admissible down to ``threshold - hysteresis`` and a challenger must beat it by more
        than ``hysteresis`` in total. 0 (default) is the paper's memory-less selection.
    max_age: a report whose stamp differs from the server's clock by more than this many
        seconds is rejected as ``stale`` (older) or ``future`` (newer); ``None`` means
        ``ttl``; ``math.inf`` disables the check (robots without synchronised clocks).
    clock: seconds, by default :func:`time.time`; a simulation injects its own.
    secret: shared HMAC key; when set, reports without a valid tag are rejected.
    max_bytes: size cap of a report frame; larger frames are dropped unread.
    liveliness: ``True`` when the transport reports robots' liveliness tokens
        (:meth:`set_alive`); a robot is then alive only while its token is present.
    compiled: the arithmetic's path. ``None`` (default): the compiled extension's sums and
        candidates when it is the assignment backend in use, else numpy; ``False``: numpy,
        the reference (dense mean, :func:`gazesel.assign.select` on it); ``True``: the
        compiled path or ``ValueError``. Both give the same sums and selections, bit for bit
        (``tests/test_server_fast.py``).
    max_identities, max_robots, max_cells: what one peer can cost (see
        ``docs/protocol.md``, trust model). A report that lists more than ``max_identities``
        identities or scores more than ``max_robots`` robots is rejected (``over_limit``),
        never truncated; so is a report of a new robot, or a new token, while ``max_robots``
        robots are held. A report that would grow the accumulators (robots x identities named
        by the stored reports) past ``max_cells`` first evicts the stored reports larger than
        itself, largest first (``Counters.evicted``), and is rejected if that is not enough.
        The accumulators hold only the robots and identities of stored reports: the names
        nobody reports any more are dropped when they take more room than the live ones.
    """

    def __init__(
        self,
        fleet: str = "default",
        *,
        ttl: float = DEFAULT_TTL,
        threshold: float = DEFAULT_THRESHOLD,
        order: str = "mask",
        hysteresis: float = 0.0,
        max_age: float | None = None,
        clock: Callable[[], float] = time.time,
        secret: bytes | None = None,
        max_bytes: int = DEFAULT_MAX_BYTES,
        liveliness: bool = False,
        epoch: int | None = None,
        exact_cells: int = 4096,
        resync_every: int = 20_000,
        max_identities: int = DEFAULT_MAX_IDENTITIES,
        max_robots: int = DEFAULT_MAX_ROBOTS,
        max_cells: int = DEFAULT_MAX_CELLS,
        compiled: bool | None = None,
    ) -> None:
        self.fleet = check_name(fleet, "fleet")
        if compiled not in (None, True, False):
            raise TypeError(f"compiled: expected None, True or False, got {compiled!r}")
        if compiled and _NATIVE is None:
            raise ValueError("compiled: the compiled fleet arithmetic is not available "
                             f"(assignment backend {_assign.BACKEND!r}); use compiled=None or False")
        self.ttl = _real(ttl, "ttl", 0.0, lo_open=True)
        self.threshold = _real(threshold, "threshold", 0.0, MAX_SCORE)
        if order not in ORDERS:
            raise ValueError(f"order: expected one of {ORDERS}, got {order!r}")
        self.order = order
        self.hysteresis = _real(hysteresis, "hysteresis", 0.0, MAX_SCORE)
        self.max_age = self.ttl if max_age is None else _real(max_age, "max_age", 0.0, lo_open=True)
        if not callable(clock):
            raise TypeError(f"clock: expected a callable returning seconds, got {type(clock).__name__}")
        self._clock = clock
        self._secret = check_secret(secret)
        if isinstance(max_bytes, bool) or not isinstance(max_bytes, int) or max_bytes <= 0:
            raise ValueError(f"max_bytes: expected a positive integer, got {max_bytes!r}")
        self.max_bytes = max_bytes
        self._decoder = ReportDecoder(secret, max_bytes)
        self.liveliness = bool(liveliness)
        self.epoch = new_epoch() if epoch is None else int(epoch)
        self._exact_cells = int(exact_cells)
        self._resync_every = int(resync_every)
        self.max_identities = _count(max_identities, "max_identities")
        self.max_robots = _count(max_robots, "max_robots")
        self.max_cells = _count(max_cells, "max_cells")
        self._rref: dict[str, int] = {}  # robot -> stored reports that score it
        self._cref: dict[str, int] = {}  # identity -> stored reports that list it

        self.counters = Counters()
        self._reports: dict[str, _Stored] = {}
        self._last: dict[str, tuple[int, int, float, float]] = {}  # robot -> (epoch, seq, stamp, accepted at)
        self._tokens: set[str] = set()
        self._listeners: list[Callable[[SelectionUpdate], None]] = []
        self._accept_hooks: list[Callable[[ScoreReport, float], None]] = []
        self._alive_hooks: list[Callable[[str, bool, float], None]] = []
        self._nat = None if compiled is False else _NATIVE  # the compiled arithmetic, None: numpy (same results)
        self._alive_cache: tuple[str, ...] | None = None  # sorted counted robots, all within ttl
        self._in_order = True  # reports stored in the order of their clock (the dict's order is the age order)
        self._latest_store = -math.inf
        self._n_positions = 0  # stored reports that carry positions
        self._reset_index()
        self._since_resync = 0
        self._cells = 0
        self._seq = 0
        self._dirty = False
        self._last_now = -math.inf
        self._last_prune = -math.inf
        self._current = SelectionUpdate(self.fleet, 0, 0.0, (), (), self.epoch)
        self._chosen: dict[str, tuple[str, float, tuple[float, float] | None]] | None = {}  # robot -> (identity, score, position)
        self._last_pairs: tuple[Any, ...] | None = None  # the last computation's pairs as arrays (see _recompute)
        self._ids: dict[str, str] = {}  # robot -> identity of the current selection
        self._stale = False

    # ------------------------------------------------------------------ listeners
    def add_listener(self, fn: Callable[[SelectionUpdate], None]) -> None:
        """Call ``fn(update)`` on every change of the selection (or of the live robots)."""
        self._listeners.append(fn)

    def add_accept_hook(self, fn: Callable[[ScoreReport, float], None]) -> None:
        """Call ``fn(report, now)`` for every accepted report (recording)."""
        self._accept_hooks.append(fn)

    def add_alive_hook(self, fn: Callable[[str, bool, float], None]) -> None:
        """Call ``fn(robot, alive, now)`` when a liveliness token appears or goes (recording)."""
        self._alive_hooks.append(fn)

    def config(self) -> dict[str, Any]:
        """The settings that decide selections (written into recordings)."""
        return {
            "fleet": self.fleet, "ttl": self.ttl, "threshold": self.threshold, "order": self.order,
            "hysteresis": self.hysteresis,
            "max_age": None if math.isinf(self.max_age) else self.max_age, "liveliness": self.liveliness,
            "max_identities": self.max_identities, "max_robots": self.max_robots, "max_cells": self.max_cells,
        }

    # ------------------------------------------------------------------ state
    @property
    def selection(self) -> SelectionUpdate:
        """The current selection (``seq`` 0 before the first one), with the latest scores."""
        if self._stale:
            cur = self._current
            self._current = self._build(cur.seq, cur.stamp, cur.alive)
        return self._current

    @property
    def tokens(self) -> frozenset[str]:
        """The robots whose liveliness token is present (only tracked with ``liveliness=True``)."""
        return frozenset(self._tokens)

    def alive(self, now: float | None = None) -> tuple[str, ...]:
        """The live robots, sorted."""
        t = self._now(now)
        return tuple(sorted(r for r in self._reports if self._is_alive(r, t)))

    def _now(self, now: float | None) -> float:
        return float(self._clock()) if now is None else float(now)

    def _is_alive(self, robot: str, now: float) -> bool:
        st = self._reports.get(robot)
        if st is None or now - st.received_at > self.ttl:
            return False
        return robot in self._tokens if self.liveliness else True

    # ------------------------------------------------------------------ input
    def receive(self, data: Any, robot: str | None = None, now: float | None = None, *, defer: bool = False) -> str:
        """Decode, authenticate and admit one report frame; returns ``"accepted"`` or the reason.

        ``robot`` is the robot named by the transport (the key the frame came on); a report
        that names another robot is rejected as ``wrong_robot``. With ``defer=True`` the
        selection is not recomputed until :meth:`flush` or :meth:`tick` (a server that
        drains a burst of reports computes once per burst).
        """
        self.counters.received += 1
        try:
            report = self._decoder.decode(data)
        except MessageError as exc:
            return self._reject(exc.reason)
        if robot is not None and report.robot != robot:
            return self._reject("wrong_robot")
        return self._admit(report, self._now(now), defer)

    def submit(self, report: ScoreReport, now: float | None = None, *, defer: bool = False) -> str:
        """Admit an already decoded report (in-process use); returns ``"accepted"`` or the reason."""
        if not isinstance(report, ScoreReport):
            raise TypeError(f"report: expected a ScoreReport, got {type(report).__name__}")
        self.counters.received += 1
        return self._admit(report, self._now(now), defer)

    def count_rejection(self, reason: str) -> None:
        """Count a frame a transport dropped unread (e.g. ``oversized``) as received and rejected."""
        if reason not in REJECT_REASONS:
            raise ValueError(f"reason: expected one of {REJECT_REASONS}, got {reason!r}")
        self.counters.received += 1
        self._reject(reason)

    def _reject(self, reason: str) -> str:
        self.counters.rejected[reason] += 1
        return reason

    def _admit(self, report: ScoreReport, now: float, defer: bool = False) -> str:
        if report.fleet != self.fleet:
            return self._reject("wrong_fleet")
        if len(report.identities) > self.max_identities or len(report.robots) > self.max_robots:
            return self._reject("over_limit")
        if report.robot not in self._reports and len(self._reports) >= self.max_robots:
            return self._reject("over_limit")
        age = now - report.stamp
        if age > self.max_age:
            return self._reject("stale")
        if -age > self.max_age:
            return self._reject("future")
        last = self._last.get(report.robot)
        if last is not None:
            epoch, seq, stamp, at = last
            if report.epoch == epoch:
                if report.seq == seq:
                    return self._reject("duplicate")
                if report.seq > seq + MAX_SEQ_JUMP:  # implausible: e.g. a forged 2**64 - 1
                    return self._reject("out_of_order")
                # a lower seq is out of order, unless nothing of this robot was taken for
                # RESYNC_AFTER s and its stamp is newer: the robot's own numbering after a
                # forged seq took its place (an old frame, replayed, has an older stamp)
                if report.seq < seq and not (now - at >= RESYNC_AFTER and report.stamp > stamp):
                    return self._reject("out_of_order")
            elif report.stamp < stamp:  # a late frame of an earlier run of the robot
                return self._reject("out_of_order")
        self._expire(now)
        if not self._fits(report):
            return self._reject("over_limit")
        self._last[report.robot] = (report.epoch, report.seq, report.stamp, now)
        self.counters.accepted += 1
        for hook in self._accept_hooks:
            hook(report, now)
        self._store(report, now)
        self._maybe_resync()
        if defer:
            self._dirty = True
        else:
            self._recompute(now)
        return ACCEPTED

    def set_alive(self, robot: str, alive: bool, now: float | None = None, *,
                  defer: bool = False) -> SelectionUpdate | None:
        """A robot's liveliness token appeared (``True``) or went (``False``).

        When it goes, the robot's report is dropped at once. Returns the update if the
        selection changed; with ``defer=True`` the selection is recomputed by the next
        :meth:`flush` or :meth:`tick` (many tokens that come or go together: one computation).
        """
        check_name(robot, "robot")
        t = self._now(now)
        alive = bool(alive)
        if alive == (robot in self._tokens):
            return None
        if alive and len(self._tokens) >= self.max_robots:
            self.counters.received += 1
            self._reject("over_limit")
            return None
        for hook in self._alive_hooks:
            hook(robot, alive, t)
        self._expire(t)
        if alive:
            self._tokens.add(robot)
            st = self._reports.get(robot)
            if st is not None and not st.counted:
                self._apply(st, +1.0)
        else:
            self._tokens.discard(robot)
            self._drop(robot)
        self._maybe_resync()
        if defer:
            self._dirty = True
            return None
        return self._recompute(t)

    def tick(self, now: float | None = None) -> SelectionUpdate | None:
        """Expire old reports and compute deferred reports; returns the update if the selection changed."""
        t = self._now(now)
        if self._expire(t):
            self._maybe_resync()
            return self._recompute(t)
        return self.flush(t)

    def flush(self, now: float | None = None) -> SelectionUpdate | None:
        """Recompute if reports were admitted with ``defer=True``; returns the update if it changed."""
        if not self._dirty:
            return None
        return self._recompute(self._now(now))

    # ------------------------------------------------------------------ aggregation
    def _reset_index(self) -> None:
        self._rix: dict[str, int] = {}
        self._cix: dict[str, int] = {}
        self._wsum = np.zeros((0, 0))
        self._wtot = np.zeros((0, 0))
        self._col_order: NDArray[np.intp] | None = None
        self._rows_cache: tuple[tuple[str, ...], NDArray[np.intp]] | None = None

    def _index(self, names: Sequence[str], table: dict[str, int]) -> NDArray[np.intp]:
        grew = False
        for n in names:
            if n not in table:
                table[n] = len(table)
                grew = True
        if grew:
            self._grow()
            self._rows_cache = None
        return np.fromiter((table[n] for n in names), dtype=np.intp, count=len(names))

    def _grow(self) -> None:
        r, c = self._wsum.shape
        need_r, need_c = len(self._rix), len(self._cix)
        if need_r > r or need_c > c:
            nr = max(need_r, 2 * r, 4) if need_r > r else r
            nc = max(need_c, 2 * c, 4) if need_c > c else c
            if nr * nc > self.max_cells:  # head room only within the limit (what is needed fits it)
                nr = max(need_r, min(nr, self.max_cells // max(need_c, 1)))
                nc = max(need_c, min(nc, self.max_cells // nr))
            kr, kc = min(r, nr), min(c, nc)  # rows and columns past the needed ones are unused zeros
            for name in ("_wsum", "_wtot"):
                old = getattr(self, name)
                new = np.zeros((nr, nc))
                new[:kr, :kc] = old[:kr, :kc]
                setattr(self, name, new)
        self._col_order = None

    def _may_count(self, robot: str) -> bool:
        return robot in self._tokens if self.liveliness else True

    # ------------------------------------------------------------------ limits
    @staticmethod
    def _ref(names: Sequence[str], refs: dict[str, int], k: int) -> None:
        for n in names:
            v = refs.get(n, 0) + k
            if v:
                refs[n] = v
            else:
                del refs[n]

    def _drop(self, robot: str) -> _Stored | None:
        """Remove a robot's stored report (its names and, when counted, its scores)."""
        st = self._reports.pop(robot, None)
        if st is not None:
            self._n_positions -= bool(st.report.positions)
            self._ref(st.report.robots, self._rref, -1)
            self._ref(st.report.identities, self._cref, -1)
            if st.counted:
                self._apply(st, -1.0)
        return st

    def _fits(self, report: ScoreReport) -> bool:
        """Whether storing ``report`` keeps the accumulators within ``max_cells``; evicts the
        stored reports larger than it (largest first) when that makes it fit."""
        old = self._reports.get(report.robot)
        same_r = old is not None and old.report.robots == report.robots
        same_c = old is not None and old.report.identities == report.identities
        if same_r and same_c:
            return True
        rref, cref = self._rref, self._cref
        new_r = 0 if same_r else sum(1 for r in report.robots if r not in rref)
        new_c = 0 if same_c else sum(1 for h in report.identities if h not in cref)
        n_r, n_c = len(rref) + new_r, len(cref) + new_c
        if n_r * n_c > self.max_cells:
            size = report.scores.size
            bigger = sorted((st.report.scores.size, r) for r, st in self._reports.items()
                            if r != report.robot and st.report.scores.size > size)
            # what would stay if the bigger reports went, largest first (no change until it fits)
            rr, cc, victims = dict(rref), dict(cref), []
            mine_r, mine_c = set(report.robots), set(report.identities)
            while n_r * n_c > self.max_cells and bigger:
                _size, victim = bigger.pop()
                victims.append(victim)
                st = self._reports[victim]
                for names, refs, mine in ((st.report.robots, rr, mine_r), (st.report.identities, cc, mine_c)):
                    self._ref(names, refs, -1)
                n_r = len(rr) + sum(1 for r in mine_r if r not in rr)
                n_c = len(cc) + sum(1 for h in mine_c if h not in cc)
            if n_r * n_c > self.max_cells:
                return False
            for victim in victims:
                self._drop(victim)
                self.counters.evicted += 1
            self._resync()
        elif (len(self._rix) + new_r) * (len(self._cix) + new_c) > self.max_cells:
            self._resync()  # names nobody reports any more take the room: drop them first
        return True

    def _store(self, report: ScoreReport, now: float) -> None:
        old = self._reports.pop(report.robot, None)
        same_r = old is not None and old.report.robots == report.robots
        same_c = old is not None and old.report.identities == report.identities
        if not same_r:
            self._ref(report.robots, self._rref, +1)
            if old is not None:
                self._ref(old.report.robots, self._rref, -1)
        if not same_c:
            self._ref(report.identities, self._cref, +1)
            if old is not None:
                self._ref(old.report.identities, self._cref, -1)
        rows = old.rows if same_r else self._index(report.robots, self._rix)  # type: ignore[union-attr]
        cols = old.cols if same_c else self._index(report.identities, self._cix)  # type: ignore[union-attr]
        if self._nat is None:
            s = report.scores
            tracked = s >= 0.0
            wsum = np.maximum(s, 0.0)  # = s where tracked, else 0 (scores are finite)
        else:  # the extension reads the scores themselves
            tracked = wsum = None
        new = _Stored(report, now, rows, cols, wsum, tracked)
        if now < self._latest_store:
            self._in_order = False  # a clock that went back: no age order any more (see _alive_now)
        self._latest_store = max(self._latest_store, now)
        self._n_positions += bool(report.positions) - (old is not None and bool(old.report.positions))
        if same_r and same_c:
            new.row_slice, new.col_slice = old.row_slice, old.col_slice  # type: ignore[union-attr]
        else:
            new.index(rows, cols)
        count = self._may_count(report.robot)
        if old is not None and old.counted and count and same_r and same_c:
            # the common case: the same robots and identities as last time -> add the difference
            # (the tracked cells rarely change: then the weights' sums stay as they are)
            if self._nat is None:
                same_tracked = np.array_equal(tracked, old.tracked)  # type: ignore[union-attr]
                self._add(new, wsum - old.wsum, None if same_tracked else new.wtot - old.wtot)  # type: ignore[union-attr]
            elif rows.size and cols.size:  # the same robots: the same self row
                self._since_resync += 1
                self._nat.fleet_accumulate(self._wsum, self._wtot, rows, cols, report.scores, old.report.scores,
                                           -1, 1.0, 1.0)
            new.counted = True
        else:
            if old is not None and old.counted:
                self._apply(old, -1.0)
            if count:
                self._apply(new, +1.0)
        self._reports[report.robot] = new

    def _apply(self, st: _Stored, sign: float) -> None:
        st.counted = sign > 0
        self._alive_cache = None
        self._cells += int(sign) * st.report.scores.size
        if self._nat is not None:
            if st.rows.size and st.cols.size:
                self._since_resync += 1
                self._nat.fleet_accumulate(self._wsum, self._wtot, st.rows, st.cols, st.report.scores, None,
                                           -1, 1.0, float(sign))
        elif sign > 0:
            self._add(st, st.wsum, st.wtot)
        else:
            self._add(st, -st.wsum, -st.wtot)

    def _add(self, st: _Stored, dsum: NDArray[np.float64], dtot: NDArray[np.float64] | None) -> None:
        rows, cols = st.rows, st.cols
        if not (rows.size and cols.size):
            return
        self._since_resync += 1
        rs, cs = st.row_slice, st.col_slice
        if rs is not None and cs is not None:  # contiguous: a view, much faster than fancy indexing
            self._wsum[rs, cs] += dsum
            if dtot is not None:
                self._wtot[rs, cs] += dtot
        else:
            ix = np.ix_(rows, cols)
            self._wsum[ix] += dsum
            if dtot is not None:
                self._wtot[ix] += dtot

    def _expire(self, now: float) -> bool:
        # reports are kept in the order received, so the scan stops at the first fresh one
        # (a clock that went backwards gets a full scan)
        gone = []
        full = now < self._last_now
        self._last_now = now
        for r, st in self._reports.items():
            if now - st.received_at > self.ttl:
                gone.append(r)
            elif not full:
                break
        for r in gone:
            self._drop(r)
            self.counters.expired += 1
        if now - self._last_prune > 1.0:
            self._prune(now)
        return bool(gone)

    def _prune(self, now: float) -> None:
        """Forget the sequence state of robots gone for longer than a frame can stay acceptable.

        Any old frame of such a robot would now be rejected as ``stale`` anyway, so this only
        bounds memory (e.g. against a flood of made-up robot ids on a fleet without a secret).
        """
        self._last_prune = now
        if math.isinf(self.max_age):
            return
        horizon = self.max_age + self.ttl
        old = [r for r, (_e, _s, stamp, _t) in self._last.items() if r not in self._reports and now - stamp > horizon]
        for r in old:
            del self._last[r]

    def _maybe_resync(self) -> None:
        small = self._cells <= self._exact_cells and len(self._reports) <= 64
        table = len(self._rix) * len(self._cix)
        dead = table > _COMPACT_FLOOR and table > 2 * len(self._rref) * len(self._cref)
        if small or dead or self._since_resync >= self._resync_every:
            self._resync()

    def _resync(self) -> None:
        """Rebuild the index and the sums exactly from the stored reports, sorted by robot.

        Small fleets (at most ``exact_cells`` counted scores, 64 reports) do this after every change, so
        their means are exactly those of :func:`gazesel.scoring.aggregate` whatever the
        arrival order; large fleets update the sums incrementally and rebuild every
        ``resync_every`` changes (which also forgets identities nobody reports any more).
        """
        self._reset_index()
        self._cells = 0
        for r in sorted(self._reports):
            st = self._reports[r]
            st.index(self._index(st.report.robots, self._rix), self._index(st.report.identities, self._cix))
        for r in sorted(self._reports):
            st = self._reports[r]
            if st.counted:
                self._apply(st, +1.0)
        self._since_resync = 0

    def aggregated(self, now: float | None = None) -> tuple[list[str], list[str], NDArray[np.float64]]:
        """``(live robots, identities, mean scores)``: the server's Table IV (-1 = not tracked)."""
        t = self._now(now)
        alive = [r for r in sorted(self._reports) if self._is_alive(r, t)]
        return self._matrix(alive)

    def _columns(self) -> tuple[NDArray[np.intp], list[str], dict[str, int]]:
        """The accumulators' columns in identity order, the identities, identity -> position."""
        if self._col_order is None:
            names = sorted(self._cix)
            self._col_order = np.fromiter((self._cix[n] for n in names), dtype=np.intp, count=len(names))
            self._col_names = names
            self._col_pos = {h: j for j, h in enumerate(names)}
        return self._col_order, self._col_names, self._col_pos

    def _alive_rows(self, alive: Sequence[str]) -> NDArray[np.intp]:
        """The accumulators' row of each robot of ``alive`` (-1: a robot no report scores)."""
        cache = self._rows_cache
        if cache is not None and cache[0] is alive:
            return cache[1]
        rows = np.fromiter((self._rix.get(r, -1) for r in alive), dtype=np.intp, count=len(alive))
        if isinstance(alive, tuple):
            self._rows_cache = (alive, rows)
        return rows

    def _matrix(self, alive: Sequence[str]) -> tuple[Sequence[str], list[str], NDArray[np.float64]]:
        cols, names, _ = self._columns()
        rows = self._alive_rows(alive)
        known = rows >= 0
        out = np.full((len(alive), cols.size), -1.0)
        if known.any() and cols.size:
            rs, cs = _as_slice(rows[known]), _as_slice(cols)
            if rs is not None and cs is not None:
                tot, tsum = self._wtot[rs, cs], self._wsum[rs, cs]
            else:
                ix = np.ix_(rows[known], cols)
                tot, tsum = self._wtot[ix], self._wsum[ix]
            sub = np.full(tot.shape, -1.0)
            np.divide(tsum, tot, out=sub, where=tot > 1e-9)
            np.minimum(sub, MAX_SCORE, out=sub)  # rounding of the incremental sums only
            out[known] = sub
        return alive, list(names), out

    def _alive_now(self, now: float) -> tuple[str, ...]:
        """The robots whose reports are counted and younger than ``ttl``, sorted.

        Cached while no report is counted or uncounted (``_apply`` clears it) and the oldest
        stored report is still within ``ttl`` (reports are stored in age order while the clock
        does not go back), so the common computation does not scan every report."""
        reps = self._reports
        if self._alive_cache is not None and self._in_order and reps:
            if now - next(iter(reps.values())).received_at <= self.ttl:
                return self._alive_cache
        ttl, alive, complete = self.ttl, [], True
        for r, st in reps.items():
            if st.counted:
                if now - st.received_at <= ttl:
                    alive.append(r)
                else:
                    complete = False
        out = tuple(sorted(alive))
        self._alive_cache = out if complete else None
        return out

    # ------------------------------------------------------------------ selection
    def _select_dense(self, alive: Sequence[str]) -> tuple[Sequence[str], list[str], list[tuple[str, str, float]]]:
        """The reference path: the dense mean, the hysteresis weights, :func:`select` on them.
        Returns ``(robots, identities, [(robot, identity, mean score)] in robot order)``."""
        robots, identities, mean = self._matrix(alive)
        weights, threshold = mean, self.threshold
        if self.hysteresis > 0.0 and mean.size:
            c = MAX_SCORE / (MAX_SCORE + self.hysteresis)
            weights = np.where(mean >= 0.0, mean * c, mean)
            col = {h: j for j, h in enumerate(identities)}
            for i, r in enumerate(robots):
                h = self._ids.get(r)
                j = col.get(h) if h is not None else None
                if j is not None and mean[i, j] > 0.0:
                    weights[i, j] = (mean[i, j] + self.hysteresis) * c
            np.minimum(weights, MAX_SCORE, out=weights)
            threshold = self.threshold * c
        sel = select(weights, threshold=threshold, order=self.order, robots=robots, identities=identities)
        rpos = {r: i for i, r in enumerate(robots)}
        hpos = {h: j for j, h in enumerate(identities)}
        pairs = [(p.robot, p.identity, float(mean[rpos[p.robot], hpos[p.identity]])) for p in sel.pairs]
        return robots, identities, pairs

    def _select_native(self, alive: tuple[str, ...]) -> tuple[Sequence[str], list[str], Any]:
        """:meth:`_select_dense` without the dense matrix: the extension computes the mean and
        the hysteresis weights of every cell from the sums (the same arithmetic) and returns the
        candidate pairs only. When no robot and no identity has two (the common case), the
        admissible candidates are the selection, as in :func:`select`; otherwise :func:`select`
        solves the matrix of the candidates alone, which has the same candidates, in the same
        relative order, with the same weights, so it takes the same branch and the same pairs.
        The pairs are a list as :meth:`_select_dense` returns them, or in the solver-free case
        three arrays (positions in ``alive``, positions in the identities, mean scores)."""
        cols, names, hpos = self._columns()
        rows = self._alive_rows(alive)
        c = h = 0.0
        threshold = self.threshold
        brow = bcol = _NO_INDEX
        if self.hysteresis > 0.0 and rows.size and cols.size:
            c, h = MAX_SCORE / (MAX_SCORE + self.hysteresis), self.hysteresis
            threshold = self.threshold * c
            held = [(i, hpos[g]) for i, r in enumerate(alive) if (g := self._ids.get(r)) is not None and g in hpos]
            if held:
                brow = np.fromiter((b[0] for b in held), dtype=np.intp, count=len(held))
                bcol = np.fromiter((b[1] for b in held), dtype=np.intp, count=len(held))
        disjoint, ci, cj, cm, cw, adm = self._nat.fleet_candidates(
            self._wsum, self._wtot, rows, cols, threshold, self.order == "paper", c, h, brow, bcol)
        if disjoint:  # the pairs as arrays (alive positions, column positions, mean scores)
            return alive, names, (ci[adm], cj[adm], cm[adm])
        else:
            ur, ri = np.unique(ci, return_inverse=True)
            if ci.size > ur.size * ur.size:
                # With R rows, a row's pair in an optimal selection can be taken among its R best
                # candidates (at most R - 1 of them are another row's): a robot that lists
                # thousands of identities costs the solver R of them, not thousands.
                order = np.lexsort((cj, -cw, ri))
                rs = ri[order]
                rank = np.arange(rs.size) - np.searchsorted(rs, rs, side="left")
                keep = np.sort(order[rank < ur.size])
                ci, cj, cm, cw = ci[keep], cj[keep], cm[keep], cw[keep]
                ur, ri = np.unique(ci, return_inverse=True)
            uc, rj = np.unique(cj, return_inverse=True)
            w = np.full((ur.size, uc.size), -1.0)
            w[ri, rj] = cw
            m = np.full((ur.size, uc.size), -1.0)
            m[ri, rj] = cm
            sel = select(w, threshold=threshold, order=self.order)
            pairs = [(alive[ur[p.robot]], names[uc[p.identity]], float(m[p.robot, p.identity])) for p in sel.pairs]
        return alive, names, pairs

    def _recompute(self, now: float) -> SelectionUpdate | None:
        self._dirty = False
        t0 = time.perf_counter()
        alive = self._alive_now(now)
        if self._nat is not None:
            robots, identities, pairs = self._select_native(alive)
        else:
            robots, identities, pairs = self._select_dense(alive)
        if isinstance(pairs, tuple):
            if not self._n_positions:
                return self._publish_arrays(now, t0, robots, identities, pairs)
            pairs = [(robots[i], identities[j], m) for i, j, m in zip(*(a.tolist() for a in pairs))]
        self._last_pairs = None
        chosen = {}
        if pairs:
            where = self._positions_of({h for _r, h, _s in pairs}, alive)
            for r, h, score in pairs:
                chosen[r] = (h, score, where.get(h))
        self._count_compute(t0)
        ids = {r: v[0] for r, v in chosen.items()}
        self._chosen = chosen  # robot -> (identity, score, position)
        return self._announce(ids, now, tuple(robots))

    def _count_compute(self, t0: float) -> None:
        """Count one computation that started at ``t0`` (perf_counter seconds)."""
        dt = time.perf_counter() - t0
        c_ = self.counters
        c_.computes += 1
        c_.compute_total_s += dt
        c_.compute_max_s = max(c_.compute_max_s, dt)
        c_.compute_recent_s.append(dt)

    def _announce(self, ids: dict[str, str], now: float, robots: tuple[str, ...]) -> SelectionUpdate | None:
        """Publish the selection ``ids`` over the live ``robots`` unless it is the current one
        (then the scores are refreshed when someone looks); returns the update or ``None``."""
        if robots == self._current.alive and ids == self._ids:
            self._stale = True
            return None
        self._ids = ids
        self._seq += 1
        self._current = self._build(self._seq, float(now), robots)
        self.counters.updates += 1
        for fn in self._listeners:
            fn(self._current)
        return self._current

    def _publish_arrays(self, now: float, t0: float, robots: tuple[str, ...], identities: list[str],
                        pairs: tuple[NDArray[np.intp], NDArray[np.intp], NDArray[np.float64]]) -> SelectionUpdate | None:
        """The end of :meth:`_recompute` for pairs as arrays (no positions): what it
        does with the list, except that the ``{robot: (identity, score, None)}`` entries are
        only built when an update is built (:meth:`_chosen_now`), and that when the live robots
        are the same tuple and the pairs the same positions as in the last computation (the
        scores may differ), the selection is known to be unchanged without building ``ids``."""
        pi, pj, _pm = pairs
        last = self._last_pairs
        same = (last is not None and last[0] is robots and last[1] is identities and np.array_equal(last[2], pi)
                and np.array_equal(last[3], pj))
        self._last_pairs = (robots, identities, *pairs)
        self._chosen = None
        self._count_compute(t0)
        if same and robots == self._current.alive:
            self._stale = True  # same selection (the last computation's ids are self._ids)
            return None
        return self._announce({robots[i]: identities[j] for i, j in zip(pi.tolist(), pj.tolist())}, now, robots)

    def _chosen_now(self) -> dict[str, tuple[str, float, tuple[float, float] | None]]:
        """``robot -> (identity, score, position)`` of the last computation."""
        if self._chosen is None:
            robots, identities, pi, pj, pm = self._last_pairs  # type: ignore[misc]
            self._chosen = {robots[i]: (identities[j], m, None) for i, j, m in zip(pi.tolist(), pj.tolist(), pm.tolist())}
        return self._chosen

    def _positions_of(self, identities: set[str], robots: Sequence[str]) -> dict[str, tuple[float, float]]:
        """The mean world position of each of ``identities`` over the reports of ``robots``."""
        sums: dict[str, list[float]] = {}
        if not self._n_positions:  # no stored report carries positions
            return {}
        for r in robots:
            st = self._reports.get(r)
            where = None if st is None else st.report.positions
            if not where:
                continue
            for h in identities.intersection(where):
                x, y = where[h]
                acc = sums.setdefault(h, [0.0, 0.0, 0.0])
                acc[0] += x
                acc[1] += y
                acc[2] += 1.0
        return {h: (a[0] / a[2], a[1] / a[2]) for h, a in sums.items()}

    def _build(self, seq: int, stamp: float, alive: tuple[str, ...]) -> SelectionUpdate:
        """The update from the last computation; unchanged entries are reused. The values are
        the server's own (ids from accepted reports, scores from its mean), so the messages are
        built without validating them again."""
        self._stale = False
        prev = {e.robot: e for e in self._current.entries}
        chosen = self._chosen_now()
        entries = []
        for r in alive:
            h, sc, xy = chosen.get(r, (None, None, None))
            e = prev.get(r)
            if e is None or e.identity != h or e.score != sc or e.position != xy:
                e = _trusted(Assignment, robot=r, identity=h, score=sc, position=xy)
            entries.append(e)
        return _trusted(SelectionUpdate, fleet=self.fleet, seq=seq, stamp=stamp, entries=tuple(entries),
                        alive=alive, epoch=self.epoch)
