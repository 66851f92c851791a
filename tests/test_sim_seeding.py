"""Independent trials: a trial's noise comes from its seed and scenario, never from the method."""

from __future__ import annotations

import hashlib
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from gazesel.methods import GAZESEL as GAZESEL_METHOD
from gazesel.methods import PAPER as PAPER_METHOD
from gazesel.sim import PAPER_NOISE, Person, Scenario, SensorModel, paper_scenarios, run
from gazesel.sim.streams import as_seed_sequence, child, scenario_key, trial_seed
from gazesel.sim.world import random_scenario


@pytest.fixture(scope="module")
def scenarios():
    return paper_scenarios()


def _errors(sc: Scenario, seed: int, robot: int = 1, frames: int = 1) -> np.ndarray:
    """The x-measurement errors (m, robot frame) of every person over ``frames`` frames of
    ``robot`` at its start pose, with the trial's streams (no misses: every person seen)."""
    nz = PAPER_NOISE.with_(p_miss=0.0, false_positive_rate=0.0)
    s = SensorModel(nz, sc.n_robots, len(sc.people), fov=sc.fov, detection_range=sc.detection_range,
                    seed=trial_seed(sc, seed))
    pose = np.asarray(sc.robots[robot])
    faces = sc.people_poses(sc.robots, 0.0)
    out = []
    for k in range(frames):
        o = s.observe(robot, pose, faces, 0.1 * k)
        true_dx = faces[o.truth, 0] - pose[0]  # robot 1 faces +x from the origin
        out.append(o.dx - true_dx)
    return np.concatenate(out)


def test_two_scenarios_with_the_same_seed_draw_independent_noise(scenarios):
    """a and d share their geometry as robot_1 sees it (robots and people at the same
    places, the same gazes): with one stream per seed, trial s of a and of d measured the
    same errors; now they are unrelated."""
    a, b = scenarios["a"], scenarios["d"]
    assert np.allclose(a.robots[:2], b.robots[:2]) and np.allclose(a.people_positions(), b.people_positions())
    ea = np.array([_errors(a, s) for s in range(300)])  # (seeds, people)
    eb = np.array([_errors(b, s) for s in range(300)])
    assert not np.allclose(ea, eb)
    for j in range(ea.shape[1]):  # 300 pairs: |r| of independent draws is below 0.2 with p > 0.999
        r = np.corrcoef(ea[:, j], eb[:, j])[0, 1]
        assert abs(r) < 0.2, (j, r)
    assert np.array_equal(ea, np.array([_errors(a, s) for s in range(300)]))  # same seed + scenario: same draws
    # the same errors keep their size: the calibration holds in both
    assert np.std(ea) == pytest.approx(np.std(eb), rel=0.15)


def _entropy(root: np.random.SeedSequence) -> tuple[int, ...]:
    """The entropy of a root built from a list of ints, as :func:`trial_seed` builds them."""
    assert isinstance(root.entropy, list), root.entropy
    return tuple(root.entropy)


def test_the_key_is_the_seed_and_a_stable_hash_of_the_scenario_name():
    assert trial_seed("a", 3).entropy == trial_seed("a", 3).entropy
    keys = {_entropy(trial_seed(k, s)) for k in "abcdef" for s in range(5)}
    assert len(keys) == 30
    # random scenarios are keyed by their name, which carries their generating seed
    assert random_scenario(4).name == "random-4"
    assert trial_seed(random_scenario(4), 0).entropy != trial_seed(random_scenario(5), 0).entropy
    # stable across processes and hash seeds (never Python's hash())
    code = "from gazesel.sim.streams import scenario_key; print(scenario_key('a'), scenario_key('random-17'))"
    outs = set()
    for hs in ("0", "1", "12345"):
        env = dict(os.environ, PYTHONHASHSEED=hs)
        outs.add(subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                                timeout=60, check=True).stdout)
    assert outs == {f"{scenario_key('a')} {scenario_key('random-17')}\n"}
    digest = hashlib.blake2b(b"a", digest_size=8).digest()
    assert scenario_key("a") == (int.from_bytes(digest[:4], "little"), int.from_bytes(digest[4:], "little"))
    with pytest.raises(ValueError, match="seed"):
        trial_seed("a", -1)
    with pytest.raises(TypeError, match="scenario"):
        trial_seed(3, 0)


def test_child_streams_do_not_depend_on_what_was_spawned_before():
    root = trial_seed("a", 0)
    first = child(root, 2, 1).generate_state(4)
    root.spawn(5)  # spawn's counter moves; child does not use it
    assert np.array_equal(child(root, 2, 1).generate_state(4), first)
    assert np.array_equal(child(trial_seed("a", 0), 2, 1).generate_state(4), first)
    assert np.array_equal(trial_seed("a", 0).spawn(3)[2].spawn(2)[1].generate_state(4), first)  # = spawn's tree
    with pytest.raises(ValueError, match=r"path\[0\]"):
        child(root, -1)
    g = np.random.default_rng(0)
    assert as_seed_sequence(g).entropy != as_seed_sequence(g).entropy  # successive draws differ
    with pytest.raises(TypeError, match="seed"):
        as_seed_sequence(1.5)


