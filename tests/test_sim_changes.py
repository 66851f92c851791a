"""Time in the scenario: a person's gaze changes (GazeChange), the intent over time, and the
measures over time (count_flicker, switch_latency, Outcome.switch_latency)."""

from __future__ import annotations

import dataclasses
import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from gazesel.methods import GAZESEL as GAZESEL_METHOD
from gazesel.methods import PAPER as PAPER_METHOD
from gazesel.sim import PAPER_NOISE, GazeChange, Person, Scenario, count_flicker, paper_scenarios, run, switch_latency
from gazesel.sim.world import (
    NOT_LOOKING_OFFSET,
    change_of_target,
    glance_away,
    late_look,
    swap_targets,
    with_gaze_changes,
)

NOISE_FREE = PAPER_NOISE.with_(
    name="none", location_error=0.0, angle_error=0.0, vote_accuracy=1.0, vote_unknown=0.0, p_miss=0.0,
    false_positive_rate=0.0, pixel_jitter=0.0,
)
ROBOTS = [(0.0, 0.45, 0.0), (0.0, 0.0, 0.0), (0.0, -0.45, 0.0)]


# ------------------------------------------------------------------ validation


@pytest.mark.parametrize("at", [-1.0, -1e-9, math.nan, math.inf, -math.inf, "1", None])
def test_a_change_needs_a_finite_time_at_or_after_zero(at):
    with pytest.raises(ValueError, match=r"GazeChange\.at: expected a finite time >= 0 \(seconds\), got"):
        GazeChange(at, looks_at=0)


def test_a_change_needs_exactly_one_target():
    with pytest.raises(ValueError, match="exactly one of looks_at .* or heading .*got both"):
        GazeChange(1.0, looks_at=0, heading=0.5)
    with pytest.raises(ValueError, match="exactly one of looks_at .* or heading .*got neither"):
        GazeChange(1.0)
    with pytest.raises(ValueError, match=r"GazeChange\.looks_at: expected a robot index >= 0 or None, got -1"):
        GazeChange(1.0, looks_at=-1)
    with pytest.raises(TypeError, match=r"GazeChange\.looks_at"):
        GazeChange(1.0, looks_at=1.5)  # type: ignore[arg-type]  # the wrong type is the point of the test
    with pytest.raises(ValueError, match=r"GazeChange\.heading: expected a finite number"):
        GazeChange(1.0, heading=math.nan)
    c = GazeChange(2, heading=3 * math.pi)
    assert c.at == 2.0 and isinstance(c.at, float)
    assert c.heading == pytest.approx(math.pi)  # wrapped as Person's heading
    with pytest.raises(dataclasses.FrozenInstanceError):
        c.at = 3.0  # type: ignore[misc]  # frozen is the point of the test


def test_changes_must_strictly_increase_after_zero():
    with pytest.raises(ValueError, match=r"Mary: changes\[1\]\.at: expected a time after Mary: changes\[0\]\.at "
                                         r"= 2\.0 s \(strictly increasing\), got 1\.0"):
        Person("Mary", (1, 0), looks_at=0, changes=(GazeChange(2.0, looks_at=1), GazeChange(1.0, looks_at=0)))
    with pytest.raises(ValueError, match=r"Mary: changes\[1\]\.at: .*strictly increasing\), got 2\.0"):
        Person("Mary", (1, 0), looks_at=0, changes=(GazeChange(2.0, looks_at=1), GazeChange(2.0, looks_at=0)))
    with pytest.raises(ValueError, match=r"Mary: changes\[2\]\.at: expected a time after Mary: changes\[1\]\.at "
                                         r"= 3\.0"):
        Person("Mary", (1, 0), looks_at=0, changes=(GazeChange(2.0, looks_at=1), GazeChange(3.0, looks_at=0),
                                                    GazeChange(2.5, heading=0.0)))
    with pytest.raises(ValueError, match=r"Mary: changes\[0\]\.at: expected a time > 0 s .*got 0\.0"):
        Person("Mary", (1, 0), looks_at=0, changes=(GazeChange(0.0, looks_at=1),))


