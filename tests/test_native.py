"""Cases that only the compiled backend has: its paths, its speed-related promises, the GIL.

Skipped (with the reason) when the extension is not built here; the behaviour shared by
every backend is in test_assign_backends.py.
"""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
import scipy.optimize
from hypothesis import given, settings
from hypothesis import strategies as st

import gazesel.assign as assign
from gazesel.assign import available_backends, load_backend

pytestmark = pytest.mark.skipif("native" not in available_backends(), reason="gazesel.assign._native is not built")


@pytest.fixture(scope="module")
def native():
    return load_backend("native")


def test_native_is_live_unless_forced(native):
    from gazesel.assign._backends import ENV_VAR, choose_backend

    assert choose_backend({}).name == "native"
    if assign.BACKEND == "native":
        # the public function is the compiled one itself, no Python wrapper in between
        assert assign.linear_sum_assignment is native.linear_sum_assignment
        assert type(assign.linear_sum_assignment).__name__ == "builtin_function_or_method"
    else:
        import os

        assert os.environ.get(ENV_VAR, "").strip().lower() == "scipy"


def test_fast_and_converting_paths_agree(native):
    rng = np.random.default_rng(3)
    base = rng.integers(0, 50, (23, 31))
    forms = [
        base.astype(np.float64),
        np.asfortranarray(base.astype(np.float64)),
        base.astype(np.float32),
        base.astype(np.int16),
        base.tolist(),
        np.repeat(base.astype(np.float64), 2, axis=1)[:, ::2],
        base.astype(">f8"),
    ]
    results = [native.linear_sum_assignment(f) for f in forms]
    for rows, cols in results[1:]:
        np.testing.assert_array_equal(rows, results[0][0])
        np.testing.assert_array_equal(cols, results[0][1])


@pytest.mark.parametrize("n", [1, 2, 3])
def test_tiny_exhaustive_path_against_scipy(native, n):
    # every n x n matrix over {0, 1, 2} (n <= 2) or many random ones (n = 3), both senses
    rng = np.random.default_rng(n)
    if n <= 2:
        import itertools

        mats = [np.array(v, dtype=float).reshape(n, n) for v in itertools.product([0.0, 1.0, 2.0], repeat=n * n)]
    else:
        mats = list(rng.integers(0, 4, (3000, 3, 3)).astype(float)) + list(rng.normal(size=(1000, 3, 3)))
    for c in mats:
        for maximize in (False, True):
            rows, cols = native.linear_sum_assignment(c, maximize=maximize)
            r2, c2 = scipy.optimize.linear_sum_assignment(c, maximize=maximize)
            assert c[rows, cols].sum() == c[r2, c2].sum()
            assert rows.tolist() == list(range(n))


def test_tiny_path_leaves_inf_and_huge_values_to_the_general_solver(native):
    c = np.array([[np.inf, 1.0, 2.0], [1.0, np.inf, 2.0], [1.0, 2.0, np.inf]])
    rows, cols = native.linear_sum_assignment(c)
    assert c[rows, cols].sum() == 4.0
    huge = np.array([[1e308, 1e308, 0.0], [1e308, 0.0, 1e308], [0.0, 1e308, 1e308]])
    rows, cols = native.linear_sum_assignment(huge)  # sums of three would overflow to inf
    assert cols.tolist() == [2, 1, 0]
    rows, cols = native.linear_sum_assignment(-huge, maximize=True)
    assert cols.tolist() == [2, 1, 0]


def test_batch_of_tiny_problems_with_mixed_paths(native):
    rng = np.random.default_rng(11)
    stack = rng.integers(0, 5, (2000, 3, 3)).astype(float)
    stack[::7, 0, 0] = np.inf  # some go through the general solver
    rows, cols = native.linear_sum_assignment_batch(stack)
    for b in range(0, 2000, 13):
        r2, c2 = scipy.optimize.linear_sum_assignment(stack[b])
        assert stack[b][rows[b], cols[b]].sum() == stack[b][r2, c2].sum()
    empty = native.linear_sum_assignment_batch(np.zeros((0, 3, 4)))
    assert empty[0].shape == (0, 3) and empty[0].dtype == np.int64
    flat = native.linear_sum_assignment_batch(np.zeros((5, 0, 4)))
    assert flat[0].shape == (5, 0)


def test_large_problems_against_scipy(native):
    rng = np.random.default_rng(5)
    for cost in (rng.random((400, 400)), rng.integers(0, 101, (400, 400)), rng.random((300, 600)),
                 rng.integers(0, 5, (500, 250))):
        for maximize in (False, True):
            rows, cols = native.linear_sum_assignment(cost, maximize=maximize)
            r2, c2 = scipy.optimize.linear_sum_assignment(cost, maximize=maximize)
            assert cost[rows, cols].sum() == pytest.approx(cost[r2, c2].sum(), rel=1e-12)


