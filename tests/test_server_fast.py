"""The server's compiled aggregation (``gazesel.fleet._arith``) against its numpy reference.

:class:`~gazesel.fleet.aggregate.ScoreAggregator` has two implementations of its arithmetic:
numpy (the reference, and what runs when the extension is missing or
``GAZESEL_ASSIGN_BACKEND=scipy``) and the extension's ``fleet_accumulate`` /
``fleet_candidates`` (the same IEEE operations in the same order, no dense mean). They must
agree bit for bit: the sums, the means, the selections, every published update. The reference
itself is checked against :func:`gazesel.scoring.aggregate` and :func:`gazesel.assign.select`.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import gazesel.assign as assign
from gazesel.assign import select
from gazesel.fleet import aggregate as aggregate_mod
from gazesel.fleet.aggregate import ScoreAggregator
from gazesel.fleet.messages import ScoreReport, SelectionUpdate, encode_report
from gazesel.fleet.nodes import ReportGate
from gazesel.fleet.server import SelectionServer, ServerConfig
from gazesel.scoring import aggregate

SCORE = ServerConfig(decision="score")  # the score decision, whose mechanics these tests pin (belief: test_belief)

NATIVE = aggregate_mod._ARITH
needs_native = pytest.mark.skipif(NATIVE is None,
                                  reason="the compiled fleet arithmetic gazesel.fleet._arith is not built")

ROBOTS = [f"r{i}" for i in range(5)]
IDS = [f"h{j}" for j in range(6)]
# scores that sit on the edges: not tracked, -0.0, a tracked 0, the threshold, the maximum
EDGE = [-1.0, -0.0, 0.0, 0.5, 40.0, 79.99999999999999, 80.0, 80.00000000000001, 95.0, 100.0]


def pair(order="mask", threshold=80.0, hysteresis=0.0, **kw):
    """The same server twice: compiled path and numpy path."""
    config = ServerConfig(order, threshold, hysteresis, decision="score")
    fast = SelectionServer("lab", config, epoch=7, compiled=True, **kw)
    ref = SelectionServer("lab", config, epoch=7, compiled=False, **kw)
    return fast, ref


def same_state(fast, ref):
    fa_, ra_ = fast.aggregator, ref.aggregator
    assert fa_.compiled and not ra_.compiled
    # the sums bit for bit (tobytes: also the sign of zeros)
    assert fa_._wsum.shape == ra_._wsum.shape
    assert fa_._wsum.tobytes() == ra_._wsum.tobytes()
    assert fa_._wtot.tobytes() == ra_._wtot.tobytes()
    fa, ra = fast.aggregated(), ref.aggregated()
    assert fa[0] == ra[0] and fa[1] == ra[1] and fa[2].tobytes() == ra[2].tobytes()
    assert fast.selection == ref.selection
    assert fast.counters.updates == ref.counters.updates
    assert fast.alive() == ref.alive()


scores_value = st.one_of(st.sampled_from(EDGE), st.floats(0.0, 100.0), st.integers(-1, 100).map(float))


@st.composite
def operations(draw):
    ops: list[tuple[Any, ...]] = []  # (kind, *arguments)
    for _ in range(draw(st.integers(1, 40))):
        kind = draw(st.sampled_from(["report"] * 6 + ["time", "alive", "gone", "resync", "tick"]))
        if kind == "report":
            sender = draw(st.sampled_from(ROBOTS))
            robots = draw(st.sampled_from([ROBOTS, ROBOTS[:3], ROBOTS[1:], ROBOTS[::-1], [ROBOTS[0], ROBOTS[3]]]))
            ids = draw(st.sampled_from([IDS, IDS[:4], IDS[2:], [IDS[5], IDS[1]], IDS[::2]]))
            vals = draw(st.lists(scores_value, min_size=len(robots) * len(ids), max_size=len(robots) * len(ids)))
            ops.append((kind, sender, robots, ids, np.array(vals, dtype=float).reshape(len(robots), len(ids))))
        elif kind == "time":
            ops.append((kind, draw(st.sampled_from([0.1, 0.4, 0.7, 1.2, -0.3]))))  # -0.3: a clock that goes back
        elif kind in ("alive", "gone"):
            ops.append((kind, draw(st.sampled_from(ROBOTS))))
        else:
            ops.append((kind,))
    return ops


@needs_native
@settings(max_examples=250, deadline=None)
@given(ops=operations(), threshold=st.sampled_from([0.0, 50.0, 80.0]), order=st.sampled_from(["mask", "paper"]),
       hysteresis=st.sampled_from([0.0, 5.0]), liveliness=st.booleans(),
       exact_cells=st.sampled_from([0, 4096]), resync_every=st.sampled_from([3, 10**9]), via_frames=st.booleans())
def test_the_compiled_path_equals_the_numpy_path_bit_for_bit(ops, threshold, order, hysteresis, liveliness,
                                                             exact_cells, resync_every, via_frames):
    t = [0.0]
    fast, ref = pair(clock=lambda: t[0], threshold=threshold, order=order, hysteresis=hysteresis,
                     liveliness=liveliness, exact_cells=exact_cells, resync_every=resync_every, max_age=math.inf)
    gates = ReportGate(fast), ReportGate(ref)
    got: dict[int, list[SelectionUpdate]] = {id(fast): [], id(ref): []}
    fast.add_listener(got[id(fast)].append)
    ref.add_listener(got[id(ref)].append)
    seq = dict.fromkeys(ROBOTS, 0)
    for op in ops:
        kind = op[0]
        if kind == "report":
            _, sender, robots, ids, scores = op
            seq[sender] += 1
            rep = ScoreReport("lab", sender, seq[sender], t[0], tuple(robots), tuple(ids), scores)
            if via_frames:
                frame = encode_report(rep)
                assert gates[0].receive(frame) == gates[1].receive(frame) == "accepted"
            else:
                assert fast.submit(rep) == ref.submit(rep) == "accepted"
        elif kind == "time":
            t[0] += op[1]
            assert fast.tick() == ref.tick()
        elif kind in ("alive", "gone"):
            assert fast.set_alive(op[1], kind == "alive") == ref.set_alive(op[1], kind == "alive")
        elif kind == "resync":
            fast.aggregator.resync()
            ref.aggregator.resync()
        else:
            assert fast.tick() == ref.tick()
        same_state(fast, ref)
    assert got[id(fast)] == got[id(ref)]


@needs_native
@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), order=st.sampled_from(["mask", "paper"]),
       hysteresis=st.sampled_from([0.0, 3.0]))
def test_a_large_fleet_with_real_scores_agrees_bit_for_bit(seed, order, hysteresis):
    """40 robots x 30 identities with scores that change every report (not the benchmark's
    constant rows), deferred computations, robots joining and leaving by token, resyncs."""
    rng = np.random.default_rng(seed)
    t = [0.0]
    fast, ref = pair(clock=lambda: t[0], order=order, hysteresis=hysteresis, liveliness=True, exact_cells=0,
                     resync_every=150, max_age=math.inf, threshold=70.0)
    gates = ReportGate(fast), ReportGate(ref)
    robots = [f"r{i:02d}" for i in range(40)]
    ids = [f"h{j:02d}" for j in range(30)]
    for srv in (fast, ref):
        for r in robots:
            srv.set_alive(r, True)
    for k in range(400):
        i = int(rng.integers(len(robots)))
        s = rng.uniform(0.0, 100.0, (len(robots), len(ids)))
        s[rng.random(s.shape) < 0.3] = -1.0
        s[:, i % len(ids)] = np.where(rng.random(len(robots)) < 0.5, 85.0 + rng.normal(0, 5, len(robots)).clip(-85, 15),
                                      s[:, i % len(ids)])
        rep = ScoreReport("lab", robots[i], k + 1, t[0], tuple(robots), tuple(ids), s)
        frame = encode_report(rep)
        assert gates[0].receive(frame, defer=True) == gates[1].receive(frame, defer=True)
        if k % 3 == 0:
            assert fast.flush() == ref.flush()
        if k % 97 == 50:  # a robot leaves, another comes back
            gone, back = robots[int(rng.integers(len(robots)))], robots[int(rng.integers(len(robots)))]
            assert fast.set_alive(gone, False, defer=True) == ref.set_alive(gone, False, defer=True)
            assert fast.set_alive(back, True) == ref.set_alive(back, True)
        t[0] += 0.004
        if k % 25 == 0:
            same_state(fast, ref)
    same_state(fast, ref)


@needs_native
def test_two_people_on_one_robot_go_through_the_solver_on_the_candidates_alone():
    """Candidates that share a robot: not the solver-free case; the compact problem must give
    the dense problem's pairs (here the only optimum: r0-h1 and r1-h0, total 180 > 175)."""
    fast, ref = pair(clock=lambda: 0.0, exact_cells=0, resync_every=10**9)
    robots, ids = ("r0", "r1", "r2"), ("h0", "h1", "h2")
    s = np.array([[95.0, 90.0, 10.0], [90.0, 40.0, -1.0], [10.0, 20.0, 30.0]])
    for srv in (fast, ref):
        for r in robots:  # all three report the same matrix: the mean is s
            srv.submit(ScoreReport("lab", r, 1, 0.0, robots, ids, s))
    same_state(fast, ref)
    assert fast.selection.as_dict() == {"r0": "h1", "r1": "h0"}
    agg = fast.aggregator
    disjoint, *_ = NATIVE.fleet_candidates(agg._wsum, agg._wtot, agg._rows(fast.alive()), agg._columns()[0],
                                           80.0, False, 0.0, 0.0, np.zeros(0, np.intp), np.zeros(0, np.intp))
    assert disjoint is False


