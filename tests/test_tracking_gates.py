"""The tracker's option beyond the paper: the association's size gate (``max_size_ratio``).

Exact sequences for the failure it removes (seen in the simulation), a brute-force reference
for the gated association on random inputs, and where it is on: in gazesel's tracker (the
default, ratio 2), not in the paper's (``PAPER.tracker``) nor in :func:`associate` by default.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_tracking_properties import box_lists, brute_force_association

from gazesel.methods import PAPER
from gazesel.tracking import FaceTracker, associate, association_cost

NAMES = ["Mary", "Andy", "Bill"]


def box(cx: float, cy: float = 240.0, size: float = 10.0) -> list[float]:
    h = size / 2.0
    return [cx - h, cy - h, cx + h, cy + h]


# --------------------------------------------------------------------------- size gate

FACE = box(330.0, size=132.0)  # a near face, large in the image
STALE = box(342.0, size=35.0)  # a small false positive's track, missed for a while
FP = box(300.0, size=21.0)  # a new small false positive inside the face's box


def test_without_the_size_gate_a_false_positive_swaps_with_a_near_face():
    # most continued tracks first: the face's track takes the small box, the stale one the face
    t, d = associate([FACE, STALE], [box(331.0, size=134.0), FP])
    assert dict(zip(t.tolist(), d.tolist(), strict=True)) == {0: 1, 1: 0}
    t, d = associate([FACE, STALE], [box(331.0, size=134.0), FP], max_size_ratio=2.0)
    assert dict(zip(t.tolist(), d.tolist(), strict=True)) == {0: 0}


def test_the_size_gate_in_the_tracker_keeps_the_face_on_its_track():
    # without it the face continues the false positive's track, named Bill: Mary's face is
    # reported as Bill (the simulation's b, seed 4, measured noise, robot_1 at 4.6 s)
    for ratio, face_track, name in ((math.inf, 1, "Bill"), (2.0, 0, "Mary")):
        tr = FaceTracker(NAMES, max_size_ratio=ratio, remove_after=10)
        for _ in range(5):
            tr.update([FACE, STALE], votes=[0, 2])
        tr.update([FACE], votes=[0])  # the false positive is gone, its track coasts
        u = tr.update([box(331.0, size=134.0), FP], votes=[0, -1])
        assert u.track(face_track).detection == 0, ratio
        assert u.track(face_track).identity == name


def test_the_gate_is_on_in_the_default_tracker_and_off_in_the_papers():
    assert FaceTracker(NAMES).config.max_size_ratio == 2.0
    assert PAPER.tracker.max_size_ratio == math.inf
    t, _ = associate([box(0.0, size=10.0)], [box(0.0, size=25.0)])  # associate: no gate unless asked
    assert t.tolist() == [0]
    for tr, created in ((FaceTracker(NAMES), (1,)), (FaceTracker(NAMES, PAPER.tracker, smoothing=None), ())):
        tr.update([box(0.0, size=10.0)])
        assert tr.update([box(0.0, size=25.0)]).created == created


def test_the_size_gate_bounds_are_inclusive_and_validated():
    t, d = associate([box(0.0, size=10.0)], [box(0.0, size=20.0)], max_size_ratio=2.0)
    assert t.tolist() == [0] and d.tolist() == [0]
    t, _ = associate([box(0.0, size=10.0)], [box(0.0, size=20.5)], max_size_ratio=2.0)
    assert t.tolist() == []
    t, _ = associate([box(0.0, size=10.0)], [box(0.0, size=5.0)], max_size_ratio=2.0)
    assert t.tolist() == [0]
    for bad, exc in ((0.5, ValueError), (math.nan, ValueError), ("2", TypeError), (True, TypeError)):
        with pytest.raises(exc, match="max_size_ratio"):
            FaceTracker(NAMES, max_size_ratio=bad)
        with pytest.raises(exc, match="max_size_ratio"):
            associate([box(0.0)], [box(0.0)], max_size_ratio=bad)  # type: ignore[arg-type]  # the wrong type is the point of the test


@settings(max_examples=150)
@given(box_lists(), box_lists(), st.sampled_from([1.0, 1.5, 2.0]))
def test_gated_association_is_a_maximum_matching_of_least_cost(tracks, dets, ratio):
    t, d = associate(tracks, dets, max_size_ratio=ratio)
    cost, gate = association_cost(tracks, dets, max_size_ratio=ratio)
    _cost0, gate0 = association_cost(tracks, dets)
    if len(tracks) and len(dets):  # the gate is the search area and the width test
        wt = tracks[:, 2] - tracks[:, 0]
        wd = dets[:, 2] - dets[:, 0]
        r = wd[None, :] / wt[:, None]
        np.testing.assert_array_equal(gate, gate0 & (r <= ratio) & (r >= 1.0 / ratio))
    assert all(gate[i, j] for i, j in zip(t.tolist(), d.tolist(), strict=True))
    k, c = brute_force_association(cost, gate)
    assert len(t) == k
    assert abs(sum(cost[i, j] for i, j in zip(t.tolist(), d.tolist(), strict=True)) - c) < 1e-9
