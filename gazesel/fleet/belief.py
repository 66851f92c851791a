"""The server's decision over time: evidence from every report, a belief per person, a level.

The paper's server decides from one mean score and a threshold, anew at every step. gazesel's
server (``ServerConfig(decision="belief")``, the default) treats the scores as what they are,
noisy observations of where each person looks, and accumulates them:

**Evidence.** A report's score ``s`` of robot ``r`` for identity ``h`` is ``100 - |theta|`` with
``theta`` the estimated angle between ``h``'s gaze and the direction to ``r`` (Eq 4), seen by
the reporting robot ``k`` with a standard deviation ``sigma`` (radians; the report's
``gaze_std`` for that cell, else the server's default) and the right identity with
probability ``c`` (the report's ``identity_confidence``, else the default). Against the
alternative "``h`` looks at no robot" (a gaze direction uniform on the circle), the
likelihood ratio of "``h`` looks at ``r``" is::

    LR = c * 2 pi * N(theta; 0, sigma) + (1 - c)

(``N`` the normal density; a wrong identity carries no information: ratio 1). The evidence of
a cell is ``log LR``; cells the robot does not track (score < 0) carry none. The robots'
cameras err independently, so the evidence of the stored reports adds up per cell
(:func:`gaze_evidence` per report, summed by the server's aggregator): a precise observation
(small ``sigma``, sure identity) weighs more than a vague one, where a plain mean weighs all
alike.

**Belief.** For each identity the server keeps a probability over the live robots and
"none" (:class:`BeliefTable`), a hidden-Markov filter in continuous time: between two
updates ``dt`` apart the person changes target with probability ``1 - exp(-hazard dt)`` (to
any target alike), and the current evidence counts ``dt / evidence_time`` times (an
estimate's errors persist for about ``evidence_time`` seconds, so a robot reporting 30 times a
second does not observe 30 independent things; the evidence is integrated over time, so the
belief does not depend on how often robots report).

**Decision.** A pair ``(r, h)`` is a candidate when ``h``'s belief in ``r`` reaches
``level``, and stays one, once selected, while the belief is at least 1/2: it is released when
the evidence has turned, i.e. when ``r`` is no longer more likely than all else together (a new
target that reaches ``level`` > 1/2 has taken that from the old one). The selection is the
assignment of largest total belief among the candidates
(:func:`gazesel.assign.max_weight_matching`), so a robot serves one person and a person one
robot, as in the paper. A person whose likeliest robot went to someone surer of it is then
decided on what is left: their belief given that their target is one of the robots still free
(or none), renormalised, against the same level (one robot serves one person, so the evidence
for a robot taken is explained away). The server takes these steps on a clock of its own
(:data:`gazesel.fleet.server.BELIEF_STEP`), so its selections do not depend on when it is asked.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np
from numpy.typing import NDArray

from .._validate import check_number
from ..scoring import MAX_SCORE

__all__ = ["gaze_evidence", "BeliefTable", "DEFAULT_GAZE_STD", "DEFAULT_IDENTITY_CONFIDENCE"]

DEFAULT_GAZE_STD = math.radians(12.0) * math.sqrt(math.pi / 2.0)
"""The standard deviation (rad) of a gaze estimate whose report gives none: the paper's
measured mean absolute head-direction error of 12 degrees (IV-B) as a normal's sigma (15 deg)."""

DEFAULT_IDENTITY_CONFIDENCE = 0.9
"""The probability that a tracked identity is right, for a report that gives none."""

_LOG_2PI_NORM = math.log(2.0 * math.pi) - 0.5 * math.log(2.0 * math.pi)  # log(2 pi / sqrt(2 pi))
_DEG = math.pi / 180.0


def gaze_evidence(scores: NDArray[np.float64], gaze_std: NDArray[np.float64] | float = DEFAULT_GAZE_STD,
                  identity_confidence: NDArray[np.float64] | float = DEFAULT_IDENTITY_CONFIDENCE
                  ) -> NDArray[np.float64]:
    """The evidence (log likelihood ratio, see the module docstring) of each cell of one report's
    ``scores`` (robots x identities, negative = not tracked: 0 evidence).

    ``gaze_std``: sigma (rad, > 0) per cell, broadcast against ``scores``; ``identity_confidence``:
    ``c`` in [0, 1] per identity (columns) or one number. The inputs are the report's, already
    checked; the result is finite for finite inputs (a score of 0, theta of 100 degrees or
    more, gives about ``log(1 - c)``, and ``c`` is taken at most 0.999)."""
    s = np.asarray(scores, dtype=np.float64)
    theta = (MAX_SCORE - np.clip(s, 0.0, MAX_SCORE)) * _DEG
    sigma = np.asarray(gaze_std, dtype=np.float64)
    c = np.minimum(np.asarray(identity_confidence, dtype=np.float64), 0.999)
    z = theta / sigma
    log_match = _LOG_2PI_NORM - np.log(sigma) - 0.5 * z * z  # log(2 pi N(theta; 0, sigma))
    out = np.log1p(c * np.expm1(log_match))  # log(c e^m + 1 - c), finite for every m, c in [0, 0.999]
    out[s < 0.0] = 0.0
    return out