# ---------------------------------------------------------------------------- the functions alone


def reference_accumulate(wsum, wtot, rows, cols, scores, old, sign):
    """The aggregator's numpy arithmetic, written out again (``ScoreAggregator._accumulate``)."""
    def w_t(s):
        return np.maximum(s, 0.0), (s >= 0.0).astype(np.float64)

    ix = np.ix_(rows, cols)
    w, t = w_t(scores)
    if old is None:
        wsum[ix] += w if sign > 0 else -w
        wtot[ix] += t if sign > 0 else -t
    else:
        ow, ot = w_t(old)
        wsum[ix] += w - ow
        if not np.array_equal(t, ot):
            wtot[ix] += t - ot


@needs_native
@settings(max_examples=200, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), diff=st.booleans(), contiguous=st.booleans())
def test_fleet_accumulate_equals_numpy(seed, diff, contiguous):
    rng = np.random.default_rng(seed)
    R, C = int(rng.integers(1, 9)), int(rng.integers(1, 9))
    nr, nc = int(rng.integers(1, R + 1)), int(rng.integers(1, C + 1))
    if contiguous:
        r0, c0 = int(rng.integers(0, R - nr + 1)), int(rng.integers(0, C - nc + 1))
        rows, cols = np.arange(r0, r0 + nr, dtype=np.intp), np.arange(c0, c0 + nc, dtype=np.intp)
    else:
        rows = rng.permutation(R)[:nr].astype(np.intp)
        cols = rng.permutation(C)[:nc].astype(np.intp)
    pick = np.array(EDGE + [12.25, 33.3, 66.6])

    def block():
        return np.where(rng.random((nr, nc)) < 0.5, rng.choice(pick, (nr, nc)), rng.uniform(-1, 100, (nr, nc)))

    scores, old = block(), (block() if diff else None)
    sign = float(rng.choice([1.0, -1.0])) if old is None else 1.0
    base_s, base_t = rng.uniform(0, 500, (R, C)), rng.uniform(0, 5, (R, C))
    a_s, a_t, b_s, b_t = base_s.copy(), base_t.copy(), base_s.copy(), base_t.copy()
    NATIVE.fleet_accumulate(a_s, a_t, rows, cols, scores, old, sign)
    reference_accumulate(b_s, b_t, rows, cols, scores, old, sign)
    assert a_s.tobytes() == b_s.tobytes() and a_t.tobytes() == b_t.tobytes()


