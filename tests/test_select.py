"""``select``: the paper's Tables I -> II and IV -> V, the two threshold orders, brute force."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from gazesel import DEFAULT_THRESHOLD, Pair, aggregate, select

import paper_reference as ref


def test_table_iv_to_table_v_exactly():
    sel = select(np.array(ref.TABLE_IV, float), robots=ref.ROBOTS, identities=ref.IDENTITIES)
    assert {p.identity: p.robot for p in sel.pairs} == ref.TABLE_V
    assert sel.pairs == (Pair("robot_0", "Mary", 94.0), Pair("robot_1", "Bill", 89.0), Pair("robot_2", "Andy", 92.0))
    assert sel.unselected_robots == () and sel.unselected_identities == ()
    assert sel.identity_of("robot_2") == "Andy" and sel.robot_of("Bill") == "robot_1"


def test_table_iii_through_the_server_to_table_v():
    stack = np.array([ref.TABLE_III[r] for r in ref.ROBOTS], float)
    for order in ("mask", "paper"):
        sel = select(aggregate(stack), order=order, robots=ref.ROBOTS, identities=ref.IDENTITIES)
        assert {p.identity: p.robot for p in sel.pairs} == ref.TABLE_V


def test_table_i_to_table_ii_exactly():
    # The tracker's step: trackers x identities, vote counts; every count is admissible.
    sel = select(np.array(ref.TABLE_I, float), threshold=0, robots=ref.TRACKERS, identities=ref.IDENTITIES)
    assert {p.identity: p.robot for p in sel.pairs} == ref.TABLE_II


def test_the_two_orders_differ_on_the_design_example():
    s = np.array([[90, 40], [85, 0]], float)
    mask = select(s, threshold=50, order="mask")
    paper = select(s, threshold=50, order="paper")
    assert mask.pairs == (Pair(0, 0, 90.0),)
    assert mask.unselected_robots == (1,) and mask.unselected_identities == (1,)
    # the paper's order solves first (40 + 85 > 90 + 0), then rejects 40 < 50
    assert paper.pairs == (Pair(1, 0, 85.0),)
    assert paper.unselected_robots == (0,)


def test_threshold_and_zero_scores():
    s = np.array([[59.9, 0.0], [60.0, 0.0]])
    assert select(s, threshold=60).pairs == (Pair(1, 0, 60.0),)  # at least the threshold
    assert select(np.zeros((2, 2)), threshold=0).pairs == ()  # a zero is never admissible
    assert select(s).threshold == DEFAULT_THRESHOLD


def test_drops_untracked_rows_and_columns_and_handles_rectangles():
    s = np.array([[-1, -1, -1, -1], [-1, 80, -1, 70], [-1, 75, -1, 90]], float)
    sel = select(s, robots=["a", "b", "c"], identities=["w", "x", "y", "z"])
    assert sel.pairs == (Pair("b", "x", 80.0), Pair("c", "z", 90.0))
    assert sel.unselected_robots == ("a",)
    assert sel.unselected_identities == ("w", "y")
    assert select(np.zeros((0, 5))).pairs == ()
    assert select(np.full((3, 0), 1.0)).unselected_robots == (0, 1, 2)
    assert select(np.full((4, 4), -1.0)).pairs == ()
    wide = select(np.array([[70, 80, 90]], float))
    assert wide.pairs == (Pair(0, 2, 90.0),) and wide.unselected_identities == (0, 1)


def _indices(pairs: tuple[Pair, ...]) -> list[tuple[int, int]]:
    """The ``(robot, identity)`` of each pair of a selection made without labels (they are indices)."""
    out = []
    for p in pairs:
        assert type(p.robot) is int and type(p.identity) is int, p
        out.append((p.robot, p.identity))
    return out


def brute_force_mask(s, threshold):
    n, m = s.shape
    adm = (s > 0) & (s >= threshold)
    best = 0.0
    best_pairs: frozenset[tuple[int, int]] = frozenset()
    for k in range(min(n, m) + 1):
        for rows in itertools.combinations(range(n), k):
            for cols in itertools.permutations(range(m), k):
                if all(adm[r, c] for r, c in zip(rows, cols, strict=True)):
                    total = sum(s[r, c] for r, c in zip(rows, cols, strict=True))
                    if total > best + 1e-12:
                        best, best_pairs = total, frozenset(zip(rows, cols, strict=True))
    return best, best_pairs


def brute_force_paper(s, threshold):
    n, m = s.shape
    tracked = s >= 0
    rows_k = [r for r in range(n) if tracked[r].any()]
    cols_k = [c for c in range(m) if tracked[:, c].any()]
    w = np.where(tracked, s, 0.0)
    best = -1.0
    best_pairs: frozenset[tuple[int, int]] = frozenset()
    k = min(len(rows_k), len(cols_k))
    for rows in itertools.combinations(rows_k, k):
        for cols in itertools.permutations(cols_k, k):
            total = sum(w[r, c] for r, c in zip(rows, cols, strict=True))
            if total > best + 1e-12:
                best, best_pairs = total, frozenset(zip(rows, cols, strict=True))
    return frozenset((r, c) for r, c in best_pairs if s[r, c] > 0 and s[r, c] >= threshold)


@pytest.mark.parametrize("seed", range(40))
def test_brute_force_on_small_random_matrices(seed):
    rng = np.random.default_rng(seed)
    n, m = rng.integers(1, 6, 2)
    s = rng.uniform(0, 100, (n, m))  # continuous: the optimum is unique
    s[rng.uniform(size=(n, m)) < 0.3] = -1.0
    threshold = float(rng.uniform(0, 80))
    best, pairs = brute_force_mask(s, threshold)
    sel = select(s, threshold=threshold)
    assert {(p.robot, p.identity) for p in sel.pairs} == pairs
    assert sum(p.score for p in sel.pairs) == pytest.approx(best)
    paper = select(s, threshold=threshold, order="paper")
    assert {(p.robot, p.identity) for p in paper.pairs} == brute_force_paper(s, threshold)
    # masking first can only do at least as well as the paper's order
    assert sum(p.score for p in sel.pairs) >= sum(p.score for p in paper.pairs) - 1e-9


scores = hnp.arrays(np.float64, hnp.array_shapes(min_dims=2, max_dims=2, min_side=0, max_side=6),
                    elements=st.one_of(st.just(-1.0), st.integers(0, 100).map(float)))


@settings(max_examples=200, deadline=None)
@given(scores, st.floats(0, 100), st.sampled_from(["mask", "paper"]))
def test_selection_properties(s, threshold, order):
    before = s.copy()
    sel = select(s, threshold=threshold, order=order)
    np.testing.assert_array_equal(s, before)
    robots = [r for r, _ in _indices(sel.pairs)]
    ids = [c for _, c in _indices(sel.pairs)]
    assert robots == sorted(robots) and len(set(robots)) == len(robots) and len(set(ids)) == len(ids)
    for p in sel.pairs:
        assert p.score == s[p.robot, p.identity] and p.score > 0 and p.score >= threshold
    assert set(robots) | set(sel.unselected_robots) == set(range(s.shape[0]))
    assert set(ids) | set(sel.unselected_identities) == set(range(s.shape[1]))
    if order == "mask" and s.size:
        best, _ = brute_force_mask(s, threshold) if max(s.shape) <= 4 else (None, None)
        if best is not None:
            assert sum(p.score for p in sel.pairs) == pytest.approx(best)


@pytest.mark.parametrize(
    "kwargs, exc, match",
    [
        (dict(scores=np.zeros(3)), ValueError, r"scores: expected a 2-D array .* got shape \(3,\)"),
        (dict(scores=[[101.0]]), ValueError, "scores: scores must be at most 100"),
        (dict(scores=[[np.nan]]), ValueError, "scores: expected finite numbers"),
        (dict(scores=[[50.0]], threshold=-1), ValueError, r"threshold: expected score points in \[0, 100\], got -1"),
        (dict(scores=[[50.0]], threshold=float("nan")), ValueError, "threshold"),
        (dict(scores=[[50.0]], threshold="60"), TypeError, "threshold"),
        (dict(scores=[[50.0]], order="greedy"), ValueError, "order: expected one of"),
        (dict(scores=[[50.0]], robots=["a", "b"]), ValueError, "robots: expected 1 labels .* got 2"),
        (dict(scores=[[50.0, 1.0]], identities=["x", "x"]), ValueError, "identities: labels must be distinct, 'x'"),
        (dict(scores=[[50.0]], robots="a"), TypeError, "robots: expected a sequence"),
    ],
)
def test_bad_input(kwargs, exc, match):
    with pytest.raises(exc, match=match):
        select(**kwargs)


def solver_selection(s, threshold, order):
    """The assignment the solver path gives: scipy on the candidate weights, then the threshold."""
    import scipy.optimize

    adm = (s > 0) & (s >= threshold)
    cand = adm if order == "mask" else (s > 0)
    w = np.where(cand, s, 0.0)
    r, c = scipy.optimize.linear_sum_assignment(w, maximize=True)
    return {(int(a), int(b)) for a, b in zip(r, c, strict=True) if adm[a, b]}


@settings(max_examples=100, deadline=None)
@given(st.integers(1, 120), st.integers(1, 120), st.integers(0, 2**32 - 1), st.sampled_from(["mask", "paper"]),
       st.floats(0.0, 0.9))
def test_when_no_robot_or_identity_has_two_candidates_the_candidates_are_the_selection(n, m, seed, order, fill):
    """The common case (each person looks at one robot) skips the solver: same pairs as the solver's."""
    rng = np.random.default_rng(seed)
    s = np.full((n, m), -1.0)
    k = min(n, m)
    rows, cols = rng.permutation(n)[:k], rng.permutation(m)[:k]
    chosen = rng.random(k) < fill + 0.1
    # at most one candidate per row and column; in the paper's order a candidate is any positive
    # score, so some of them fall below the threshold and are dropped after the assignment
    lo = 80.0 if order == "mask" else 1.0
    s[rows[chosen], cols[chosen]] = rng.uniform(lo, 100.0, int(chosen.sum()))
    if order == "mask":  # tracked but below the threshold elsewhere: not candidates
        low = (s < 0) & (rng.random((n, m)) < 0.3)
        s[low] = rng.uniform(0.0, 79.0, int(low.sum()))
    sel = select(s, threshold=80.0, order=order)
    assert {(p.robot, p.identity) for p in sel.pairs} == solver_selection(s, 80.0, order)
    ij = _indices(sel.pairs)
    assert [r for r, _ in ij] == sorted(r for r, _ in ij)
    assert all(p.score == s[r, c] and type(p) is Pair for p, (r, c) in zip(sel.pairs, ij, strict=True))
    assert len(sel.pairs) == int((s >= 80.0).sum())
