"""The central server of the paper (III-C): :class:`SelectionServer` and its :class:`ServerConfig`.

:class:`SelectionServer` is selection logic with an injectable clock and no I/O: it admits
decoded reports (ignoring stale, duplicate and out-of-order ones), keeps the latest report of
each live robot, expires a report after ``ttl`` seconds, averages the non-negative scores (the
paper's mean, :class:`~gazesel.fleet.aggregate.ScoreAggregator`), selects robots by identities
(:func:`gazesel.assign.select`) holding the current selection with hysteresis, and calls its
listeners on every change. The simulation drives it directly with simulated time;
:class:`~gazesel.fleet.nodes.ServerNode` decodes and authenticates the frames of a transport
endpoint (:mod:`gazesel.fleet.transport`) for it.

Liveness (decision, see ``docs/protocol.md``): a robot is *alive* while it has a report
received at most ``ttl`` seconds ago and, once the server has seen a liveliness token (the
transport tracks them), while its token is present. Only reports of live robots are averaged
and only live robots' rows enter the assignment: a robot that is not alive is never selected,
even if other robots still report scores for it. A server that accepts reports but can
select nobody, or rejects reports for a clock skew, logs why (see :class:`SelectionServer`).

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

import dataclasses
import logging
import math
import os
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, cast

import numpy as np

from .._validate import Range, check_count, check_number, check_points, check_ranges, check_real, ranged, show_value
from ..assign import DEFAULT_THRESHOLD, ORDERS
from ..assign._select import _matching
from ..scoring import MAX_SCORE
from .aggregate import DEFAULT_MAX_CELLS, ScoreAggregator
from .belief import DEFAULT_GAZE_STD, DEFAULT_IDENTITY_CONFIDENCE, BeliefTable, gaze_evidence
from .messages import DECODE_REASONS, Assignment, ScoreReport, SelectionUpdate, _trusted, check_name

__all__ = [
    "DEFAULT_TTL",
    "NO_SELECTION_AFTER",
    "REJECT_REASONS",
    "Counters",
    "SelectionServer",
    "ServerConfig",
    "DECISIONS",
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

MAX_SEQ_JUMP = 1 << 32
"""Largest step of a ``seq`` over the last one taken that a server (reports) or a robot
(selections) believes; a larger jump (e.g. a forged ``2**64 - 1``) is refused."""

RESYNC_AFTER = 2.0
"""Seconds without a frame taken after which a lower ``seq`` of the same epoch is taken again
(the sender's own numbering, after a forged ``seq`` took its place)."""

ACCEPTED = "accepted"

NO_SELECTION_AFTER = 2.0
"""Seconds of the server's clock of accepted reports with no robot that can be selected after
which a server warns once why (see :class:`SelectionServer`)."""

_WATCH_EVERY = 0.25  # seconds of the server's clock between two looks at whether a robot can be selected

_log = logging.getLogger(__name__)

BELIEF_STEP = 0.05
"""Seconds between two steps of the belief decision (``decision="belief"``): the server's
selections change at most this often, on multiples of it of the server's clock."""

_MAX_STEPS = 1200  # after a silence, the last 60 s of steps are taken one by one, the earlier ones as one
_STEP_CELLS = 20_000  # belief cells one step covers (about a millisecond); a larger table steps less often


def _assigned(n_robots: int, n_identities: int, ci: np.ndarray, cj: np.ndarray, weight: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray]:
    """The candidate pairs ``(ci, cj)`` made one-to-one by the largest total ``weight``."""
    if np.unique(ci).size != ci.size or np.unique(cj).size != cj.size:  # a robot or a person twice
        keep = _matching(n_robots, n_identities, ci, cj, weight)
        return ci[keep], cj[keep]
    return ci, cj


def _few(names: list[str] | tuple[str, ...], n: int = 5) -> str:
    """The first ``n`` of ``names`` for a message: ``['a', 'b', ... (12 in all)]``."""
    shown = ", ".join(repr(x) for x in names[:n])
    return f"[{shown}]" if len(names) <= n else f"[{shown}, ... ({len(names)} in all)]"


def new_epoch() -> int:
    """A random 63-bit epoch for a node that starts (distinguishes restarts from replays)."""
    return int.from_bytes(os.urandom(8), "little") >> 1


DECISIONS = ("belief", "score")
"""How a server decides: ``"belief"`` accumulates evidence over time (:mod:`gazesel.fleet.belief`);
``"score"`` selects on each step's mean score and the threshold (the paper's way)."""


_BELIEF_FIELDS = ("decision", "level", "hazard", "evidence_time", "gaze_std", "identity_confidence", "memory")


@dataclass(frozen=True)
class ServerConfig:
    """How the server selects. The defaults are gazesel's method; the paper's is
    ``ServerConfig(decision="score", order="paper", threshold=80.0, hysteresis=0.0)``.

    With ``decision="belief"`` (:mod:`gazesel.fleet.belief`) the fields that decide are
    ``level``, ``hazard``, ``evidence_time`` and the defaults for reports that carry no
    uncertainty (``gaze_std``, ``identity_confidence``); ``order``, ``threshold`` and
    ``hysteresis`` act only with ``decision="score"``.
    """

    order: str = "mask"
    """``"mask"``: drop sub-threshold pairs, then solve; ``"paper"``: solve, then reject them."""
    threshold: float = DEFAULT_THRESHOLD
    """Lowest mean score (points, 0-100) of a selected pair (:func:`gazesel.assign.select`)."""
    hysteresis: float = 10.0
    """Score points by which a selected pair is held against challengers (0: memory-less)."""
    decision: str = "belief"
    """``"belief"`` (gazesel) or ``"score"`` (the paper): see :data:`DECISIONS`."""
    level: float = ranged(0.9, Range(0.5, 1.0, low_open=True, high_open=True))
    """The belief (a probability) at which a person's pair with a robot is selected; it is
    released when the belief falls below 1/2. Higher: fewer wrong and flickering
    selections, later ones (docs/results.md has the curve)."""
    hazard: float = ranged(0.01, Range(0.0, 100.0, low_open=True, unit="per second"))
    """How often (1/s) the belief expects a person to change target: the floor under every
    alternative, so a new target can take over."""
    evidence_time: float = ranged(1.5, Range(0.01, 60.0, unit="seconds"))
    """Seconds of reports that count as one independent observation (how long an estimate's
    error persists)."""
    gaze_std: float = ranged(DEFAULT_GAZE_STD, Range(1e-3, math.pi, unit="radians"))
    """Sigma (rad) of a gaze estimate whose report carries no ``gaze_std`` (the paper's 12 deg
    mean error as a normal's sigma)."""
    identity_confidence: float = ranged(DEFAULT_IDENTITY_CONFIDENCE, Range(0.0, 1.0))
    """The probability that a tracked identity is right, for a report that carries none."""
    memory: float = ranged(5.0, Range(0.0, 600.0, unit="seconds"))
    """Seconds the belief of a person whom no live report lists is kept (moved by the hazard
    alone) before it is forgotten: a selection outlasts a moment in which no camera sees the
    person (the selected robot drives toward their last reported position)."""
    ttl: float = DEFAULT_TTL
    """Seconds after which a robot's last report expires, and with it the robot's being alive
    (positive; ``math.inf``: never)."""
    max_age: float | None = None
    """Seconds a report's stamp may lie before or after the server's clock; an older one is
    rejected as ``stale``, a newer one as ``future`` (positive; ``None``: ``ttl``; ``math.inf``:
    no check)."""

    def __post_init__(self) -> None:
        if self.order not in ORDERS:
            raise ValueError(f"order: expected one of {ORDERS}, got {show_value(self.order)}")
        if self.decision not in DECISIONS:
            raise ValueError(f"decision: expected one of {DECISIONS}, got {show_value(self.decision)}")
        object.__setattr__(self, "threshold", check_points(self.threshold, "threshold"))
        object.__setattr__(self, "hysteresis", check_points(self.hysteresis, "hysteresis"))
        object.__setattr__(self, "ttl", check_number(self.ttl, "ttl", allow_inf=True, unit="seconds"))
        if self.max_age is not None:
            object.__setattr__(self, "max_age", check_number(self.max_age, "max_age", allow_inf=True, unit="seconds"))
        check_ranges(self)


@dataclass
class Counters:
    """What a server has done (:attr:`SelectionServer.counters`; every key of :meth:`as_dict`
    is described in :class:`SelectionServer`'s docstring). ``compute_*`` is the wall time of
    aggregation + selection; ``superseded`` counts frames skipped unread under overload because
    a newer frame of the same robot was waiting (see :meth:`ServerNode.step`)."""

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
    compute_recent_s: deque[float] = field(default_factory=lambda: deque(maxlen=4096))

    @property
    def rejected_total(self) -> int:
        """Every rejection, whatever its reason."""
        return sum(self.rejected.values())

    def compute_median_s(self) -> float:
        """The median wall time of the last 4096 computations (seconds; 0 before the first)."""
        return float(np.median(self.compute_recent_s)) if self.compute_recent_s else 0.0

    def count_compute(self, t0: float) -> None:
        """Count one computation that started at ``t0`` (:func:`time.perf_counter` seconds)."""
        dt = time.perf_counter() - t0
        self.computes += 1
        self.compute_total_s += dt
        self.compute_max_s = max(self.compute_max_s, dt)
        self.compute_recent_s.append(dt)

    def as_dict(self) -> dict[str, Any]:
        """The counters as plain values (times in milliseconds): see :class:`SelectionServer`."""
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


class SelectionServer:
    """The central server of the paper (III-C): latest reports -> mean -> optimal selection.

    Parameters
    ----------
    fleet: the fleet id; reports of another fleet are rejected (``wrong_fleet``).
    config: how to select (:class:`ServerConfig`; ``None``: gazesel's defaults), including
        ``ttl`` and ``max_age``.
    ttl, max_age: when given, they replace the config's (:attr:`config` then holds them):
        ``ttl`` seconds after which a robot's last report expires; a report stamped more than
        ``max_age`` seconds before or after the server's clock is rejected (``stale``,
        ``future``; ``math.inf``: no check; the config's ``None``: ``ttl``).
    clock: seconds, by default :func:`time.time`; a simulation injects its own.
    liveliness: follow the robots' liveliness tokens (:meth:`set_alive`; default ``True``, as
        :meth:`gazesel.methods.Method.build_server` has it). From the first token on, a robot
        counts only while its token is present, and a token that goes drops its robot's
        report at once; a server that has seen no token (fed by hand, with :meth:`submit`
        alone) counts every fresh report. So the default is right over a transport that tracks
        tokens (which :class:`~gazesel.fleet.nodes.ServerNode` requires) and by hand alike;
        ``False`` ignores tokens for counting (a token that goes still drops the report).
    epoch: this run's epoch in every update (default: a random one, :func:`new_epoch`).
    max_identities, max_robots, max_cells: what one peer can cost (docs/protocol.md, trust
        model): a report over a limit, or of a new robot while ``max_robots`` are held, is
        rejected (``over_limit``), never truncated; one that would grow the accumulators past
        ``max_cells`` first evicts the larger stored reports, largest first (``evicted``).
    exact_cells, resync_every, compiled: :class:`~gazesel.fleet.aggregate.ScoreAggregator`'s; ``compiled``
        picks the compiled arithmetic (``None``: when available) or numpy, the reference (``False``).

    Warnings (logger ``gazesel.fleet.server``), so that a server that selects nobody says why:

    * reports accepted for :data:`NO_SELECTION_AFTER` (2 s) of the server's clock while no
      robot can be selected: none of the reporting robots has a liveliness token, or the
      reports score only robots that are not alive (a robot is alive while its own report is
      fresh). Said once; again only after a robot could be selected and then no longer.
    * the first report rejected as ``stale`` or ``future``: the robot and the clock skew (its
      stamp minus the server's clock, in seconds). Later ones are counted quietly.

    Attributes
    ----------
    counters: a :class:`Counters`, what the server has done since it was built;
        ``counters.as_dict()`` (what ``gazesel serve`` prints) has the keys

        * ``received``: reports submitted, frames refused before decoding and tokens refused
          (:meth:`count_rejection`) and frames skipped unread (``superseded``), each once;
        * ``accepted``: reports admitted (stored as their robot's latest);
        * ``rejected``: ``{reason: count}`` for every reason of :data:`REJECT_REASONS`
          (``counters.rejected_total``: their sum); ``received = accepted + rejected_total +
          superseded``;
        * ``updates``: selections published (a change of the pairs or of the live robots);
        * ``expired``: stored reports dropped for being older than ``ttl``;
        * ``superseded``: frames skipped unread: under overload because a newer frame of the
          same robot was waiting (:meth:`~gazesel.fleet.nodes.ServerNode.step`), or dropped
          by the endpoint's own bounds;
        * ``evicted``: stored reports dropped to keep the accumulators within ``max_cells``;
        * ``computes``: computations of the selection (aggregation + selection);
        * ``compute_mean_ms``, ``compute_median_ms`` (of the last 4096), ``compute_max_ms``:
          their wall time in milliseconds.
    """

    def __init__(
        self,
        fleet: str = "default",
        config: ServerConfig | None = None,
        *,
        ttl: float | None = None,
        max_age: float | None = None,
        clock: Callable[[], float] = time.time,
        liveliness: bool = True,
        epoch: int | None = None,
        max_identities: int = DEFAULT_MAX_IDENTITIES,
        max_robots: int = DEFAULT_MAX_ROBOTS,
        max_cells: int = DEFAULT_MAX_CELLS,
        exact_cells: int = 4096,
        resync_every: int = 20_000,
        compiled: bool | None = None,
    ) -> None:
        self.fleet = check_name(fleet, "fleet")
        if not isinstance(config, (ServerConfig, type(None))):
            raise TypeError(f"config: expected a ServerConfig or None, got {type(config).__name__}")
        cfg = ServerConfig() if config is None else config
        if ttl is not None or max_age is not None:
            cfg = dataclasses.replace(cfg, ttl=cfg.ttl if ttl is None else ttl,
                                      max_age=cfg.max_age if max_age is None else max_age)
        self._config = cfg
        self.ttl = cfg.ttl
        """Seconds after which a robot's last report expires (``config.ttl``)."""
        self.max_age = cfg.ttl if cfg.max_age is None else cfg.max_age
        """Seconds a report's stamp may lie from the server's clock (``config.max_age``, or ``ttl``)."""
        if not callable(clock):
            raise TypeError(f"clock: expected a callable returning seconds, got {type(clock).__name__}")
        self._clock = clock
        self.liveliness = bool(liveliness)
        self._following = False  # liveliness on and a token seen: a robot counts only with its token
        self.epoch = new_epoch() if epoch is None else int(epoch)
        self.max_identities = check_count(max_identities, "max_identities")
        self.max_robots = check_count(max_robots, "max_robots")
        evidence = None
        if cfg.decision == "belief":
            std, conf = cfg.gaze_std, cfg.identity_confidence

            def evidence(report: ScoreReport) -> np.ndarray:
                if report.gaze_std is not None and report.identity_confidence is not None:
                    return gaze_evidence(report.scores, report.gaze_std, report.identity_confidence)
                return gaze_evidence(report.scores, std, conf)

        self.aggregator = ScoreAggregator(max_cells=max_cells, exact_cells=exact_cells,
                                          resync_every=resync_every, compiled=compiled, evidence=evidence)
        self.belief = BeliefTable(cfg.hazard, cfg.evidence_time) if cfg.decision == "belief" else None
        """Each identity's belief over the robots (``decision="belief"``; ``None`` otherwise)."""
        self.counters = Counters()
        self._received: dict[str, float] = {}  # robot -> when its stored report came (in age order)
        self._last: dict[str, tuple[int, int, float, float]] = {}  # robot -> (epoch, seq, stamp, accepted at)
        self._tokens: set[str] = set()
        self._listeners: list[Callable[[SelectionUpdate], None]] = []
        self._accept_hooks: list[Callable[[ScoreReport, float], None]] = []
        self._alive_hooks: list[Callable[[str, bool, float], None]] = []
        self._alive_cache: tuple[str, ...] | None = None  # sorted counted robots, all within ttl
        self._in_order = True  # reports stored in the order of the clock (_received's order is the age order)
        self._latest_store = -math.inf
        self._seq = 0
        self._dirty = False
        self._last_now = -math.inf
        self._last_prune = -math.inf
        self._current = SelectionUpdate(self.fleet, 0, 0.0, (), (), self.epoch)
        self._ids: dict[str, str] = {}  # robot -> identity of the current selection
        self._pairs: tuple[Any, ...] | None = None  # the last computation (see _recompute)
        self._step_k: int | None = None  # the belief's last step, in BELIEF_STEPs of the clock (see _advance)
        self._seen: dict[str, float] = {}  # identity -> the last step a live report listed it (belief)
        self._where: dict[str, tuple[float, float]] = {}  # identity -> its last reported position (belief)
        self._stale = False
        self._skew_warned = False  # the first stale or future report has been logged
        self._watched_at = -math.inf  # the last look at whether a robot can be selected (_watch)
        self._unselectable_since: float | None = None  # since when no robot could be selected
        self._unselectable_warned = False

    @property
    def config(self) -> ServerConfig:
        """How the server selects (:class:`ServerConfig`, read-only)."""
        return self._config

    @property
    def threshold(self) -> float:
        """``config.threshold`` (read-only)."""
        return self._config.threshold

    @property
    def order(self) -> str:
        """``config.order`` (read-only)."""
        return self._config.order

    @property
    def hysteresis(self) -> float:
        """``config.hysteresis`` (read-only)."""
        return self._config.hysteresis

    @property
    def max_cells(self) -> int:
        """``aggregator.max_cells`` (read-only)."""
        return int(self.aggregator.max_cells)

    def add_listener(self, fn: Callable[[SelectionUpdate], None]) -> None:
        """Call ``fn(update)`` on every change of the selection (or of the live robots)."""
        self._listeners.append(fn)

    def add_accept_hook(self, fn: Callable[[ScoreReport, float], None]) -> None:
        """Call ``fn(report, now)`` for every accepted report (recording)."""
        self._accept_hooks.append(fn)

    def add_alive_hook(self, fn: Callable[[str, bool, float], None]) -> None:
        """Call ``fn(robot, alive, now)`` when a liveliness token appears or goes (recording)."""
        self._alive_hooks.append(fn)

    def settings(self) -> dict[str, Any]:
        """The settings that decide selections, as plain values (written into recordings)."""
        return {
            "fleet": self.fleet, "ttl": self.ttl, "threshold": self.threshold, "order": self.order,
            "hysteresis": self.hysteresis, **{k: getattr(self._config, k) for k in _BELIEF_FIELDS},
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
    def last_update(self) -> SelectionUpdate:
        """The last published update as it was published (its scores not refreshed)."""
        return self._current

    @property
    def tokens(self) -> frozenset[str]:
        """The robots whose liveliness token is present (tracked whatever ``liveliness``; with it on
        they decide, from the first token on, which robots count)."""
        return frozenset(self._tokens)

    def alive(self, now: float | None = None) -> tuple[str, ...]:
        """The live robots, sorted."""
        t = self.now(now)
        return tuple(sorted(r for r in self._received if self._is_alive(r, t)))

    def ack(self, robot: str) -> tuple[int, int] | None:
        """``(epoch, seq)`` of ``robot``'s latest accepted report: what a selection sent to it
        acknowledges, its proof of freshness (``docs/protocol.md``); ``None``: none."""
        last = self._last.get(robot)
        return None if last is None else (last[0], last[1])

    def now(self, now: float | None = None) -> float:
        """``now``, or the server's clock when it is ``None``: finite seconds (``ValueError``
        naming ``now``, or the clock, for NaN or an infinite time)."""
        if now is None:
            return check_real(self._clock(), "clock() (the server's clock)", unit="seconds")
        return check_real(now, "now", unit="seconds")

    def _is_alive(self, robot: str, now: float) -> bool:
        at = self._received.get(robot)
        if at is None or now - at > self.ttl:
            return False
        return robot in self._tokens if self._following else True

    def aggregated(self, now: float | None = None) -> tuple[list[str], list[str], np.ndarray]:
        """``(live robots, identities, mean scores)``: the server's Table IV (-1 = not tracked)."""
        t = self.now(now)
        alive = [r for r in sorted(self._received) if self._is_alive(r, t)]
        return (alive, *self.aggregator.mean(alive))

    # ------------------------------------------------------------------ input
    def submit(self, report: ScoreReport, now: float | None = None, *, defer: bool = False) -> str:
        """Admit a decoded report; returns ``"accepted"`` or the reason it was rejected.

        With ``defer=True`` the selection is not recomputed until :meth:`flush` or :meth:`tick`
        (a server that drains a burst of reports computes once per burst).
        """
        if not isinstance(report, ScoreReport):
            raise TypeError(f"report: expected a ScoreReport, got {type(report).__name__}")
        self.counters.received += 1
        return self._admit(report, self.now(now), defer)

    def count_rejection(self, reason: str) -> str:
        """Count a frame that was refused before it became a report (undecodable, unauthenticated,
        oversized, sent on another robot's key) as received and rejected; returns ``reason``."""
        if reason not in REJECT_REASONS:
            raise ValueError(f"reason: expected one of {REJECT_REASONS}, got {reason!r}")
        self.counters.received += 1
        return self._reject(reason)

    def _reject(self, reason: str) -> str:
        self.counters.rejected[reason] += 1
        return reason

    def _admit(self, report: ScoreReport, now: float, defer: bool = False) -> str:
        if report.fleet != self.fleet:
            return self._reject("wrong_fleet")
        if len(report.identities) > self.max_identities or len(report.robots) > self.max_robots:
            return self._reject("over_limit")
        if report.robot not in self._received and len(self._received) >= self.max_robots:
            return self._reject("over_limit")
        age = now - report.stamp
        if age > self.max_age:
            return self._reject_skew(report, now, "stale")
        if -age > self.max_age:
            return self._reject_skew(report, now, "future")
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
        if self.belief is not None:
            self._advance(now)  # the belief up to now, on the evidence before this report
        self._expire(now)
        victims = self.aggregator.fit(report)
        if victims is None:
            return self._reject("over_limit")
        for victim in victims:
            self._drop(victim)
            self.counters.evicted += 1
        if victims:
            self.aggregator.resync()
        self._last[report.robot] = (report.epoch, report.seq, report.stamp, now)
        self.counters.accepted += 1
        for hook in self._accept_hooks:
            hook(report, now)
        self._store(report, now)
        self.aggregator.maybe_resync()
        if defer:
            self._dirty = True
        else:
            self._recompute(now)
        self._watch(now)
        return ACCEPTED

    def _reject_skew(self, report: ScoreReport, now: float, reason: str) -> str:
        """Reject ``report`` as ``stale`` or ``future``; the first such rejection is logged with
        the clock skew, the rest are counted quietly."""
        if not self._skew_warned:
            self._skew_warned = True
            _log.warning("server %r: rejected a report of robot %r as %s: its stamp is %+.3f s from the "
                         "server's clock (stamp minus server time; max_age %g s): the robot's clock and the "
                         "server's disagree (synchronise them, or set max_age=math.inf); later stale and future "
                         "reports are counted quietly in counters.rejected", self.fleet, report.robot, reason,
                         report.stamp - now, self.max_age)
        return self._reject(reason)

    def _watch(self, now: float) -> None:
        """After an accepted report: warn once when no robot could be selected for
        :data:`NO_SELECTION_AFTER` seconds (looked at every ``_WATCH_EVERY`` s of the clock)."""
        if 0.0 <= now - self._watched_at < _WATCH_EVERY:
            return
        self._watched_at = now
        cause = self._unselectable(now)
        if cause is None:
            self._unselectable_since, self._unselectable_warned = None, False
        elif self._unselectable_since is None or now < self._unselectable_since:
            self._unselectable_since = now
        elif not self._unselectable_warned and now - self._unselectable_since >= NO_SELECTION_AFTER:
            self._unselectable_warned = True
            _log.warning("server %r: nothing can be selected: reports were accepted for %g s, but %s",
                         self.fleet, now - self._unselectable_since, cause)

    def _unselectable(self, now: float) -> str | None:
        """Why no robot can be selected now, or ``None`` when one can (a live robot that the live
        reports score)."""
        agg, alive = self.aggregator, self._alive_now(now)
        for r in alive:  # the common case: a live robot scores itself
            stored = agg.report(r)
            if stored is not None and r in stored.robots:
                return None
        scored: set[str] = set()
        for r in alive:
            stored = agg.report(r)
            if stored is not None:
                scored.update(stored.robots)
        if scored & set(alive):
            return None
        if alive:
            return (f"the live robots {_few(alive)} report scores only for {_few(sorted(scored))}, which are not "
                    f"alive: a robot is alive while its own report is younger than ttl={self.ttl:g} s, so each "
                    f"robot that may be selected must report")
        if self._following:
            waiting = [r for r in self._received if r not in self._tokens]
            return (f"none of the robots that report ({_few(sorted(waiting))}) has a liveliness token (present: "
                    f"{_few(sorted(self._tokens))}): since the first token came, a robot counts only while its "
                    f"token is present; declare each robot's token (a RobotNode does when it opens), or build "
                    f"the server with liveliness=False")
        return f"every report expired before it could count (ttl={self.ttl:g} s)"

    def _store(self, report: ScoreReport, now: float) -> None:
        robot, agg = report.robot, self.aggregator
        count = robot in self._tokens if self._following else True
        if not (count and agg.counted(robot)):
            self._alive_cache = None  # the counted robots change
        agg.put(report, count)
        self._received.pop(robot, None)  # to the end: _received stays in age order
        self._received[robot] = now
        if now < self._latest_store:
            self._in_order = False  # a clock that went back: no age order any more (see _alive_now)
        self._latest_store = max(self._latest_store, now)

    def _drop(self, robot: str) -> None:
        """Forget a robot's stored report."""
        if self.aggregator.drop(robot):
            del self._received[robot]
            self._alive_cache = None

    def set_alive(self, robot: str, alive: bool, now: float | None = None, *,
                  defer: bool = False) -> SelectionUpdate | None:
        """A robot's liveliness token appeared (``True``) or went (``False``).

        When it goes, the robot's report is dropped at once. Returns the update if the
        selection changed; with ``defer=True`` the selection is recomputed by the next
        :meth:`flush` or :meth:`tick` (many tokens that come or go together: one computation).
        """
        check_name(robot, "robot")
        t = self.now(now)
        alive = bool(alive)
        if alive == (robot in self._tokens):
            return None
        if alive and len(self._tokens) >= self.max_robots:
            self.count_rejection("over_limit")
            return None
        for hook in self._alive_hooks:
            hook(robot, alive, t)
        if self.belief is not None:
            self._advance(t)
        self._expire(t)
        if alive:
            if self.liveliness and not self._following:
                self._follow_tokens()
            self._tokens.add(robot)
            self.aggregator.include(robot)
            self._alive_cache = None
        else:
            self._tokens.discard(robot)
            self._drop(robot)
        self.aggregator.maybe_resync()
        if defer:
            self._dirty = True
            return None
        return self._recompute(t)

    def _follow_tokens(self) -> None:
        """The first token came: from now on a robot counts only while its token is present (the
        reports stored so far, all counted, are held aside until their robots' tokens come)."""
        self._following = True
        agg = self.aggregator
        for robot in self._received:
            stored = agg.report(robot)
            if stored is not None and agg.counted(robot):
                agg.put(stored, False)
        self._alive_cache = None

    def tick(self, now: float | None = None) -> SelectionUpdate | None:
        """Expire old reports and compute deferred reports; returns the update if the selection changed."""
        t = self.now(now)
        if self.belief is not None:  # the belief moves with time, reports or not; its steps expire
            return self._recompute(t)  # the reports at their own times (not all at t first)
        if self._expire(t):
            self.aggregator.maybe_resync()
            return self._recompute(t)
        return self.flush(t)

    def _advance(self, now: float) -> SelectionUpdate | None:
        """The belief decision's clock: at every multiple of :data:`BELIEF_STEP` seconds of the
        server's time up to ``now``, expire the reports older than ``ttl``, fold the evidence in
        effect into the belief, decide, and announce a change (stamped with that step's time). A
        step's evidence is that of the reports stored at its time, so the decisions do not depend
        on when the server is asked (ticks, report arrivals): a replay of the same reports makes
        the same selections. Returns the last update announced, if any."""
        table = cast(BeliefTable, self.belief)
        target = math.floor(now / BELIEF_STEP + 1e-9)
        if self._step_k is None:
            self._step_k = target
        steps = target - self._step_k
        if steps <= 0:
            return None
        last: SelectionUpdate | None = None
        if steps > _MAX_STEPS:  # a long silence: one step for all but the last ones (the evidence is gone by then)
            k = target - _MAX_STEPS
            self._step(table, k, (k - self._step_k) * BELIEF_STEP)
        while self._step_k < target:
            # a step costs the table's cells: a table made huge (a flood of identities) is stepped
            # less often, by whole steps, so the server keeps up and the steps stay a function of
            # the reports alone
            stride = max(1, -(-table.belief.size // _STEP_CELLS))
            k = self._step_k + stride
            if k > target:
                break
            last = self._step(table, k, stride * BELIEF_STEP) or last
        return last

    def _remembered(self, t: float, identities: list[str], evidence: np.ndarray) -> tuple[list[str], np.ndarray]:
        """The identities of the live reports and those the belief holds that no report has listed
        for at most ``ServerConfig.memory`` seconds (a person whom no camera sees for a moment, as
        when the only robot that saw them drives away; their belief then moves by the hazard
        alone), with their columns of evidence (0)."""
        seen, memory = self._seen, self._config.memory
        for h in identities:
            seen[h] = t
        listed = set(identities)
        kept = [h for h in cast(BeliefTable, self.belief).identities if h not in listed and t - seen[h] <= memory]
        for h in [h for h, at in seen.items() if t - at > memory]:
            del seen[h]
            self._where.pop(h, None)
        if not kept:
            return identities, evidence
        names = sorted(listed.union(kept))
        at = {h: j for j, h in enumerate(identities)}
        cols = [at.get(h, -1) for h in names]
        pick = np.array([max(c, 0) for c in cols], dtype=np.intp)
        new = np.array([c < 0 for c in cols])
        e = evidence[:, pick] if evidence.shape[1] else np.zeros((evidence.shape[0], len(names)))
        e[:, new] = 0.0
        return names, e

    def _step(self, table: BeliefTable, k: int, dt: float) -> SelectionUpdate | None:
        """One step of the belief decision, to the time ``k * BELIEF_STEP`` (``dt`` after the last)."""
        t = k * BELIEF_STEP
        self._step_k = k
        agg = self.aggregator
        if self._expire(t):
            agg.maybe_resync()
        alive = self._alive_now(t)
        identities, evidence = self._remembered(t, agg.identities(), agg.evidence(alive))
        table.update(alive, identities, evidence, t, dt)
        level, held = self._config.level, self._ids
        ci, cj = _assigned(len(alive), len(identities), *table.candidates(level, held))
        free = np.ones(len(alive), dtype=bool)
        free[ci] = False
        if free.any() and cj.size < len(identities):  # what is left, to those who are left
            ri, rj, rb = table.candidates(level, held, free)
            rest = ~np.isin(rj, cj)
            ri, rj = _assigned(len(alive), len(identities), ri[rest], rj[rest], rb[rest])
            ci, cj = np.concatenate([ci, ri]), np.concatenate([cj, rj])
        ids = {alive[i]: identities[j] for i, j in zip(ci.tolist(), cj.tolist(), strict=True)}
        changed = ids != self._ids or alive != self._current.alive
        live = agg.positions(set(ids.values()), alive) if agg.has_positions else {}
        self._where.update(live)
        where = {h: xy for h in ids.values() if (xy := live.get(h, self._where.get(h))) is not None}
        mean = np.clip(agg.mean_at(alive, identities, ci, cj), 0.0, MAX_SCORE)  # a remembered pair's: 0
        self._pairs = (alive, identities, ci, cj, mean, where)
        if not changed:
            self._stale = True
            return None
        return self._announce(ids, t, alive)

    def flush(self, now: float | None = None) -> SelectionUpdate | None:
        """Recompute if reports were admitted with ``defer=True``; returns the update if it changed."""
        if not self._dirty:
            return None
        return self._recompute(self.now(now))

    def _expire(self, now: float) -> bool:
        # reports are kept in the order received, so the scan stops at the first fresh one
        # (a clock that went backwards gets a full scan)
        full = now < self._last_now
        self._last_now = now
        gone = []
        for r, at in self._received.items():
            if now - at > self.ttl:
                gone.append(r)
            elif not full:
                break
        for r in gone:
            self._drop(r)
            self.counters.expired += 1
        if now - self._last_prune > 1.0:
            # forget the sequence state of robots gone for longer than a frame stays acceptable
            # (any old frame of theirs is stale now): bounds memory against made-up robot ids
            self._last_prune = now
            horizon = self.max_age + self.ttl
            for r in [r for r, v in self._last.items() if r not in self._received and now - v[2] > horizon]:
                del self._last[r]
        return bool(gone)

    # ------------------------------------------------------------------ selection
    def _alive_now(self, now: float) -> tuple[str, ...]:
        """The robots whose reports are counted and younger than ``ttl``, sorted.

        Cached while the counted robots stay the same and the oldest stored report is still
        within ``ttl`` (reports are stored in age order while the clock does not go back), so
        the common computation does not scan every report."""
        rec = self._received
        if self._alive_cache is not None and self._in_order and rec and now - next(iter(rec.values())) <= self.ttl:
            return self._alive_cache
        alive, complete = [], True
        for r, at in rec.items():
            if self.aggregator.counted(r):
                if now - at <= self.ttl:
                    alive.append(r)
                else:
                    complete = False
        out = tuple(sorted(alive))
        self._alive_cache = out if complete else None
        return out

    def _recompute(self, now: float) -> SelectionUpdate | None:
        self._dirty = False
        t0 = time.perf_counter()
        if self.belief is not None:
            upd = self._advance(now)
            self.counters.count_compute(t0)
            return upd
        alive = self._alive_now(now)
        agg = self.aggregator
        identities, pi, pj, pm = agg.select(alive, self.threshold, self.order, self.hysteresis, self._ids)
        where = agg.positions({identities[j] for j in pj.tolist()}, alive) if agg.has_positions else {}
        last = self._pairs
        # the same live robots (the same tuple) and the same pairs as the last computation:
        # the same selection, known without building it (the scores may differ)
        same = (last is not None and last[0] is alive and last[1] is identities and not where and not last[5]
                and np.array_equal(last[2], pi) and np.array_equal(last[3], pj))
        self._pairs = (alive, identities, pi, pj, pm, where)
        self.counters.count_compute(t0)
        if same and alive == self._current.alive:
            self._stale = True
            return None
        ids = {alive[i]: identities[j] for i, j in zip(pi.tolist(), pj.tolist(), strict=True)}
        return self._announce(ids, now, alive)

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

    def _build(self, seq: int, stamp: float, alive: tuple[str, ...]) -> SelectionUpdate:
        """The update from the last computation; unchanged entries are reused. The values are
        the server's own (ids from accepted reports, scores from its mean), so the messages are
        built without validating them again."""
        self._stale = False
        chosen: dict[str, tuple[str, float, tuple[float, float] | None]] = {}
        if self._pairs is not None:
            robots, identities, pi, pj, pm, where = self._pairs
            for i, j, m in zip(pi.tolist(), pj.tolist(), pm.tolist(), strict=True):
                chosen[robots[i]] = (identities[j], m, where.get(identities[j]))
        prev = {e.robot: e for e in self._current.entries}
        entries = []
        for r in alive:
            h, sc, xy = chosen.get(r, (None, None, None))
            e = prev.get(r)
            if e is None or e.identity != h or e.score != sc or e.position != xy:
                e = _trusted(Assignment, robot=r, identity=h, score=sc, position=xy)
            entries.append(e)
        update: SelectionUpdate = _trusted(SelectionUpdate, fleet=self.fleet, seq=seq, stamp=stamp,
                                           entries=tuple(entries), alive=alive, epoch=self.epoch)
        return update
