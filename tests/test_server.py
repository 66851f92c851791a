"""SelectionServer: the paper's Tables III-V, a reference implementation, admission rules,
expiry, liveliness, hysteresis, ServerConfig; ReportGate, ServerNode and RobotNode on the
in-process bus. The helper ``server()`` is memory-less (hysteresis 0, as the references are)
unless a test asks for hysteresis."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gazesel.assign import DEFAULT_THRESHOLD, select
from gazesel.fleet.messages import ScoreReport, SelectionUpdate, encode_report
from gazesel.fleet.nodes import ReportGate, RobotNode, ServerNode
from gazesel.fleet.report_files import JsonReport, combine_reports
from gazesel.fleet.server import REJECT_REASONS, SelectionServer, ServerConfig
from gazesel.fleet.transport import InProcessBus
from gazesel.scoring import aggregate

from paper_reference import IDENTITIES, ROBOTS, TABLE_III, TABLE_IV, TABLE_V

SCORE = ServerConfig(decision="score")  # the score decision, whose mechanics these tests pin (belief: test_belief)

SECRET = b"a-shared-secret-for-the-tests"


class Clock:
    def __init__(self, t: float = 1000.0) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


def report(robot, scores, seq=1, stamp=1000.0, robots=ROBOTS, identities=IDENTITIES, fleet="lab", epoch=1):
    return ScoreReport(fleet, robot, seq, stamp, tuple(robots), tuple(identities), scores, epoch=epoch)


def server(clock=None, order="mask", threshold=DEFAULT_THRESHOLD, hysteresis=0.0, **kw):
    return SelectionServer("lab", ServerConfig(order, threshold, hysteresis, decision="score"), clock=clock or Clock(),
                           **kw)


# ---------------------------------------------------------------------------- the paper


@pytest.mark.parametrize("config", [SCORE, ServerConfig(order="paper", hysteresis=0.0, decision="score")],
                         ids=["gazesel", "paper"])
@pytest.mark.parametrize("order", list(itertools.permutations(ROBOTS)))
def test_table_iii_gives_table_iv_and_table_v_in_any_arrival_order(order, config):
    srv = SelectionServer("lab", config, clock=Clock())
    for r in order:
        assert srv.submit(report(r, TABLE_III[r])) == "accepted"
    robots, identities, mean = srv.aggregated()
    assert robots == ROBOTS
    cols = [identities.index(h) for h in IDENTITIES]
    np.testing.assert_array_equal(np.round(mean[:, cols]), TABLE_IV)  # the paper rounds 70.5 etc.
    assert mean[0, cols[0]] == 94.0 and mean[1, cols[2]] == 89.0 and mean[2, cols[1]] == 92.0
    sel = srv.selection
    assert {h: r for r, h in sel.as_dict().items()} == TABLE_V
    assert sel.alive == tuple(ROBOTS) and sel.seq >= 1


def test_server_mean_equals_the_foundation_aggregate_exactly():
    srv = server()
    for r in ROBOTS:
        srv.submit(report(r, TABLE_III[r]))
    robots, identities, mean = srv.aggregated()
    stack = np.array([TABLE_III[r] for r in ROBOTS], dtype=float)
    ref = aggregate(stack)
    cols = [identities.index(h) for h in IDENTITIES]
    np.testing.assert_array_equal(mean[:, cols], ref)


# ---------------------------------------------------------------------------- reference


def reference(reports: dict[str, ScoreReport], threshold, order):
    jr = [JsonReport(r.robot, r.robots, r.identities, np.array(r.scores)) for r in reports.values()]
    robots, identities, stack = combine_reports(jr)
    agg = aggregate(stack)
    alive = sorted(reports)
    hs = sorted(identities)
    rows = [robots.index(r) if r in robots else None for r in alive]
    mat = np.full((len(alive), len(hs)), -1.0)
    for i, ri in enumerate(rows):
        if ri is not None:
            mat[i] = agg[ri, [identities.index(h) for h in hs]]
    return mat, alive, hs, select(mat, threshold, order, robots=alive, identities=hs).as_dict()


pool_r = [f"r{i}" for i in range(5)]
pool_h = ["Ann", "Bo", "Cy", "Di", "Ed", "Flo"]


@st.composite
def report_streams(draw):
    n = draw(st.integers(1, 12))
    out = []
    for _ in range(n):
        sender = draw(st.sampled_from(pool_r[:4]))
        robots = draw(st.lists(st.sampled_from(pool_r), min_size=0, max_size=5, unique=True))
        ids = draw(st.lists(st.sampled_from(pool_h), min_size=0, max_size=6, unique=True))
        vals = draw(st.lists(st.integers(-1, 100), min_size=len(robots) * len(ids), max_size=len(robots) * len(ids)))
        out.append((sender, robots, ids, np.array(vals, dtype=float).reshape(len(robots), len(ids))))
    return out


@settings(max_examples=150)
@given(stream=report_streams(), threshold=st.integers(0, 100), order=st.sampled_from(["mask", "paper"]),
       exact_cells=st.sampled_from([0, 50_000]))
def test_selection_equals_the_reference_after_every_report(stream, threshold, order, exact_cells):
    """Integer scores keep every sum exact, so the incremental path must agree bit for bit."""
    srv = server(threshold=threshold, order=order, exact_cells=exact_cells)
    latest: dict[str, ScoreReport] = {}
    seqs = dict.fromkeys(pool_r, 0)
    for sender, robots, ids, scores in stream:
        seqs[sender] += 1
        rep = report(sender, scores, seq=seqs[sender], robots=robots, identities=ids)
        assert srv.submit(rep) == "accepted"
        latest[sender] = rep
        mat, alive, hs, expected = reference(latest, threshold, order)
        got_r, got_h, got = srv.aggregated()
        assert got_r == alive and set(hs) <= set(got_h)
        keep = [got_h.index(h) for h in hs]
        np.testing.assert_array_equal(got[:, keep], mat)
        others = [j for j, h in enumerate(got_h) if h not in hs]  # identities of replaced reports
        assert np.all(got[:, others] == -1.0)
        assert srv.selection.as_dict() == expected
        assert srv.selection.alive == tuple(alive)
        # the server builds its updates without re-validating: they must pass validation
        assert SelectionUpdate.from_dict(srv.selection.to_dict()) == srv.selection


@settings(max_examples=40)
@given(seed=st.integers(0, 2**32 - 1))
def test_incremental_sums_with_real_scores_stay_within_rounding_of_the_reference(seed):
    rng = np.random.default_rng(seed)
    srv = server(exact_cells=0, resync_every=10**9)
    latest = {}
    for k in range(60):
        sender = f"r{rng.integers(0, 4)}"
        scores = np.where(rng.random((4, 5)) < 0.3, -1.0, rng.uniform(0, 100, (4, 5)))
        rep = report(sender, scores, seq=k + 1, robots=[f"r{i}" for i in range(4)],
                     identities=[f"h{j}" for j in range(5)])
        srv.submit(rep)
        latest[sender] = rep
    mat, alive, hs, _ = reference(latest, 60.0, "mask")
    _, got_h, got = srv.aggregated()
    np.testing.assert_allclose(got[:, [got_h.index(h) for h in hs]], mat, rtol=0, atol=1e-9)


# ---------------------------------------------------------------------------- admission


def test_stale_future_duplicate_out_of_order_and_restarts():
    clock = Clock(1000.0)
    srv = server(clock, ttl=1.0)
    s = TABLE_III["robot_0"]
    assert srv.submit(report("robot_0", s, seq=5, stamp=1000.0)) == "accepted"
    assert srv.submit(report("robot_0", s, seq=5, stamp=1000.0)) == "duplicate"
    assert srv.submit(report("robot_0", s, seq=4, stamp=1000.0)) == "out_of_order"
    assert srv.submit(report("robot_0", s, seq=6, stamp=998.9)) == "stale"
    assert srv.submit(report("robot_0", s, seq=6, stamp=1001.1)) == "future"
    assert srv.submit(report("robot_0", s, seq=6, stamp=999.0)) == "accepted"  # exactly max_age old: still fine
    # the robot restarts: a new epoch with seq 1 is a new run, not a replay ...
    assert srv.submit(report("robot_0", s, seq=1, stamp=1000.0, epoch=2)) == "accepted"
    # ... but a late frame of the old run is out of order
    assert srv.submit(report("robot_0", s, seq=7, stamp=999.5, epoch=1)) == "out_of_order"
    assert srv.submit(report("robot_0", s, seq=2, fleet="other", epoch=2)) == "wrong_fleet"
    c = srv.counters
    assert c.received == 9 and c.accepted == 3
    assert {k: v for k, v in c.rejected.items() if v} == {
        "duplicate": 1, "out_of_order": 2, "stale": 1, "future": 1, "wrong_fleet": 1}
    assert set(c.rejected) == set(REJECT_REASONS)


def test_max_age_inf_accepts_unsynchronised_clocks():
    srv = server(Clock(1000.0), max_age=math.inf)
    assert srv.submit(report("robot_0", TABLE_III["robot_0"], stamp=5.0)) == "accepted"


def test_frames_are_decoded_authenticated_and_matched_to_the_key():
    srv = server()
    gate = ReportGate(srv, secret=SECRET)
    rep = report("robot_1", TABLE_III["robot_1"])
    assert gate.receive(encode_report(rep)) == "unauthenticated"
    assert gate.receive(encode_report(rep, b"the-wrong-secret-16b")) == "unauthenticated"
    assert gate.receive(b"\x00garbage") == "malformed"
    assert gate.receive(b"x" * (gate.max_bytes + 1)) == "oversized"
    assert gate.receive(encode_report(rep, SECRET), robot="robot_0") == "wrong_robot"
    assert srv.selection.seq == 0 and srv.counters.received == 5  # nothing got through, all counted
    assert gate.receive(encode_report(rep, SECRET), robot="robot_1") == "accepted"
    assert srv.selection.as_dict() == {"robot_1": "Bill"}
    rej = srv.counters.rejected
    assert (rej["unauthenticated"], rej["malformed"], rej["oversized"], rej["wrong_robot"]) == (2, 1, 1, 1)


# ---------------------------------------------------------------------------- liveness


def test_reports_expire_after_the_ttl():
    clock = Clock(1000.0)
    srv = server(clock, ttl=1.0)
    for r in ROBOTS:
        srv.submit(report(r, TABLE_III[r]))
    assert len(srv.selection.as_dict()) == 3
    clock.t = 1001.0  # exactly the TTL: still alive
    assert srv.tick() is None and srv.alive() == tuple(ROBOTS)
    srv.submit(report("robot_1", TABLE_III["robot_1"], seq=2, stamp=1001.0))
    clock.t = 1001.0 + 1e-6
    upd = srv.tick()
    assert upd is not None and upd.alive == ("robot_1",)
    assert upd.as_dict() == {"robot_1": "Bill"}  # robot_1 alone: its own scores only
    assert srv.counters.expired == 2


def test_a_robot_that_is_not_alive_is_never_selected_even_when_others_score_it():
    srv = server()
    # robot_2 never reports; robots 0 and 1 still score Andy looking at robot_2 at 90+
    srv.submit(report("robot_0", TABLE_III["robot_0"]))
    srv.submit(report("robot_1", TABLE_III["robot_1"]))
    sel = srv.selection
    assert "robot_2" not in sel.as_dict() and "robot_2" not in sel.alive
    assert sel.as_dict() == {"robot_0": "Mary", "robot_1": "Bill"}


def test_liveliness_tokens_gate_the_live_robots():
    clock = Clock()
    srv = server(clock, liveliness=True)
    srv.set_alive("robot_2", True)  # the server follows tokens from the first one on
    srv.submit(report("robot_0", TABLE_III["robot_0"]))
    assert srv.selection.seq == 0 and srv.alive() == ()  # a report before its token counts for nothing
    upd = srv.set_alive("robot_0", True)
    assert upd is not None and upd.as_dict() == {"robot_0": "Mary"}
    srv.set_alive("robot_1", True)
    srv.submit(report("robot_1", TABLE_III["robot_1"]))
    assert srv.selection.as_dict() == {"robot_0": "Mary", "robot_1": "Bill"}
    upd = srv.set_alive("robot_1", False)  # link lost: dropped at once, well before the TTL
    assert upd is not None and upd.alive == ("robot_0",) and upd.as_dict() == {"robot_0": "Mary"}
    assert srv.set_alive("robot_1", False) is None
    # its report is gone: the token coming back is not enough, it must report again
    srv.set_alive("robot_1", True)
    assert srv.alive() == ("robot_0",)


def test_a_server_that_has_seen_no_token_counts_every_fresh_report():
    """liveliness=True is the default of SelectionServer() and of Method.build_server(): fed by
    hand (no token ever), every fresh report counts; the first token turns the tokens on, and
    the reports stored until then wait for their robots' tokens."""
    clock = Clock()
    srv = server(clock)
    assert srv.liveliness is True
    srv.submit(report("robot_0", TABLE_III["robot_0"]))
    srv.submit(report("robot_1", TABLE_III["robot_1"]))
    assert srv.selection.as_dict() == {"robot_0": "Mary", "robot_1": "Bill"}
    upd = srv.set_alive("robot_1", True)  # the first token: robot_0 has none
    assert upd is not None and upd.alive == ("robot_1",) and srv.alive() == ("robot_1",)
    robots, _, _ = srv.aggregated()
    assert robots == ["robot_1"]
    upd = srv.set_alive("robot_0", True)  # its stored report counts again
    assert upd is not None and upd.as_dict() == {"robot_0": "Mary", "robot_1": "Bill"}
    off = server(clock, liveliness=False)  # liveliness off: tokens never gate the reports
    off.set_alive("robot_1", True)
    off.submit(report("robot_0", TABLE_III["robot_0"]))
    assert off.alive() == ("robot_0",)


