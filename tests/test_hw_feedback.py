"""Selection feedback: speech engines and the honest fallback, the green box overlay, SelectionFeedback."""

from __future__ import annotations

import dataclasses
import importlib.util
import shutil
import wave
from typing import Any

import numpy as np
import pytest

from gazesel.hw.approach import ApproachConfig, ApproachController, ApproachState
from gazesel.hw.feedback import SELECTED_COLOR_BGR, SelectionFeedback, Speaker, draw_selection
from gazesel.hw.twin import CREATE_LIKE_LIMITS, SimRobot
from gazesel.methods import PAPER

HAVE_ESPEAK = shutil.which("espeak-ng") is not None
HAVE_PYTTSX3 = importlib.util.find_spec("pyttsx3") is not None


# -- speech -----------------------------------------------------------------------------
def test_silent_engine_is_honest(tmp_path):
    sp = Speaker("silent")
    res = sp.say("Alice")
    assert res.engine == "silent" and not res.audible and res.wav_path is None
    path = tmp_path / "alice.wav"
    res = sp.say("Hello Alice Smith", wav_path=path)
    assert res.engine == "silent" and res.wav_content == "tone" and not res.audible
    with wave.open(str(path)) as w:
        assert w.getnchannels() == 1 and w.getframerate() == 16000
        assert w.getnframes() == 3 * int(0.2 * 16000)  # one 0.15 s beep + 0.05 s gap per word
        pcm = np.frombuffer(w.readframes(w.getnframes()), dtype="<i2")
    assert np.abs(pcm).max() > 5000  # a real tone, not an empty file
    assert [r.text for r in sp.history] == ["Alice", "Hello Alice Smith"]


def test_auto_engine_choice():
    expected = "espeak-ng" if HAVE_ESPEAK else "pyttsx3" if HAVE_PYTTSX3 else "silent"
    assert Speaker("auto").engine == expected


def test_missing_engine_is_an_error_not_a_downgrade():
    # a command that is on no PATH stands for a machine without espeak-ng
    with pytest.raises(RuntimeError, match="espeak-ng"):
        Speaker("espeak-ng", espeak_command="espeak-ng-not-installed-here").say("Bob")


@pytest.mark.skipif(not HAVE_ESPEAK, reason="espeak-ng is not installed (apt-get install espeak-ng to run this)")
def test_espeak_writes_speech(tmp_path):
    path = tmp_path / "bob.wav"
    res = Speaker("espeak-ng").say("Bob", wav_path=path)
    assert res.engine == "espeak-ng" and res.wav_content == "speech"
    with wave.open(str(path)) as w:
        assert w.getnframes() > 0


def test_speaker_bad_arguments():
    with pytest.raises(ValueError, match="engine"):
        Speaker("festival")
    with pytest.raises(ValueError, match="rate_wpm"):
        Speaker(rate_wpm=5)
    with pytest.raises(TypeError, match="text"):
        Speaker("silent").say(42)  # type: ignore[arg-type]  # the wrong type is the point of the test


# -- the overlay -----------------------------------------------------------------------------
def frame():
    rng = np.random.default_rng(0)
    return rng.integers(0, 120, size=(240, 320, 3), dtype=np.uint8)  # no pure green anywhere


def is_green(px):
    return tuple(int(c) for c in px) == SELECTED_COLOR_BGR


def test_draw_selection_green_box_with_name_on_a_copy():
    img = frame()
    before = img.copy()
    out = draw_selection(img, (100, 80, 180, 170), "Alice")
    assert np.array_equal(img, before)  # the caller's frame is untouched
    assert out is not img and out.shape == img.shape and out.dtype == np.uint8
    for x, y in [(140, 80), (140, 170), (100, 120), (180, 120)]:  # the four sides
        assert is_green(out[y, x])
    assert not is_green(out[125, 140])  # the face itself is not painted over
    label = out[60:78, 100:150]  # the name's green label above the box
    green = np.all(label == SELECTED_COLOR_BGR, axis=-1)
    dark = np.all(label < 40, axis=-1)
    assert green.mean() > 0.3 and dark.any()  # a filled label with dark text in it
    changed = np.any(out != before, axis=-1)
    ys, xs = np.nonzero(changed)
    assert ys.min() >= 55 and ys.max() <= 172 and xs.min() >= 98 and xs.max() <= 182


def test_draw_selection_label_inside_at_the_top_edge():
    out = draw_selection(frame(), (10, 0, 90, 60), "Bob")
    assert np.all(out[5:15, 12:40] == SELECTED_COLOR_BGR, axis=-1).mean() > 0.3


def test_draw_selection_on_a_view():
    big = frame()
    view = big[10:130, 20:220]  # not contiguous: drawn on a contiguous copy
    before = big.copy()
    out = draw_selection(view, (10, 10, 50, 60), "C")
    assert is_green(out[10, 30]) and np.array_equal(big, before)