@needs_native
@settings(max_examples=200, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), threshold=st.sampled_from([0.0, 30.0, 80.0]), paper=st.booleans(),
       hysteresis=st.sampled_from([0.0, 4.0]))
def test_fleet_candidates_equal_the_dense_mean_and_selects_candidates(seed, threshold, paper, hysteresis):
    rng = np.random.default_rng(seed)
    R, C = int(rng.integers(1, 12)), int(rng.integers(1, 12))
    wtot = rng.choice([0.0, 1.0, 2.0, 3.0, 0.5, 1e-10], (R, C))
    wsum = np.where(wtot > 0, wtot * rng.choice([0.0, 50.0, 80.0, 100.0, 100.00000000000001, 20.5], (R, C)), 0.0)
    wsum += rng.choice([0.0, 1e-13, -1e-13], (R, C)) * (wtot > 0)
    rows = rng.integers(-1, R, int(rng.integers(0, R + 1))).astype(np.intp)
    rows = np.unique(rows)  # distinct rows (and -1 at most once)
    cols = rng.permutation(C)[: int(rng.integers(0, C + 1))].astype(np.intp)
    # the dense reference (ScoreAggregator.mean and select on the numpy path)
    mean = np.full((rows.size, cols.size), -1.0)
    for a, r in enumerate(rows):
        for b, c in enumerate(cols):
            if r >= 0 and wtot[r, c] > 1e-9:
                mean[a, b] = min(wsum[r, c] / wtot[r, c], 100.0)
    c_, h_, t = 0.0, 0.0, threshold
    weights = mean
    brow, bcol = np.zeros(0, np.intp), np.zeros(0, np.intp)
    if hysteresis and mean.size:
        c_, h_ = 100.0 / (100.0 + hysteresis), hysteresis
        t = threshold * c_
        weights = np.where(mean >= 0.0, mean * c_, mean)
        k = min(rows.size, cols.size)
        brow = rng.permutation(rows.size)[:k].astype(np.intp)
        bcol = rng.permutation(cols.size)[:k].astype(np.intp)
        for bi, bj in zip(brow, bcol, strict=True):
            if mean[bi, bj] > 0.0:
                weights[bi, bj] = (mean[bi, bj] + hysteresis) * c_
        np.minimum(weights, 100.0, out=weights)
    adm = (weights > 0.0) & (weights >= t)
    cand = (weights > 0.0) if paper else adm
    disjoint, ci, cj, cm, cw, ca = NATIVE.fleet_candidates(wsum, wtot, rows, cols, t, paper, c_, h_, brow, bcol)
    er, ec = np.nonzero(cand)
    assert ci.tolist() == er.tolist() and cj.tolist() == ec.tolist()
    assert cm.tobytes() == mean[er, ec].tobytes() and cw.tobytes() == weights[er, ec].tobytes()
    assert ca.tolist() == adm[er, ec].tolist()
    per_r, per_c = np.count_nonzero(cand, axis=1), np.count_nonzero(cand, axis=0)
    assert disjoint == bool(per_r.max(initial=0) <= 1 and per_c.max(initial=0) <= 1)
    if mean.size:  # select on the candidates alone = select on the dense weights
        full = select(weights, threshold=t, order="paper" if paper else "mask")
        if ci.size:
            ur, ri = np.unique(ci, return_inverse=True)
            uc, rj = np.unique(cj, return_inverse=True)
            w = np.full((ur.size, uc.size), -1.0)
            w[ri, rj] = cw
            part = select(w, threshold=t, order="paper" if paper else "mask")
            got = []
            for p in part.pairs:
                assert type(p.robot) is int and type(p.identity) is int, p  # no labels: indices
                got.append((int(ur[p.robot]), int(uc[p.identity]), p.score))
            assert got == list(full.pairs)
        else:
            assert full.pairs == ()


