"""The robot interface's values: Limits.clip, DriveCommand, SensorState, the error hierarchy."""

from __future__ import annotations

import inspect
import math
import threading
import time

import pytest
from hypothesis import given
from hypothesis import strategies as st

from gazesel.hw.base import (
    DriveCommand,
    Limits,
    NotConnectedError,
    Robot,
    RobotConnectionError,
    SensorState,
    check_speed,
)

LIM = Limits(max_v=0.5, max_omega=3.0, max_wheel_speed=0.5, wheel_base=0.258)


@given(v=st.floats(-5, 5), omega=st.floats(-20, 20))
def test_clip_stays_within_limits_keeps_the_arc_and_is_idempotent(v, omega):
    cv, co = LIM.clip(v, omega)
    assert abs(cv) <= 0.5 + 1e-12 and abs(co) <= 3.0 + 1e-12
    assert abs(cv) + abs(co) * 0.129 <= 0.5 + 1e-12
    # one common factor in [0, 1]: the same direction of travel and the same curvature
    assert cv * v >= 0 and co * omega >= 0 and abs(cv) <= abs(v) and abs(co) <= abs(omega)
    if abs(v) > 1e-6 and abs(omega) > 1e-6:
        assert co / cv == pytest.approx(omega / v, rel=1e-9)
    assert LIM.clip(cv, co) == (cv, co)


def test_clip_leaves_admissible_commands_alone():
    assert LIM.clip(0.2, 1.0) == (0.2, 1.0)
    assert LIM.clip(-0.5, 0.0) == (-0.5, 0.0)


def test_limits_validation():
    with pytest.raises(ValueError, match="max_omega"):
        Limits(max_v=1.0, max_omega=-1.0)
    with pytest.raises(ValueError, match="wheel_base"):
        Limits(max_v=1.0, max_omega=1.0, max_wheel_speed=0.5)
    with pytest.raises(ValueError, match="max_accel"):
        Limits(max_v=1.0, max_omega=1.0, max_accel=math.nan)


def test_drive_command_flags():
    assert DriveCommand(0.5, 0.0, 2.0, 0.0).clipped
    assert not DriveCommand(0.2, 0.1, 0.2, 0.1).clipped
    assert DriveCommand(0.0, 0.0, 0.3, 0.0).is_stop


def test_sensor_state_summaries():
    s = SensorState()
    assert s.safe_to_drive and not s.bumped and s.battery_fraction is None
    assert SensorState(bump_right=True).bumped
    assert SensorState(wheel_drop_caster=True).wheel_dropped
    assert SensorState(charge=3.0, capacity=2.0).battery_fraction == 1.0


def test_errors_subclass_the_builtin():
    assert issubclass(NotConnectedError, ConnectionError)
    assert issubclass(RobotConnectionError, ConnectionError)


@pytest.mark.parametrize("bad,err", [(True, TypeError), ("1", TypeError), (1j, TypeError), (math.inf, ValueError),
                                     (None, TypeError)])
def test_check_speed(bad, err):
    with pytest.raises(err, match="v"):
        check_speed(bad, "v")


def test_every_public_member_of_the_hw_api_is_documented():
    import gazesel.hw as hw

    missing = []
    for name in hw.__all__:
        obj = getattr(hw, name)
        if not inspect.isclass(obj) or obj.__module__ == "gazesel.hw.approach":
            continue
        for attr, member in vars(obj).items():
            if attr.startswith("_"):
                continue
            target = member.fget if isinstance(member, property) else getattr(obj, attr)
            if callable(target) and not inspect.getdoc(target):
                missing.append(f"{name}.{attr}")
    assert missing == []


# -- the Robot base class: public hooks, the template methods and the watchdog -------------------


class ManualClock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


class RecordingRobot(Robot):
    """A user's driver: the four public hooks and nothing else."""

    def __init__(self, watchdog_timeout=0.5, **kw):
        super().__init__(Limits(max_v=1.0, max_omega=2.0), watchdog_timeout=watchdog_timeout, **kw)
        self.sent: list[tuple[float, float, float]] = []  # (monotonic time, v, omega)
        self.events: list[str] = []
        self.answer = None
        self.fail_with: Exception | None = None

    def open_link(self):
        self.events.append("open")

    def apply_velocity(self, v, omega):
        if self.fail_with is not None:
            raise self.fail_with
        self.sent.append((time.monotonic(), v, omega))
        return self.answer

    def close_link(self):
        self.events.append("close")

    def read_sensors(self):
        self._require_connected()
        return SensorState(bump_left=True)