def test_threads_share_no_state(native):
    rng = np.random.default_rng(9)
    problems = [rng.random((60, 80)) for _ in range(8)]
    expected = [native.linear_sum_assignment(p)[1] for p in problems]
    errors: list[str] = []

    def work(k: int) -> None:
        for _ in range(30):
            for i in range(k, len(problems), 4):
                if not np.array_equal(native.linear_sum_assignment(problems[i])[1], expected[i]):
                    errors.append(f"problem {i}")

    threads = [threading.Thread(target=work, args=(k,)) for k in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=60)
    assert not errors


def test_large_solves_release_the_gil(native):
    # While another thread is inside the solver, this thread must be able to run Python
    # code: with the GIL held for the whole call, no timestamp of this thread could fall
    # inside the call's time window.
    cost = np.random.default_rng(1).random((1500, 1500))
    finished = threading.Event()
    window: dict[str, float] = {}

    def solve() -> None:
        window["start"] = time.perf_counter()
        native.linear_sum_assignment(cost)
        window["end"] = time.perf_counter()
        finished.set()

    stamps: list[float] = []
    t = threading.Thread(target=solve)
    t.start()
    deadline = time.perf_counter() + 60
    while not finished.is_set() and time.perf_counter() < deadline:
        stamps.append(time.perf_counter())
        time.sleep(0)
    t.join(60)
    start, end = window["start"], window["end"]
    margin = 0.2 * (end - start)
    inside = [s for s in stamps if start + margin < s < end - margin]
    assert end - start > 0.002  # a real solve, long enough to be observed
    assert len(inside) > 10, (len(inside), end - start)


# ---------------------------------------------------------------------------------------
# The dense solver's kernel sets: portable scalar code ("none") and, on CPUs that have them,
# AVX2 ("avx2", from 32 columns) and AVX-512 ("avx512", from 128 columns), the widest chosen
# at import. All must be exact and must agree with each other.


def _kernel_sets(native_module) -> list[str]:
    sets = ["none"]
    prev = native_module._set_simd("none")
    try:
        for name in ("avx2", "avx512"):
            try:
                native_module._set_simd(name)
            except ValueError:
                break
            sets.append(name)
    finally:
        native_module._set_simd(prev)
    return sets


def _module():
    from gazesel.assign import _native  # type: ignore[attr-defined]  # the compiled extension has no stubs

    return _native


@pytest.fixture(scope="module")
def kernels(native):
    """(module, the kernel sets this CPU runs)."""
    mod = _module()
    return mod, _kernel_sets(mod)


def test_kernel_choice_is_reported_and_validated(native):
    mod = _module()
    assert mod._simd() in ("none", "avx2", "avx512")
    prev = mod._set_simd("none")
    try:
        assert mod._simd() == "none"
        with pytest.raises(ValueError, match="_set_simd: expected 'none' or a kernel set"):
            mod._set_simd("avx512-please")
        with pytest.raises(TypeError, match="expected a str"):
            mod._set_simd(2)
        assert mod._simd() == "none"  # a refused name changes nothing
    finally:
        mod._set_simd(prev)


def _solve_with(mod, name, cost, maximize):
    """Solve with the kernel set `name`, then restore the import-time choice."""
    prev = mod._set_simd(name)
    try:
        return mod.linear_sum_assignment(cost, maximize=maximize)
    finally:
        mod._set_simd(prev)


@st.composite
def dense_problems(draw):
    """Square, wide and tall problems on both sides of the kernels' 32- and 128-column switches."""
    size = st.one_of(st.integers(1, 90), st.integers(120, 180))
    n = draw(size)
    m = draw(st.sampled_from([n, n, draw(size)]))
    kind = draw(st.sampled_from(["uniform", "integer", "ties", "forbidden", "tiny-differences", "huge", "negative"]))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    c: np.ndarray  # float, int64 for the "integer" problems
    if kind == "uniform":
        c = rng.random((n, m))
    elif kind == "integer":
        c = rng.integers(0, 101, (n, m))
    elif kind == "ties":
        c = rng.integers(0, 3, (n, m)).astype(float)
    elif kind == "forbidden":
        c = rng.integers(0, 50, (n, m)).astype(float)
        c[rng.random((n, m)) < draw(st.floats(0.0, 0.95))] = np.inf
    elif kind == "tiny-differences":  # differences below float32's resolution near 1
        c = 1.0 + rng.random((n, m)) * 1e-6
    elif kind == "huge":
        c = rng.normal(size=(n, m)) * 1e150
    else:
        c = -rng.random((n, m)) * 1e4
    return c, draw(st.booleans())


@settings(max_examples=200, deadline=None)
@given(dense_problems())
def test_every_kernel_set_is_optimal_and_they_agree(kernels, problem):
    mod, sets = kernels
    cost, maximize = problem
    if maximize and cost.dtype == float:
        cost = np.where(np.isposinf(cost), -np.inf, cost)
    try:
        r2, c2 = scipy.optimize.linear_sum_assignment(cost, maximize=maximize)
    except ValueError as exc:
        for name in sets:
            with pytest.raises(ValueError) as ours:
                _solve_with(mod, name, cost, maximize)
            assert str(ours.value) == str(exc)
        return
    theirs = float(cost[r2, c2].sum())
    scale = float(np.abs(cost[np.isfinite(cost)]).max(initial=1.0)) * max(cost.shape)
    results = []
    for name in sets:
        rows, cols = _solve_with(mod, name, cost, maximize)
        assert len(rows) == len(r2) and np.all(np.diff(rows) > 0)
        if cost.shape[0] <= cost.shape[1]:
            assert rows.tolist() == list(range(cost.shape[0]))
        assert len(set(cols.tolist())) == len(cols)
        assert float(cost[rows, cols].sum()) == pytest.approx(theirs, rel=1e-12, abs=1e-12 * scale)
        results.append((rows, cols))
    for rows_cols in results[1:]:  # the same pairs, not only the same total
        np.testing.assert_array_equal(rows_cols[0], results[0][0])
        np.testing.assert_array_equal(rows_cols[1], results[0][1])


