"""The engagement hold (ApproachConfig.engage_hold, a method's approach): a robot that has
arrived at the person who selected it follows a change of its selection only once the
change has lasted engage_hold seconds."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gazesel.hw.approach import ApproachConfig, ApproachController, ApproachState
from gazesel.hw.twin import CREATE_LIKE_LIMITS, SimRobot
from gazesel.methods import GAZESEL
from gazesel.methods import PAPER as PAPER_METHOD
from gazesel.sim import PAPER_NOISE, paper_scenarios, run

DT = 0.05
A = (2.0, 0.0)  # person A, straight ahead of a robot at the origin
B = (0.0, 2.0)  # person B, to its left

NOISE_FREE = PAPER_NOISE.with_(
    name="none", location_error=0.0, angle_error=0.0, vote_accuracy=1.0, vote_unknown=0.0, p_miss=0.0,
    false_positive_rate=0.0, pixel_jitter=0.0,
)


def _approach(**changes):
    """The paper's approach (stop when deselected, no hold) with ``changes``."""
    return dataclasses.replace(PAPER_METHOD.approach, **changes)


class Bench:
    """A SimRobot with a controller, stepped at DT with the time passed as ``now``."""

    def __init__(self, **config):
        self.robot = SimRobot((0.0, 0.0, 0.0), CREATE_LIKE_LIMITS)
        self.robot.connect()
        self.ctl = ApproachController(_approach(**config))
        self.t = 0.0

    def step(self, who, n=1, bumped=False):
        """``n`` steps selected by ``who`` (``"A"``, ``"B"`` or ``None``); the states."""
        states = []
        for _ in range(n):
            person = {"A": A, "B": B, None: None}[who]
            cmd = self.ctl.update(self.robot.pose_array(), person=person, selected=who is not None, identity=who,
                                  now=self.t, bumped=bumped)
            self.robot.drive(cmd.v, cmd.omega)
            self.robot.step(DT)
            self.t += DT
            states.append(cmd.state)
        return states

    def arrive(self, who="A"):
        states = self.step(who, 400)
        assert states[-1] is ApproachState.ARRIVED
        while self.robot.velocity != (0.0, 0.0):
            self.step(who)
        return self.robot.pose_array().copy()

    @property
    def pose(self):
        return self.robot.pose_array()


def test_a_dropout_shorter_than_the_hold_does_not_move_an_arrived_robot():
    b = Bench(engage_hold=3.0)
    here = b.arrive("A")
    assert b.ctl.engaged == "A"
    assert set(b.step(None, 50)) == {ApproachState.HOLDING}  # 2.5 s of no selection
    assert np.array_equal(b.pose, here)
    assert b.step("A", 5) == [ApproachState.ARRIVED] * 5  # back: still arrived, no new approach
    assert np.array_equal(b.pose, here) and b.ctl.engaged == "A"
    # the hold restarts with every change: another 2.5 s dropout is held again
    assert set(b.step(None, 50)) == {ApproachState.HOLDING}


def test_a_change_that_lasts_the_hold_is_followed():
    b = Bench(engage_hold=1.0)
    here = b.arrive("A")
    states = b.step(None, 30)
    # 1.0 s at 20 steps a second: steps at 0, 0.05, ..., 0.95 s hold, the 21st follows
    assert states[:20] == [ApproachState.HOLDING] * 20 and set(states[20:]) == {ApproachState.IDLE}
    assert np.array_equal(b.pose, here) and b.ctl.engaged is None


def test_a_new_person_is_approached_only_after_the_hold():
    b = Bench(engage_hold=2.0)
    b.arrive("A")
    states = b.step("B", 40)  # 2 s: held
    assert set(states) == {ApproachState.HOLDING}
    states = b.step("B", 400)
    assert states[0] in (ApproachState.TURNING, ApproachState.APPROACHING)
    assert states[-1] is ApproachState.ARRIVED and b.ctl.engaged == "B"
    assert math.dist(b.pose[:2], B) == pytest.approx(0.35, abs=0.03)


def test_a_change_through_nobody_to_another_person_counts_from_the_first_change():
    b = Bench(engage_hold=2.0)
    b.arrive("A")
    # 40 steps, 0 to 1.95 s after the first change, are held; the step at 2.0 s follows B
    assert set(b.step(None, 20) + b.step("B", 20)) == {ApproachState.HOLDING}
    assert b.step("B", 1)[0] in (ApproachState.TURNING, ApproachState.APPROACHING)


def test_before_arrival_there_is_no_hold():
    b = Bench(engage_hold=5.0)
    assert b.step("A", 10)[-1] is ApproachState.APPROACHING
    assert b.ctl.engaged is None
    assert b.step(None, 1) == [ApproachState.IDLE]


