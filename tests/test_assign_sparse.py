"""The sparse path: the backends' max-weight matching, components, and ``select_sparse``.

Oracles: the dense solver (a maximum-weight matching of positive weights is scipy's
``linear_sum_assignment(maximize=True)`` on the zero-filled matrix, minus the zero pairs)
and ``select`` on the dense matrix. Runs against every backend that loads.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap

import numpy as np
import pytest
import scipy.optimize
from hypothesis import given, settings
from hypothesis import strategies as st

from gazesel.assign import DEFAULT_THRESHOLD, Pair, available_backends, load_backend, select, select_sparse
from gazesel.assign._select import DENSE_LIMIT, max_weight_matching

BACKENDS = available_backends()


@pytest.fixture(params=BACKENDS, scope="module")
def backend(request):
    return load_backend(request.param)


def random_graph(rng, n, m, density, integer):
    mask = rng.random((n, m)) < density
    w = rng.integers(1, 10, (n, m)).astype(float) if integer else rng.uniform(0.5, 100.0, (n, m))
    r, c = np.nonzero(mask)
    return r.astype(np.int64), c.astype(np.int64), w[r, c]


def dense_optimum(n, m, r, c, w) -> float:
    dense = np.zeros((n, m))
    dense[r, c] = w
    a, b = scipy.optimize.linear_sum_assignment(dense, maximize=True)
    return float(dense[a, b].sum())


def csr(n, r, c, w):
    order = np.lexsort((c, r))
    indptr = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(np.bincount(r, minlength=n), out=indptr[1:])
    return indptr, c[order], w[order]


def check_matching(n, m, r, c, w, col_of_row) -> float:
    assert col_of_row.dtype == np.int64 and col_of_row.shape == (n,)
    used = col_of_row[col_of_row >= 0]
    assert len(set(used.tolist())) == used.size
    weight = {(int(a), int(b)): float(x) for a, b, x in zip(r, c, w, strict=True)}
    total = 0.0
    for i, j in enumerate(col_of_row.tolist()):
        if j >= 0:
            assert (i, j) in weight, "matched a pair that is not an edge"
            total += weight[(i, j)]
    return total


@settings(max_examples=150, deadline=None)
@given(st.integers(0, 25), st.integers(0, 25), st.floats(0.0, 1.0), st.booleans(), st.integers(0, 2**32 - 1))
def test_backend_sparse_matching_against_dense(backend, n, m, density, integer, seed):
    rng = np.random.default_rng(seed)
    r, c, w = random_graph(rng, n, m, density, integer)
    indptr, idx, ww = csr(n, r, c, w)
    before = (indptr.copy(), idx.copy(), ww.copy())
    col_of_row = backend.sparse_max_weight_matching(n, m, indptr, idx, ww)
    for a, b in zip(before, (indptr, idx, ww), strict=True):
        np.testing.assert_array_equal(a, b)
    total = check_matching(n, m, r, c, w, col_of_row)
    assert total == pytest.approx(dense_optimum(n, m, r, c, w), rel=1e-12)


def test_sparse_matching_never_loops_on_rounding():
    # Long augmenting paths over non-representable sums once made the path flip of the
    # compiled solver cycle; run a stress set in a child process with a time-out.
    code = textwrap.dedent(
        """
        import numpy as np
        from gazesel.assign import available_backends, load_backend
        b = load_backend(available_backends()[0])
        rng = np.random.default_rng(0)
        for t in range(300):
            n, m = rng.integers(20, 90, 2)
            mask = rng.random((n, m)) < rng.uniform(0.01, 0.2)
            w = rng.uniform(0, 100, (n, m))
            r, c = np.nonzero(mask)
            indptr = np.zeros(n + 1, dtype=np.int64)
            np.cumsum(np.bincount(r, minlength=n), out=indptr[1:])
            b.sparse_max_weight_matching(int(n), int(m), indptr, c.astype(np.int64), w[r, c])
        print("done")
        """
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.stdout.strip() == "done", out.stderr


def test_components_through_each_backend():
    rng = np.random.default_rng(4)
    # many stars (one robot or one person), a few small tangles, one component > DENSE_LIMIT
    parts = []
    offset_r = offset_c = 0
    # ... and one large dense component (solved as one dense assignment, DENSE_FILL)
    for n, m, dens in [(1, 5, 1.0)] * 20 + [(6, 1, 1.0)] * 20 + [(5, 6, 0.5)] * 20 + [(90, 90, 0.08), (70, 80, 0.5)]:
        r, c, w = random_graph(rng, n, m, dens, integer=False)
        parts.append((r + offset_r, c + offset_c, w))
        offset_r += n
        offset_c += m
    r = np.concatenate([p[0] for p in parts])
    c = np.concatenate([p[1] for p in parts])
    w = np.concatenate([p[2] for p in parts])
    assert DENSE_LIMIT < 90 * 90
    want = dense_optimum(offset_r, offset_c, r, c, w)
    for name in BACKENDS:
        e = max_weight_matching(offset_r, offset_c, r, c, w, backend=load_backend(name))
        assert np.all(np.diff(e) > 0)
        assert len(set(r[e].tolist())) == e.size and len(set(c[e].tolist())) == e.size
        assert float(w[e].sum()) == pytest.approx(want, rel=1e-12)


def dense_and_sparse(s):
    r, c = np.nonzero(s >= 0)
    return r, c, s[r, c]


def positions(labels) -> list[int]:
    """The robots or identities of a selection without labels: their int positions."""
    out = list(labels)
    assert all(isinstance(x, int) for x in out)
    return out


@settings(max_examples=120, deadline=None)
@given(st.integers(1, 80), st.integers(1, 80), st.floats(0.0, 1.0), st.floats(0, 100), st.booleans(),
       st.integers(0, 2**32 - 1))
def test_select_sparse_equals_select(n, m, tracked, threshold, integer, seed):
    rng = np.random.default_rng(seed)
    s = rng.integers(0, 101, (n, m)).astype(float) if integer else rng.uniform(0, 100, (n, m))
    s[rng.random((n, m)) >= tracked] = -1.0
    r, c, v = dense_and_sparse(s)
    for order in ("mask", "paper"):
        dense = select(s, threshold=threshold, order=order)
        sparse = select_sparse(r, c, v, s.shape, threshold=threshold, order=order)
        for sel in (dense, sparse):
            robots = positions(p.robot for p in sel.pairs)
            ids = positions(p.identity for p in sel.pairs)
            assert robots == sorted(robots) and len(set(ids)) == len(ids)
            assert all(p.score == s[r, i] and p.score >= threshold and p.score > 0
                       for p, r, i in zip(sel.pairs, robots, ids, strict=True))
            assert sorted(robots + positions(sel.unselected_robots)) == list(range(n))
            assert sorted(ids + positions(sel.unselected_identities)) == list(range(m))
        if order == "mask" or not integer:  # the paper's order depends on ties before rejection
            assert sum(p.score for p in sparse.pairs) == pytest.approx(sum(p.score for p in dense.pairs), rel=1e-12)
        if order == "mask":
            adm = np.where((s > 0) & (s >= threshold), s, 0.0)
            a, b = scipy.optimize.linear_sum_assignment(adm, maximize=True)
            assert sum(p.score for p in dense.pairs) == pytest.approx(adm[a, b].sum(), rel=1e-12)


def test_large_dense_select_is_one_assignment_and_optimal():
    rng = np.random.default_rng(13)
    s = rng.uniform(0, 100, (150, 170))
    s[rng.random(s.shape) < 0.5] = -1.0
    for threshold in (0.0, 60.0, 95.0):
        sel = select(s, threshold=threshold)
        adm = np.where((s > 0) & (s >= threshold), s, 0.0)
        a, b = scipy.optimize.linear_sum_assignment(adm, maximize=True)
        assert sum(p.score for p in sel.pairs) == pytest.approx(adm[a, b].sum(), rel=1e-12)


def test_large_dense_select_uses_components_and_is_optimal():
    rng = np.random.default_rng(12)
    n = 300
    s = np.full((n, n), -1.0)
    people = np.arange(n)
    for _ in range(3):  # each person tracked by three robots, scores 40..100
        s[rng.integers(0, n, n), people] = rng.uniform(40, 100, n)
    sel = select(s, threshold=60)
    adm = np.where(s >= 60, s, 0.0)
    a, b = scipy.optimize.linear_sum_assignment(adm, maximize=True)
    assert sum(p.score for p in sel.pairs) == pytest.approx(adm[a, b].sum(), rel=1e-12)


def test_select_sparse_labels_and_empty():
    sel = select_sparse([0, 1, 1], [1, 1, 0], [90.0, 80.0, 70.0], (3, 2), threshold=60, robots=["a", "b", "c"],
                        identities=["x", "y"])
    assert sel.pairs == (Pair("a", "y", 90.0), Pair("b", "x", 70.0))
    assert sel.unselected_robots == ("c",) and sel.unselected_identities == ()
    assert sel.threshold == 60.0 and sel.order == "mask"
    assert select_sparse([], [], [], (1, 1)).threshold == DEFAULT_THRESHOLD
    empty = select_sparse([], [], [], (2, 3))
    assert empty.pairs == () and empty.unselected_robots == (0, 1) and empty.unselected_identities == (0, 1, 2)
    none = select_sparse(np.array([0]), np.array([0]), np.array([-1.0]), (1, 1))
    assert none.pairs == ()


def test_select_sparse_never_mutates():
    r, c, v = np.array([0, 1]), np.array([1, 0]), np.array([90.0, 70.0])
    copies = r.copy(), c.copy(), v.copy()
    select_sparse(r, c, v, (2, 2))
    for a, b in zip(copies, (r, c, v), strict=True):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize(
    "args, kwargs, exc, match",
    [
        (([0], [0], [50.0], (1,)), {}, ValueError, r"shape: expected \(n_robots, n_identities\)"),
        (([0], [0], [50.0], (1, -2)), {}, ValueError, "shape: expected"),
        (([0], [0], [50.0], (1.5, 2)), {}, ValueError, "shape: expected"),
        (([[0]], [0], [50.0], (1, 1)), {}, ValueError, r"rows: expected a 1-D array of indices, got shape \(1, 1\)"),
        (([0.0], [0], [50.0], (1, 1)), {}, TypeError, "rows: expected integer indices, got dtype float64"),
        (([0], [3], [50.0], (1, 2)), {}, ValueError, r"cols: expected indices in \[0, 2\), got 3"),
        (([-1], [0], [50.0], (1, 2)), {}, ValueError, r"rows: expected indices in \[0, 1\), got -1"),
        (([0, 0], [0], [50.0], (1, 1)), {}, ValueError, "rows, cols, scores: expected three arrays of one length"),
        (([0, 0], [1, 1], [50.0, 60.0], (1, 2)), {}, ValueError, r"each pair may appear once, \(0, 1\) appears 2"),
        (([0], [0], [101.0], (1, 1)), {}, ValueError, "scores: scores must be at most 100"),
        (([0], [0], [np.nan], (1, 1)), {}, ValueError, "scores: expected finite numbers"),
        (([0], [0], [50.0], (1, 1)), {"threshold": 200}, ValueError, "threshold"),
        (([0], [0], [50.0], (1, 1)), {"order": "greedy"}, ValueError, "order: expected one of"),
        (([0], [0], [50.0], (1, 1)), {"robots": ["a", "b"]}, ValueError, "robots: expected 1 labels"),
    ],
)
def test_select_sparse_bad_input(args, kwargs, exc, match):
    with pytest.raises(exc, match=match):
        select_sparse(*args, **kwargs)


def fleet(n_robots=10_000, n_people=10_000, per_person=3, seed=2026):
    rng = np.random.default_rng(seed)
    k = rng.poisson(per_person - 1, n_people) + 1
    people = np.repeat(np.arange(n_people), k)
    robots = rng.integers(0, n_robots, people.size)
    key = np.unique(robots.astype(np.int64) * n_people + people)
    return key // n_people, key % n_people, rng.uniform(60.0, 100.0, key.size)


def test_fleet_scale_selection_agrees_across_backends():
    r, c, v = fleet()
    totals = {}
    for name in BACKENDS:
        e = max_weight_matching(10_000, 10_000, r, c, v, backend=load_backend(name))
        assert len(set(r[e].tolist())) == e.size and len(set(c[e].tolist())) == e.size
        totals[name] = float(v[e].sum())
    sel = select_sparse(r, c, v, (10_000, 10_000), threshold=60.0)  # every generated pair is admissible
    assert len(sel.pairs) + len(sel.unselected_robots) == 10_000
    for t in totals.values():
        assert t == pytest.approx(sum(p.score for p in sel.pairs), rel=1e-12)


# ---------------------------------------------------------------------------------------
# Connected components: each backend's own, against scipy's labelling exactly.


def scipy_labels(n, m, r, c):
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    graph = coo_matrix((np.ones(r.size, dtype=np.int8), (r, n + c)), shape=(n + m, n + m))
    return connected_components(graph, directed=False)


@settings(max_examples=150, deadline=None)
@given(n=st.integers(0, 12), m=st.integers(0, 12), seed=st.integers(0, 2**32 - 1),
       density=st.sampled_from([0.0, 0.05, 0.2, 0.6]))
def test_bipartite_components_label_like_scipy(n, m, seed, density):
    rng = np.random.default_rng(seed)
    r, c = np.nonzero(rng.random((n, m)) < density)
    r, c = r.astype(np.int64), c.astype(np.int64)
    order = rng.permutation(r.size)  # edge order must not matter
    r, c = r[order], c[order]
    want_n, want = scipy_labels(n, m, r, c)
    for name in BACKENDS:
        components = load_backend(name).bipartite_components
        assert components is not None
        got_n, got = components(n, m, r, c)
        assert got_n == want_n
        assert got.dtype == np.int64 and got.tolist() == want.tolist()


def test_bipartite_components_chain_and_stars():
    # a chain r0-h0-r1-h1-...-r49 (one component across all of it) next to 30 stars
    n = 50
    r = np.concatenate([np.arange(n), np.arange(1, n), n + np.arange(30)]).astype(np.int64)
    c = np.concatenate([np.arange(n), np.arange(n - 1), n + np.arange(30)]).astype(np.int64)
    want_n, want = scipy_labels(n + 30, n + 30, r, c)
    assert want_n == 31
    for name in BACKENDS:
        components = load_backend(name).bipartite_components
        assert components is not None
        got_n, got = components(n + 30, n + 30, r, c)
        assert (got_n, got.tolist()) == (want_n, want.tolist())


@pytest.mark.skipif("native" not in BACKENDS, reason="gazesel.assign._native is not built")
def test_native_bipartite_components_rejects_bad_input():
    f = load_backend("native").bipartite_components
    assert f is not None
    with pytest.raises(ValueError, match=r"rows, cols: expected indices in \[0, 2\) x \[0, 3\), got \(2, 0\)"):
        f(2, 3, np.array([2]), np.array([0]))
    with pytest.raises(ValueError, match=r"got \(0, -1\)"):
        f(2, 3, np.array([0]), np.array([-1]))
    with pytest.raises(ValueError, match="two arrays of one length, got 2, 1"):
        f(2, 3, np.array([0, 1]), np.array([0]))
    with pytest.raises(ValueError, match="non-negative sizes"):
        f(-1, 3, np.array([], dtype=np.int64), np.array([], dtype=np.int64))


def test_max_weight_matching_without_backend_components_uses_scipy():
    from dataclasses import replace

    rng = np.random.default_rng(11)
    r, c, w = random_graph(rng, 80, 90, 0.04, integer=True)
    for name in BACKENDS:
        b = load_backend(name)
        bare = replace(b, bipartite_components=None)
        assert max_weight_matching(80, 90, r, c, w, backend=bare).tolist() == \
            max_weight_matching(80, 90, r, c, w, backend=b).tolist()


@pytest.mark.parametrize(("args", "words"), [
    ((2, 2, [0, 1], [0, 1], [5.0, np.nan]), "weights: expected finite positive weights, got nan"),
    ((2, 2, [0, 1], [0, 1], [5.0, np.inf]), "weights: expected finite positive weights, got inf"),
    ((2, 2, [0, 1], [0, 1], [5.0, -1.0]), "weights: expected finite positive weights, got -1.0"),
    ((2, 2, [0, 2], [0, 1], [5.0, 1.0]), r"rows: expected integer indices in range\(2\)"),
    ((2, 2, [0, 1], [-1, 1], [5.0, 1.0]), r"cols: expected integer indices in range\(2\)"),
    ((2, 2, [0, 1], [0, 1], [5.0]), "weights: expected a 1-D array of"),
])
def test_max_weight_matching_refuses_bad_edges_by_name(args, words):
    n, m, r, c, w = args
    with pytest.raises(ValueError, match=words):
        max_weight_matching(n, m, np.array(r), np.array(c), np.array(w))