def test_changes_must_be_a_sequence_of_gaze_changes():
    with pytest.raises(ValueError, match=r"Mary: changes\[1\]: expected a GazeChange, got tuple \(3\.0, 1\)"):
        Person("Mary", (1, 0), looks_at=0, changes=(GazeChange(2.0, looks_at=1), (3.0, 1)))  # type: ignore[arg-type]  # the wrong type is the point
    with pytest.raises(ValueError, match=r"Mary: changes: expected a sequence of GazeChange .*got GazeChange"):
        Person("Mary", (1, 0), looks_at=0, changes=GazeChange(2.0, looks_at=1))  # type: ignore[arg-type]  # the wrong type is the point
    with pytest.raises(ValueError, match=r"Mary: changes: expected a sequence of GazeChange .*got NoneType"):
        Person("Mary", (1, 0), looks_at=0, changes=None)  # type: ignore[arg-type]  # the wrong type is the point
    p = Person("Mary", (1, 0), looks_at=0, changes=[GazeChange(2.0, looks_at=1)])
    assert p.changes == (GazeChange(2.0, looks_at=1),)  # a list becomes a tuple: the Person stays hashable
    hash(p)


def test_the_scenario_checks_the_robot_index_of_every_change():
    mary = Person("Mary", (1.6, 0.45), looks_at=0,
                  changes=(GazeChange(2.0, looks_at=1), GazeChange(3.0, looks_at=3)))
    with pytest.raises(ValueError, match=r"Mary: changes\[1\]\.looks_at: expected a robot index in \[0, 2\], got 3"):
        Scenario(robots=ROBOTS, people=[mary])
    Scenario(robots=ROBOTS + [(0.0, -0.9, 0.0)], people=[mary])  # four robots: fine


def test_no_two_people_look_at_one_robot_at_any_time():
    mary = Person("Mary", (1.6, 0.45), looks_at=0, changes=(GazeChange(2.0, looks_at=1), GazeChange(4.0, looks_at=0)))
    andy = Person("Andy", (1.6, 0.0), looks_at=1, changes=(GazeChange(3.0, looks_at=2),))
    with pytest.raises(ValueError, match=r"'Mary' and 'Andy' both look at robot 1 from t = 2 s; .*ambiguous|"
                                         r"'Andy' and 'Mary' both look at robot 1 from t = 2 s"):
        Scenario(robots=ROBOTS, people=[mary, andy])
    andy_early = Person("Andy", (1.6, 0.0), looks_at=1, changes=(GazeChange(1.5, looks_at=2),))
    sc = Scenario(robots=ROBOTS, people=[mary, andy_early])  # Andy has left robot_1 before Mary comes
    assert sc.expected(2.0) == {0: None, 1: 0, 2: 1}


# ------------------------------------------------------------------ the gaze over time


def test_target_at_holds_each_target_from_its_time_until_the_next():
    p = Person("Mary", (1.6, 0.45), looks_at=0,
               changes=(GazeChange(2.0, heading=1.0), GazeChange(3.5, looks_at=2)))
    assert p.target_at(-1.0) == (0, None)
    assert p.target_at(0.0) == (0, None)
    assert p.target_at(math.nextafter(2.0, 0.0)) == (0, None)  # just before the first change: the initial target
    assert p.target_at(2.0) == (None, 1.0)  # from its `at` (included)
    assert p.target_at(math.nextafter(3.5, 0.0)) == (None, 1.0)
    assert p.target_at(3.5) == (2, None)
    assert p.target_at(1e9) == (2, None)  # the last change holds for good
    assert p.change_times == (2.0, 3.5)
    q = Person("Bill", (1.6, -0.45), heading=0.3)
    assert q.target_at(0.0) == q.target_at(100.0) == (None, 0.3)


def test_the_world_reads_the_gaze_at_the_current_time():
    mary = Person("Mary", (1.6, 0.45), looks_at=0, changes=(GazeChange(2.0, heading=1.0), GazeChange(3.0, looks_at=1)))
    sc = Scenario(robots=ROBOTS, people=[mary])
    to_0 = math.atan2(0.0, -1.6)
    to_1 = math.atan2(-0.45, -1.6)
    assert sc.people_headings(sc.robots, 0.0)[0] == pytest.approx(to_0)
    assert sc.people_headings(sc.robots, 1.999)[0] == pytest.approx(to_0)
    assert sc.people_headings(sc.robots, 2.0)[0] == pytest.approx(1.0)
    assert sc.people_poses(sc.robots, 3.0)[0, 2] == pytest.approx(to_1)
    assert sc.expected() == sc.expected(0.0) == {0: 0, 1: None, 2: None}
    assert sc.expected(2.5) == {0: None, 1: None, 2: None}
    assert sc.expected(3.0) == {0: None, 1: 0, 2: None}
    assert sc.intents() == ((0.0, {0: 0, 1: None, 2: None}), (2.0, {0: None, 1: None, 2: None}),
                            (3.0, {0: None, 1: 0, 2: None}))
    assert sc.intents(until=2.5) == sc.intents()[:2]
    assert sc.has_changes and not sc.without_changes().has_changes
    assert sc.without_changes().name == sc.name