def test_off_in_the_papers_approach_and_without_identity_only_deselection_counts():
    assert PAPER_METHOD.approach.engage_hold == 0.0
    b = Bench()
    b.arrive("A")
    assert b.ctl.engaged is None and b.step(None, 1) == [ApproachState.IDLE]
    # selected without an identity: the engagement is with "a selection"; a dropout is held
    ctl = ApproachController(_approach(engage_hold=1.0))
    assert ctl.update(face=(0.36, 0.0), now=0.0).state is ApproachState.ARRIVED
    assert ctl.engaged is True
    assert ctl.update(selected=False, now=0.5).state is ApproachState.HOLDING
    assert ctl.update(face=(0.36, 0.0), now=0.6).state is ApproachState.ARRIVED


def test_with_return_home_the_return_delay_counts_from_the_withdrawal():
    # hold 1 s, delay 2 s: held for 1 s, then waiting for the rest of the 2 s, then going back
    b = Bench(engage_hold=1.0, return_home=True, return_delay=2.0)
    b.step(None, 2)
    b.arrive("A")
    states = b.step(None, 60)
    assert states[:20] == [ApproachState.HOLDING] * 20
    assert states[20:40] == [ApproachState.WAITING] * 20
    assert states[40] is ApproachState.RETURNING
    # hold 3 s, delay 2 s: the return starts as soon as the hold ends
    b = Bench(engage_hold=3.0, return_home=True, return_delay=2.0)
    b.step(None, 2)
    b.arrive("A")
    states = b.step(None, 61)
    assert states[:60] == [ApproachState.HOLDING] * 60 and states[60] is ApproachState.RETURNING
    states = b.step(None, 1200)
    assert states[-1] is ApproachState.IDLE and math.hypot(*b.pose[:2]) <= 0.05 + 1e-9


def test_a_bump_ends_the_hold_at_once():
    b = Bench(engage_hold=5.0)
    here = b.arrive("A")
    assert b.step(None, 5) == [ApproachState.HOLDING] * 5
    assert b.step(None, 1, bumped=True) == [ApproachState.IDLE]
    assert b.ctl.engaged is None and np.array_equal(b.pose, here)
    # selected by someone else and bumped: the bump latches, no approach
    b = Bench(engage_hold=5.0)
    b.arrive("A")
    assert b.step("B", 1, bumped=True) == [ApproachState.BUMPED]
    assert b.step("B", 20) == [ApproachState.BUMPED] * 20
    # a bump with return_home while held: it stays where it was bumped
    b = Bench(engage_hold=5.0, return_home=True)
    b.step(None, 2)
    here = b.arrive("A")
    b.step(None, 3)
    assert b.step(None, 1, bumped=True) == [ApproachState.IDLE]
    assert set(b.step(None, 100)) == {ApproachState.IDLE} and np.array_equal(b.pose, here)


def test_engage_hold_is_checked():
    for bad in (-1.0, math.inf, math.nan, "2"):
        with pytest.raises((ValueError, TypeError), match="engage_hold"):
            ApproachConfig(engage_hold=bad)  # type: ignore[arg-type]  # the wrong type is the point of the test
    ctl = ApproachController(_approach(engage_hold=1.0))
    ctl.update(face=(0.36, 0.0), identity="A", now=0.0)
    with pytest.raises(ValueError, match="now"):
        ctl.update(face=(0.36, 0.0), identity="B")  # a change while engaged needs a time
    with pytest.raises(ValueError, match="identity"):
        ctl.update(selected=False, identity="A", now=1.0)
    assert PAPER_METHOD.approach.engage_hold == 0.0 and GAZESEL.approach.engage_hold == 8.0


def _reference(keys, hold):
    """The states of a robot standing at its stop distance from whoever selects it:
    ARRIVED when selected and not held, IDLE when not, HOLDING while a change away from the
    engaged selection is younger than ``hold`` (one step is DT)."""
    out, engaged, since = [], None, None
    for k, key in enumerate(keys):
        t = k * DT
        if engaged is not None and key != engaged:
            since = t if since is None else since
            if t - since < hold - 1e-9:
                out.append(ApproachState.HOLDING)
                continue
            engaged = since = None
        elif engaged is not None:
            since = None
        if key is None:
            out.append(ApproachState.IDLE)
        else:
            out.append(ApproachState.ARRIVED)
            engaged = key
    return out


@settings(max_examples=150, deadline=None)
@given(st.lists(st.sampled_from([None, "A", "B", "C"]), min_size=1, max_size=120),
       st.sampled_from([0.0, 0.05, 0.3, 1.0, 2.5]))
def test_the_hold_matches_a_reference_on_random_selection_sequences(keys, hold):
    ctl = ApproachController(_approach(engage_hold=hold))
    got = []
    for k, key in enumerate(keys):
        # every person stands 0.36 m straight ahead: a selected robot is at once arrived
        cmd = ctl.update(face=None if key is None else (0.36, 0.0), selected=key is not None, identity=key,
                         now=k * DT)
        assert (cmd.v, cmd.omega) == (0.0, 0.0)
        got.append(cmd.state)
    ref = _reference(keys, hold) if hold > 0 else [ApproachState.IDLE if k is None else ApproachState.ARRIVED
                                                   for k in keys]
    assert got == ref


