"""gazesel.fleet.reporter: ``ReportingConfig(identity_hold=T)``, an identity that disappears held."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gazesel.fleet.reporter import GAZESEL_REPORTING, PAPER_REPORTING, ReportingConfig, ScoreReporter
from gazesel.scoring import score_rows

from test_reporting import FLEET, IDS, track, upd  # the scripted tracker updates of the reporter's tests


P = [1.6, 0.0, math.pi]
Q = [1.6, -0.45, math.pi - 0.2]


def test_a_renamed_track_holds_the_old_name_for_T_seconds_then_it_ends():
    rep = ScoreReporter(IDS, ReportingConfig(identity_hold=0.3))
    out = rep.update(upd(track(1, P, identity="Andy")), FLEET, 0.0)
    assert set(out.poses) == {"Andy"}
    # the track is renamed to Bill: Andy is held at his last pose, Bill is live
    moved = [1.7, 0.1, math.pi - 0.1]
    got = []
    for k in range(1, 6):
        out = rep.update(upd(track(1, moved, identity="Bill")), FLEET, 0.1 * k)
        got.append(sorted(out.poses))
        np.testing.assert_array_equal(out.poses["Bill"], moved)
        np.testing.assert_array_equal(out.scores[:, 2], score_rows(np.array([moved]), FLEET)[:, 0])
        if "Andy" in out.poses:
            np.testing.assert_array_equal(out.poses["Andy"], P)
            np.testing.assert_array_equal(out.scores[:, 1], score_rows(np.array([P]), FLEET)[:, 0])
        else:
            assert out.scores[:, 1].tolist() == [-1.0] * 3
        np.testing.assert_array_equal(out.scores[:, 0], [-1.0] * 3)  # Mary: never seen, never claimed
        assert out.held == ({"Andy"} if "Andy" in out.poses else set())
    # held at 0.1, 0.2, 0.3 s after the last report (0.1 * 3 = 0.30000000000000004: inclusive), gone after
    assert got == [["Andy", "Bill"]] * 3 + [["Bill"]] * 2
    assert out.positions == {"Bill": (1.7, 0.1)}


def test_the_hold_scores_the_held_pose_against_this_frames_fleet():
    rep = ScoreReporter(IDS, ReportingConfig(identity_hold=1.0))
    rep.update(upd(track(1, P, identity="Andy")), FLEET, 0.0)
    fleet2 = FLEET + np.array([0.3, 0.0, 0.2])
    out = rep.update(upd(), fleet2, 0.5, robots=("a", "b", "c"))
    assert out.robots == ("a", "b", "c")
    np.testing.assert_array_equal(out.scores[:, 1], score_rows(np.array([P]), fleet2)[:, 0])
    assert out.positions == {"Andy": (1.6, 0.0)}
    # and with no fleet rows the position is still there
    out = rep.update(upd(), None, 0.6)
    assert out.scores.shape == (0, 3) and out.positions == {"Andy": (1.6, 0.0)}


def test_the_hold_ends_when_the_identity_returns_and_the_live_pose_rules():
    rep = ScoreReporter(IDS, ReportingConfig(identity_hold=2.0))
    rep.update(upd(track(1, P, identity="Andy")), FLEET, 0.0)
    out = rep.update(upd(track(1, P, identity="Bill")), FLEET, 0.1)  # renamed: Andy held, Bill live
    np.testing.assert_array_equal(out.poses["Andy"], P)
    # a new track named Andy elsewhere: the live one wins, once
    out = rep.update(upd(track(1, P, identity="Bill"), track(2, Q, identity="Andy")), FLEET, 0.2)
    np.testing.assert_array_equal(out.poses["Andy"], Q)
    np.testing.assert_array_equal(out.scores[:, 1], score_rows(np.array([Q]), FLEET)[:, 0])
    # ... and a later disappearance holds the newest live pose, counted from the newest report
    out = rep.update(upd(track(1, P, identity="Bill")), FLEET, 2.1)
    np.testing.assert_array_equal(out.poses["Andy"], Q)
    assert set(rep.update(upd(), FLEET, 2.2).poses) == {"Andy", "Bill"}  # 2.0 s after Andy's last report
    assert set(rep.update(upd(), FLEET, 2.25).poses) == {"Bill"}  # 2.05 s: Andy's hold has ended
    assert set(rep.update(upd(), FLEET, 4.1).poses) == {"Bill"}  # Bill: reported last at 2.1 s
    assert set(rep.update(upd(), FLEET, 4.2).poses) == set()


def test_unconfirmed_or_unnamed_tracks_and_removals_are_held_too():
    rep = ScoreReporter(IDS, ReportingConfig(identity_hold=1.0))
    rep.update(upd(track(1, P, identity="Andy"), track(2, Q, identity="Bill")), FLEET, 0.0)
    out = rep.update(upd(track(1, [2.0, 0.0, 0.0], identity="Andy", confirmed=False),
                         track(2, [2.0, 1.0, 0.0], identity=None)), FLEET, 0.1)
    np.testing.assert_array_equal(out.poses["Andy"], P)
    np.testing.assert_array_equal(out.poses["Bill"], Q)
    out = rep.update(upd(removed=(track(1, None), track(2, None))), FLEET, 0.2)
    assert set(out.poses) == {"Andy", "Bill"}
    rep.reset()  # forgets the holds
    assert rep.update(upd(), FLEET, 0.0).poses == {}


def test_the_hold_reports_the_averaged_pose():
    cfg = ReportingConfig(pose_average=3.0, identity_hold=1.0)
    rep = ScoreReporter(IDS, cfg)
    ref = ScoreReporter(IDS, ReportingConfig(pose_average=3.0))
    for k, pose in enumerate(([1.6, 0.0, 3.0], [1.8, 0.2, 2.8])):
        out = rep.update(upd(track(1, pose, identity="Andy")), FLEET, 0.1 * k)
        r = ref.update(upd(track(1, pose, identity="Andy")), FLEET, 0.1 * k)
    np.testing.assert_array_equal(out.poses["Andy"], r.poses["Andy"])
    held = rep.update(upd(), FLEET, 0.2)
    np.testing.assert_array_equal(held.poses["Andy"], r.poses["Andy"])
    # the held frames do not enter the mean: back after 0.5 s, the same mean as without the hold
    out = rep.update(upd(track(1, [1.7, 0.1, 2.9], identity="Andy")), FLEET, 0.6)
    r = ref.update(upd(track(1, [1.7, 0.1, 2.9], identity="Andy")), FLEET, 0.6)
    np.testing.assert_array_equal(out.poses["Andy"], r.poses["Andy"])


def test_hold_after_holds_only_an_identity_reported_that_long_in_a_row():
    rep = ScoreReporter(IDS, ReportingConfig(identity_hold=1.0, hold_after=0.3))
    rep.update(upd(track(1, P, identity="Andy")), FLEET, 0.0)
    rep.update(upd(track(1, P, identity="Bill")), FLEET, 0.1)  # Andy: reported for 0 s, not held
    out = rep.update(upd(track(1, P, identity="Andy")), FLEET, 0.2)  # Bill: 0 s, not held either
    assert set(out.poses) == {"Andy"}
    for k in range(3, 6):  # Andy reported in a row from 0.2 to 0.5 s
        rep.update(upd(track(1, Q, identity="Andy")), FLEET, 0.1 * k)
    out = rep.update(upd(track(1, Q, identity="Bill")), FLEET, 0.6)
    assert set(out.poses) == {"Andy", "Bill"}
    np.testing.assert_array_equal(out.poses["Andy"], Q)
    # a run is broken by a frame without a live report (a held frame does not count)
    rep2 = ScoreReporter(IDS, ReportingConfig(identity_hold=1.0, hold_after=0.3))
    for t, names in ((0.0, "Andy"), (0.1, "Andy"), (0.2, None), (0.3, "Andy"), (0.4, "Andy"), (0.5, None)):
        out = rep2.update(upd(track(1, P, identity=names)), FLEET, t)
    assert out.poses == {}  # the run 0.3-0.4 s was 0.1 s long


@pytest.mark.parametrize("bad", [-0.1, math.inf, math.nan, True, "1"])
@pytest.mark.parametrize("name", ["identity_hold", "hold_after"])
def test_identity_hold_is_validated(bad, name):
    with pytest.raises(ValueError, match=name):
        ReportingConfig(**{name: bad})


def test_off_by_default_and_in_the_named_configs():
    assert (ReportingConfig().identity_hold, ReportingConfig().hold_after) == (0.0, 0.0)
    assert PAPER_REPORTING.identity_hold == 0.0 and GAZESEL_REPORTING.identity_hold == 0.0


def test_the_sims_method_passes_it_and_validates_it():
    import dataclasses

    from gazesel.sim import GAZESEL_METHOD, Method

    assert GAZESEL_METHOD.identity_hold == 0.0 and GAZESEL_METHOD.reporting == GAZESEL_REPORTING
    m = dataclasses.replace(GAZESEL_METHOD, identity_hold=1.5, hold_after=2.0)
    assert m.reporting == dataclasses.replace(GAZESEL_REPORTING, identity_hold=1.5, hold_after=2.0)
    for bad in (-1.0, math.inf, True):
        for name in ("identity_hold", "hold_after"):
            with pytest.raises(ValueError, match=name):
                Method("x", **{name: bad})


# --- random sequences: the hold only adds held identities, exactly as a reference model says ---

_pose = st.tuples(st.floats(0.5, 3.0), st.floats(-1.5, 1.5), st.floats(-math.pi, math.pi))
_track = st.tuples(st.integers(0, 3), st.sampled_from(IDS + (None, "Zed")), st.booleans(), st.booleans(), _pose)
_frame = st.tuples(st.floats(0.01, 0.6), st.lists(_track, max_size=4, unique_by=lambda x: x[0]),
                   st.lists(st.integers(0, 3), max_size=2, unique=True), st.booleans())


def _updates(frames):
    t = 0.0
    for dt, tracks, removed, moved in frames:
        t += dt
        fleet = FLEET + (np.array([0.2, 0.1, 0.3]) if moved else 0.0)
        live = {tid for tid, *_ in tracks}
        u = upd(*(track(tid, p, identity=h, detected=det, confirmed=conf) for tid, h, det, conf, p in tracks),
                removed=tuple(track(i, None) for i in removed if i not in live))
        yield u, fleet, t


@settings(max_examples=150, deadline=None)
@given(frames=st.lists(_frame, min_size=1, max_size=25), hold=st.sampled_from([0.0, 0.25, 0.7, 1.5]),
       after=st.sampled_from([0.0, 0.0, 0.3, 1.0]),
       base=st.sampled_from([PAPER_REPORTING, GAZESEL_REPORTING,
                             ReportingConfig(pose_average=1.0, average_gate=0.5, gate_frames=2)]))
def test_random_sequences_match_a_reference_model_of_the_hold(frames, hold, after, base):
    import dataclasses

    on = ScoreReporter(IDS, dataclasses.replace(base, identity_hold=hold, hold_after=after))
    off = ScoreReporter(IDS, base)  # the reporter without the option: the live reports
    last: dict = {}  # reference: identity -> (last live pose, time, start of its run)
    prev_live: set = set()
    for u, fleet, t in _updates(frames):
        a, b = on.update(u, fleet, t), off.update(u, fleet, t)
        for h, p in b.poses.items():
            last[h] = (p.copy(), t, last[h][2] if h in prev_live else t)
        prev_live = set(b.poses)
        want = dict(b.poses)
        if hold > 0:
            want.update({h: p for h, (p, t0, t1) in last.items()
                         if h not in b.poses and t - t0 <= hold + 1e-9 and t0 - t1 >= after - 1e-9})
        assert set(a.poses) == set(want)
        assert a.held == set(want) - set(b.poses) and b.held == frozenset()
        for h, p in want.items():
            np.testing.assert_array_equal(a.poses[h], p)
        expect = np.full_like(b.scores, -1.0)
        for h, p in want.items():
            expect[:, IDS.index(h)] = score_rows(p[None, :], fleet)[:, 0]
        np.testing.assert_allclose(a.scores, expect, rtol=0, atol=1e-9)
        if hold == 0:  # off: the very same report
            np.testing.assert_array_equal(a.scores, b.scores)
            assert a.positions == b.positions