def test_a_change_that_leaves_the_intent_as_it_was_is_no_change_of_intent():
    bill = Person("Bill", (1.6, -0.45), heading=0.3, changes=(GazeChange(1.0, heading=-0.3),))
    mary = Person("Mary", (1.6, 0.45), looks_at=0, changes=(GazeChange(2.0, looks_at=0),))
    sc = Scenario(robots=ROBOTS, people=[mary, bill])
    assert sc.intents() == ((0.0, {0: 0, 1: None, 2: None}),)


def test_the_families_change_as_described():
    g = glance_away(1.0)
    assert g.name == "glance-1s" and g.robot_names == paper_scenarios()["a"].robot_names
    assert [t for t, _ in g.intents()] == [0.0, 2.0, 3.0]
    assert g.intents()[1][1] == {0: None, 1: 1, 2: 2} and g.intents()[2][1] == {0: 0, 1: 1, 2: 2}
    # looking away is the paper scenarios' "no robot": NOT_LOOKING_OFFSET outward from her robot
    h = g.people_headings(g.robots, 2.5)[0]
    assert abs(abs(h - math.pi) - NOT_LOOKING_OFFSET) < 1e-9 and h > 0
    assert [t for t, _ in glance_away(0.5, at=3.0).intents()] == [0.0, 3.0, 3.5]
    c = change_of_target()
    assert c.intents() == ((0.0, {0: None, 1: 0, 2: 1}), (2.0, {0: 0, 1: None, 2: 1}))
    s = swap_targets()
    assert s.intents() == ((0.0, {0: 0, 1: 1, 2: 2}), (2.0, {0: 1, 1: 0, 2: 2}))
    late = late_look()
    assert late.intents() == ((0.0, {0: 0, 1: 1, 2: None}), (3.0, {0: 0, 1: 1, 2: 2}))
    assert len({sc.name for sc in (g, c, s, late)}) == 4  # independent noise
    with pytest.raises(ValueError, match=r"changes: expected the names of people in scenario 'a' \(Mary, Andy, Bill\), "
                                         r"got 'Zoe'"):
        with_gaze_changes(paper_scenarios()["a"], {"Zoe": ()})
    with pytest.raises(ValueError, match="away: expected a positive finite number of seconds"):
        glance_away(0.0)


# ------------------------------------------------------------------ the flicker rule


def _old_flicker(trace, expected):
    """The count before time entered the scenario (gazesel/sim/run.py until then): the
    selection changes after the selection was first entirely correct."""
    flicker, first_correct, last = 0, False, None
    for _, sel in trace:
        changed = sel != last and (last is not None or any(v is not None for v in sel.values()))
        if changed and first_correct:
            flicker += 1
        last = sel
        if not first_correct and sel == expected:
            first_correct = True
    return flicker


_people = st.sampled_from([None, "M", "A", "B"])
_selection = st.fixed_dictionaries({"r0": _people, "r1": _people, "r2": _people})


def _trace(sels):
    return [(0.1 * k, s) for k, s in enumerate(sels)]


@given(st.lists(_selection, max_size=40), _selection)
def test_without_changes_of_intent_the_count_is_the_old_one(sels, intent):
    trace = _trace(sels)
    assert count_flicker(trace, [(0.0, intent)]) == _old_flicker(trace, intent)


@given(st.lists(_selection, min_size=1, max_size=40),
       st.lists(st.tuples(st.integers(0, 45), _selection), max_size=5), _selection)
def test_flicker_counts_frames_with_a_change(sels, changes, first):
    trace = _trace(sels)
    intents = [(0.0, first)] + [(0.1 * k + 0.05, e) for k, e in sorted(dict(changes).items())]
    n = count_flicker(trace, intents)
    frames_with_change = sum(1 for k, (_, s) in enumerate(trace) if s != (trace[k - 1][1] if k else
                                                                          dict.fromkeys(s)))
    assert 0 <= n <= frames_with_change