# ---------------------------------------------------------------------------- options


def test_hysteresis_holds_a_selection_until_a_challenger_clearly_wins():
    two = ["a", "b"]

    def run(h):
        clock = Clock()
        srv = server(clock, hysteresis=h, threshold=50)
        seq = itertools.count(1)
        picks = []
        for sa, sb in [(80, 70), (74, 76), (72, 78), (70, 81), (56, 45), (45, 40)]:
            k = next(seq)
            srv.submit(report("b", np.zeros((0, 0)), seq=k, robots=[], identities=[]))  # b is alive
            srv.submit(report("a", [[sa], [sb]], seq=k, robots=two, identities=["Ann"]))
            picks.append(srv.selection.as_dict().get("a", "-") + srv.selection.as_dict().get("b", "-"))
        return picks

    assert run(0.0) == ["Ann-", "-Ann", "-Ann", "-Ann", "Ann-", "--"]
    # with 10 points: b must beat a by more than 10; a stays selected down to 50 - 10 = 40
    assert run(10.0) == ["Ann-", "Ann-", "Ann-", "-Ann", "Ann-", "Ann-"]


@pytest.mark.parametrize(
    "kw, words",
    [(dict(ttl=0), "ttl: expected a positive number of seconds \\(inf allowed\\), got 0"), (dict(ttl=-1), "ttl"),
     (dict(max_age=0), "max_age"), (dict(ttl="1"), "ttl: expected a number, got str"),
     (dict(config={"hysteresis": 0}), "config: expected a ServerConfig or None, got dict"),
     (dict(max_robots=0), "max_robots: expected an integer >= 1, got 0"),
     (dict(max_cells=1.5), "max_cells: expected an integer >= 1, got 1.5"),
     (dict(compiled="yes"), "compiled: expected None, True or False, got 'yes'")],
)
def test_bad_settings_are_named(kw, words):
    with pytest.raises((ValueError, TypeError), match=words):
        SelectionServer("lab", **kw)