def test_draw_selection_out():
    img = frame()
    before = img.copy()
    buf = np.zeros_like(img)
    res = draw_selection(img, (100, 80, 180, 170), "Alice", out=buf)
    assert res is buf and is_green(buf[80, 140]) and np.array_equal(img, before)
    res = draw_selection(img, (100, 80, 180, 170), "Alice", out=img)  # in place, when asked
    assert res is img and is_green(img[80, 140])


@pytest.mark.parametrize("bad,err", [
    (dict(frame=np.zeros((10, 10), np.uint8)), ValueError),
    (dict(frame=np.zeros((10, 10, 3), np.float32)), ValueError),
    (dict(frame=[[0]]), TypeError),
    (dict(box=(5, 5, 1, 9)), ValueError),
    (dict(box=(0, 0, 5)), ValueError),
    (dict(box=(0, 0, np.nan, 5)), ValueError),
    (dict(name=3), TypeError),
    (dict(out=np.zeros((5, 5, 3), np.uint8)), ValueError),
    (dict(out=np.zeros((40, 80, 3), np.uint8)[:, ::2]), ValueError),
])
def test_draw_selection_bad_inputs(bad, err):
    kw: dict[str, Any] = dict(frame=np.zeros((40, 40, 3), np.uint8), box=(1, 1, 20, 20), name="A")
    kw.update(bad)
    with pytest.raises(err):
        draw_selection(kw.pop("frame"), kw.pop("box"), kw.pop("name"), **kw)


# -- SelectionFeedback with a simulated robot ----------------------------------------------------
def test_selection_feedback_speaks_once_approaches_and_stops():
    robot = SimRobot((0.0, 0.0, 0.0), CREATE_LIKE_LIMITS)
    robot.connect()
    fb = SelectionFeedback(robot, speaker=Speaker("silent"), names={"p1": "Alice", "p2": "Bob"},
                           controller=ApproachController(PAPER.approach))  # the paper's: stop when deselected
    person = (1.5, 0.0)
    said = []
    for _ in range(120):
        step = fb.update("p1", robot_pose=robot.pose_array(), person=person)
        if step.speech is not None:
            said.append(step.speech.text)
        robot.step(0.1)
    assert said == ["Alice"]  # once per selection, not every step
    assert step.approach.state is ApproachState.ARRIVED
    step = fb.update(None, robot_pose=robot.pose_array(), person=person)
    assert step.applied.is_stop and step.approach.state is ApproachState.IDLE
    step = fb.update("p2", robot_pose=robot.pose_array(), person=(0.0, 2.0))
    assert step.speech is not None and step.speech.text == "Bob" and step.approach.omega > 0
    img = fb.overlay(frame(), (10, 20, 60, 90))
    assert is_green(img[20, 30])


def test_selection_feedback_reads_the_bumper():
    robot = SimRobot((0.0, 0.0, 0.0), CREATE_LIKE_LIMITS, obstacles=[(0.8, 0.0, 0.1)])
    robot.connect()
    fb = SelectionFeedback(robot, speaker=Speaker("silent"))
    for _ in range(100):
        step = fb.update("p1", robot_pose=robot.pose_array(), person=(3.0, 0.0))
        robot.step(0.1)
    assert step.approach.state is ApproachState.BUMPED and step.applied.is_stop
    assert fb.speaker.history[0].text == "p1"


def _drive(fb, robot, identity, person, seconds, t0, dt=0.1):
    """Step the feedback for ``seconds`` of simulated time; returns the steps and the end time."""
    steps, t = [], t0
    for _ in range(round(seconds / dt)):
        steps.append(fb.update(identity, robot_pose=robot.pose_array(), person=person, now=t))
        robot.step(dt)
        t += dt
    return steps, t


def test_selection_feedback_return_home_goes_back_after_the_delay():
    robot = SimRobot((0.0, 0.0, 0.0), CREATE_LIKE_LIMITS)
    robot.connect()
    ctl = ApproachController(dataclasses.replace(PAPER.approach, return_home=True, return_delay=2.0))
    fb = SelectionFeedback(robot, speaker=Speaker("silent"), controller=ctl)
    steps, t = _drive(fb, robot, "p1", (1.5, 0.0), 12.0, 0.0)
    assert steps[-1].approach.state is ApproachState.ARRIVED and robot.pose_array()[0] > 1.0
    steps, t = _drive(fb, robot, None, None, 1.5, t)  # withdrawn for less than the delay: stays
    assert {s.approach.state for s in steps} == {ApproachState.WAITING} and robot.pose_array()[0] > 1.0
    steps, t = _drive(fb, robot, None, None, 15.0, t)
    assert ApproachState.RETURNING in {s.approach.state for s in steps}
    assert steps[-1].approach.state is ApproachState.IDLE and steps[-1].identity is None
    assert np.hypot(*robot.pose_array()[:2]) < 0.06  # home, within home_tolerance (+ a step)