@given(st.lists(st.tuples(st.integers(1, 8), _selection), min_size=1, max_size=6), st.integers(0, 4))
def test_a_selection_that_follows_the_intent_does_not_flicker(periods, lag):
    """Intent changes one by one; the server lets go of the robots whose person changed,
    then (``lag`` frames later) gives them their new person: every change is explained."""
    intents, trace = [], []
    k = 0
    prev = None
    for length, intent in periods:
        intents.append((0.1 * k, intent))
        for i in range(length + lag):
            if prev is None:
                sel = dict(intent)
            elif i < lag:  # let go where the intent changed, keep the rest
                sel = {r: (prev[r] if prev[r] == intent[r] else None) for r in intent}
            else:
                sel = dict(intent)
            trace.append((0.1 * k, sel))
            k += 1
        prev = intent
    assert count_flicker(trace, intents) == 0


def test_flicker_examples():
    a: dict[str, str | None] = {"r0": "M", "r1": "A"}
    glance: dict[str, str | None] = {"r0": None, "r1": "A"}
    intents = [(0.0, a), (1.0, glance), (2.0, a)]

    def count(*sels, intents=intents):
        return count_flicker([(0.5 * k, s) for k, s in enumerate(sels)], intents)

    # holding through the glance, or letting go and taking her back: no flicker
    assert count(a, a, a, a, a) == 0
    assert count(a, a, glance, glance, a) == 0
    # taken back while she still looks away (t = 1.5): not explained
    assert count(a, a, glance, a, a, a) == 1
    # ... and letting her go at 2.0, when she looks back, neither
    assert count(a, a, glance, a, glance, a, a) == 2
    # held at first, let go and taken back while she looks away: the letting go is explained
    assert count_flicker([(0.0, a), (1.0, a), (1.25, glance), (1.5, a), (2.5, a)], intents) == 1
    # another robot's changes while Mary's robot is switching: flicker (Andy let go, then taken back: two)
    assert count(a, a, {"r0": None, "r1": None}, glance, a) == 2
    # wrong before the first correct selection: explained (as always); after it, not
    assert count({"r0": "A", "r1": "M"}, a, a, a, a) == 0
    # (a wrong swap, then robot_1 back to Andy, whose intent did not change: two, as in a static world)
    assert count(a, {"r0": "A", "r1": "M"}, glance, glance, a) == 2
    # a swap through a release is explained; straight across too
    swap = [(0.0, a), (1.0, {"r0": "A", "r1": "M"})]
    assert count(a, a, a, {"r0": None, "r1": None}, {"r0": "A", "r1": None}, {"r0": "A", "r1": "M"},
                 intents=swap) == 0
    assert count(a, a, a, {"r0": "A", "r1": "M"}, intents=swap) == 0
    # once the swap is complete, everyone is settled again: a later release counts
    assert count(a, a, {"r0": "A", "r1": "M"}, {"r0": None, "r1": "M"}, intents=swap) == 1


def test_switch_latency_examples():
    a: dict[str, str | None] = {"r0": "M", "r1": None}
    b: dict[str, str | None] = {"r0": None, "r1": "M"}
    nobody: dict[str, str | None] = {"r0": None, "r1": None}
    trace = [(0.5 * k, s) for k, s in enumerate([a, a, a, a, nobody, b, b])]
    assert switch_latency(trace, [(0.0, a)]) is None  # no change of intent
    assert switch_latency(trace, [(0.0, a), (1.5, b)]) == pytest.approx(1.0)  # 1.5 s -> 2.5 s
    assert switch_latency(trace, [(0.0, a), (2.5, b)]) == 0.0  # matched at the frame of the change
    assert switch_latency(trace, [(0.0, b), (0.5, a)]) == 0.0  # already served when it changed
    assert switch_latency(trace[:5], [(0.0, a), (1.5, b)]) is None  # never served
    assert switch_latency(trace, [(0.0, a), (1.5, b), (9.0, a)]) == pytest.approx(1.0)  # after the trace: not yet
    assert switch_latency(trace, [(0.0, a), (1.5, a)]) is None  # an entry that changes nothing