def test_every_abstract_method_of_robot_is_public_and_documented():
    import pydoc

    assert Robot.__abstractmethods__ == {"open_link", "apply_velocity", "close_link", "read_sensors"}
    for name in Robot.__abstractmethods__:
        assert inspect.getdoc(getattr(Robot, name)), name
    text = pydoc.render_doc(Robot, renderer=pydoc.plaintext)  # type: ignore[attr-defined]
    for name in ("open_link", "apply_velocity", "close_link", "read_sensors", "check_watchdog", "watchdog_timeout"):
        assert name in text, name
    assert "_apply" not in text.replace("apply_velocity", "")


def test_a_driver_missing_a_hook_cannot_be_built_and_the_error_names_it():
    class NoSensors(Robot):
        def open_link(self): ...
        def apply_velocity(self, v, omega): ...
        def close_link(self): ...

    with pytest.raises(TypeError, match="read_sensors"):
        NoSensors(Limits(1.0, 1.0))  # type: ignore[abstract]


def test_the_templates_call_the_hooks_clip_and_keep_the_life_cycle():
    r = RecordingRobot(watchdog_timeout=None)
    with pytest.raises(NotConnectedError, match="RecordingRobot: not connected"):
        r.drive(0.1, 0.0)
    with r:
        r.connect()  # a no-op when connected
        assert r.is_connected and r.events == ["open"]
        cmd = r.drive(2.0, 0.0)  # None from the hook: it did what it was sent (after the limits)
        assert (cmd.v, cmd.omega, cmd.clipped) == (1.0, 0.0, True) and r.moving
        r.answer = (0.25, 0.5)  # the hook's answer is what the robot does
        cmd = r.drive(0.3, 0.5)
        assert (cmd.v, cmd.omega, cmd.requested_v) == (0.25, 0.5, 0.3)
        assert r.stop().is_stop is False  # the hook still answers (0.25, 0.5): reported as is
        r.answer = None
        assert r.stop().is_stop and not r.moving
        assert r.read_sensors().bump_left
    assert not r.is_connected and r.events == ["open", "close"]
    r.close()  # idempotent: the hook is called again and must be
    assert r.events == ["open", "close", "close"]
    with pytest.raises(NotConnectedError):
        r.read_sensors()


@pytest.mark.parametrize("answer", [(1.0,), (0.1, math.nan), ("0.1", 0.0), 0.1, [0.1, 0.0], (True, 0.0)])
def test_a_hook_answer_that_is_not_a_command_is_a_type_error_naming_the_hook(answer):
    with RecordingRobot(watchdog_timeout=None) as r:
        r.answer = answer
        with pytest.raises(TypeError, match=r"RecordingRobot.apply_velocity: expected None or a tuple"):
            r.drive(0.1, 0.0)


def test_a_broken_link_in_the_hook_closes_the_robot_and_propagates():
    r = RecordingRobot(watchdog_timeout=None)
    r.connect()
    r.fail_with = RobotConnectionError("cable pulled")
    with pytest.raises(RobotConnectionError, match="cable pulled"):
        r.drive(0.1, 0.0)
    assert not r.is_connected and r.events == ["open", "close"]
    r2 = RecordingRobot(watchdog_timeout=None)
    r2.connect()
    r2.fail_with = ValueError("other")  # any other error leaves the robot connected
    with pytest.raises(ValueError, match="other"):
        r2.drive(0.1, 0.0)
    assert r2.is_connected
    r2.close()


def test_watchdog_timeout_is_checked_by_the_base_class():
    with pytest.raises(ValueError, match="watchdog_timeout"):
        RecordingRobot(watchdog_timeout=-1)
    with pytest.raises(ValueError, match="watchdog_timeout"):
        RecordingRobot(watchdog_timeout=math.nan)
    with pytest.raises(TypeError, match="clock"):
        RecordingRobot(clock=3.0)
    assert RecordingRobot().watchdog_timeout == 0.5  # a user driver has it by default


