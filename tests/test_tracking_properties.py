"""Properties of the tracker on random frame sequences, against independent references.

* association: brute force over every partial matching (most continued tracks, then the
  least total cost);
* identity matching: brute force over every partial injection of tracks into identities;
* lifecycle and identity windows: a bookkeeping model written from the paper's rules (and
  gazesel's size gate and identity confidence floor),
  fed with the association the tracker reports;
* invariants: no identity held twice, ids never reused, each detection used exactly once.
"""

from __future__ import annotations

import dataclasses
import itertools
from collections import deque

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from gazesel.methods import PAPER
from gazesel.tracking import FaceTracker, TrackerConfig, associate, association_cost, match_identities

K = 3


@st.composite
def box_lists(draw, max_boxes=5):
    n = draw(st.integers(0, max_boxes))
    out = []
    for _ in range(n):
        cx = draw(st.integers(0, 12)) * 5.0
        cy = draw(st.integers(0, 3)) * 5.0
        w = draw(st.sampled_from([4.0, 6.0, 10.0]))
        h = draw(st.sampled_from([4.0, 6.0, 10.0]))
        out.append([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2])
    return np.array(out, dtype=float).reshape(n, 4)


def brute_force_association(cost, gate):
    """(most pairs, least cost) over every partial matching inside the gate."""
    n_t, n_d = gate.shape
    best = (0, 0.0)
    for k in range(min(n_t, n_d), 0, -1):
        found = None
        for ts in itertools.combinations(range(n_t), k):
            for ds in itertools.permutations(range(n_d), k):
                if all(gate[t, d] for t, d in zip(ts, ds, strict=True)):
                    c = sum(cost[t, d] for t, d in zip(ts, ds, strict=True))
                    found = c if found is None else min(found, c)
        if found is not None:
            return (k, found)
    return best


@settings(max_examples=150)
@given(box_lists(), box_lists())
def test_association_is_a_maximum_matching_of_least_cost(tracks, dets):
    t, d = associate(tracks, dets)
    cost, gate = association_cost(tracks, dets)
    assert len(set(t.tolist())) == len(t) and len(set(d.tolist())) == len(d)
    assert all(gate[i, j] for i, j in zip(t.tolist(), d.tolist(), strict=True))
    k, c = brute_force_association(cost, gate)
    assert len(t) == k
    assert abs(sum(cost[i, j] for i, j in zip(t.tolist(), d.tolist(), strict=True)) - c) < 1e-9


def brute_force_identities(conf, min_conf):
    n_t, n_k = conf.shape
    best = 0.0
    for k in range(1, min(n_t, n_k) + 1):
        for ts in itertools.combinations(range(n_t), k):
            for ks in itertools.permutations(range(n_k), k):
                if all(conf[t, j] > min_conf for t, j in zip(ts, ks, strict=True)):
                    best = max(best, sum(conf[t, j] for t, j in zip(ts, ks, strict=True)))
    return best


@settings(max_examples=150)
@given(
    st.integers(0, 4).flatmap(
        lambda n: st.integers(0, 4).flatmap(
            lambda m: st.lists(st.lists(st.integers(0, 5), min_size=m, max_size=m), min_size=n, max_size=n).map(
                lambda rows: np.array(rows, dtype=float).reshape(n, m)
            )
        )
    ),
    st.sampled_from([0.0, 1.0, 2.5]),
)
def test_identity_matching_is_optimal_and_injective(conf, min_conf):
    ident = match_identities(conf, min_confidence=min_conf)
    held = ident[ident >= 0]
    assert len(set(held.tolist())) == len(held)
    assert all(conf[t, k] > min_conf for t, k in enumerate(ident.tolist()) if k >= 0)
    total = sum(conf[t, k] for t, k in enumerate(ident.tolist()) if k >= 0)
    assert abs(total - brute_force_identities(conf, min_conf)) < 1e-9


frames = st.lists(
    box_lists().flatmap(
        lambda b: st.tuples(st.just(b), st.lists(st.integers(-1, K - 1), min_size=len(b), max_size=len(b)))),
    min_size=1,
    max_size=14,
)


