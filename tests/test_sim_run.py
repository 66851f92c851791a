"""The experiment loop: real tracker, scoring, transport, server and approach on simulated cameras."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from gazesel.methods import GAZESEL as GAZESEL_METHOD
from gazesel.methods import PAPER as PAPER_METHOD
from gazesel.sim import PAPER_NOISE, Person, Scenario, paper_scenarios, run
from gazesel.sim.delay import PAPER_DELAY

from fleet_helpers import zenoh_loopback_problem

NOISE_FREE = PAPER_NOISE.with_(
    name="none", location_error=0.0, angle_error=0.0, vote_accuracy=1.0, vote_unknown=0.0, p_miss=0.0,
    false_positive_rate=0.0, pixel_jitter=0.0,
)


@pytest.fixture(scope="module")
def scenarios():
    return paper_scenarios()


@pytest.mark.parametrize("key", list("abcdef"))
def test_with_a_perfect_camera_gazesel_succeeds_in_every_scenario(scenarios, key):
    o = run(scenarios[key], seed=0, noise=NOISE_FREE, method=GAZESEL_METHOD)
    assert o.success, o
    assert o.selection == o.expected
    # the belief decision does not take a camera to be perfect (it assumes the paper's 12 deg mean
    # error), so even perfect observations of robots 16 deg apart take it 2-7 s to be sure of
    assert o.time_to_first_correct is not None and o.time_to_first_correct <= 8.0
    # the camera's delay (the method's, gazesel.sim.delay) shows each robot its people at another
    # time, so the selection may grow pair by pair; it never holds a wrong pair
    tr = o.trace
    assert tr is not None and tr.intent is not None
    assert o.flicker == 0 and 1 <= o.selection_changes <= scenarios[key].n_robots
    assert np.all((tr.selection == -1) | (tr.selection == tr.intent))
    for d in o.final_distances:
        if d is not None:  # selected robots end at the stopping distance (0.35 m + a frame's travel)
            assert 0.30 <= d <= 0.40
    # robots nobody looks at did not move
    for i, name in enumerate(scenarios[key].robot_names):
        if o.expected[name] is None:
            assert np.allclose(tr.robots[-1, i], scenarios[key].robots[i])


def test_robots_that_cannot_see_their_person_turn_to_the_position_the_fleet_reports(scenarios):
    """d: robot_2 is turned away (yaw -90 deg) and is selected by Bill, whom only the others see."""
    sc = scenarios["d"]
    # what the server tells robot_2, frame by frame: (t, (identity, position) or None)
    told: list[tuple[float, tuple[str | None, tuple[float, float] | None] | None]] = []

    def watch(frame):
        e = frame["server"].selection.entry("robot_2")
        told.append((frame["t"], None if e is None else (e.identity, e.position)))

    o = run(sc, seed=0, noise=NOISE_FREE, method=GAZESEL_METHOD, on_frame=watch)
    assert o.success
    # the server tells robot_2 that Bill selected it, and where he is (the mean of the positions
    # the robots that see him report), once the belief is sure of it (a few seconds)
    when = [t for t, v in told if v is not None and v[0] == "Bill"]
    early = [v for t, v in told if v is not None and v[0] == "Bill"]
    assert when and when[0] <= 8.0 and early[0][1] is not None
    bill = sc.people_positions(0.0)[list(sc.identities).index("Bill")]
    assert math.dist(early[0][1], bill) < 0.05
    # it first turned toward Bill (Eq 7) without seeing him, then approached
    tr = o.trace
    assert tr is not None
    assert tr.states[int(round((when[0] + 0.5) * 10))][2] in ("turning", "approaching")
    assert tr.robots[-1, 2, 2] == pytest.approx(0.0, abs=math.radians(15))  # facing Bill at the end


def test_the_papers_solve_then_reject_order_selects_the_wrong_robot_in_c(scenarios):
    """In c, Bill looks at no robot; solving first lets his sub-threshold score take robot_2
    from Andy (the totals tie), and rejecting afterwards leaves Andy on robot_1. Masking the
    sub-threshold pair before solving gives the right answer (DESIGN.md)."""
    o = run(scenarios["c"], seed=0, noise=NOISE_FREE, method=PAPER_METHOD, duration=5)
    assert not o.success
    assert o.selection == {"robot_0": "Mary", "robot_1": "Andy", "robot_2": None}
    assert o.expected == {"robot_0": "Mary", "robot_1": None, "robot_2": "Andy"}
    mask_only = PAPER_METHOD.replace(name="mask-only", server=dataclasses.replace(PAPER_METHOD.server, order="mask"))
    assert run(scenarios["c"], seed=0, noise=NOISE_FREE, method=mask_only, duration=5).selection == o.expected


def test_same_seed_same_outcome_and_seeds_differ(scenarios):
    a = run(scenarios["b"], seed=3, duration=6)
    b = run(scenarios["b"], seed=3, duration=6)
    c = run(scenarios["b"], seed=4, duration=6)
    assert a.to_dict() == b.to_dict()
    assert a.trace is not None and b.trace is not None and c.trace is not None
    assert np.array_equal(a.trace.robots, b.trace.robots)
    assert not np.array_equal(a.trace.robots, c.trace.robots)


def test_outcome_fields_and_trace_shapes(scenarios):
    o = run(scenarios["a"], seed=0, duration=3)
    assert o.trace is not None
    assert o.frames == len(o.trace.times) == 31
    assert o.trace.robots.shape == (31, 3, 3)
    assert o.trace.people.shape == (31, 3, 3)
    assert o.trace.selection.shape == (31, 3)
    assert o.duration == pytest.approx(3.0)
    d = o.to_dict()
    assert set(d) >= {"success", "selection", "expected", "time_to_first_correct", "time_to_approach", "flicker"}
    assert run(scenarios["a"], seed=0, duration=1, record=False).trace is None


def test_a_custom_scenario_with_more_robots_than_people():
    # robot_3 stands aside facing +y: it cannot see Bob, who selects it
    sc = Scenario(
        robots=[(0, 0.6, 0), (0, 0, 0), (0, -0.6, 0), (0.5, -1.2, math.pi / 2)],
        people=[Person("Ann", (1.5, 0.3), looks_at=0), Person("Bob", (1.5, -0.3), looks_at=3)],
        name="custom4",
    )
    assert sc.unseen_targets() == [(3, 1)]
    o = run(sc, seed=0, noise=NOISE_FREE)
    assert o.success, o
    assert o.expected == {"robot_0": "Ann", "robot_1": None, "robot_2": None, "robot_3": "Bob"}


def test_run_rejects_bad_arguments(scenarios):
    sc = scenarios["a"]
    with pytest.raises(TypeError, match="scenario"):
        run("a")  # type: ignore[arg-type]  # the wrong type is the point of the test
    with pytest.raises(ValueError, match="seed"):
        run(sc, seed=-1)
    with pytest.raises(ValueError, match="fps"):
        run(sc, fps=0)
    with pytest.raises(ValueError, match="transport"):
        run(sc, transport="udp")
    with pytest.raises(ValueError, match="method"):
        run(sc, method="best")
    with pytest.raises(ValueError, match="noise"):
        run(sc, noise="loud")
    with pytest.raises(ValueError, match="duration"):
        run(sc, duration=-1.0)


@pytest.mark.network
def test_zenoh_on_loopback_gives_the_same_outcome_as_in_process(scenarios):
    why = zenoh_loopback_problem()
    if why:
        pytest.skip(why)
    sc = scenarios["e"]
    z = run(sc, seed=1, transport="zenoh", duration=4, timeout=5.0)
    i = run(sc, seed=1, transport="inproc", duration=4)
    assert z.to_dict() == i.to_dict()
    assert z.trace is not None and i.trace is not None
    assert np.array_equal(z.trace.robots, i.trace.robots)


def test_the_papers_count_for_a_single_robot():
    from gazesel.sim.run import _robot_ok

    people = np.array([[1.6, 0.0], [1.6, 0.45]])
    start = np.array([0.0, 0.0, 0.0])
    reach, facing = 0.6, math.radians(30)
    # selected: near the person and facing them
    assert _robot_ok(np.array([1.25, 0.0, 0.0]), start, people[0], people, reach, facing)
    assert not _robot_ok(np.array([1.25, 0.0, math.pi / 2]), start, people[0], people, reach, facing)  # not facing
    assert not _robot_ok(np.array([0.9, 0.0, 0.0]), start, people[0], people, reach, facing)  # too far
    # nobody looks at it: twitching a little is not approaching; half-way is
    assert _robot_ok(np.array([0.3, 0.0, 0.0]), start, None, people, reach, facing)
    assert not _robot_ok(np.array([0.85, 0.0, 0.0]), start, None, people, reach, facing)
    assert not _robot_ok(np.array([1.2, 0.4, 0.0]), start, None, people, reach, facing)


def _random_scenario(rng: np.random.Generator, k: int) -> Scenario:
    """3-6 robots and people in a row, some robots turned away, random gaze targets."""
    n_r, n_p = int(rng.integers(3, 7)), int(rng.integers(3, 7))
    robots = []
    for i in range(n_r):
        yaw = float(rng.choice([math.pi / 2, -math.pi / 2, math.pi])) if rng.random() < 0.3 else 0.0
        robots.append((0.0, 0.6 * (i - (n_r - 1) / 2), yaw))
    targets = [int(x) for x in rng.permutation(n_r)[: min(n_r, n_p)]]
    people = []
    for j in range(n_p):
        y = 0.6 * (j - (n_p - 1) / 2)
        if j < len(targets) and rng.random() < 0.8:
            people.append(Person(f"p{j}", (1.7, y), looks_at=targets[j]))
        else:
            people.append(Person(f"p{j}", (1.7, y), heading=float(rng.uniform(-1, 1))))
    return Scenario(robots=robots, people=people, name=f"random{k}", detection_range=2.5, duration=15)


@pytest.mark.parametrize("k", range(1, 5))
def test_random_scenarios_with_a_perfect_camera_succeed_including_unseen_selectors(k):
    sc = _random_scenario(np.random.default_rng(100 + k), k)
    o = run(sc, seed=k, noise=NOISE_FREE)
    # the belief decision takes the paper's 12 deg error for granted, even from a perfect camera:
    # it never selects a wrong pair, and a robot whose person sees another robot within 15 deg of
    # it (here p3 in random3: robot_0 and robot_1 10 deg apart) may stay undecided; every other
    # robot is served (flicker is not asserted: a robot turning at full rate moves faces across
    # the image faster than the tracker's search area, so tracks restart while it turns)
    tr = o.trace
    assert tr is not None and tr.intent is not None and sc.robot_names is not None
    for k_frame in range(len(tr.times)):
        for i, chosen in enumerate(tr.selection[k_frame]):
            assert chosen < 0 or chosen == tr.intent[k_frame][i], (tr.times[k_frame], i, chosen)
    starts = np.array(sc.robots, dtype=float)
    for i, name in enumerate(sc.robot_names):
        person = o.expected[name]
        if person is None:
            continue
        p = np.array(sc.people_positions(0.0)[list(sc.identities).index(person)])
        bearing = [math.atan2(starts[r, 1] - p[1], starts[r, 0] - p[0]) for r in range(len(starts))]
        gap = min(abs(math.remainder(bearing[r] - bearing[i], math.tau)) for r in range(len(starts)) if r != i)
        if gap >= math.radians(15.0):
            assert o.robot_ok[i], (name, person, math.degrees(gap), o)
    assert o.time_to_first_correct is not None and o.time_to_first_correct <= 8.0 or not o.success


def test_robots_can_be_made_to_collide():
    # b with swapped targets: robot_0 and robot_1 cross; with collisions they bump and stop
    base = paper_scenarios()["a"]
    people = [Person("Mary", base.people[0].position, looks_at=1), Person("Andy", base.people[1].position, looks_at=0)]
    sc = Scenario(robots=base.robots, people=people, name="cross")
    free = run(sc, seed=0, noise=NOISE_FREE, record=False)
    bumped = run(sc, seed=0, noise=NOISE_FREE, record=False, robot_collisions=True)
    assert free.success
    assert not bumped.success


def test_a_selection_is_lost_when_the_only_robot_that_sees_the_person_turns_away():
    """The paper's failure mode (V): p0 is seen only by robot_0; when robot_0 turns to approach
    its own person, nobody sees p0 any more, and robot_5, selected by p0 from 3.4 m away,
    loses its selection and stops."""
    sc = _random_scenario(np.random.default_rng(100), 0)
    assert sc.visibility()[:, 0].tolist() == [True, False, False, False, False, False]
    o = run(sc, seed=0, noise=NOISE_FREE, method=PAPER_METHOD)  # the paper's server: selected at once
    assert not o.success
    # it was selected at first: once found (the paper's camera delay) and confirmed (5 frames at 10 fps)
    first = max(PAPER_DELAY.found_s) + PAPER_METHOD.tracker.confirm_after / 10.0 + 0.2
    assert o.delay == "paper" and o.time_to_first_correct is not None and o.time_to_first_correct <= first
    assert o.selection["robot_5"] is None and o.expected["robot_5"] == "p0"
    assert [ok for ok in o.robot_ok] == [True, True, True, True, True, False]
    assert o.trace is not None
    final = o.trace.robots[-1]
    assert not sc.visibility(final)[:, 0].any()  # nobody sees p0 at the end


def test_on_server_gets_the_trials_server_once_before_any_report():
    seen = []

    def on_server(server):
        seen.append((server, server.counters.received))

    o = run(paper_scenarios()["a"], seed=1, method=GAZESEL_METHOD, duration=1.0, on_server=on_server,
            on_frame=lambda info: seen.append(info["server"]))
    assert o.frames > 0
    (server, received), *frames = seen
    assert received == 0 and frames and all(s is server for s in frames)