@needs_native
def test_fleet_functions_reject_bad_arguments():
    acc, tot = np.zeros((3, 3)), np.zeros((3, 3))
    ix = np.arange(2, dtype=np.intp)
    s = np.zeros((2, 2))
    with pytest.raises(ValueError, match="rows: expected indices in"):
        NATIVE.fleet_accumulate(acc, tot, np.array([0, 3], np.intp), ix, s, None, 1.0)
    with pytest.raises(TypeError, match="intp"):
        NATIVE.fleet_accumulate(acc, tot, ix.astype(np.int32), ix, s, None, 1.0)
    with pytest.raises(TypeError, match="writeable C-contiguous"):
        NATIVE.fleet_accumulate(acc[:, :2], tot, ix, ix, s, None, 1.0)
    with pytest.raises(ValueError, match=r"scores: expected a \(2, 2\) array"):
        NATIVE.fleet_accumulate(acc, tot, ix, ix, np.zeros((2, 3)), None, 1.0)
    with pytest.raises(ValueError, match=r"old: expected a \(2, 2\) array"):
        NATIVE.fleet_accumulate(acc, tot, ix, ix, s, np.zeros(3), 1.0)
    with pytest.raises(ValueError, match="sign: expected 1.0 or -1.0, got 2.0"):
        NATIVE.fleet_accumulate(acc, tot, ix, ix, s, None, 2.0)
    with pytest.raises(TypeError, match="7 arguments"):
        NATIVE.fleet_accumulate(acc, tot)
    with pytest.raises(ValueError, match="cols: expected indices in"):
        NATIVE.fleet_candidates(acc, tot, ix, np.array([5], np.intp), 80.0, False, 0.0, 0.0, ix[:0], ix[:0])
    # a boosted cell must lie inside the rows and columns scanned, also when there are none
    # (an index into an empty table would write outside it)
    none, zero = ix[:0], np.zeros(1, np.intp)
    for rows, cols in ((none, ix), (ix, none), (none, none)):
        with pytest.raises(ValueError, match="boost_(rows|cols): expected indices in"):
            NATIVE.fleet_candidates(acc, tot, rows, cols, 80.0, False, 0.8, 25.0, zero, zero)
    with pytest.raises(ValueError, match="boost_rows: expected indices in"):
        NATIVE.fleet_candidates(acc, tot, ix, ix, 80.0, False, 0.8, 25.0, np.array([2], np.intp), zero)
    assert NATIVE.fleet_candidates(acc, tot, none, none, 80.0, False, 0.8, 25.0, none, none)[0] is True
    assert (acc == 0).all() and (tot == 0).all()  # nothing was written by a rejected call


