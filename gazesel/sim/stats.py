"""How sure a success rate is: Wilson intervals, the exact sign test on paired trials, and
the dispersion of per-seed success counts.

* :func:`wilson_interval` — the Wilson score interval of ``k`` successes in ``n`` trials
  (95 % by default); it stays inside ``[0, 1]`` and is sensible at ``k = 0`` and ``k = n``.
* :func:`sign_test` / :func:`paired_sign_test` — two methods run on the same trials (the
  same scenario and seed, so the same noise): only the trials where exactly one of them
  succeeded say which is better. Under "no difference" each such trial goes either way with
  probability 1/2, so the count for one method is binomial; the two-sided p-value is
  computed exactly (integer arithmetic).
* :func:`dispersion` — trials of several scenarios that share seeds: the sample variance of
  the per-seed success counts divided by ``sum_k p_k (1 - p_k)`` (``p_k`` scenario ``k``'s
  success rate), about 1 when the scenarios' outcomes are independent, up to the number of
  scenarios when they move together; a permutation test (each scenario's outcomes shuffled
  over the seeds on their own) gives its spread under independence.

Only the standard library and numpy: the simulation, the CLI and ``benchmarks/`` import it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from fractions import Fraction
from statistics import NormalDist
from typing import Any

import numpy as np

from .._validate import check_int, check_real

__all__ = [
    "wilson_interval",
    "format_interval",
    "format_rate",
    "sign_test",
    "SignTest",
    "paired_sign_test",
    "Dispersion",
    "dispersion",
]


def _open_unit(value: Any, name: str) -> float:
    """A probability strictly between 0 and 1 (a confidence level or a significance level)."""
    c = check_real(value, name)
    if not 0.0 < c < 1.0:
        raise ValueError(f"{name}: expected a number in (0, 1), got {value!r}")
    return c


def wilson_interval(successes: int, trials: int, confidence: float = 0.95) -> tuple[float, float]:
    """The Wilson score interval ``(low, high)`` of a success probability.

    ``successes`` of ``trials`` (``0 <= successes <= trials``, ``trials >= 1``); ``confidence``
    in (0, 1). With ``z`` the normal quantile of ``(1 + confidence) / 2`` and ``p = k / n``:
    ``(p + z^2 / 2n +- z sqrt(p (1 - p) / n + z^2 / 4n^2)) / (1 + z^2 / n)``; the low end is
    exactly 0 at ``k = 0`` and the high end exactly 1 at ``k = n``.
    """
    k = check_int(successes, "successes", low=0)
    n = check_int(trials, "trials", low=0)
    if n == 0:
        raise ValueError("trials: expected at least 1 trial, got 0 (no rate to bound)")
    if k > n:
        raise ValueError(f"successes: expected at most trials = {n}, got {k}")
    z = NormalDist().inv_cdf(0.5 + 0.5 * _open_unit(confidence, "confidence"))
    z2 = z * z
    centre = (k + 0.5 * z2) / (n + z2)
    half = z / (n + z2) * math.sqrt(k * (n - k) / n + 0.25 * z2)
    low = 0.0 if k == 0 else max(0.0, centre - half)
    high = 1.0 if k == n else min(1.0, centre + half)
    return low, high


def format_interval(successes: int, trials: int, confidence: float = 0.95) -> str:
    """The Wilson interval in whole per cent, e.g. ``"63-90%"`` for 24 of 30."""
    lo, hi = wilson_interval(successes, trials, confidence)
    return f"{100.0 * lo:.0f}-{100.0 * hi:.0f}%"


def format_rate(successes: int, trials: int, confidence: float = 0.95) -> str:
    """A rate with its count and interval, e.g. ``"24/30 = 80% (95% CI 63-90%)"``."""
    lo, hi = wilson_interval(successes, trials, confidence)
    return (f"{successes}/{trials} = {100.0 * successes / trials:.0f}% "
            f"({100.0 * confidence:g}% CI {100.0 * lo:.0f}-{100.0 * hi:.0f}%)")


def sign_test(a_only: int, b_only: int) -> float:
    """The exact two-sided sign test: the p-value of ``a_only`` against ``b_only``.

    ``a_only``: the paired trials where A succeeded and B failed; ``b_only``: the reverse
    (trials where both or neither succeeded carry no information about the difference).
    Under "no difference" ``a_only`` is binomial ``(a_only + b_only, 1/2)``; the p-value is
    ``min(1, 2 P(X <= min(a_only, b_only)))``, exactly, and 1 when there is no discordant
    trial.
    """
    a = check_int(a_only, "a_only", low=0)
    b = check_int(b_only, "b_only", low=0)
    n = a + b
    if n == 0:
        return 1.0
    tail = sum(math.comb(n, i) for i in range(min(a, b) + 1))
    return float(min(Fraction(1), Fraction(2 * tail, 2 ** n)))


@dataclass(frozen=True)
class SignTest:
    """The paired comparison of methods A and B on the same trials.

    ``a_only`` / ``b_only``: trials only A / only B succeeded in; ``both``, ``neither``;
    ``p_value``: :func:`sign_test` on the discordant trials.
    """

    a_only: int
    b_only: int
    both: int
    neither: int
    p_value: float

    @property
    def trials(self) -> int:
        return self.a_only + self.b_only + self.both + self.neither

    def beyond_noise(self, alpha: float = 0.05) -> bool:
        """Whether the difference is significant at level ``alpha`` (two-sided)."""
        return self.p_value < _open_unit(alpha, "alpha")

    def describe(self, a: str = "A", b: str = "B", alpha: float = 0.05) -> str:
        """One line: the discordant counts, the p-value and the verdict at ``alpha``, e.g.
        ``"gazesel alone 5, paper alone 7 of 30 paired trials; p = 0.77, within noise (p >= 0.05)"``."""
        verdict = (f"beyond noise (p < {alpha:g})" if self.beyond_noise(alpha)
                   else f"within noise (p >= {alpha:g})")
        return (f"{a} alone {self.a_only}, {b} alone {self.b_only} of {self.trials} paired trials; "
                f"p = {self.p_value:.2g}, {verdict}")

    def to_dict(self) -> dict[str, Any]:
        return {"a_only": self.a_only, "b_only": self.b_only, "both": self.both, "neither": self.neither,
                "p_value": self.p_value}


def _outcomes(values: Any, name: str) -> list[bool]:
    out = []
    for i, v in enumerate(values):
        if not isinstance(v, (bool, np.bool_)):
            raise TypeError(f"{name}[{i}]: expected a bool (success or not), got {type(v).__name__} {v!r}"[:160])
        out.append(bool(v))
    return out


def paired_sign_test(a: Sequence[bool], b: Sequence[bool]) -> SignTest:
    """:class:`SignTest` of outcomes ``a[i]`` and ``b[i]`` of the same trial ``i`` (bools)."""
    xa, xb = _outcomes(a, "a"), _outcomes(b, "b")
    if len(xa) != len(xb):
        raise ValueError(f"b: expected one outcome per trial of a ({len(xa)}), got {len(xb)}")
    a_only = sum(x and not y for x, y in zip(xa, xb, strict=True))
    b_only = sum(y and not x for x, y in zip(xa, xb, strict=True))
    both = sum(x and y for x, y in zip(xa, xb, strict=True))
    return SignTest(a_only, b_only, both, len(xa) - a_only - b_only - both, sign_test(a_only, b_only))


@dataclass(frozen=True)
class Dispersion:
    """:func:`dispersion`'s result.

    ``counts`` per seed; ``rates`` per scenario; ``variance`` the sample variance (ddof 1) of
    the counts; ``expected`` ``sum_k p_k (1 - p_k)``; ``ratio`` their quotient; ``null`` the
    2.5 % and 97.5 % points of the ratio under independence (permutations) and ``p_value``
    the fraction of permutations with a ratio at least the observed one.
    """

    counts: tuple[int, ...]
    rates: tuple[float, ...]
    variance: float
    expected: float
    ratio: float
    null: tuple[float, float]
    p_value: float

    def to_dict(self) -> dict[str, Any]:
        return {"counts": list(self.counts), "rates": list(self.rates), "variance": self.variance,
                "expected": self.expected, "ratio": self.ratio, "null_95": list(self.null), "p_value": self.p_value}


def dispersion(outcomes: Any, *, permutations: int = 10000, seed: int = 0) -> Dispersion:
    """The variance of per-seed success counts against independence.

    ``outcomes`` is ``(seeds, scenarios)`` of bools (trial ``s`` of every scenario). The
    ratio is ``var(counts, ddof=1) / sum_k p_k (1 - p_k)``; its expectation under
    independent scenarios is ``seeds / (seeds - 1)`` (about 1), and it is ``scenarios x
    seeds / (seeds - 1)`` when every scenario has the same outcome in each seed.
    ``permutations`` shuffles (reproducible from ``seed``) give the null range and p-value.
    Raises ``ValueError`` when every scenario always succeeded or always failed (the ratio
    is 0 / 0).
    """
    x = np.asarray(outcomes)
    if x.dtype != np.bool_ or x.ndim != 2:
        raise ValueError(f"outcomes: expected a (seeds, scenarios) array of bools, got {x.dtype} of shape {x.shape}")
    if x.shape[0] < 2 or x.shape[1] < 1:
        raise ValueError(f"outcomes: expected at least 2 seeds and 1 scenario, got shape {x.shape}")
    n_perm = check_int(permutations, "permutations", low=0)
    xi = x.astype(np.int64)
    p = xi.mean(axis=0)
    expected = float(np.sum(p * (1.0 - p)))
    if expected == 0.0:
        raise ValueError("outcomes: every scenario always succeeded or always failed; the ratio is 0 / 0")
    counts = xi.sum(axis=1)
    variance = float(np.var(counts, ddof=1))
    ratio = variance / expected
    null: tuple[float, float] = (math.nan, math.nan)
    pv = math.nan
    if n_perm:
        rng = np.random.default_rng(check_int(seed, "seed", low=0))
        # each scenario's column shuffled over the seeds on its own: the rates stay, any
        # dependence between scenarios goes
        keys = rng.random((n_perm,) + xi.shape)
        shuffled = np.take_along_axis(np.broadcast_to(xi, keys.shape), np.argsort(keys, axis=1), axis=1)
        ratios = np.var(shuffled.sum(axis=2), axis=1, ddof=1) / expected
        null = (float(np.quantile(ratios, 0.025)), float(np.quantile(ratios, 0.975)))
        pv = float(np.mean(ratios >= ratio - 1e-12))
    return Dispersion(tuple(int(c) for c in counts), tuple(float(v) for v in p), variance, expected, ratio, null, pv)
