"""What one peer can cost the server, and what a robot believes: in process, on an injected clock.

The server's limits (``max_identities``, ``max_robots``, ``max_cells``) reject and count, never
truncate; the accumulators hold only what stored reports name; the mean over what is stored stays
:func:`gazesel.scoring.aggregate`'s. The robot takes only fresh selections of the server run it
talks to, refuses implausible sequence jumps and resynchronises with the server's re-sends.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gazesel import aggregate, select
from gazesel.fleet.aggregate import _COMPACT_FLOOR
from gazesel.fleet.messages import Assignment, ScoreReport, SelectionUpdate, encode_selection
from gazesel.fleet.nodes import RobotNode
from gazesel.fleet.server import MAX_SEQ_JUMP, RESYNC_AFTER, SelectionServer, ServerConfig
from gazesel.fleet.transport.base import Event

SCORE = ServerConfig(decision="score")  # the score decision, whose mechanics these tests pin (belief: test_belief)


def report(robot, identities, robots=None, seq=1, t=0.0, value=90.0, scores=None):
    robots = (robot,) if robots is None else tuple(robots)
    s = np.full((len(robots), len(identities)), value) if scores is None else scores
    return ScoreReport("lab", robot, seq, t, robots, tuple(identities), s)


def test_a_report_over_the_identity_or_robot_limit_is_rejected_whole_and_counted():
    srv = SelectionServer("lab", SCORE, clock=lambda: 0.0, max_identities=10, max_robots=3)
    assert srv.submit(report("r0", [f"p{j}" for j in range(11)])) == "over_limit"
    assert srv.submit(report("r0", ["a"], robots=["r0", "r1", "r2", "r3"])) == "over_limit"
    assert srv.counters.rejected["over_limit"] == 2 and srv.counters.accepted == 0
    assert srv.aggregated()[1] == []  # nothing stored, nothing truncated into the mean
    assert srv.submit(report("r0", [f"p{j}" for j in range(10)])) == "accepted"


def test_new_robots_and_tokens_beyond_max_robots_are_refused_while_the_held_ones_stay():
    srv = SelectionServer("lab", SCORE, clock=lambda: 0.0, max_robots=2, liveliness=True)
    for r in ("r0", "r1"):
        srv.set_alive(r, True)
        assert srv.submit(report(r, [f"{r}_p"])) == "accepted"
    srv.set_alive("ghost", True)
    assert "ghost" not in srv.tokens and srv.counters.rejected["over_limit"] == 1
    assert srv.submit(report("ghost", ["g"])) == "over_limit"
    assert srv.submit(report("r0", ["r0_p"], seq=2)) == "accepted"  # a held robot goes on
    assert srv.selection.as_dict() == {"r0": "r0_p", "r1": "r1_p"}


def test_a_flood_evicts_the_largest_reports_first_and_an_honest_robot_stays():
    srv = SelectionServer("lab", SCORE, clock=lambda: 0.0, max_cells=400)
    assert srv.submit(report("ghost", [f"g{j}" for j in range(300)])) == "accepted"
    # 2 robots x 301 identities would be 602 cells: the larger ghost report goes
    assert srv.submit(report("honest", ["Mary"])) == "accepted"
    assert srv.counters.evicted == 1 and srv.alive() == ("honest",)
    # a report that does not fit even alone with what is smaller than it is refused
    assert srv.submit(report("ghost2", [f"h{j}" for j in range(500)])) == "over_limit"
    assert srv.selection.as_dict() == {"honest": "Mary"}


names = st.sampled_from([f"r{i}" for i in range(6)])
people = st.lists(st.sampled_from([f"p{i}" for i in range(40)]), min_size=0, max_size=25, unique=True)


@settings(max_examples=60, deadline=None)
@given(steps=st.lists(st.tuples(names, people, st.lists(names, min_size=1, max_size=4, unique=True),
                                st.floats(0.0, 0.7)), min_size=1, max_size=30),
       max_cells=st.integers(20, 300), seed=st.integers(0, 2**32 - 1))
def test_the_tables_stay_within_the_limit_and_what_is_live_and_the_mean_is_the_reference(steps, max_cells, seed):
    rng = np.random.default_rng(seed)
    t = [0.0]
    srv = SelectionServer("lab", SCORE, clock=lambda: t[0], ttl=1.0, max_cells=max_cells, exact_cells=0)
    seq = 0
    for robot, ids, robots, dt in steps:
        t[0] += dt
        seq += 1
        robots = list(dict.fromkeys([robot, *robots]))
        scores = np.where(rng.random((len(robots), len(ids))) < 0.3, -1.0, rng.uniform(0, 100, (len(robots), len(ids))))
        srv.submit(report(robot, ids, robots=robots, seq=seq, t=t[0], scores=scores))
        srv.tick()
        agg = srv.aggregator
        assert agg._wsum.size <= max_cells  # the accumulators never grow past the limit
        table = len(agg._rix) * len(agg._cix)
        live = len(agg._rref) * len(agg._cref)
        assert table <= max(2 * live, _COMPACT_FLOOR)  # memory follows what is live
        # the mean over the stored, live reports is gazesel.scoring.aggregate's
        robots_alive, identities, mean = srv.aggregated()
        stored = [agg.report(r) for r in robots_alive]
        if not identities:
            continue
        stack = np.full((len(stored), len(robots_alive), len(identities)), -1.0)
        rpos = {r: i for i, r in enumerate(robots_alive)}
        hpos = {h: j for j, h in enumerate(identities)}
        for k, rep in enumerate(stored):
            assert rep is not None  # every live robot's report is stored
            for i, r in enumerate(rep.robots):
                if r in rpos:
                    for j, h in enumerate(rep.identities):
                        stack[k, rpos[r], hpos[h]] = rep.scores[i, j]
        ref = aggregate(stack) if stored else np.full((0, len(identities)), -1.0)
        np.testing.assert_allclose(mean, ref, atol=1e-9)


@settings(max_examples=40, deadline=None)
@given(n_robots=st.integers(1, 5), per_robot=st.integers(5, 60), seed=st.integers(0, 2**32 - 1))
def test_a_wide_selection_is_the_full_solvers_one(n_robots, per_robot, seed):
    """Robots that list many identities each: the server's selection equals select() on the mean."""
    rng = np.random.default_rng(seed)
    srv = SelectionServer("lab", ServerConfig(hysteresis=0.0, decision="score"), clock=lambda: 0.0, exact_cells=0)
    ids = [f"p{j}" for j in range(n_robots * per_robot)]
    robots = [f"r{i}" for i in range(n_robots)]
    for r in robots:
        srv.submit(report(r, ids, robots=robots, scores=rng.uniform(0, 100, (n_robots, len(ids)))))
    live, identities, mean = srv.aggregated()
    want = select(mean, threshold=srv.threshold, robots=list(live), identities=identities).as_dict()
    assert srv.selection.as_dict() == want


