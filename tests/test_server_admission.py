"""The server's fast admission path: frames through ``ReportGate.receive`` (ReportDecoder, the per-robot
memory of lists, the incremental sums that skip unchanged tracked cells) give exactly what the
exact rebuild gives."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from gazesel.fleet.messages import ScoreReport, encode_report
from gazesel.fleet.nodes import ReportGate
from gazesel.fleet.server import SelectionServer, ServerConfig

SCORE = ServerConfig(decision="score")  # the score decision, whose mechanics these tests pin (belief: test_belief)

ROBOTS = [f"r{i}" for i in range(4)]
IDS = [f"h{j}" for j in range(5)]


@st.composite
def streams(draw):
    out = []
    for _ in range(draw(st.integers(1, 30))):
        sender = draw(st.sampled_from(ROBOTS))
        robots = draw(st.sampled_from([ROBOTS, ROBOTS[:3], ROBOTS[1:]]))  # mostly the same lists again
        ids = draw(st.sampled_from([IDS, IDS[:4], IDS[2:]]))
        vals = draw(st.lists(st.integers(-1, 100), min_size=len(robots) * len(ids), max_size=len(robots) * len(ids)))
        out.append((sender, robots, ids, np.array(vals, dtype=float).reshape(len(robots), len(ids))))
    return out


@settings(max_examples=120, deadline=None)
@given(stream=streams())
def test_frames_through_the_fast_path_equal_the_exact_rebuild(stream):
    """Integer scores keep every sum exact: the incremental server must agree bit for bit."""
    fast = SelectionServer("lab", SCORE, clock=lambda: 0.0, exact_cells=0, resync_every=10**9)
    exact = SelectionServer("lab", SCORE, clock=lambda: 0.0, exact_cells=10**6)
    gate = ReportGate(fast)
    seq = dict.fromkeys(ROBOTS, 0)
    for sender, robots, ids, scores in stream:
        seq[sender] += 1
        rep = ScoreReport("lab", sender, seq[sender], 0.0, tuple(robots), tuple(ids), scores)
        assert gate.receive(encode_report(rep), robot=sender) == "accepted"
        assert exact.submit(rep) == "accepted"
        (fr, fh, fm), (er, eh, em) = fast.aggregated(), exact.aggregated()
        assert fr == er
        cols = [fh.index(h) for h in eh]
        np.testing.assert_array_equal(fm[:, cols], em)
        assert np.all(np.delete(fm, cols, axis=1) == -1.0)  # identities nobody reports any more
        assert fast.selection.as_dict() == exact.selection.as_dict()


def test_a_robot_that_stops_tracking_someone_no_longer_counts_for_them():
    srv = SelectionServer("lab", SCORE, clock=lambda: 0.0, exact_cells=0, resync_every=10**9)
    a = ScoreReport("lab", "r0", 1, 0.0, ("r0", "r1"), ("Mary",), np.array([[90.0], [40.0]]))
    b = ScoreReport("lab", "r1", 1, 0.0, ("r0", "r1"), ("Mary",), np.array([[70.0], [20.0]]))
    gate = ReportGate(srv)
    gate.receive(encode_report(a))
    gate.receive(encode_report(b))
    assert srv.aggregated()[2].tolist() == [[80.0], [30.0]]
    gate.receive(encode_report(ScoreReport("lab", "r0", 2, 0.0, ("r0", "r1"), ("Mary",), np.array([[-1.0], [50.0]]))))
    assert srv.aggregated()[2].tolist() == [[70.0], [35.0]]
    gate.receive(encode_report(ScoreReport("lab", "r1", 2, 0.0, ("r0", "r1"), ("Mary",), np.array([[-1.0], [-1.0]]))))
    assert srv.aggregated()[2].tolist() == [[-1.0], [50.0]]


def test_heartbeats_are_spread_over_the_period_and_reach_every_robot_once():
    from gazesel.fleet.nodes import RobotNode, ServerNode
    from gazesel.fleet.transport import InProcessBus

    t = [0.0]
    bus = InProcessBus()
    srv = SelectionServer("lab", SCORE, clock=lambda: t[0], ttl=100.0, max_age=float("inf"), liveliness=True)
    node = ServerNode(srv, bus.server("lab"), republish=1.0)
    node.open()
    names = [f"r{i:02d}" for i in range(40)]
    robots = [RobotNode(r, bus.robot("lab", r), fleet="lab") for r in names]
    for rn in robots:
        rn.open()
        rn.report(names, ["h0"], [[90.0 if j == 0 else 0.0] for j in range(40)])
    node.step(0)
    assert srv.selection.as_dict() == {"r00": "h0"}
    first = node.published
    assert first >= 40  # the first update reaches everyone at once
    per_step = []
    for _ in range(100):  # 1 s in steps of 10 ms
        t[0] += 0.01
        before = node.published
        node.step(0)
        per_step.append(node.published - before)
    assert sum(per_step) in (39, 40, 41)  # one heartbeat per robot and period
    assert max(per_step) <= 40 // 20 + 1  # in slices, never the whole fleet at once
    for rn in robots:
        rn.poll()
    ids = []
    for rn in robots:
        assert rn.assignment is not None, rn  # every robot has heard the selection
        ids.append(rn.assignment.identity)
    assert ids == ["h0"] + [None] * 39


def test_tokens_that_go_together_cost_one_computation():
    from gazesel.fleet.nodes import RobotNode, ServerNode
    from gazesel.fleet.transport import InProcessBus

    bus = InProcessBus()
    srv = SelectionServer("lab", SCORE, clock=lambda: 0.0, ttl=100.0, max_age=float("inf"), liveliness=True)
    node = ServerNode(srv, bus.server("lab"), republish=None)
    node.open()
    names = [f"r{i:02d}" for i in range(30)]
    robots = [RobotNode(r, bus.robot("lab", r), fleet="lab") for r in names]
    for rn in robots:
        rn.open()
        rn.report(names, ["h0"], [[90.0 if j == 5 else 0.0] for j in range(30)])
    node.step(0)
    assert srv.selection.as_dict() == {"r05": "h0"} and len(srv.selection.alive) == 30
    before = srv.counters.computes
    for rn in robots[:29]:
        rn.close()  # 29 tokens go in one burst
    (upd,) = node.step(0)
    assert srv.counters.computes == before + 1
    assert upd.alive == ("r29",) and upd.as_dict() == {}
    assert srv.set_alive("r29", False) is not None  # direct callers still get the update at once