@pytest.mark.parametrize(
    "kw, words",
    [(dict(threshold=101), r"threshold: expected score points in \[0, 100\], got 101"),
     (dict(threshold=-1), r"threshold: expected score points in \[0, 100\], got -1"),
     (dict(threshold=math.nan), r"threshold: expected score points in \[0, 100\], got nan"),
     (dict(threshold="80"), r"threshold: expected score points in \[0, 100\], got str '80'"),
     (dict(hysteresis=-1), r"hysteresis: expected score points in \[0, 100\], got -1"),
     (dict(hysteresis=True), r"hysteresis: expected score points in \[0, 100\], got bool True"),
     (dict(order="x"), r"order: expected one of \('mask', 'paper'\), got 'x'")],
)
def test_a_bad_server_config_is_named(kw, words):
    with pytest.raises((ValueError, TypeError), match=words):
        ServerConfig(**kw, decision="score")


def test_the_server_config_defaults_are_gazesels_method_and_frozen():
    c = ServerConfig(decision="score")
    assert (c.order, c.threshold, c.hysteresis) == ("mask", DEFAULT_THRESHOLD, 10.0)
    assert ServerConfig(threshold=50).threshold == 50.0 and type(ServerConfig(threshold=50).threshold) is float
    srv = SelectionServer("lab", SCORE)
    assert srv.config == c and (srv.order, srv.threshold, srv.hysteresis) == ("mask", DEFAULT_THRESHOLD, 10.0)
    with pytest.raises(AttributeError):
        c.hysteresis = 0.0  # type: ignore[misc]  # assigning to a frozen config is what is tested
    with pytest.raises(AttributeError):
        srv.threshold = 50.0  # type: ignore[misc]  # a read-only property: assigning it is what is tested
    with pytest.raises(AttributeError):
        srv.config = ServerConfig(hysteresis=0.0, decision="score")  # type: ignore[misc]  # a read-only property: assigning it is what is tested