def test_adding_a_robot_does_not_shift_the_other_robots_draws():
    faces = np.array([[1.6, 0.45, math.pi], [1.6, 0.0, math.pi], [1.6, -0.45, math.pi]])
    poses = np.array([[0.0, y, 0.0] for y in (0.45, 0.0, -0.45, 0.9)])
    root = trial_seed("a", 7)
    three = SensorModel(PAPER_NOISE, 3, 3, fov=math.radians(60), detection_range=2.0, seed=root)
    four = SensorModel(PAPER_NOISE, 4, 3, fov=math.radians(60), detection_range=2.0, seed=root)
    for k in range(30):
        for i in range(3):
            a, b = three.observe(i, poses[i], faces, 0.1 * k), four.observe(i, poses[i], faces, 0.1 * k)
            for name in ("boxes", "dx", "dy", "theta", "votes", "truth"):
                assert np.array_equal(getattr(a, name), getattr(b, name)), (k, i, name)
        four.observe(3, poses[3], faces, 0.1 * k)


def test_false_positives_do_not_shift_the_true_detections_noise():
    """A false positive costs a random number of draws; it has a stream of its own."""
    faces = np.array([[1.6, 0.3, math.pi], [1.6, -0.3, math.pi]])
    root = trial_seed("x", 1)
    fov = math.radians(60)
    quiet = SensorModel(PAPER_NOISE.with_(false_positive_rate=0.0), 1, 2, fov=fov, detection_range=2.0, seed=root)
    busy = SensorModel(PAPER_NOISE.with_(false_positive_rate=0.8), 1, 2, fov=fov, detection_range=2.0, seed=root)
    n_fp = 0
    for k in range(50):
        a, b = quiet.observe(0, [0, 0, 0], faces, 0.1 * k), busy.observe(0, [0, 0, 0], faces, 0.1 * k)
        real = b.truth >= 0
        n_fp += int(np.sum(~real))
        assert np.array_equal(a.dx, b.dx[real]) and np.array_equal(a.votes, b.votes[real])
    assert n_fp > 10


def _observations(sc: Scenario, seed: int, method, noise="paper", delay="none") -> list[list]:
    """Every frame's observations of every robot; by default with the instant camera (the
    methods' delays differ: gazesel.sim.delay)."""
    frames: list[list] = []
    run(sc, seed=seed, noise=noise, method=method, record=False, delay=delay,
        on_frame=lambda info: frames.append(info["observations"]))
    return frames


def _same(a, b) -> bool:
    return all(np.array_equal(getattr(a, n), getattr(b, n)) for n in ("boxes", "dx", "dy", "theta", "votes", "truth"))


def test_both_methods_see_the_same_noise_in_a_trial(scenarios):
    """Common random numbers: the method is not part of the key. While no robot has moved,
    the two methods' cameras report exactly the same detections (with the instant camera;
    with each method's own delay, a subset of them), and they are the draws of a SensorModel
    built from trial_seed(scenario, seed)."""
    sc = scenarios["b"]
    paper, gazesel = _observations(sc, 4, PAPER_METHOD), _observations(sc, 4, GAZESEL_METHOD)
    ref = SensorModel("paper", sc.n_robots, len(sc.people), fov=sc.fov, detection_range=sc.detection_range,
                      seed=trial_seed(sc, 4))
    faces = sc.people_poses(sc.robots, 0.0)
    for i in range(sc.n_robots):
        expected = ref.observe(i, sc.robots[i], faces, 0.0)
        assert _same(paper[0][i], expected) and _same(gazesel[0][i], expected)
    for method in (PAPER_METHOD, GAZESEL_METHOD):  # the delay hides detections, it changes none
        own = _observations(sc, 4, method, delay=None)
        for i in range(sc.n_robots):
            o, full = own[0][i], paper[0][i]
            keep = np.isin(full.truth, o.truth)
            assert np.array_equal(full.boxes[keep], o.boxes) and np.array_equal(full.dx[keep], o.dx)
    # a different scenario with the same seed and the same geometry sees other noise
    other = _observations(scenarios["a"], 4, PAPER_METHOD)
    assert not all(_same(x, y) for x, y in zip(other[0], paper[0], strict=True))


def test_both_methods_see_the_same_noise_in_every_frame_when_no_robot_moves():
    """Nobody looks at a robot: neither method selects anyone, no robot moves, so every
    frame's observations are the same for both methods: the draws are shared all along.
    (Each person faces 50 degrees away from the robot in front, seen by it; without head-yaw
    error and false positives no score comes near the threshold. Every other component, the
    position's drift and white noise, misses and identity votes, is drawn as usual.)"""
    people = []
    for n, y in (("Ann", 0.4), ("Bo", -0.4)):
        to_robot = math.atan2(math.copysign(0.45, y) - y, -1.6)
        people.append(Person(n, (1.6, y), looks_at=None, heading=to_robot + math.copysign(math.radians(50.0), -y)))
    sc = Scenario(robots=[(0.0, 0.45, 0.0), (0.0, -0.45, 0.0)], people=people, name="away", duration=3.0)
    nz = PAPER_NOISE.with_(angle_error=0.0, false_positive_rate=0.0)
    paper, gazesel = _observations(sc, 2, PAPER_METHOD, nz), _observations(sc, 2, GAZESEL_METHOD, nz)
    assert len(paper) == len(gazesel) == 31
    assert all(_same(x, y) for fa, fb in zip(paper, gazesel, strict=True) for x, y in zip(fa, fb, strict=True))
    assert sum(len(o) for f in paper for o in f) > 60  # they did see the people


def test_same_seed_and_scenario_reproduce_the_run(scenarios):
    a = run(scenarios["c"], seed=11, noise="paper", method=GAZESEL_METHOD)
    b = run(scenarios["c"], seed=11, noise="paper", method=GAZESEL_METHOD)
    assert a.to_dict() == b.to_dict()
    assert a.trace is not None and b.trace is not None
    assert np.array_equal(a.trace.robots, b.trace.robots) and np.array_equal(a.trace.selection, b.trace.selection)