# ------------------------------------------------------------------------------ the robot


class Inbox:
    def __init__(self):
        self.frames = []
        self.sent = 0

    def recv(self, timeout):
        return Event("selection", "r0", self.frames.pop(0)) if self.frames else None

    def send_report(self, payload):
        self.sent += 1


def robot(now):
    inbox = Inbox()
    node = RobotNode("r0", inbox, fleet="lab", clock=lambda: now[0], epoch=5, ack_window=3.0, resync_after=2.0)
    return node, inbox


def _identity(node: RobotNode) -> str | None:
    """The identity of the selection ``node`` follows (it must follow one)."""
    assert node.assignment is not None, node
    return node.assignment.identity


def frame(identity, seq, epoch=11, ack=None):
    entry = Assignment("r0", identity, None if identity is None else 90.0)
    return encode_selection(SelectionUpdate("lab", seq, 0.0, (entry,), (), epoch, ack))


def test_a_robot_takes_only_selections_that_acknowledge_a_recent_report_of_its_own():
    now = [100.0]
    node, inbox = robot(now)
    node.report((), (), np.zeros((0, 0)))
    inbox.frames += [frame("A", 1), frame("B", 2, ack=(6, 1)), frame("C", 3, ack=(5, 2))]  # none, other epoch, unsent
    assert node.poll() == [] and node.unfresh == 3 and node.assignment is None
    inbox.frames.append(frame("Mary", 1, ack=(5, 1)))
    assert [u.as_dict() for u in node.poll()] == [{"r0": "Mary"}]
    now[0] += 3.5  # the report it acknowledges is older than ack_window
    inbox.frames.append(frame("Bill", 2, ack=(5, 1)))
    assert node.poll() == [] and _identity(node) == "Mary"