@pytest.mark.parametrize("kw, words", [(dict(secret=b"short"), "secret: expected at least 16 bytes, got 5"),
                                       (dict(max_bytes=0), "max_bytes: expected an integer >= 1, got 0")])
def test_bad_gate_settings_are_named(kw, words):
    with pytest.raises((ValueError, TypeError), match=words):
        ReportGate(server(), **kw)
    with pytest.raises((ValueError, TypeError), match=words):
        ServerNode(server(), InProcessBus().server("lab"), **kw)
    with pytest.raises(TypeError, match="server: expected a SelectionServer, got str"):
        ReportGate("lab")  # type: ignore[arg-type]  # the wrong type is the point of the test


def test_counters_record_compute_time_and_the_input_is_not_mutated():
    srv = server()
    s = np.array(TABLE_III["robot_1"], dtype=float)
    before = s.copy()
    srv.submit(report("robot_1", s))
    np.testing.assert_array_equal(s, before)
    c = srv.counters.as_dict()
    assert c["computes"] >= 1 and 0 < c["compute_max_ms"] < 1000 and c["updates"] == 1


# ---------------------------------------------------------------------------- nodes on the in-process bus


def run_fleet(epoch: int = 7):
    clock = Clock()
    bus = InProcessBus()
    srv = SelectionServer("lab", SCORE, clock=clock, liveliness=True, epoch=epoch)
    node = ServerNode(srv, bus.server("lab"))
    node.open()
    robots = {r: RobotNode(r, bus.robot("lab", r), fleet="lab", clock=clock, epoch=i) for i, r in enumerate(ROBOTS)}
    for n in robots.values():
        n.open()
    updates = []
    for r, n in robots.items():
        n.report(ROBOTS, IDENTITIES, TABLE_III[r])
        updates += node.step(0)
    return clock, bus, srv, node, robots, updates


