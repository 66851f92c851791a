"""The server's belief decision (gazesel.fleet.belief): the evidence of a score against a literal
reference, the belief's filter, and the server's selections over time on the paper's Table III.

The selections of a belief server are a function of the reports and their times alone: they come
on the server's own step clock, so neither ticks nor the rate of identical reports change them.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gazesel.fleet.belief import DEFAULT_GAZE_STD, BeliefTable, gaze_evidence
from gazesel.fleet.messages import ScoreReport
from gazesel.fleet.server import BELIEF_STEP, SelectionServer, ServerConfig

from paper_reference import IDENTITIES, ROBOTS, TABLE_III, TABLE_V


def _reference_evidence(score: float, sigma: float, c: float) -> float:
    """log(c * 2 pi * N(theta; 0, sigma) + 1 - c), theta = (100 - score) degrees, written out."""
    if score < 0:
        return 0.0
    theta = math.radians(100.0 - min(max(score, 0.0), 100.0))
    density = math.exp(-0.5 * (theta / sigma) ** 2) / (math.sqrt(2.0 * math.pi) * sigma)
    c = min(c, 0.999)
    return math.log(c * 2.0 * math.pi * density + (1.0 - c))


@settings(max_examples=200, deadline=None)
@given(scores=st.lists(st.one_of(st.just(-1.0), st.floats(0.0, 100.0)), min_size=1, max_size=12),
       sigma=st.floats(1e-2, 3.0), c=st.floats(0.0, 1.0))
def test_the_evidence_of_a_score_is_the_literal_likelihood_ratio(scores, sigma, c):
    got = gaze_evidence(np.array([scores]), sigma, c)
    want = [_reference_evidence(s, sigma, c) for s in scores]
    np.testing.assert_allclose(got[0], want, rtol=1e-9, atol=1e-9)
    assert np.all(np.isfinite(got))


def test_evidence_falls_with_the_angle_and_a_vague_or_unsure_observation_weighs_less():
    s = np.array([[100.0, 95.0, 85.0, 70.0, 40.0, 0.0]])
    e = gaze_evidence(s)[0]
    assert np.all(np.diff(e) < 0)  # the nearer the gaze to the robot, the more for it
    assert e[0] > 0 > e[-1]  # looking at it: for; looking 100 degrees away: against
    sure, vague = gaze_evidence(s[:, :1], DEFAULT_GAZE_STD)[0, 0], gaze_evidence(s[:, :1], 3 * DEFAULT_GAZE_STD)[0, 0]
    assert sure > vague > 0
    assert gaze_evidence(s[:, :1], identity_confidence=0.5)[0, 0] < gaze_evidence(s[:, :1])[0, 0]
    assert np.all(gaze_evidence(s, identity_confidence=0.0) == 0.0)  # a wrong identity says nothing
    assert np.all(gaze_evidence(np.full((2, 3), -1.0)) == 0.0)  # not tracked: no evidence


def test_the_belief_follows_the_evidence_and_the_hazard_lets_a_new_target_take_over():
    table = BeliefTable(hazard=0.1, evidence_time=1.0)
    robots, people = ("r0", "r1"), ("Mary",)
    for k in range(40):  # 2 s of evidence for r0
        b = table.update(robots, people, np.array([[2.0], [0.0]]), k * 0.05, 0.05)
    assert b[0, 0] > 0.9 and abs(b[:, 0].sum() - 1.0) < 1e-12
    assert table.candidates(0.9, {})[:2] == (np.array([0]), np.array([0]))
    t = 2.0
    b_r1 = []
    for k in range(200):  # then for r1
        b = table.update(robots, people, np.array([[0.0], [2.0]]), t + k * 0.05, 0.05)
        b_r1.append(b[1, 0])
    assert np.all(np.diff(b_r1) >= -1e-12) and b_r1[-1] > 0.95  # the hazard keeps a floor under the others
    # held pairs stay candidates down to 1/2, new ones need the level
    table2 = BeliefTable(hazard=0.1, evidence_time=1.0)
    table2.update(robots, people, np.zeros((2, 1)), 0.0, 0.0)
    table2.belief = np.array([[0.6], [0.3], [0.1]])
    assert table2.candidates(0.9, {})[0].size == 0
    assert table2.candidates(0.9, {"r0": "Mary"})[0].tolist() == [0]


def test_the_belief_keeps_what_it_knew_when_robots_and_identities_come_and_go():
    table = BeliefTable(hazard=0.1, evidence_time=1.0)
    for k in range(40):
        table.update(("r0", "r1"), ("Mary", "Andy"), np.array([[2.0, 0.0], [0.0, 2.0]]), k * 0.05, 0.05)
    before = table.belief.copy()
    b = table.update(("r1", "r2"), ("Andy", "Bill"), np.zeros((2, 2)), 2.0, 0.0)
    assert b.shape == (3, 2) and np.allclose(b.sum(axis=0), 1.0)
    # Andy's belief in r1 is what it was, renormalised over r1, the new r2 and none
    assert b[0, 0] > 0.9 and b[0, 0] == pytest.approx(before[1, 1] / (before[1, 1] + before[2, 1] + b[1, 0]))
    assert np.allclose(b[:, 1], 1.0 / 3.0)  # Bill is new: the prior


def _paper_reports(t: float, seq: int) -> list[ScoreReport]:
    return [ScoreReport("lab", r, seq, t, tuple(ROBOTS), tuple(IDENTITIES), np.array(TABLE_III[r], dtype=float))
            for r in ROBOTS]


def _run(ticks_per_step: int, report_every: int, seconds: float = 6.0) -> list[tuple]:
    """Table III reported at a rate (every ``report_every`` steps of 10 ms) with ticks between."""
    t = [1000.0]
    srv = SelectionServer("lab", ServerConfig(), clock=lambda: t[0], ttl=1.0)
    updates: list = []
    srv.add_listener(updates.append)
    n = int(seconds / 0.01)
    seq = 0
    for k in range(n):
        t[0] = 1000.0 + k * 0.01
        if k % report_every == 0:
            seq += 1
            for rep in _paper_reports(t[0], seq):
                srv.submit(rep)
        if ticks_per_step and k % ticks_per_step == 0:
            srv.tick()
    return [(u.seq, u.stamp, tuple((e.robot, e.identity) for e in u.entries)) for u in updates]


def test_the_belief_server_reaches_table_v_and_stays_there():
    updates = _run(ticks_per_step=1, report_every=3)
    final = dict(updates[-1][2])
    assert {h: r for r, h in final.items() if h is not None} == TABLE_V
    # it never selected a pair Table V does not have (no flicker on constant reports)
    for _, _, entries in updates:
        for r, h in entries:
            assert h is None or TABLE_V[h] == r
    # each update is on the server's step clock
    assert all(abs(stamp / BELIEF_STEP - round(stamp / BELIEF_STEP)) < 1e-6 for _, stamp, _ in updates)


def test_the_selections_do_not_depend_on_ticks_or_on_how_often_the_same_report_comes():
    base = _run(ticks_per_step=0, report_every=5)
    assert base
    assert _run(ticks_per_step=1, report_every=5) == base
    assert _run(ticks_per_step=7, report_every=5) == base
    # the same reports twice as often: the same evidence in time, so the same selections
    assert [(s, e) for _, s, e in _run(ticks_per_step=0, report_every=1)] == [(s, e) for _, s, e in base]


def test_a_higher_level_selects_later_and_the_paper_method_decides_at_once():
    def first_time(cfg):
        t = [0.0]
        srv = SelectionServer("lab", cfg, clock=lambda: t[0], ttl=1.0)
        for k in range(1, 1000):
            t[0] = k * 0.01
            for rep in _paper_reports(t[0], k):
                srv.submit(rep)
            if len(srv.selection.as_dict()) == 3 and all(srv.selection.as_dict().values()):
                return t[0]
        return math.inf

    low, high = first_time(ServerConfig(level=0.6, hazard=0.05)), first_time(ServerConfig(level=0.97, hazard=0.05))
    assert 0 < low < high < math.inf
    assert first_time(ServerConfig(decision="score", order="paper", hysteresis=0.0)) == 0.01


def test_decision_settings_are_checked_by_name():
    for kw, words in (({"decision": "vote"}, "decision: expected one of"), ({"level": 0.5}, "level: expected"),
                      ({"level": 1.0}, "level: expected"), ({"hazard": 0.0}, "hazard: expected"),
                      ({"evidence_time": math.nan}, "evidence_time: expected"),
                      ({"gaze_std": -1.0}, "gaze_std: expected"),
                      ({"identity_confidence": 1.5}, "identity_confidence")):
        with pytest.raises(ValueError, match=words):
            ServerConfig(**kw)


def test_a_person_no_report_lists_keeps_the_selection_and_last_position_for_the_memory():
    """The only robot that saw Mary stops listing her (it drove away): her selection and her last
    reported position stay for ServerConfig.memory seconds, then she is forgotten."""
    t = [0.0]
    srv = SelectionServer("lab", ServerConfig(memory=3.0), clock=lambda: t[0], ttl=1.0)
    seq = 0

    def send(scores, positions):
        nonlocal seq
        seq += 1
        for r in ("robot_0", "robot_1"):  # both report; only robot_0 sees her
            ids = ("Mary",) if r == "robot_0" and scores is not None else ()
            mat = np.array(scores if ids else np.zeros((2, 0)), dtype=float).reshape(2, len(ids))
            srv.submit(ScoreReport("lab", r, seq, t[0], ("robot_0", "robot_1"), ids, mat,
                                   positions=positions if ids else None))

    while srv.selection.as_dict().get("robot_1") != "Mary" and t[0] < 10.0:
        t[0] = round(t[0] + 0.05, 2)
        send([[30.0], [98.0]], {"Mary": (1.5, 0.2)})
    assert srv.selection.as_dict()["robot_1"] == "Mary"
    lost = t[0]
    while t[0] < lost + 2.5:  # nobody lists her: held, her position forwarded
        t[0] = round(t[0] + 0.05, 2)
        send(None, None)
        entry = srv.selection.entry("robot_1")
        assert entry is not None and entry.identity == "Mary" and entry.position == pytest.approx((1.5, 0.2))
    while t[0] < lost + 4.0:  # past the memory: forgotten
        t[0] = round(t[0] + 0.05, 2)
        send(None, None)
    assert srv.selection.as_dict().get("robot_1") is None


def test_a_report_that_expires_between_ticks_counts_until_its_expiry_step_as_in_a_replay():
    """A tick long after the last report steps through the time between with the reports as they
    were at each step (they expire at their own step), so a live server that ticks and a replay
    that does not make the same selections."""
    def run(tick_every: int) -> list[tuple]:
        t = [0.0]
        srv = SelectionServer("lab", ServerConfig(), clock=lambda: t[0], ttl=1.0)
        ups: list = []
        srv.add_listener(ups.append)
        for k in range(1, 61):  # 3 s of Table III, then silence
            t[0] = k * 0.05
            for rep in _paper_reports(t[0], k):
                srv.submit(rep)
        for k in range(61, 200):
            t[0] = k * 0.05
            if tick_every and k % tick_every == 0:
                srv.tick()
        t[0] = 10.0
        srv.tick()
        return [(u.seq, u.stamp, u.as_dict()) for u in ups]

    assert run(1) == run(0) == run(37)


def test_a_belief_table_checks_its_numbers_by_name():
    for kw, words in (({"hazard": 0.0, "evidence_time": 1.0}, "hazard"), ({"hazard": 0.1, "evidence_time": -1.0},
                                                                          "evidence_time")):
        with pytest.raises(ValueError, match=words):
            BeliefTable(**kw)
