"""Random scenarios: deterministic, well posed (every constraint the docstring promises), clear errors."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from gazesel.geometry import wrap_angle
from gazesel.sim import Scenario
from gazesel.sim.world import NOT_LOOKING_OFFSET, RANDOM_NAMES, random_scenario, random_scenarios, visible


def _dirs(p, robots):
    d = robots[:, :2] - p
    return np.arctan2(d[:, 1], d[:, 0])


def _seg_dist(a, b, q):
    ab = b - a
    t = min(max(float((q - a) @ ab) / float(ab @ ab), 0.0), 1.0)
    return float(np.hypot(*(q - (a + t * ab))))


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 10**6))
def test_every_promised_constraint_holds(seed):
    try:
        sc = random_scenario(seed)
    except RuntimeError as exc:  # documented: a rare seed has no well-posed draw (e.g. 210474, 6 x 6)
        assert "relax" in str(exc) and str(seed) in str(exc)
        assume(False)  # hypothesis fails the test if this is not rare
    assert isinstance(sc, Scenario)
    n_r, n_p = sc.n_robots, len(sc.people)
    assert 3 <= n_r <= 6 and 3 <= n_p <= 6
    pos = sc.people_positions()
    vis = visible(sc.robots, pos, sc.fov, sc.detection_range)
    seen_by = vis.sum(axis=0)
    assert np.all(seen_by >= 1), "every person is seen by some robot"
    assert np.sum(seen_by == 1) >= 1, "someone is seen by exactly one robot"
    targets = [p.looks_at for p in sc.people]
    looked = [t for t in targets if t is not None]
    assert looked and len(set(looked)) == len(looked)
    for j, p in enumerate(sc.people):
        assert p.name == RANDOM_NAMES[j]
        dirs = _dirs(pos[j], sc.robots)
        # people keep their distance from robots and from each other
        assert np.min(np.hypot(*(sc.robots[:, :2] - pos[j]).T)) >= 0.6 - 1e-9
        for k in range(j):
            assert math.hypot(*(pos[j] - pos[k])) >= 0.5 - 1e-9
        if p.looks_at is None:
            # faces away from every robot by at least the not-looking offset
            assert np.all(np.abs(wrap_angle(dirs - p.heading)) >= NOT_LOOKING_OFFSET - 1e-6)
        else:
            others = np.delete(dirs, p.looks_at)
            assert np.all(np.abs(wrap_angle(others - dirs[p.looks_at])) >= math.radians(15.0) - 1e-9)
            for k in range(n_p):
                if k != j:
                    assert _seg_dist(sc.robots[p.looks_at, :2], pos[j], pos[k]) >= 0.45 - 1e-9


def test_the_same_seed_gives_the_same_scenario_and_seeds_differ():
    a, b = random_scenario(7), random_scenario(7)
    assert np.array_equal(a.robots, b.robots) and a.people == b.people and a.name == "random-7"
    c = random_scenario(8)
    assert not (c.robots.shape == a.robots.shape and np.array_equal(c.robots, a.robots))
    assert [s.name for s in random_scenarios(3, seed=5)] == ["random-5", "random-6", "random-7"]
    assert random_scenarios(0) == []


def test_counts_and_options_are_honoured():
    sc = random_scenario(3, n_robots=4, n_people=6, p_turned=0.0, p_not_looking=0.0)
    assert sc.n_robots == 4 and len(sc.people) == 6
    # with no robot turned away every robot faces the people (within 20 degrees of +x)
    assert np.all(np.abs(sc.robots[:, 2]) <= math.radians(20.0) + 1e-12)
    # more people than robots: every robot is looked at, the rest look at none
    assert sorted(p.looks_at for p in sc.people if p.looks_at is not None) == [0, 1, 2, 3]
    sc2 = random_scenario(3, fov=math.radians(90.0), detection_range=3.0, duration=12.0)
    assert sc2.fov == pytest.approx(math.radians(90.0)) and sc2.detection_range == 3.0 and sc2.duration == 12.0
    turned = [random_scenario(s, p_turned=0.6) for s in range(10)]
    assert any(np.any(np.abs(t.robots[:, 2]) > math.radians(59.0)) for t in turned)


def test_some_targets_are_unseen_by_their_robot_in_a_sample():
    # the paper's d-f: a robot selected by someone it cannot see; random draws include such cases
    assert any(random_scenario(s).unseen_targets() for s in range(20))


@pytest.mark.parametrize(
    "kwargs, exc, text",
    [
        ({"seed": -1}, ValueError, "seed"),
        ({"seed": 1.5}, ValueError, "seed"),
        ({"seed": 0, "n_robots": 0}, ValueError, "n_robots"),
        ({"seed": 0, "n_robots": "3"}, TypeError, "n_robots"),
        ({"seed": 0, "n_people": 99}, ValueError, "n_people"),
        ({"seed": 0, "p_turned": 1.5}, ValueError, "p_turned"),
        ({"seed": 0, "p_not_looking": float("nan")}, ValueError, "p_not_looking"),
        ({"seed": 0, "fov": 0.0}, ValueError, "fov"),
        ({"seed": 0, "detection_range": -1.0}, ValueError, "detection_range"),
        ({"seed": 0, "min_separation": 4.0}, ValueError, "min_separation"),
        ({"seed": 0, "n_people": 3, "min_single_view": 4}, ValueError, "min_single_view"),
    ],
)
def test_bad_arguments_name_themselves(kwargs, exc, text):
    with pytest.raises(exc, match=text):
        random_scenario(**kwargs)


def test_impossible_constraints_end_with_a_clear_error():
    # no robot can be 120 degrees from every other one as seen from a person in front of a row
    with pytest.raises(RuntimeError, match="no well-posed scenario"):
        random_scenario(0, n_robots=4, min_separation=math.radians(120.0), max_attempts=50)