def test_the_path_is_a_public_choice():
    assert not SelectionServer("lab", SCORE, compiled=False).aggregator.compiled
    with pytest.raises(TypeError, match="compiled: expected None, True or False"):
        SelectionServer("lab", SCORE, compiled="yes")  # type: ignore[arg-type]  # the wrong type is the point of the test
    if NATIVE is None:  # not built here: no compiled fleet arithmetic to ask for
        not_built = r"compiled: expected None or False here: .*gazesel.fleet._arith.* not built"
        with pytest.raises(ValueError, match=not_built):
            SelectionServer("lab", SCORE, compiled=True)
        assert not SelectionServer("lab", SCORE).aggregator.compiled
    else:
        assert SelectionServer("lab", SCORE, compiled=True).aggregator.compiled
        # the default takes it when the compiled assignment backend is in use too
        # (GAZESEL_ASSIGN_BACKEND=scipy: the reference everywhere)
        assert SelectionServer("lab", SCORE).aggregator.compiled == (assign.BACKEND == "native")
    assert (NATIVE is not None) == aggregate_mod.COMPILED_AVAILABLE


# ---------------------------------------------------------------------------- the aggregator alone


@st.composite
def report_sets(draw):
    """Random sets of reports (and drops and late counts) of up to 5 robots over 6 identities."""
    ops: list[tuple[Any, ...]] = []  # (kind, *arguments)
    for k in range(draw(st.integers(1, 25))):
        sender = draw(st.sampled_from(ROBOTS))
        kind = draw(st.sampled_from(["put"] * 5 + ["drop", "include"]))
        if kind != "put":
            ops.append((kind, sender))
            continue
        robots = draw(st.lists(st.sampled_from(ROBOTS), min_size=0, max_size=5, unique=True))
        ids = draw(st.lists(st.sampled_from(IDS), min_size=0, max_size=6, unique=True))
        vals = draw(st.lists(scores_value, min_size=len(robots) * len(ids), max_size=len(robots) * len(ids)))
        scores = np.array(vals, dtype=float).reshape(len(robots), len(ids))
        report = ScoreReport("lab", sender, k + 1, 0.0, tuple(robots), tuple(ids), scores)
        ops.append((kind, report, draw(st.booleans())))
    return ops


def _selected_pairs(sel):
    """The (robot, identity, score) triples of an aggregator's selection, in a canonical order."""
    return sorted(zip(sel[1].tolist(), sel[2].tolist(), sel[3].tolist(), strict=True))


@needs_native
@settings(max_examples=300, deadline=None)
@given(ops=report_sets(), exact_cells=st.sampled_from([0, 4096]), threshold=st.sampled_from([0.0, 50.0, 80.0]),
       order=st.sampled_from(["mask", "paper"]), hysteresis=st.sampled_from([0.0, 10.0]),
       seed=st.integers(0, 2**32 - 1))
