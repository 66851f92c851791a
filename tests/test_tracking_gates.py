"""The tracker's two options beyond the paper: the association's size gate (``max_size_ratio``)
and the identity matching's treatment of missed tracks (``miss_decay``).

Exact sequences for the failure each one removes (both seen in the simulation), references
(brute force for the gated association, a hand-built weight matrix for the matching) on
random inputs, and: both off by default, where the tracker is the paper's.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gazesel.tracking import FaceTracker, association_cost, associate, match_identities
from test_tracking_properties import K, box_lists, brute_force_association, frames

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
    assert dict(zip(t.tolist(), d.tolist())) == {0: 1, 1: 0}
    t, d = associate([FACE, STALE], [box(331.0, size=134.0), FP], max_size_ratio=2.0)
    assert dict(zip(t.tolist(), d.tolist())) == {0: 0}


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
            associate([box(0.0)], [box(0.0)], max_size_ratio=bad)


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
    assert all(gate[i, j] for i, j in zip(t.tolist(), d.tolist()))
    k, c = brute_force_association(cost, gate)
    assert len(t) == k
    assert abs(sum(cost[i, j] for i, j in zip(t.tolist(), d.tolist())) - c) < 1e-9


# --------------------------------------------------------------------------- miss_decay


def _lost_and_found(decay: float, frames_missed: int) -> list[tuple[str | None, str | None]]:
    """Mary's track (A, at x=0) loses her face for ``frames_missed`` frames while her face
    is found again as a new track (B, at x=100) that votes Mary; per frame (A, B)'s identities."""
    tr = FaceTracker(NAMES, window=5, remove_after=frames_missed + 1, identity_hysteresis=1.0, miss_decay=decay)
    for _ in range(5):
        tr.update([box(0.0)], votes=[0])
    out = []
    for _ in range(frames_missed):
        u = tr.update([box(100.0)], votes=[0])
        ids = {t.id: t.identity for t in u.tracks}
        out.append((ids.get(0), ids.get(1)))
    return out


def test_a_face_found_again_takes_its_identity_from_the_track_that_lost_it():
    # the paper's matching: the lost track keeps Mary (5 votes + 1) while it lives
    assert _lost_and_found(1.0, 6) == [("Mary", None)] * 6
    # halved per miss: (5 + 1) / 2**m against B's m votes -> B takes Mary at the 2nd miss
    assert _lost_and_found(0.5, 6) == [("Mary", None)] + [(None, "Mary")] * 5


def test_a_missed_track_never_takes_another_identity():
    """A (x=0) holds Mary on 2 votes against 3 for Andy, whom B (x=100) holds; then A is
    missed while B's votes turn to Bill, freeing Andy. The paper's matching gives the
    unseen A Andy; with miss_decay A keeps Mary (its weight halving each miss)."""
    names = {}
    for decay in (1.0, 0.5):
        tr = FaceTracker(NAMES, window=5, remove_after=10, miss_decay=decay)
        for v in (1, 1, 1, 0, 0):
            u = tr.update([box(0.0), box(100.0)], votes=[v, 1])
        assert [t.identity for t in u.tracks] == ["Mary", "Andy"]
        seen = []
        for _ in range(5):
            u = tr.update([box(100.0)], votes=[2])
            seen.append(tuple(t.identity for t in u.tracks))
        names[decay] = seen
    assert names[1.0] == [("Mary", "Andy"), ("Mary", "Andy"), ("Andy", "Bill"), ("Andy", "Bill"), ("Andy", "Bill")]
    assert names[0.5] == [("Mary", "Andy"), ("Mary", "Andy"), ("Mary", "Bill"), ("Mary", "Bill"), ("Mary", "Bill")]
    for bad in (1.5, -0.1, math.nan):
        with pytest.raises(ValueError, match="miss_decay"):
            FaceTracker(NAMES, miss_decay=bad)


def _reference_weights(tracks, previous, decay, hysteresis, min_conf):
    """The matching weights of ``miss_decay``, built from the snapshots the tracker returns."""
    w = np.array([t.confidences for t in tracks], dtype=float).reshape(len(tracks), K)
    prev = np.array([previous.get(t.id, -1) for t in tracks], dtype=np.int64)
    for i, t in enumerate(tracks):
        if t.misses:
            k = int(prev[i])
            keep = w[i, k] if k >= 0 else 0.0
            w[i, :] = 0.0
            if k >= 0 and keep > min_conf:
                w[i, k] = (keep + hysteresis) * decay ** t.misses
            prev[i] = -1
    return w, prev


@settings(max_examples=120, deadline=None)
@given(frames, st.sampled_from([1.0, 0.7, 0.3, 0.0]), st.sampled_from([0.0, 1.5]), st.sampled_from([0.0, 1.0]))
def test_miss_decay_matches_a_reference_built_from_the_snapshots(seq, decay, hysteresis, min_conf):
    tr = FaceTracker(K, window=4, remove_after=3, miss_decay=decay, identity_hysteresis=hysteresis,
                     min_identity_confidence=min_conf)
    ref = FaceTracker(K, window=4, remove_after=3, identity_hysteresis=hysteresis, min_identity_confidence=min_conf)
    previous: dict[int, int] = {}
    for boxes, votes in seq:
        v = np.array(votes, dtype=int).reshape(len(boxes))
        u = tr.update(boxes, votes=v)
        u0 = ref.update(boxes, votes=v)
        # association and lifecycle do not depend on the option
        assert [(t.id, t.detection, t.misses) for t in u.tracks] == [(t.id, t.detection, t.misses) for t in u0.tracks]
        w, prev = _reference_weights(u.tracks, previous, decay, hysteresis, min_conf)
        want = match_identities(w, min_confidence=min_conf, previous=prev, hysteresis=hysteresis)
        got = np.array([t.identity_index for t in u.tracks], dtype=np.int64)
        if decay == 1.0:
            want = np.array([t.identity_index for t in u0.tracks], dtype=np.int64)
        np.testing.assert_array_equal(got, want)
        for t in u.tracks:  # a missed track keeps its identity or loses it
            if t.misses and decay < 1.0:
                assert t.identity_index in (previous.get(t.id, -1), -1)
        previous = {t.id: t.identity_index for t in u.tracks}