def test_the_watchdog_on_a_clock_of_the_drivers_own():
    clock = ManualClock()
    r = RecordingRobot(watchdog_timeout=0.5, clock=clock, watchdog_thread=False)
    r.connect()
    assert not r.check_watchdog()  # not moving: nothing to stop
    r.drive(0.2, 0.0)
    clock.t = 0.5
    assert not r.check_watchdog() and r.moving  # exactly the timeout: not yet
    clock.t = 0.5001
    assert r.check_watchdog() and not r.moving and r.watchdog_stops == 1
    assert [(v, w) for _, v, w in r.sent] == [(0.2, 0.0), (0.0, 0.0)]
    clock.t = 5.0
    assert not r.check_watchdog() and r.watchdog_stops == 1  # one stop per silence
    r.drive(0.0, 0.3)
    clock.t = 5.4
    r.drive(0.0, 0.3)  # a fresh command restarts the time-out
    clock.t = 5.8
    assert not r.check_watchdog()
    r.note_stopped()  # the robot stopped itself: nothing left for the watchdog
    clock.t = 10.0
    assert not r.check_watchdog() and r.watchdog_stops == 1
    r.close()
    off = RecordingRobot(watchdog_timeout=None, clock=clock, watchdog_thread=False)
    off.connect()
    off.drive(0.2, 0.0)
    clock.t = 100.0
    assert not off.check_watchdog() and off.moving


def test_the_watchdog_thread_looks_again_at_the_deadline_not_a_period_late():
    """It sleeps a period (50 ms) while nothing moves, and no longer than to a millisecond past
    a moving robot's deadline, so the stop comes on time (never before: the check is strict)."""
    clock = ManualClock()
    r = RecordingRobot(watchdog_timeout=0.5, clock=clock, watchdog_thread=False)
    r.connect()
    assert r._watch_wait(0.5, 0.05) == 0.05  # not moving
    r.drive(0.2, 0.0)  # at t = 0
    clock.t = 0.3
    assert r._watch_wait(0.5, 0.05) == 0.05
    clock.t = 0.48
    assert r._watch_wait(0.5, 0.05) == pytest.approx(0.021)
    clock.t = 0.52
    assert r._watch_wait(0.5, 0.05) == 1e-3  # overdue: at once
    r.close()


def _watchdog_threads():
    return [t for t in threading.enumerate() if t.name.startswith("gazesel-watchdog-")]


def test_a_user_driver_gets_the_watchdog_thread_without_writing_any_code():
    before = len(_watchdog_threads())
    r = RecordingRobot(watchdog_timeout=0.2)
    with r:
        assert len(_watchdog_threads()) == before + 1
        for _ in range(6):  # commands keep coming: no stop
            r.drive(0.2, 0.0)
            time.sleep(0.05)
        assert r.watchdog_stops == 0
        t_last = r.sent[-1][0]
        deadline = time.monotonic() + 3.0
        while r.moving and time.monotonic() < deadline:
            time.sleep(0.01)
        assert not r.moving and r.watchdog_stops == 1
        t_stop, v, w = r.sent[-1]
        assert (v, w) == (0.0, 0.0) and 0.2 <= t_stop - t_last <= 0.6
        time.sleep(0.3)
        assert r.watchdog_stops == 1 and len(r.sent) == 7  # one stop per silence
    deadline = time.monotonic() + 2.0
    while len(_watchdog_threads()) > before and time.monotonic() < deadline:
        time.sleep(0.01)
    assert len(_watchdog_threads()) == before  # close() ends the thread


def test_a_broken_link_during_the_watchdogs_stop_closes_the_robot(caplog):
    r = RecordingRobot(watchdog_timeout=0.1)
    r.connect()
    r.drive(0.2, 0.0)
    r.fail_with = RobotConnectionError("gone")
    deadline = time.monotonic() + 3.0
    while r.is_connected and time.monotonic() < deadline:
        time.sleep(0.01)
    assert not r.is_connected and r.events == ["open", "close"] and r.watchdog_stops == 0
    assert "the watchdog's stop failed (gone); closing" in caplog.text
    r.close()