def test_robots_receive_their_own_entry_of_table_v():
    _clock, _bus, srv, _node, robots, updates = run_fleet()
    assert {h: r for r, h in srv.selection.as_dict().items()} == TABLE_V
    for r, n in robots.items():
        msgs = n.poll()
        assert msgs and all(len(m.entries) == 1 and m.entries[0].robot == r for m in msgs)
        assert n.assignment.identity == {v: k for k, v in TABLE_V.items()}[r]
    assert [u.seq for u in updates] == list(range(1, len(updates) + 1))


def test_the_in_process_fleet_is_deterministic():
    a = [u.to_dict() for u in run_fleet()[5]]
    b = [u.to_dict() for u in run_fleet()[5]]
    assert a == b


def test_a_robot_that_leaves_is_told_and_the_rest_are_reassigned():
    clock, _bus, srv, node, robots, _ = run_fleet()
    for n in robots.values():
        n.poll()
    robots["robot_2"].close()
    (upd,) = node.step(0)
    assert upd.alive == ("robot_0", "robot_1") and "robot_2" not in upd.as_dict()
    assert robots["robot_0"].poll() == []  # unchanged: nothing sent
    # a heartbeat brings robot_0 up to the current seq; repeating it again changes nothing
    clock.t += 1.0  # the republish period
    robots["robot_0"].report(ROBOTS, IDENTITIES, TABLE_III["robot_0"])  # keep them alive past the TTL
    robots["robot_1"].report(ROBOTS, IDENTITIES, TABLE_III["robot_1"])
    assert node.step(0) == []
    (msg,) = robots["robot_0"].poll()
    assert msg.seq == upd.seq and msg.entries[0].identity == "Mary"
    assert node.step(0) == []
    assert robots["robot_0"].poll() == [] and robots["robot_0"].assignment.identity == "Mary"


