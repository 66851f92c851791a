"""gazesel.sim.stats: Wilson intervals, the exact sign test, the dispersion of per-seed counts."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.stats import binomtest

from gazesel.sim.stats import (
    SignTest,
    dispersion,
    format_interval,
    format_rate,
    paired_sign_test,
    sign_test,
    wilson_interval,
)

Z95 = 1.959963984540054  # the normal 97.5 % quantile


def test_wilson_hand_computed_values():
    # k = 0: the high end is z^2 / (n + z^2); k = n mirrors it
    assert wilson_interval(0, 5) == (0.0, pytest.approx(Z95**2 / (5 + Z95**2), abs=1e-12))
    assert wilson_interval(0, 5)[1] == pytest.approx(0.434482, abs=1e-6)
    assert wilson_interval(5, 5) == (pytest.approx(0.565518, abs=1e-6), 1.0)
    # 24 of 30 by hand: centre (24 + z^2/2) / (30 + z^2) = 0.76594, half 0.13900
    lo, hi = wilson_interval(24, 30)
    assert (lo, hi) == (pytest.approx(0.626943, abs=1e-6), pytest.approx(0.904949, abs=1e-6))
    assert format_interval(24, 30) == "63-90%"
    assert format_rate(24, 30) == "24/30 = 80% (95% CI 63-90%)"
    # a wider interval at 99 %
    lo99, hi99 = wilson_interval(24, 30, confidence=0.99)
    assert lo99 < lo and hi99 > hi


@settings(max_examples=300, deadline=None)
@given(st.integers(1, 2000).flatmap(lambda n: st.tuples(st.integers(0, n), st.just(n))),
       st.sampled_from([0.8, 0.9, 0.95, 0.99]))
def test_wilson_matches_scipy_and_its_properties(kn, conf):
    k, n = kn
    lo, hi = wilson_interval(k, n, conf)
    ref = binomtest(k, n).proportion_ci(confidence_level=conf, method="wilson")
    assert lo == pytest.approx(ref.low, abs=1e-9) and hi == pytest.approx(ref.high, abs=1e-9)
    assert 0.0 <= lo <= k / n <= hi <= 1.0
    assert lo < hi
    # symmetry: failures and successes swap the interval
    lo2, hi2 = wilson_interval(n - k, n, conf)
    assert lo2 == pytest.approx(1.0 - hi, abs=1e-12) and hi2 == pytest.approx(1.0 - lo, abs=1e-12)
    # one more success moves both ends up
    if k < n:
        lo3, hi3 = wilson_interval(k + 1, n, conf)
        assert lo3 > lo and hi3 > hi


@settings(max_examples=100, deadline=None)
@given(st.integers(0, 50), st.integers(1, 50), st.integers(2, 8))
def test_wilson_narrows_with_more_trials_at_the_same_rate(k, n, m):
    k = min(k, n)
    lo, hi = wilson_interval(k, n)
    lo_m, hi_m = wilson_interval(k * m, n * m)
    assert hi_m - lo_m < hi - lo


@pytest.mark.parametrize("args, exc, match", [
    ((6, 5), ValueError, "successes: expected at most trials = 5"),
    ((0, 0), ValueError, "trials: expected at least 1"),
    ((-1, 5), ValueError, "successes: expected an integer >= 0, got -1"),
    ((True, 5), TypeError, "successes: expected an integer"),
    ((2.0, 5), ValueError, "successes: expected an integer >= 0, got 2.0"),
    (("2", 5), TypeError, "successes: expected an integer >= 0, got str"),
    ((1, 5, 1.0), ValueError, "confidence"),
    ((1, 5, 0.0), ValueError, "confidence"),
])
def test_wilson_rejects_bad_input(args, exc, match):
    with pytest.raises(exc, match=match):
        wilson_interval(*args)


def test_sign_test_exact_values():
    assert sign_test(0, 0) == 1.0
    assert sign_test(0, 5) == sign_test(5, 0) == 0.0625  # 2 / 2^5
    assert sign_test(0, 6) == 0.03125
    assert sign_test(3, 3) == 1.0
    assert sign_test(8, 3) == pytest.approx(0.2265625, abs=0)  # 2 (1 + 11 + 55 + 165) / 2^11
    with pytest.raises(ValueError, match="b_only"):
        sign_test(1, -1)
    with pytest.raises(ValueError, match="a_only: expected an integer >= 0, got 1.5"):
        sign_test(1.5, 1)  # type: ignore[arg-type]  # the wrong type is the point of the test


@settings(max_examples=300, deadline=None)
@given(st.integers(0, 400), st.integers(0, 400))
def test_sign_test_matches_scipys_exact_binomial_test(a, b):
    p = sign_test(a, b)
    if a + b == 0:
        assert p == 1.0
        return
    ref = binomtest(a, a + b, 0.5, alternative="two-sided").pvalue
    assert p == pytest.approx(ref, rel=1e-9, abs=1e-300)
    assert p == sign_test(b, a)
    assert 0.0 <= p <= 1.0


def test_paired_sign_test_counts_only_the_discordant_trials():
    a = [True, True, False, False, True, True, True]
    b = [True, False, False, True, False, False, True]
    t = paired_sign_test(a, b)
    assert t == SignTest(a_only=3, b_only=1, both=2, neither=1, p_value=sign_test(3, 1))
    assert t.trials == 7 and not t.beyond_noise()
    line = t.describe("gazesel", "paper")
    assert line == "gazesel alone 3, paper alone 1 of 7 paired trials; p = 0.62, within noise (p >= 0.05)"
    strong = paired_sign_test([True] * 10, [False] * 10)
    assert strong.beyond_noise() and "beyond noise" in strong.describe()
    with pytest.raises(ValueError, match="one outcome per trial"):
        paired_sign_test([True], [True, False])
    with pytest.raises(TypeError, match=r"b\[0\]: expected a bool"):
        paired_sign_test([True], [1])  # type: ignore[list-item]  # the wrong type is the point of the test


def test_dispersion_is_about_one_for_independent_scenarios_and_k_for_identical_ones():
    rng = np.random.default_rng(1)
    p = np.array([0.9, 0.3, 0.5, 0.7, 0.95, 0.4])
    x = rng.random((4000, 6)) < p
    d = dispersion(x, permutations=200)
    assert d.ratio == pytest.approx(1.0, abs=0.06)
    assert d.null[0] < d.ratio < d.null[1]
    # every scenario has the same outcome per seed: the ratio is K n / (n - 1)
    col = rng.random(40) < 0.6
    same = np.repeat(col[:, None], 6, axis=1)
    ds = dispersion(same, permutations=500)
    assert ds.ratio == pytest.approx(6 * 40 / 39, rel=1e-12)
    assert ds.p_value == 0.0 and ds.null[1] < 2.0
    # the definition, by hand
    counts = x.sum(axis=1)
    rates = x.mean(axis=0)
    assert d.variance == pytest.approx(np.var(counts, ddof=1))
    assert d.expected == pytest.approx(np.sum(rates * (1 - rates)))
    assert d.counts == tuple(counts.tolist())


def test_dispersion_of_the_issue_counts():
    """Issue 18's per-seed counts 2 6 6 5 5 6 5 4 3 5 3 4 have sample variance 19 / 11."""
    counts = [2, 6, 6, 5, 5, 6, 5, 4, 3, 5, 3, 4]
    x = np.array([[j < c for j in range(6)] for c in counts])  # any layout with these counts
    assert dispersion(x, permutations=0).variance == pytest.approx(19 / 11)
    assert math.isnan(dispersion(x, permutations=0).p_value)


def test_dispersion_rejects_bad_input():
    with pytest.raises(ValueError, match="array of bools"):
        dispersion(np.zeros((5, 3)))
    with pytest.raises(ValueError, match="at least 2 seeds"):
        dispersion(np.zeros((1, 3), bool))
    with pytest.raises(ValueError, match="0 / 0"):
        dispersion(np.ones((5, 3), bool))


def test_the_stats_module_imports_nothing_above_the_simulation():
    import subprocess
    import sys

    code = ("import sys; import gazesel.sim.stats; "
            "print(sorted(m for m in sys.modules if m.startswith('gazesel') and m not in "
            "('gazesel', 'gazesel.sim', 'gazesel.sim.stats')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True).stdout
    assert "gazesel.cli" not in out and out.startswith("[")
