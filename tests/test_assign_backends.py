"""Every assignment backend against the same reference table and the same oracles.

The table and the oracles run against each backend that loads here (``native`` when the
extension is built, always ``scipy``), through ``load_backend(name)``, and through the
public functions of ``gazesel.assign``. Oracles: exhaustive search (n <= 7) and
``scipy.optimize.linear_sum_assignment`` itself (random sizes, rectangular, ties,
constant, empty, integer, large magnitudes, negative costs, forbidden pairs).
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import scipy.optimize
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import gazesel.assign as assign
from gazesel.assign import available_backends, load_backend
from gazesel.assign._backends import ENV_VAR, Backend, choose_backend

BACKENDS = available_backends()


def _public() -> Backend:
    return Backend("public", assign.linear_sum_assignment, assign.linear_sum_assignment_batch)


@pytest.fixture(params=["public"] + BACKENDS, scope="module")
def backend(request) -> Backend:
    return _public() if request.param == "public" else load_backend(request.param)


def brute_force(cost: np.ndarray, maximize: bool = False) -> float | None:
    """The optimal total by exhaustive search; ``None`` when no complete matching exists."""
    c = np.asarray(cost, dtype=float)
    if c.shape[0] > c.shape[1]:
        c = c.T
    n, m = c.shape
    if n == 0:
        return 0.0
    sign = -1.0 if maximize else 1.0
    perms = np.array(list(itertools.permutations(range(m), n)))
    totals = (sign * c)[np.arange(n), perms].sum(axis=1)
    best = totals.min()
    return None if best == np.inf else sign * float(best)


def check_assignment(cost: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> None:
    """Structure of a scipy result: int64, min(n, m) pairs, rows sorted, no repeats."""
    k = min(np.shape(cost))
    assert rows.dtype == np.int64 and cols.dtype == np.int64
    assert rows.shape == cols.shape == (k,)
    assert np.all(np.diff(rows) > 0)
    assert len(set(cols.tolist())) == k
    if np.shape(cost)[0] <= np.shape(cost)[1]:
        np.testing.assert_array_equal(rows, np.arange(k))


# ---------------------------------------------------------------------------------------
# The reference table: (cost, maximize, the optimal assignment as {row: col} when it is
# unique, the optimal total). Exact values, worked by hand or from the paper.
REFERENCE = [
    # scipy's documentation example
    ([[4, 1, 3], [2, 0, 5], [3, 2, 2]], False, {0: 1, 1: 0, 2: 2}, 5),
    ([[4, 1, 3], [2, 0, 5], [3, 2, 2]], True, {0: 0, 1: 2, 2: 1}, 11),
    # paper Table I -> Table II (trackers x identities, maximised)
    ([[3, 1, 1], [1, 3, 1], [1, 0, 4]], True, {0: 0, 1: 1, 2: 2}, 10),
    # paper Table IV -> Table V (robots x identities, maximised): Mary-0, Bill-1, Andy-2
    ([[94, 22, 71], [71, 49, 89], [16, 92, 42]], True, {0: 0, 1: 2, 2: 1}, 275),
    # the greedy choice is wrong: row 0 must give up its minimum
    ([[1, 2], [1, 100]], False, {0: 1, 1: 0}, 3),
    # wide and tall
    ([[10, 1, 10, 10], [10, 10, 1, 10]], False, {0: 1, 1: 2}, 2),
    ([[10, 10], [1, 10], [10, 1], [5, 5]], False, {1: 0, 2: 1}, 2),
    ([[1, 2, 3, 4], [2, 4, 6, 8], [3, 6, 9, 12]], False, None, 10),
    # one row, one column
    ([[5, 3, 9]], False, {0: 1}, 3),
    ([[5], [3], [9]], True, {2: 0}, 9),
    ([[-2.5]], False, {0: 0}, -2.5),
    # negative and large magnitudes
    ([[-1e9, 0], [0, -1e9]], False, {0: 0, 1: 1}, -2e9),
    ([[1e15, 1e15 + 2], [1e15 + 2, 1e15 + 8]], False, {0: 1, 1: 0}, 2e15 + 4),
    # forbidden pairs: +inf when minimising, -inf when maximising
    ([[1, np.inf], [np.inf, 2]], False, {0: 0, 1: 1}, 3),
    ([[np.inf, 1, np.inf], [2, np.inf, np.inf], [np.inf, np.inf, 7]], False, {0: 1, 1: 0, 2: 2}, 10),
    ([[-np.inf, 5], [3, -np.inf]], True, {0: 1, 1: 0}, 8),
    ([[np.inf, 4, 1], [np.inf, 3, 2]], False, {0: 2, 1: 1}, 4),
    # a 4x4 where column reduction leaves two rows free
    ([[7, 53, 183, 439], [497, 383, 563, 79], [627, 343, 773, 959], [447, 283, 463, 29]], False,
     {0: 0, 1: 3, 2: 1, 3: 2}, 7 + 79 + 343 + 463),
]


@pytest.mark.parametrize("cost, maximize, expected, total", REFERENCE)
def test_reference_table(backend, cost, maximize, expected, total):
    c = np.array(cost, dtype=float)
    before = c.copy()
    rows, cols = backend.linear_sum_assignment(c, maximize=maximize)
    np.testing.assert_array_equal(c, before)
    check_assignment(c, rows, cols)
    assert float(c[rows, cols].sum()) == total
    if expected is not None:
        assert dict(zip(rows.tolist(), cols.tolist(), strict=True)) == expected


@pytest.mark.parametrize("cost, maximize, expected, total", REFERENCE)
def test_reference_table_batch(backend, cost, maximize, expected, total):
    c = np.array(cost, dtype=float)
    stack = np.stack([c, c, c])
    rows, cols = backend.linear_sum_assignment_batch(stack, maximize=maximize)
    assert rows.shape == cols.shape == (3, min(c.shape))
    assert rows.dtype == cols.dtype == np.int64
    for b in range(3):
        assert float(c[rows[b], cols[b]].sum()) == total


@pytest.mark.parametrize(
    "cost, maximize",
    [
        ([[np.inf, np.inf], [1.0, 2.0]], False),  # a row with no allowed column
        ([[np.inf, 1.0], [np.inf, 2.0]], False),  # a column with no allowed row
        ([[1.0, np.inf, np.inf], [np.inf, np.inf, 2.0], [3.0, np.inf, np.inf]], False),  # Hall fails
        ([[-np.inf, 1.0], [-np.inf, 2.0]], True),
        ([[np.inf], [np.inf]], False),
        ([[np.inf, np.inf, np.inf]], False),
    ],
)
def test_infeasible_like_scipy(backend, cost, maximize):
    with pytest.raises(ValueError, match="^cost matrix is infeasible$"):
        backend.linear_sum_assignment(np.array(cost), maximize=maximize)
    with pytest.raises(ValueError, match="^cost matrix is infeasible$"):
        scipy.optimize.linear_sum_assignment(np.array(cost), maximize=maximize)


BAD_INPUT = [
    (np.zeros((2, 2, 2)), False),
    (np.zeros(3), False),
    (np.float64(5.0), False),
    ([[1, "a"]], False),
    (np.array([[1 + 1j]]), False),
    (np.array([[1]], dtype=object), False),
    (np.array([[np.timedelta64(1)]]), False),
    (np.array([[np.nan, 1.0], [1.0, 2.0]]), False),
    (np.array([[-np.inf, 1.0], [1.0, 2.0]]), False),
    (np.array([[np.inf, 1.0], [1.0, 2.0]]), True),
    (np.array([[np.nan, np.inf], [np.inf, np.inf]]), False),  # invalid wins over infeasible
    (np.array([[np.inf, np.inf], [np.inf, np.nan]]), False),
    (np.array([[1.0, 2.0, np.nan]]), False),
    (np.array([[1.0], [np.nan], [2.0]]), False),
    (np.array([[np.inf], [np.inf], [np.nan]]), False),
    (np.full((5, 5), np.nan), True),
]


@pytest.mark.parametrize("cost, maximize", BAD_INPUT)
def test_errors_are_scipys(backend, cost, maximize):
    with pytest.raises(Exception) as theirs:
        scipy.optimize.linear_sum_assignment(cost, maximize=maximize)
    with pytest.raises(type(theirs.value)) as ours:
        backend.linear_sum_assignment(cost, maximize=maximize)
    assert str(ours.value) == str(theirs.value)


def test_arguments_like_scipy(backend):
    lsa = backend.linear_sum_assignment
    c = [[1, 2], [3, 0]]
    for call in (lambda: lsa(c, True), lambda: lsa(c, maximize=1), lambda: lsa(cost_matrix=c, maximize=[1])):
        rows, cols = call()
        assert cols.tolist() == [1, 0]
    assert lsa(c, maximize=0)[1].tolist() == [0, 1]
    for bad in (lambda: lsa(), lambda: lsa(c, True, 3), lambda: lsa(c, maximise=True)):
        with pytest.raises(TypeError):
            bad()


@pytest.mark.parametrize(
    "cost",
    [
        [[1, 2], [3, 0]],
        ((1.5, 2.0, 0.0), (3.0, 0.0, 1.0)),
        np.array([[1, 2], [3, 0]], dtype=np.int8),
        np.array([[1, 2], [3, 0]], dtype=np.uint64),
        np.array([[True, False], [False, True]]),
        np.array([[0.1, 0.2], [0.3, 0.05]], dtype=np.float32),
        np.array([[0.1, 0.2], [0.3, 0.05]], dtype=np.float16),
        np.array([[0.1, 0.2], [0.3, 0.05]], dtype=">f8"),
        np.arange(48.0).reshape(6, 8)[::2, ::3],  # not contiguous
        np.asfortranarray(np.arange(12.0).reshape(3, 4) % 5),
        np.zeros((0, 0)),
        np.zeros((0, 4)),
        np.zeros((4, 0), dtype=np.int32),
    ],
)
def test_accepts_what_scipy_accepts(backend, cost):
    rows, cols = backend.linear_sum_assignment(cost)
    r2, c2 = scipy.optimize.linear_sum_assignment(cost)
    check_assignment(np.asarray(cost), rows, cols)
    a = np.asarray(cost, dtype=float)
    assert a[rows, cols].sum() == a[r2, c2].sum()


def test_read_only_and_never_mutated(backend):
    c = np.array([[4.0, 1.0, 3.0], [2.0, 0.0, 5.0], [3.0, 2.0, 2.0], [1.0, 1.0, 1.0]])
    c.setflags(write=False)
    for maximize in (False, True):
        rows, cols = backend.linear_sum_assignment(c, maximize=maximize)
        r2, c2 = backend.linear_sum_assignment(c.T, maximize=maximize)
        assert c[rows, cols].sum() == c.T[r2, c2].sum()
    assert c.tolist() == [[4.0, 1.0, 3.0], [2.0, 0.0, 5.0], [3.0, 2.0, 2.0], [1.0, 1.0, 1.0]]


def test_float32_and_integers_are_exact(backend):
    # float32 values that float64 represents exactly but that differ below float32's step,
    # and int64 values far above float32's precision but exact in float64 (< 2**53)
    f = np.array([[1.0, 1.0 + 2**-23], [1.0 + 2**-22, 1.0]], dtype=np.float32)
    assert backend.linear_sum_assignment(f)[1].tolist() == [0, 1]
    big = 2**50
    i = np.array([[big, big + 1, big + 3], [big + 2, big, big + 5], [big + 1, big + 4, big]], dtype=np.int64)
    rows, cols = backend.linear_sum_assignment(i)
    assert cols.tolist() == [0, 1, 2]
    rows, cols = backend.linear_sum_assignment(i, maximize=True)
    assert int(i[rows, cols].sum()) == 3 * big + 3 + 2 + 4


# ---------------------------------------------------------------------------------------
# Oracles.

small = st.tuples(st.integers(0, 7), st.integers(0, 7)).flatmap(
    lambda s: st.one_of(
        hnp.arrays(np.float64, s, elements=st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False)),
        hnp.arrays(np.int64, s, elements=st.integers(-5, 5)),  # many ties
        hnp.arrays(np.float64, s, elements=st.sampled_from([1.0, 2.0, np.inf])),  # forbidden pairs
    )
)


@settings(max_examples=250, deadline=None)
@given(small, st.booleans())
def test_brute_force_oracle(backend, cost, maximize):
    if maximize:
        cost = np.where(np.isposinf(cost), -np.inf, cost) if cost.dtype == float else cost
    best = brute_force(cost, maximize)
    if best is None:
        with pytest.raises(ValueError, match="^cost matrix is infeasible$"):
            backend.linear_sum_assignment(cost, maximize=maximize)
        return
    rows, cols = backend.linear_sum_assignment(cost, maximize=maximize)
    check_assignment(cost, rows, cols)
    assert float(np.asarray(cost, dtype=float)[rows, cols].sum()) == pytest.approx(best, rel=1e-12, abs=1e-9)


@st.composite
def any_problem(draw):
    n = draw(st.integers(0, 40))
    m = draw(st.integers(0, 40))
    kind = draw(st.sampled_from(["uniform", "integer", "ties", "constant", "huge", "negative", "forbidden"]))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    c: np.ndarray  # float, int64 for the "integer" problems
    if kind == "uniform":
        c = rng.random((n, m))
    elif kind == "integer":
        c = rng.integers(0, 101, (n, m))
    elif kind == "ties":
        c = rng.integers(0, 3, (n, m)).astype(float)
    elif kind == "constant":
        c = np.full((n, m), draw(st.floats(-1e6, 1e6)))
    elif kind == "huge":
        c = rng.normal(size=(n, m)) * 1e150
    elif kind == "negative":
        c = -rng.random((n, m)) * 1e4
    else:
        c = rng.integers(0, 50, (n, m)).astype(float)
        c[rng.random((n, m)) < draw(st.floats(0.0, 0.9))] = np.inf
    return c, draw(st.booleans())


@settings(max_examples=300, deadline=None)
@given(any_problem())
def test_scipy_oracle(backend, problem):
    cost, maximize = problem
    if maximize and cost.dtype == float:
        cost = np.where(np.isposinf(cost), -np.inf, cost)
    try:
        r2, c2 = scipy.optimize.linear_sum_assignment(cost, maximize=maximize)
    except ValueError as exc:
        with pytest.raises(ValueError) as raised:
            backend.linear_sum_assignment(cost, maximize=maximize)
        assert str(raised.value) == str(exc)
        return
    rows, cols = backend.linear_sum_assignment(cost, maximize=maximize)
    check_assignment(cost, rows, cols)
    ours, theirs = float(cost[rows, cols].sum()), float(cost[r2, c2].sum())
    scale = float(np.abs(cost[np.isfinite(cost)]).max(initial=1.0)) * max(cost.shape, default=1)
    assert ours == pytest.approx(theirs, rel=1e-12, abs=1e-12 * scale)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 60), st.integers(0, 6), st.integers(0, 6), st.booleans(), st.integers(0, 2**32 - 1))
def test_batch_matches_single_calls(backend, b, n, m, maximize, seed):
    rng = np.random.default_rng(seed)
    stack = rng.integers(0, 9, (b, n, m)).astype(float)
    rows, cols = backend.linear_sum_assignment_batch(stack, maximize=maximize)
    k = min(n, m)
    assert rows.shape == cols.shape == (b, k)
    for i in range(b):
        r1, c1 = backend.linear_sum_assignment(stack[i], maximize=maximize)
        np.testing.assert_array_equal(rows[i], r1)
        assert stack[i][rows[i], cols[i]].sum() == stack[i][r1, c1].sum()


def test_batch_errors(backend):
    with pytest.raises(ValueError, match=r"expected a stack of matrices \(3-D array\), got a 2-D array"):
        backend.linear_sum_assignment_batch(np.zeros((3, 3)))
    # the failing problem is named by its index, on the tiny (3 x 3) and the general path alike
    for shape in ((4, 3, 3), (4, 5, 7)):
        stack = np.zeros(shape)
        stack[2, 1, 1] = np.nan
        with pytest.raises(ValueError, match=r"^problems\[2\]: matrix contains invalid numeric entries$"):
            backend.linear_sum_assignment_batch(stack)
        stack[2, 1, 1] = 0.0
        stack[3, :, 0] = np.inf
        stack[3, 0, :] = np.inf
        with pytest.raises(ValueError, match=r"^problems\[3\]: cost matrix is infeasible$"):
            backend.linear_sum_assignment_batch(stack)
        assert stack[3, 0, 0] == np.inf and stack[2, 1, 1] == 0.0  # untouched
        stack[1, 0, 0] = -np.inf  # the first failing problem is the one named
        with pytest.raises(ValueError, match=r"^problems\[1\]: matrix contains invalid numeric entries$"):
            backend.linear_sum_assignment_batch(stack)


def test_the_batch_function_is_public():
    assert "linear_sum_assignment_batch" in assign.__all__
    from gazesel.assign import linear_sum_assignment_batch

    assert linear_sum_assignment_batch is assign.linear_sum_assignment_batch


def test_larger_problems_against_scipy(backend):
    rng = np.random.default_rng(2026)
    for n, m in [(150, 150), (120, 240), (240, 120), (200, 200)]:
        for cost in (rng.random((n, m)), rng.integers(0, 101, (n, m)), rng.integers(0, 3, (n, m))):
            for maximize in (False, True):
                rows, cols = backend.linear_sum_assignment(cost, maximize=maximize)
                r2, c2 = scipy.optimize.linear_sum_assignment(cost, maximize=maximize)
                check_assignment(cost, rows, cols)
                assert cost[rows, cols].sum() == pytest.approx(cost[r2, c2].sum(), rel=1e-12)


# ---------------------------------------------------------------------------------------
# The seam.


def test_backend_choice(monkeypatch):
    assert "scipy" in BACKENDS
    assert choose_backend({ENV_VAR: "scipy"}).name == "scipy"
    assert choose_backend({ENV_VAR: " SciPy "}).name == "scipy"
    assert choose_backend({ENV_VAR: "auto"}).name == BACKENDS[0]
    assert choose_backend({}).name == BACKENDS[0]
    with pytest.raises(ValueError, match=f"{ENV_VAR}: expected 'auto' or one of"):
        choose_backend({ENV_VAR: "fortran"})
    with pytest.raises(ValueError, match="backend: expected one of"):
        load_backend("fortran")


def test_native_backend_is_built_in_ci():
    # The compiled solver is optional for users (the build falls back to scipy), but the
    # project's own CI builds it with the README's install command and must not skip it.
    import os

    if not os.environ.get("CI"):
        pytest.skip("only CI insists on the compiled backend (CI is not set)")
    assert "native" in BACKENDS, "gazesel.assign._native was not built by the install command"


def test_public_functions_are_the_live_backends():
    live = load_backend(assign.BACKEND)
    assert assign.linear_sum_assignment is live.linear_sum_assignment
    assert assign.linear_sum_assignment_batch is live.linear_sum_assignment_batch
    assert choose_backend().name == assign.BACKEND


def test_forced_fallback_in_a_fresh_interpreter():
    import os
    import subprocess
    import sys

    code = "import gazesel.assign as a; print(a.BACKEND, a.linear_sum_assignment([[4,1],[2,0]])[1].tolist())"
    env = dict(os.environ, **{ENV_VAR: "scipy"})
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["scipy", "[1,", "0]"]
    env[ENV_VAR] = "nonsense"
    bad = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert bad.returncode != 0 and f"{ENV_VAR}: expected 'auto'" in bad.stderr