def test_the_measures_check_their_input():
    a = {"r0": "M"}
    with pytest.raises(ValueError, match=r"trace\[1\]\[0\]: expected a time after trace\[0\]\[0\] = 1\.0 "
                                         r"\(strictly increasing\), got 1\.0"):
        count_flicker([(1.0, a), (1.0, a)], [(0.0, a)])
    with pytest.raises(ValueError, match=r"intents\[1\]\[0\]: .*strictly increasing"):
        switch_latency([(1.0, a)], [(0.0, a), (0.0, a)])
    with pytest.raises(ValueError, match=r"trace\[0\]\[1\]: expected the robots \['r0'\], got \['r0', 'r1'\]"):
        count_flicker([(1.0, {"r0": "M", "r1": None})], [(0.0, a)])
    with pytest.raises(ValueError, match=r"intents: expected at least one"):
        count_flicker([(1.0, a)], [])
    with pytest.raises(ValueError, match=r"intents\[0\]\[0\]: expected a time <= the trace's first time 1\.0, "
                                         r"got 2\.0"):
        count_flicker([(1.0, a)], [(2.0, a)])
    with pytest.raises(ValueError, match=r"trace\[0\]\[0\]: expected a finite time"):
        count_flicker([(math.nan, a)], [(0.0, a)])
    with pytest.raises(ValueError, match=r"trace\[0\]: expected a pair"):
        count_flicker([a], [(0.0, a)])  # type: ignore[list-item]  # the wrong type is the point


# ------------------------------------------------------------------ runs


def _frames(o, sc):
    """The run's trace as (time, {robot name: identity or None})."""
    tr = o.trace
    return [(float(t), {sc.robot_names[i]: (None if j < 0 else sc.identities[int(j)]) for i, j in enumerate(row)})
            for t, row in zip(tr.times, tr.selection, strict=True)]


@pytest.mark.parametrize("key", ["a", "e"])
def test_a_static_world_counts_flicker_as_before(key):
    """The paper's method under the paper's noise flickers: the count is the old one, and a
    change that changes nobody's intent changes nothing in the outcome."""
    sc = paper_scenarios()[key]
    o = run(sc, seed=3, noise="paper", method=PAPER_METHOD)
    assert o.switch_latency is None
    assert o.flicker == _old_flicker(_frames(o, sc), o.expected)
    assert o.trace is not None and o.trace.intent is not None and (o.trace.intent == o.trace.intent[0]).all()
    same = with_gaze_changes(sc, {"Mary": (GazeChange(1.0, looks_at=0),)})  # the same robot again
    o2 = run(same, seed=3, noise="paper", method=PAPER_METHOD)
    assert o2.to_dict() == o.to_dict()


def test_a_change_of_target_is_followed_without_noise():
    sc = change_of_target()
    o = run(sc, seed=0, noise=NOISE_FREE, method=GAZESEL_METHOD)
    assert o.success, o
    assert o.expected == {"robot_0": "Mary", "robot_1": None, "robot_2": "Andy"}  # the final intent
    assert o.selection == o.expected
    assert o.switch_latency is not None and 0.0 < o.switch_latency < 10.0
    assert o.flicker == 0
    tr = o.trace
    assert tr is not None and tr.intent is not None
    before = tr.times < 2.0
    assert (tr.intent[before] == [-1, 0, 1]).all() and (tr.intent[~before] == [0, -1, 1]).all()
    # the latency is the time from the change to the first frame whose selection is the final intent
    served = [t for t, row in zip(tr.times, tr.selection, strict=True) if t >= 2.0 and list(row) == [0, -1, 1]]
    assert o.switch_latency == pytest.approx(served[0] - 2.0)
    # the run did not end before the change, and the static run's selection was the first intent
    o0 = run(sc.without_changes(), seed=0, noise=NOISE_FREE, method=GAZESEL_METHOD)
    assert o0.success and o0.expected == {"robot_0": None, "robot_1": "Mary", "robot_2": "Andy"}
    assert o0.switch_latency is None


def test_a_run_with_changes_does_not_end_before_the_last_change():
    sc = glance_away(1.0, at=12.0)  # long after every robot has settled in scenario a (about 8 s)
    o = run(sc, seed=0, noise=NOISE_FREE, method=PAPER_METHOD)
    assert o.duration >= 13.0
    assert o.success and o.switch_latency is not None