def test_another_server_run_is_taken_only_if_it_heard_from_the_robot_since():
    now = [0.0]
    node, inbox = robot(now)
    node.report((), (), np.zeros((0, 0)))
    old = frame("Mary", 4, epoch=11, ack=(5, 1))  # recorded from the first server run
    inbox.frames.append(old)
    assert len(node.poll()) == 1
    now[0] += 0.5
    node.report((), (), np.zeros((0, 0)))
    inbox.frames.append(frame(None, 1, epoch=12, ack=(5, 2)))  # the restarted server heard report 2
    assert len(node.poll()) == 1 and node.assignment.identity is None
    inbox.frames += [old, old]  # replayed: acknowledges only report 1
    assert node.poll() == [] and node.assignment.identity is None


def test_a_forged_sequence_number_is_refused_or_healed_by_the_re_sends():
    now = [0.0]
    node, inbox = robot(now)
    node.report((), (), np.zeros((0, 0)))
    inbox.frames.append(frame("Mary", 7, ack=(5, 1)))
    assert len(node.poll()) == 1
    inbox.frames.append(frame("Mallory", 7 + MAX_SEQ_JUMP + 1, ack=(5, 1)))  # an implausible jump
    assert node.poll() == [] and node.assignment.identity == "Mary"
    inbox.frames.append(frame("Mallory", 7 + MAX_SEQ_JUMP, ack=(5, 1)))  # within the window: taken
    assert node.poll()[0].as_dict() == {"r0": "Mallory"}
    for _ in range(4):  # the server's re-sends of seq 7, once a second
        now[0] += 1.0
        node.report((), (), np.zeros((0, 0)))
        inbox.frames.append(frame("Mary", 7, ack=(5, node.seq)))
        taken = node.poll()
        if now[0] - 0.0 < 2.0:
            assert taken == [] and node.assignment.identity == "Mallory"
    assert node.assignment.identity == "Mary"  # resynchronised after resync_after


@pytest.mark.parametrize("kw", [dict(max_identities=0), dict(max_robots=-1), dict(max_cells=1.5)])
def test_limits_are_positive_integers(kw):
    with pytest.raises(ValueError, match=next(iter(kw))):
        SelectionServer("lab", **kw)


def test_one_forged_report_sequence_number_does_not_lock_a_robot_out():
    t = [100.0]
    srv = SelectionServer("lab", SCORE, clock=lambda: t[0], ttl=1.0, max_age=10.0)

    def honest(seq):
        return ScoreReport("lab", "r0", seq, t[0], ("r0",), ("Mary",), np.array([[95.0]]), epoch=3)

    assert srv.submit(honest(1)) == "accepted"
    forged = ScoreReport("lab", "r0", 2**64 - 1, t[0], ("r0",), ("Mallory",), np.array([[99.0]]), epoch=3)
    assert srv.submit(forged) == "out_of_order"  # a jump over MAX_SEQ_JUMP
    t[0] += 0.1
    forged = ScoreReport("lab", "r0", 1 + MAX_SEQ_JUMP, t[0], ("r0",), ("Mallory",), np.array([[99.0]]), epoch=3)
    assert srv.submit(forged) == "accepted" and srv.selection.as_dict() == {"r0": "Mallory"}
    results, sent = [], {}
    for seq in range(2, 40):  # the robot goes on with its own numbering, 10 reports a second
        t[0] += 0.1
        sent[seq] = honest(seq)
        results.append(srv.submit(sent[seq]))
    first = results.index("accepted")
    assert set(results[:first]) == {"out_of_order"} and set(results[first:]) == {"accepted"}
    assert 0.1 * (first + 1) == pytest.approx(RESYNC_AFTER, abs=0.11)  # taken again after RESYNC_AFTER
    assert srv.selection.as_dict() == {"r0": "Mary"}
    # an old frame of the robot, replayed after it fell silent (an older stamp), is no resynchronisation
    t[0] += 3.0
    assert srv.submit(sent[25]) == "out_of_order"