def test_the_compiled_aggregator_equals_the_reference_on_random_report_sets(ops, exact_cells, threshold, order,
                                                                            hysteresis, seed):
    fast = ScoreAggregator(compiled=True, exact_cells=exact_cells, resync_every=10**9)
    ref = ScoreAggregator(compiled=False, exact_cells=exact_cells, resync_every=10**9)
    rng = np.random.default_rng(seed)
    for op in ops:
        for agg in (fast, ref):
            if op[0] == "put":
                agg.put(op[1], op[2])
            elif op[0] == "drop":
                agg.drop(op[1])
            else:
                agg.include(op[1])
            agg.maybe_resync()
        assert fast._wsum.tobytes() == ref._wsum.tobytes() and fast._wtot.tobytes() == ref._wtot.tobytes()
        robots = tuple(sorted(r for r in ROBOTS if ref.counted(r)))
        fh, fm = fast.mean(robots)
        rh, rm = ref.mean(robots)
        assert fh == rh and fm.tobytes() == rm.tobytes()
        held = {r: IDS[int(rng.integers(len(IDS)))] for r in robots if rng.random() < 0.5}
        f_sel = fast.select(robots, threshold, order, hysteresis, held)
        r_sel = ref.select(robots, threshold, order, hysteresis, held)
        assert f_sel[0] == r_sel[0]
        assert _selected_pairs(f_sel) == _selected_pairs(r_sel)


@settings(max_examples=200, deadline=None)
@given(ops=report_sets(), threshold=st.sampled_from([0.0, 50.0, 80.0]), order=st.sampled_from(["mask", "paper"]))
def test_the_reference_aggregator_is_scoring_aggregate_and_select(ops, threshold, order):
    """Small tables are rebuilt exactly after every change: the mean is aggregate()'s on the stack
    of the counted reports, bit for bit, and the memory-less selection is select()'s on it."""
    agg = ScoreAggregator(compiled=False)
    stored: dict[str, tuple[ScoreReport, bool]] = {}
    for op in ops:
        if op[0] == "put":
            agg.put(op[1], op[2])
            stored[op[1].robot] = (op[1], op[2])
        elif op[0] == "drop":
            agg.drop(op[1])
            stored.pop(op[1], None)
        elif op[1] in stored:
            agg.include(op[1])
            stored[op[1]] = (stored[op[1]][0], True)
        agg.maybe_resync()
    robots = tuple(sorted(r for r, (_rep, c) in stored.items() if c))
    identities, mean = agg.mean(robots)
    assert identities == sorted({h for rep, _c in stored.values() for h in rep.identities})
    counted = [stored[r][0] for r in robots]
    stack = np.full((len(counted), len(robots), len(identities)), -1.0)
    for k, rep in enumerate(counted):
        for i, r in enumerate(rep.robots):
            if r in robots:
                for j, h in enumerate(rep.identities):
                    stack[k, robots.index(r), identities.index(h)] = rep.scores[i, j]
    want = aggregate(stack) if counted else np.full((0, len(identities)), -1.0)
    np.testing.assert_array_equal(mean, want)
    _h, pi, pj, pm = agg.select(robots, threshold, order)
    got = sorted(zip(pi.tolist(), pj.tolist(), pm.tolist(), strict=True))
    if not counted:
        assert got == []
        return
    expected = sorted((p.robot, p.identity, p.score) for p in select(want, threshold=threshold, order=order).pairs)
    assert len({i for i, _j, _m in got}) == len(got) == len({j for _i, j, _m in got})  # a matching
    assert all(m > 0.0 and m >= threshold and m == want[i, j] for i, j, m in got)  # of admissible pairs
    cand = (want > 0.0) if order == "paper" else (want > 0.0) & (want >= threshold)
    n_rows = int(np.count_nonzero(cand.any(axis=1)))
    if cand.sum() <= n_rows * n_rows or cand.sum(axis=1).max(initial=0) <= n_rows:
        assert got == expected  # no robot's candidates were pruned: select()'s own pairs
    elif order == "mask":  # pruned to each robot's R best: the same optimal total
        assert sum(m for *_ij, m in got) == pytest.approx(sum(m for *_ij, m in expected), abs=1e-9)


@needs_native
def test_a_tie_among_pruned_candidates_is_broken_alike_on_both_paths():
    """Two robots, three people all at 100 for both: more candidates than 2 x 2, so each robot
    keeps its 2 best and every selection of two pairs is optimal; both paths pick the same."""
    ids = ("h0", "h1", "h2")
    picks = []
    for compiled in (True, False):
        agg = ScoreAggregator(compiled=compiled)
        for r in ("r0", "r1"):
            agg.put(ScoreReport("lab", r, 1, 0.0, ("r0", "r1"), ids, np.full((2, 3), 100.0)), True)
        _h, pi, pj, pm = agg.select(("r0", "r1"), 80.0, "mask")
        picks.append((pi.tolist(), pj.tolist(), pm.tolist()))
    assert picks[0] == picks[1] and len(picks[0][0]) == 2 and picks[0][2] == [100.0, 100.0]