@settings(max_examples=120)
@given(
    frames,
    st.integers(1, 5),  # window
    st.integers(1, 5),  # confirm_after
    st.integers(1, 4),  # remove_after
    st.booleans(),  # gazesel's gates: the size gate and the identity confidence floor
)
def test_replayed_sequences_follow_the_papers_rules(seq, window, confirm_after, remove_after, gates):
    # the paper's tracker (no size gate, any evidence, no hysteresis, raw poses); with
    # ``gates`` gazesel's size gate and confidence floor on top (TrackerConfig's defaults)
    config = PAPER.tracker
    if gates:
        config = dataclasses.replace(config, max_size_ratio=TrackerConfig().max_size_ratio,
                                     min_identity_confidence=TrackerConfig().min_identity_confidence)
    ratio, floor = config.max_size_ratio, config.min_identity_confidence
    tr = FaceTracker(K, config, smoothing=None, window=window, confirm_after=confirm_after, remove_after=remove_after)
    model: dict[int, dict] = {}  # the reference bookkeeping of live tracks
    seen_ids: set[int] = set()
    removed_ids: set[int] = set()
    for f, (boxes, votes) in enumerate(seq):
        live_before = dict(model)
        u = tr.update(boxes, votes=np.array(votes, dtype=int).reshape(len(boxes)))
        assert u.frame == f
        n = len(boxes)
        # every detection continues or starts exactly one live track, which reports using it
        assert u.detection_track.shape == (n,)
        assert len(set(u.detection_track.tolist())) == n
        live = {t.id: t for t in u.tracks}
        for d, tid in enumerate(u.detection_track.tolist()):
            assert live[tid].detection == d
            np.testing.assert_array_equal(live[tid].box, boxes[d])
        assert sum(t.detection is not None for t in u.tracks) == n
        # new ids are fresh and increasing; removed ids never come back
        created = [tid for tid in u.detection_track.tolist() if tid not in live_before]
        assert sorted(created) == list(u.created)
        assert all(c not in seen_ids for c in created)
        if seen_ids and created:
            assert min(created) > max(seen_ids)
        seen_ids.update(created)
        assert not (set(live) & removed_ids)
        # continued tracks were gated: detection centre in the x2 area of the last box
        for d, tid in enumerate(u.detection_track.tolist()):
            if tid in live_before:
                last = live_before[tid]["box"]
                c_last = (last[:2] + last[2:]) / 2
                half = last[2:] - last[:2]
                c = (boxes[d, :2] + boxes[d, 2:]) / 2
                assert np.all(np.abs(c - c_last) <= half + 1e-12)
                width = (boxes[d, 2] - boxes[d, 0]) / (last[2] - last[0])
                assert 1.0 / ratio <= width <= ratio
        # reference lifecycle
        used = {tid: d for d, tid in enumerate(u.detection_track.tolist())}
        next_model = {}
        for tid, m in live_before.items():
            m = dict(m, window=deque(m["window"], maxlen=window))
            m["age"] += 1
            if tid in used:
                m.update(hits=m["hits"] + 1, streak=m["streak"] + 1, misses=0, box=boxes[used[tid]])
            else:
                m.update(streak=0, misses=m["misses"] + 1)
                if m["misses"] >= remove_after:
                    removed_ids.add(tid)
                    continue
            next_model[tid] = m
        for tid in created:
            next_model[tid] = dict(age=1, hits=1, streak=1, misses=0, confirmed=False,
                                   box=boxes[used[tid]], window=deque(maxlen=window))
        for tid, m in next_model.items():
            if tid in used:
                if m["streak"] >= confirm_after:
                    m["confirmed"] = True
                m["window"].append(votes[used[tid]])
        model = next_model
        assert {t.id for t in u.removed} == set(live_before) - set(model)
        assert set(live) == set(model)
        for tid, t in live.items():
            m = model[tid]
            assert (t.age, t.hits, t.hit_streak, t.misses, t.confirmed) == (
                m["age"], m["hits"], m["streak"], m["misses"], m["confirmed"]
            )
            counts = np.bincount([v for v in m["window"] if v >= 0], minlength=K)
            np.testing.assert_array_equal(t.confidences, counts)
            assert t.observations == len(m["window"])
        # identities: never held twice, only with evidence, and an optimal total
        held = [t.identity for t in u.tracks if t.identity is not None]
        assert len(held) == len(set(held))
        assert all(t.confidences[t.identity_index] > floor for t in u.tracks if t.identity is not None)
        total = sum(t.identity_confidence for t in u.tracks)
        assert abs(total - brute_force_identities(u.confidence, floor)) < 1e-9