def test_selection_feedback_engaged_robot_holds_then_follows_the_change():
    robot = SimRobot((0.0, 0.0, 0.0), CREATE_LIKE_LIMITS)
    robot.connect()
    # engage_hold alone (switch_hold None: a change to another person is held as long)
    ctl = ApproachController(dataclasses.replace(PAPER.approach, engage_hold=2.0))
    fb = SelectionFeedback(robot, speaker=Speaker("silent"), controller=ctl, names={"p1": "Alice", "p2": "Bob"})
    steps, t = _drive(fb, robot, "p1", (1.5, 0.0), 12.0, 0.0)
    assert steps[-1].approach.state is ApproachState.ARRIVED and ctl.engaged == "p1"
    at = robot.pose_array().copy()
    steps, t = _drive(fb, robot, "p2", (0.0, 2.0), 1.5, t)  # shorter than the hold: stays with Alice
    assert {s.approach.state for s in steps} == {ApproachState.HOLDING}
    assert {s.identity for s in steps} == {"p1"} and all(s.speech is None for s in steps)
    assert np.allclose(robot.pose_array(), at)
    steps, t = _drive(fb, robot, "p2", (0.0, 2.0), 1.0, t)  # the change has lasted: follows it
    followed = [s for s in steps if s.approach.state is not ApproachState.HOLDING]
    assert followed and followed[0].identity == "p2" and followed[0].speech.text == "Bob"
    assert [h.text for h in fb.speaker.history] == ["Alice", "Bob"]


def test_selection_feedback_by_default_holds_the_engagement_then_goes_home():
    robot = SimRobot((0.0, 0.0, 0.0), CREATE_LIKE_LIMITS)
    robot.connect()
    fb = SelectionFeedback(robot, speaker=Speaker("silent"))
    assert fb.controller.config == ApproachConfig()  # gazesel's: engage_hold 8 s, return_home after 2 s
    steps, t = _drive(fb, robot, "p1", (1.5, 0.0), 12.0, 0.0)
    assert steps[-1].approach.state is ApproachState.ARRIVED and fb.controller.engaged == "p1"
    at = robot.pose_array().copy()
    steps, t = _drive(fb, robot, None, None, 7.5, t)  # withdrawn for less than engage_hold: stays
    assert {s.approach.state for s in steps} == {ApproachState.HOLDING} and np.allclose(robot.pose_array(), at)
    steps, t = _drive(fb, robot, None, None, 15.0, t)  # the withdrawal held (and return_delay within it)
    assert steps[0].approach.state is ApproachState.HOLDING
    assert ApproachState.WAITING not in {s.approach.state for s in steps}
    assert ApproachState.RETURNING in {s.approach.state for s in steps}
    assert steps[-1].approach.state is ApproachState.IDLE
    assert np.hypot(*robot.pose_array()[:2]) < 0.06  # home, within home_tolerance (+ a step)


def test_selection_feedback_halt_stops_even_when_the_controller_would_go_home():
    robot = SimRobot((0.0, 0.0, 0.0), CREATE_LIKE_LIMITS)
    robot.connect()
    fb = SelectionFeedback(robot, speaker=Speaker("silent"),
                           controller=ApproachController(ApproachConfig(return_home=True, return_delay=0.0)))
    _drive(fb, robot, "p1", (1.5, 0.0), 3.0, 0.0)
    assert robot.pose_array()[0] > 0.1
    step = fb.halt()
    assert step.applied.is_stop and step.identity is None and fb.identity is None


def test_a_robot_going_home_stops_where_it_bumps():
    """The bumper is read while deselected too: on its way home (gazesel's default approach)
    a robot that runs into someone stops there instead of pushing on."""
    bot = SimRobot((0.0, 0.0, 0.0), CREATE_LIKE_LIMITS)
    bot.connect()
    fb = SelectionFeedback(bot, speaker=Speaker("silent"), controller=ApproachController(ApproachConfig()))
    dt, t = 0.05, 0.0
    for _ in range(200):  # selected by a person 1.5 m ahead: drive up to her
        pose = bot.pose_array()
        fb.update("Mary", robot_pose=pose, face=(1.5 - pose[0], 0.0), now=t)
        bot.step(dt)
        t += dt
    assert bot.pose_array()[0] > 1.0
    bot.obstacles.append((0.6, 0.0, 0.15))  # someone steps between the robot and its start
    states = []
    for _ in range(400):  # withdrawn: after return_delay it turns and drives home
        step = fb.update(None, robot_pose=bot.pose_array(), now=t)
        states.append(step.approach.state)
        bot.step(dt)
        t += dt
    assert ApproachState.RETURNING in states and bot.read_sensors().bumped
    x = bot.pose_array()[0]
    assert x > 0.6 + 0.15 and states[-1] is ApproachState.IDLE  # it stopped at the obstacle, short of home
    assert bot.velocity == (0.0, 0.0)