def test_a_restarted_server_is_followed_by_the_robots():
    clock, bus, srv, node, robots, _ = run_fleet(epoch=7)
    for n in robots.values():
        n.poll()
    node.close()
    srv2 = SelectionServer("lab", SCORE, clock=clock, liveliness=True, epoch=8)
    node2 = ServerNode(srv2, bus.server("lab"))
    node2.open()  # learns the live robots from the tokens (history)
    for r, n in robots.items():
        n.report(ROBOTS, IDENTITIES, TABLE_III[r])
    node2.step(0)
    for n in robots.values():
        msgs = n.poll()
        assert msgs and msgs[-1].epoch == 8  # seq restarted at 1 under a new epoch and was taken
    assert {h: r for r, h in srv2.selection.as_dict().items()} == TABLE_V


def test_signed_fleet_and_an_unsigned_intruder():
    clock = Clock()
    bus = InProcessBus()
    srv = SelectionServer("lab", SCORE, clock=clock, liveliness=True)
    node = ServerNode(srv, bus.server("lab"), secret=SECRET)
    node.open()
    good = RobotNode("robot_1", bus.robot("lab", "robot_1"), fleet="lab", clock=clock, secret=SECRET)
    bad = RobotNode("robot_0", bus.robot("lab", "robot_0"), fleet="lab", clock=clock)
    good.open()
    bad.open()
    bad.report(ROBOTS, IDENTITIES, TABLE_III["robot_0"])
    good.report(ROBOTS, IDENTITIES, TABLE_III["robot_1"])
    node.step(0)
    assert srv.selection.as_dict() == {"robot_1": "Bill"}
    assert srv.counters.rejected["unauthenticated"] == 1
    assert good.poll()[-1].entries[0].identity == "Bill"
    assert bad.poll() == []  # not alive at the server: it is told nothing
    # and a signed robot ignores selections that the server did not sign
    from gazesel.fleet.messages import Assignment, SelectionUpdate, encode_selection

    forged = SelectionUpdate("lab", 99, clock.t, (Assignment("robot_1", "Mallory", 99.0),), (), srv.epoch)
    node.endpoint.publish_selection("robot_1", encode_selection(forged))
    assert good.poll() == [] and good.rejected == 1
    assert good.assignment is not None and good.assignment.identity == "Bill"


def test_deferred_reports_are_computed_once_per_burst():
    srv = server()
    for r in ROBOTS:
        assert srv.submit(report(r, TABLE_III[r]), defer=True) == "accepted"
    assert srv.selection.seq == 0 and srv.counters.computes == 0
    upd = srv.flush()
    assert upd is not None and {h: r for r, h in upd.as_dict().items()} == TABLE_V
    assert srv.counters.computes == 1 and srv.flush() is None


