"""The shared scalar checks of gazesel._validate: what each accepts, what it returns, and the
error (type and message "<argument>: expected <what>, got <value>") for everything else."""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from gazesel._validate import (
    MAX_UINT64,
    check_count,
    check_fraction,
    check_int,
    check_number,
    check_real,
    check_reals,
    check_uint64,
)

NOT_NUMBERS = [True, False, np.bool_(True), "1.0", b"1", None, 1j, [1.0], object()]


# ---------------------------------------------------------------- check_real

@given(st.one_of(st.floats(allow_nan=False, allow_infinity=False), st.integers(-10**15, 10**15)))
def test_real_returns_the_float(v):
    out = check_real(v, "x")
    assert type(out) is float and out == float(v)


@pytest.mark.parametrize("v", [np.float32(1.5), np.float64(-2.0), np.int64(3), Fraction(1, 4)])
def test_real_takes_numpy_and_other_reals(v):
    assert check_real(v, "x") == float(v)


@pytest.mark.parametrize("bad", NOT_NUMBERS)
def test_real_refuses_what_is_not_a_real_number(bad):
    with pytest.raises(TypeError, match=r"^x: expected a real number, got "):
        check_real(bad, "x")


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, np.float64("nan")])
def test_real_refuses_nan_and_inf(bad):
    with pytest.raises(ValueError, match=r"^t: expected a finite number of seconds, got "):
        check_real(bad, "t", unit="seconds")


# ---------------------------------------------------------------- check_number

@given(st.floats(min_value=0.0, exclude_min=True, allow_infinity=False))
def test_number_positive(v):
    assert check_number(v, "x") == v


def test_number_zero_and_inf_only_when_allowed():
    with pytest.raises(ValueError, match=r"^x: expected a positive finite number, got 0"):
        check_number(0, "x")
    assert check_number(0, "x", allow_zero=True) == 0.0
    with pytest.raises(ValueError, match=r"^x: expected a positive finite number, got inf"):
        check_number(math.inf, "x")
    assert check_number(math.inf, "x", allow_inf=True) == math.inf
    with pytest.raises(ValueError, match=r"^max_age: expected a positive number of seconds \(inf allowed\), got -1"):
        check_number(-1, "max_age", allow_inf=True, unit="seconds")
    with pytest.raises(ValueError, match=r"^r: expected a non-negative finite number of metres, got -0.5"):
        check_number(-0.5, "r", allow_zero=True, unit="metres")


@given(st.floats(max_value=0.0, exclude_max=True) | st.just(math.nan))
def test_number_refuses_negatives_and_nan(v):
    for allow_zero in (False, True):
        with pytest.raises(ValueError, match="^x: expected a "):
            check_number(v, "x", allow_zero=allow_zero, allow_inf=True)


@pytest.mark.parametrize("bad", NOT_NUMBERS)
def test_number_refuses_what_is_not_a_number(bad):
    with pytest.raises(TypeError, match=r"^x: expected a number, got "):
        check_number(bad, "x", allow_zero=True)


# ---------------------------------------------------------------- check_fraction

@given(st.floats(0.0, 1.0))
def test_fraction_closed(v):
    assert check_fraction(v, "p") == v


def test_fraction_ends():
    with pytest.raises(ValueError, match=r"^p: expected a fraction in \[0, 1\), got 1"):
        check_fraction(1, "p", open_top=True)
    with pytest.raises(ValueError, match=r"^p: expected a fraction in \[0, 1\], got 1.0000001"):
        check_fraction(1.0000001, "p")
    with pytest.raises(ValueError, match=r"^p: expected a non-negative"):
        check_fraction(-1e-300, "p")


# ---------------------------------------------------------------- check_int / check_count

@given(st.integers(-10**30, 10**30), st.integers(-100, 100), st.integers(0, 200))
def test_int_range(v, low, width):
    high = low + width
    if low <= v <= high:
        out = check_int(v, "n", low, high)
        assert type(out) is int and out == v
    else:
        with pytest.raises(ValueError, match=rf"^n: expected an integer in \[{low}, {high}\], got {v}$"):
            check_int(v, "n", low, high)


def test_int_open_bounds_and_numpy():
    assert check_int(-10**40, "n") == -10**40
    assert check_int(np.int16(-3), "n", high=0) == -3 and type(check_int(np.uint8(7), "n", low=0)) is int
    with pytest.raises(ValueError, match=r"^n: expected an integer >= 0, got -1$"):
        check_int(-1, "n", low=0)
    with pytest.raises(ValueError, match=r"^n: expected an integer <= 5, got 6$"):
        check_int(6, "n", high=5)


@pytest.mark.parametrize("bad", [1.5, 2.0, np.float64(3.0), math.nan, math.inf])
def test_int_refuses_floats_even_whole_ones(bad):
    with pytest.raises(ValueError, match=r"^n: expected an integer >= 1, got "):
        check_int(bad, "n", low=1)


@pytest.mark.parametrize("bad", [b for b in NOT_NUMBERS])
def test_int_refuses_what_is_not_an_integer(bad):
    with pytest.raises(TypeError, match=r"^n: expected an integer, got "):
        check_int(bad, "n")


def test_count_is_an_integer_of_at_least_one():
    assert check_count(1, "size") == 1
    for bad in (0, -3, 1.5):
        with pytest.raises(ValueError, match=r"^size: expected an integer >= 1, got "):
            check_count(bad, "size")
    with pytest.raises(TypeError, match=r"^size: expected an integer >= 1, got bool True"):
        check_count(True, "size")


# ---------------------------------------------------------------- check_uint64 (wire counters)

@given(st.integers(0, MAX_UINT64))
def test_uint64_takes_every_counter(v):
    assert check_uint64(v, "seq") == v and check_uint64(np.uint64(v), "seq") == v


@pytest.mark.parametrize("bad", [-1, MAX_UINT64 + 1])
def test_uint64_refuses_integers_out_of_range(bad):
    with pytest.raises(ValueError, match=rf"^seq: expected an integer in \[0, 2\*\*64\), got {bad}$"):
        check_uint64(bad, "seq")


@pytest.mark.parametrize("bad", [True, 1.0, np.float64(2.0), "1", None])
def test_uint64_refuses_what_is_not_an_integer(bad):
    with pytest.raises(TypeError, match=rf"^seq: expected an integer in \[0, 2\*\*64\), got {type(bad).__name__}$"):
        check_uint64(bad, "seq")


# ---------------------------------------------------------------- check_reals (fixed-length tuples)

def test_reals_returns_a_tuple_of_floats():
    assert check_reals([1, np.float32(2.5)], 2, "xy", "(x, y)") == (1.0, 2.5)
    assert check_reals(np.array([1.0, 2.0, 3.0]), 3, "pose", "(x, y, yaw)") == (1.0, 2.0, 3.0)


@pytest.mark.parametrize("bad", [[1.0], [1.0, 2.0, 3.0], "12", b"12", 1.0, None, {1.0, 2.0}])
def test_reals_refuses_another_kind_or_length_naming_what_it_expected(bad):
    with pytest.raises(ValueError, match=r"^xy: expected a position \(x, y\), got "):
        check_reals(bad, 2, "xy", "a position (x, y)")


def test_reals_names_the_bad_item():
    with pytest.raises(ValueError, match=r"^xy\[1\]: expected a finite number, got nan"):
        check_reals([0.0, math.nan], 2, "xy", "(x, y)")
    with pytest.raises(TypeError, match=r"^xy\[0\]: expected a real number, got bool True"):
        check_reals([True, 0.0], 2, "xy", "(x, y)")