@pytest.mark.parametrize("shape", [(40, 40), (64, 100), (100, 64), (200, 200), (130, 260), (260, 130)])
def test_every_kernel_set_rejects_bad_entries_like_scipy(kernels, shape):
    mod, sets = kernels
    rng = np.random.default_rng(sum(shape))
    base = rng.random(shape)
    cases = []
    for value, maximize in ((np.nan, False), (np.nan, True), (-np.inf, False), (np.inf, True)):
        c = base.copy()
        c[shape[0] // 2, shape[1] - 1] = value
        cases.append((c, maximize, "matrix contains invalid numeric entries"))
    blocked = base.copy()  # a row (tall: a column) with no allowed pair
    if shape[0] <= shape[1]:
        blocked[shape[0] // 3, :] = np.inf
    else:
        blocked[:, shape[1] // 3] = np.inf
    cases.append((blocked, False, "cost matrix is infeasible"))
    hall = base.copy()  # t + 1 rows (tall: columns) whose allowed pairs lie in t columns (rows)
    t = min(shape) // 2
    if shape[0] <= shape[1]:
        hall[: t + 1, t:] = np.inf
    else:
        hall[t:, : t + 1] = np.inf
    cases.append((hall, False, "cost matrix is infeasible"))
    for cost, maximize, message in cases:
        with pytest.raises(ValueError) as theirs:
            scipy.optimize.linear_sum_assignment(cost, maximize=maximize)
        assert str(theirs.value) == message
        for name in sets:
            with pytest.raises(ValueError, match=f"^{message}$"):
                _solve_with(mod, name, cost, maximize)


def test_every_kernel_set_on_adversarial_matrices(kernels):
    mod, sets = kernels
    n = 150
    i, j = np.indices((n, n))
    rng = np.random.default_rng(77)
    problems = {
        "machol-wien i*j": (i * j).astype(float),  # a classic hard case for JV codes
        "constant": np.full((n, n), 5.0),
        "offset 1e15 + small integers": 1e15 + rng.integers(0, 5, (n, n)),
        "one cheap diagonal": np.where(i == j, 0.0, 1.0),
        "a path through forbidden pairs": np.where(np.abs(i - j) <= 1, (i + 2 * j) % 7, np.inf).astype(float),
        "1 + U(0, 1e-6)": 1.0 + rng.random((n, n)) * 1e-6,
        "integers 0..10^6, wide": rng.integers(0, 10**6, (n, 2 * n)).astype(float),
    }
    for label, cost in problems.items():
        for maximize in (False, True):
            c = np.where(np.isposinf(cost), -np.inf, cost) if maximize else cost
            r2, c2 = scipy.optimize.linear_sum_assignment(c, maximize=maximize)
            want = float(c[r2, c2].sum())
            got = []
            for name in sets:
                rows, cols = _solve_with(mod, name, c, maximize)
                assert float(c[rows, cols].sum()) == pytest.approx(want, rel=1e-13, abs=1e-9), (label, name)
                got.append(cols)
            for cols in got[1:]:
                np.testing.assert_array_equal(cols, got[0], err_msg=label)


def test_the_compiled_functions_have_text_signatures(native):
    import inspect

    from gazesel.assign import _native  # type: ignore[attr-defined]  # a compiled extension

    lsa = inspect.signature(native.linear_sum_assignment)
    assert str(lsa) == "(cost_matrix, maximize=False)"  # scipy's documented names and defaults
    assert str(inspect.signature(native.linear_sum_assignment_batch)) == "(costs, maximize=False)"
    assert str(inspect.signature(native.sparse_max_weight_matching)) == "(n_rows, n_cols, indptr, indices, weights, /)"
    assert str(inspect.signature(_native.bipartite_components)) == "(n_rows, n_cols, rows, cols, /)"
    assert str(inspect.signature(_native._simd)) == "()" and str(inspect.signature(_native._set_simd)) == "(name, /)"
    # the signatures are true: the keywords they name are accepted
    rows, cols = native.linear_sum_assignment(cost_matrix=[[1.0, 0.0], [0.0, 1.0]], maximize=True)
    assert cols.tolist() == [0, 1]
    rows, cols = native.linear_sum_assignment_batch(costs=np.eye(2)[None], maximize=False)
    assert cols.tolist() == [[1, 0]]
    assert "ties" in native.linear_sum_assignment.__doc__ and "--" not in native.linear_sum_assignment.__doc__