def test_under_overload_only_the_newest_frame_of_each_robot_is_read():
    clock = Clock()
    bus = InProcessBus()
    srv = SelectionServer("lab", SCORE, clock=clock, liveliness=True)
    node = ServerNode(srv, bus.server("lab"), shed_above=4)
    node.open()
    robots = {r: RobotNode(r, bus.robot("lab", r), fleet="lab", clock=clock) for r in ROBOTS}
    for n in robots.values():
        n.open()
    for _ in range(3):  # 9 frames waiting > 4: the first two of each robot are skipped unread
        for r, n in robots.items():
            n.report(ROBOTS, IDENTITIES, TABLE_III[r])
    node.step(0)
    c = srv.counters
    assert (c.received, c.accepted, c.superseded) == (9, 3, 6)
    assert {h: r for r, h in srv.selection.as_dict().items()} == TABLE_V
    for _ in range(1):  # under the limit, every frame is read
        for r, n in robots.items():
            n.report(ROBOTS, IDENTITIES, TABLE_III[r])
    node.step(0)
    assert (c.received, c.accepted, c.superseded) == (12, 6, 6)


def test_sequence_state_of_long_gone_robots_is_forgotten_without_reopening_replays():
    clock = Clock(1000.0)
    srv = server(clock, ttl=1.0)  # max_age = ttl
    for k in range(50):
        srv.submit(report(f"ghost{k}", [[50.0]], robots=["robot_0"], identities=["Mary"]))
    clock.t = 1003.0
    srv.tick()
    assert srv._last == {} and srv.alive() == ()
    # a replayed frame of a forgotten robot is still refused: it is stale
    assert srv.submit(report("ghost1", [[50.0]], robots=["robot_0"], identities=["Mary"])) == "stale"


def test_public_handle_and_tokens_for_lock_step_callers():
    clock = Clock()
    bus = InProcessBus()
    srv = SelectionServer("lab", SCORE, clock=clock, liveliness=True)
    node = ServerNode(srv, bus.server("lab"))
    node.open()
    r = RobotNode("robot_0", bus.robot("lab", "robot_0"), fleet="lab", clock=clock)
    r.open()
    r.report(ROBOTS, IDENTITIES, TABLE_III["robot_0"])
    while (ev := node.endpoint.recv(0)) is not None:
        node.handle(ev)
    assert srv.tokens == frozenset({"robot_0"}) and srv.counters.accepted == 1
    assert srv.selection.seq == 0  # deferred until the node steps
    (upd,) = node.step(0)
    assert upd.as_dict() == {"robot_0": "Mary"}


def test_gazesel_serve_flags_default_to_the_methods_server_config():
    from gazesel.cli import build_parser
    from gazesel.cli.serve_cmd import effective_method
    from gazesel.methods import PAPER

    args = build_parser().parse_args(["serve"])
    assert effective_method(args).server == ServerConfig()
    args = build_parser().parse_args(["serve", "--order", "paper", "--hysteresis", "0", "--decision", "score"])
    assert effective_method(args).server == ServerConfig(order="paper", hysteresis=0.0, decision="score")
    args = build_parser().parse_args(["serve", "--level", "0.99"])
    assert effective_method(args).server == ServerConfig(level=0.99)
    args = build_parser().parse_args(["serve", "--method", "paper", "--threshold", "70"])
    assert effective_method(args).server == ServerConfig(order="paper", threshold=70.0, hysteresis=0.0,
                                                         decision="score")
    assert effective_method(build_parser().parse_args(["serve", "--method", "paper"])).server == PAPER.server


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_a_non_finite_now_is_refused_by_name_and_admits_nothing(bad):
    srv = server()
    with pytest.raises(ValueError, match="^now: expected a finite"):
        srv.submit(report("robot_0", TABLE_III["robot_0"]), now=bad)
    gate = ReportGate(srv)
    with pytest.raises(ValueError, match="^now: expected a finite"):
        gate.receive(encode_report(report("robot_0", TABLE_III["robot_0"])), now=bad)
    assert srv.counters.accepted == 0 and srv.aggregated(1000.0)[0] == []
    clock = Clock(bad)
    with pytest.raises(ValueError, match="clock"):
        server(clock).submit(report("robot_0", TABLE_III["robot_0"]))