def test_in_the_simulation_a_perfect_camera_gives_the_same_run_with_or_without_the_hold():
    sc = paper_scenarios()["f"]
    base = run(sc, seed=0, noise=NOISE_FREE, method=GAZESEL)
    held = run(sc, seed=0, noise=NOISE_FREE,
               method=GAZESEL.replace(name="held", approach=dataclasses.replace(GAZESEL.approach, engage_hold=3.0)))
    assert base.success and held.to_dict() == {**base.to_dict(), "method": held.method}
    assert base.trace is not None and held.trace is not None
    assert np.array_equal(base.trace.robots, held.trace.robots)


def test_in_the_simulation_an_arrived_robot_holds_through_a_dropout():
    """a, noisy: find a frame in which an arrived robot's selection changed; with the hold it
    stands still (HOLDING) for engage_hold seconds, and the run does not end meanwhile."""
    sc = paper_scenarios()["a"]
    # the hold alone (GAZESEL also goes home and does not hold a switch)
    m = GAZESEL.replace(name="hold", server=dataclasses.replace(GAZESEL.server, hysteresis=0.0),
                        approach=_approach(engage_hold=2.0))
    held = []
    for seed in range(20):
        o = run(sc, seed=seed, noise="paper", method=m, settle=math.inf)
        assert o.trace is not None
        st_ = np.array(o.trace.states)
        if (st_ == "holding").any():
            held.append((seed, o))
            break
    assert held, "no dropout after arrival in 20 seeds"
    seed, o = held[0]
    tr = o.trace
    assert tr is not None
    st_ = np.array(tr.states)
    for r in range(st_.shape[1]):
        runs = np.flatnonzero(st_[:, r] == "holding")
        if not runs.size:
            continue
        k0 = runs[0]
        assert st_[k0 - 1, r] == "arrived"
        k1 = k0
        while k1 + 1 < len(st_) and st_[k1 + 1, r] == "holding":
            k1 += 1
        assert np.allclose(tr.robots[k0:k1 + 1, r], tr.robots[k0, r])  # it stood still
        assert tr.times[k1] - tr.times[k0] <= 2.0 + 1e-9  # at most the hold
        if k1 + 1 < len(st_):
            after = st_[k1 + 1, r]
            if tr.times[k1] - tr.times[k0] < 2.0 - 0.1 - 1e-9:
                assert after == "arrived"  # the selection came back in time
            else:
                assert after in ("idle", "turning", "approaching", "no_target", "arrived")


def test_switch_hold_sets_the_hold_for_a_change_to_another_person():
    b = Bench(engage_hold=3.0, switch_hold=0.0)
    b.arrive("A")
    assert b.step("B", 1)[0] in (ApproachState.TURNING, ApproachState.APPROACHING)  # followed at once
    b = Bench(engage_hold=3.0, switch_hold=0.0)
    b.arrive("A")
    assert b.step(None, 40) == [ApproachState.HOLDING] * 40  # a withdrawal is still held
    # nobody, then another person: that person is followed at once (the hold of the selection now)
    assert b.step("B", 1)[0] in (ApproachState.TURNING, ApproachState.APPROACHING)
    b = Bench(engage_hold=1.0, switch_hold=2.0)
    b.arrive("A")
    assert b.step("B", 40) == [ApproachState.HOLDING] * 40 and b.step("B", 1)[0] is not ApproachState.HOLDING
    b = Bench(switch_hold=1.0)  # only a switch is held; a withdrawal is followed at once
    b.arrive("A")
    assert b.ctl.engaged == "A" and b.step(None, 1) == [ApproachState.IDLE]
    for bad in (-1.0, math.inf, math.nan, "2"):
        with pytest.raises((ValueError, TypeError), match="switch_hold"):
            ApproachConfig(switch_hold=bad)  # type: ignore[arg-type]  # the wrong type is the point of the test
    assert PAPER_METHOD.approach.switch_hold is None and GAZESEL.approach.switch_hold == 0.0


def test_engage_margin_engages_a_robot_in_its_last_centimetres():
    b = Bench(engage_hold=2.0, engage_margin=0.15)
    states: list[ApproachState] = []
    while not states or states[-1] is not ApproachState.HOLDING:
        d = math.dist(b.pose[:2], A)
        states += b.step("A" if d - 0.35 > 0.1 else None)  # withdrawn 0.1 m before its stopping distance
        assert len(states) < 400
    assert b.ctl.engaged == "A" and states[-2] is ApproachState.APPROACHING
    # without the margin the same withdrawal is followed at once
    b = Bench(engage_hold=2.0)
    while math.dist(b.pose[:2], A) - 0.35 > 0.1:
        b.step("A")
    assert b.ctl.engaged is None and b.step(None) == [ApproachState.IDLE]
    # outside the margin: not engaged
    b = Bench(engage_hold=2.0, engage_margin=0.15)
    while math.dist(b.pose[:2], A) - 0.35 > 0.3:
        b.step("A")
    assert b.ctl.engaged is None and b.step(None) == [ApproachState.IDLE]
    for bad in (-0.1, math.inf, math.nan):
        with pytest.raises(ValueError, match="engage_margin"):
            ApproachConfig(engage_margin=bad)