class BeliefTable:
    """Each identity's belief over the live robots and "none" (see the module docstring).

    :meth:`update` folds in the evidence of a step; :meth:`candidates` gives the pairs the
    decision rule admits. Columns are identities, rows the robots then "none" (the last row);
    the table follows the robots and identities it is given, keeping what it knew of those
    that stay (a robot or identity that comes starts from the prior). ``time``: the ``now`` of the
    last update (s), ``None`` before the first.
    """

    def __init__(self, hazard: float, evidence_time: float) -> None:
        self.hazard = check_number(hazard, "hazard", unit="per second")
        self.evidence_time = check_number(evidence_time, "evidence_time", unit="seconds")
        self.robots: tuple[str, ...] = ()
        self.identities: tuple[str, ...] = ()
        self.belief = np.ones((1, 0))  # (robots + 1) x identities, columns sum to 1
        self.time: float | None = None

    def _follow(self, robots: tuple[str, ...], identities: tuple[str, ...]) -> None:
        """Re-index the table to ``robots`` and ``identities`` (when they changed): what was known
        of those that stay is kept; a robot that comes gets no more than the least-held target."""
        if robots == self.robots and identities == self.identities:
            return
        n = len(robots) + 1
        new = np.full((n, len(identities)), 1.0 / n)
        if self.identities and identities:
            hmap = {h: j for j, h in enumerate(self.identities)}
            oj = np.fromiter((hmap.get(h, -1) for h in identities), np.intp, len(identities))
            keep = oj >= 0
            if keep.any():
                rmap = {r: i for i, r in enumerate(self.robots)}
                oi = np.fromiter((rmap.get(r, -1) for r in robots), np.intp, len(robots))
                old = self.belief[:, oj[keep]]
                block = np.tile(np.minimum(1.0 / n, old.min(axis=0)), (n, 1))
                have = np.flatnonzero(oi >= 0)
                block[have] = old[oi[have]]
                block[-1] = old[-1]
                new[:, keep] = block / block.sum(axis=0, keepdims=True)
        self.robots, self.identities, self.belief = robots, identities, new

    def update(self, robots: Sequence[str], identities: Sequence[str], evidence: NDArray[np.float64],
               now: float, dt: float) -> NDArray[np.float64]:
        """Advance by ``dt`` seconds to ``now`` under ``evidence`` (robots x identities, the
        summed :func:`gaze_evidence` of the live reports) and return the belief ((robots + 1) x
        identities, read-only view; the last row is "none")."""
        self._follow(tuple(robots), tuple(identities))
        self.time = now
        b = self.belief
        if dt > 0.0 and b.size:  # in place: a table of a million cells makes no copies
            n = b.shape[0]
            p = -math.expm1(-self.hazard * dt)  # a change of target within dt
            b *= 1.0 - p
            b += p / n
            np.log(b, out=b)
            b[:-1] += np.multiply(evidence, dt / self.evidence_time)
            b -= b.max(axis=0, keepdims=True)
            np.exp(b, out=b)
            b /= b.sum(axis=0, keepdims=True)
        view = self.belief.view()
        view.setflags(write=False)
        return view

    def candidates(self, level: float, held: Mapping[str, str], free: NDArray[np.bool_] | None = None
                   ) -> tuple[NDArray[np.intp], NDArray[np.intp], NDArray[np.float64]]:
        """``(rows, columns, beliefs)`` of the admissible pairs: belief >= ``level``, or, for a
        pair in ``held`` (robot -> identity, the current selection), belief >= 1/2.

        ``free`` (a mask over the robots): the belief of each identity given that its target is
        one of the free robots or none (renormalised over them), for the pairs among the free
        robots: what is left to a person whose likeliest robot went to someone surer of it."""
        b = self.belief
        if free is not None:
            keep = np.append(free, True)
            b = b * keep[:, None]
            b = b / np.maximum(b.sum(axis=0, keepdims=True), 1e-300)
        b = b[:-1]
        admit = b >= level
        if held:
            col = {h: j for j, h in enumerate(self.identities)}
            for i, r in enumerate(self.robots):
                h = held.get(r)
                j = None if h is None else col.get(h)
                if j is not None and b[i, j] >= 0.5:
                    admit[i, j] = True
        if free is not None:
            admit &= free[:, None]
        ci, cj = np.nonzero(admit)
        return ci.astype(np.intp), cj.astype(np.intp), b[ci, cj]
