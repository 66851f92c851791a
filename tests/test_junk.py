"""Junk fed to every public function of the foundation raises only ValueError or TypeError."""

from __future__ import annotations

import contextlib
from collections.abc import Callable

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import gazesel
from gazesel import assign, geometry, scoring
from gazesel.fleet import report_files as reports

scalars = st.one_of(
    st.none(), st.booleans(), st.integers(-10**20, 10**20), st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=5), st.binary(max_size=5), st.complex_numbers(max_magnitude=10),
)
arrays: st.SearchStrategy[np.ndarray] = hnp.arrays(
    dtype=st.sampled_from([np.float64, np.float32, np.int64, np.uint8, np.bool_, np.complex128]),
    shape=hnp.array_shapes(min_dims=0, max_dims=4, min_side=0, max_side=4),
    elements=None,
)
junk = st.one_of(
    scalars,
    arrays,
    st.lists(scalars, max_size=4),
    st.lists(st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=4), max_size=4),  # ragged
    st.dictionaries(st.text(max_size=3), scalars, max_size=3),
)

PUBLIC: dict[str, tuple[Callable[..., object], int]] = {
    "wrap_angle": (geometry.wrap_angle, 1),
    "face_world_pose": (geometry.face_world_pose, 4),
    "gaze_offset": (geometry.gaze_offset, 2),
    "bearing": (geometry.bearing, 2),
    "relative_position": (geometry.relative_position, 2),
    "Pose2D": (geometry.Pose2D, 3),
    "Pose2D.from_array": (geometry.Pose2D.from_array, 1),
    "face_score": (scoring.face_score, 1),
    "score_rows": (scoring.score_rows, 2),
    "aggregate": (scoring.aggregate, 1),
    "select": (assign.select, 1),
    "select(threshold, order)": (lambda s, t, o: assign.select(s, threshold=t, order=o), 3),
    "select(labels)": (lambda s, r, i: assign.select(s, robots=r, identities=i), 3),
    "linear_sum_assignment": (assign.linear_sum_assignment, 1),
    "linear_sum_assignment_batch": (assign.linear_sum_assignment_batch, 1),
    "select_sparse": (lambda r, c, s, n: assign.select_sparse(r, c, s, shape=n), 4),
    "parse_report": (reports.parse_report, 1),
}


def test_every_public_function_is_covered():
    names = {n for n in gazesel.__all__ if callable(getattr(gazesel, n)) and not isinstance(getattr(gazesel, n), type)}
    names |= {"Pose2D"}
    covered = {k.split("(")[0] for k in PUBLIC}
    assert names - {"Pair", "Selection"} <= covered


@pytest.mark.parametrize("name", sorted(PUBLIC))
@settings(max_examples=150, deadline=None)
@given(data=st.data())
def test_junk_raises_only_value_or_type_errors(name, data):
    fn, arity = PUBLIC[name]
    args = [data.draw(junk, label=f"arg{i}") for i in range(arity)]
    with contextlib.suppress(ValueError, TypeError):
        fn(*args)
