"""SimRobot: unicycle kinematics against closed-form arcs, limits, watchdog, bumps."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from gazesel.hw.base import Limits, NotConnectedError
from gazesel.hw.twin import CREATE_LIKE_LIMITS, SimRobot

FREE = Limits(max_v=10.0, max_omega=10.0)  # no acceleration limits: exact kinematics


def arc(pose, v, omega, t):
    """Closed-form unicycle motion at constant (v, omega) for t seconds.

    ``r (sin th2 - sin th)`` written as ``2 r sin(h) cos(th + h)`` with ``h = omega t / 2``, and
    ``2 r sin(h)`` as ``v t sin(h) / h`` (likewise for y): the same arc, without the
    cancellation that made the difference form wrong by 5e-5 m at omega = 1.3e-12 rad/s, nor
    the overflow of ``v / omega`` for a subnormal omega (hypothesis found both; the simulator
    was right).
    """
    x, y, th = pose
    h = omega * t / 2.0
    th2 = th + omega * t
    mid = th + h
    chord = v * t * (math.sin(h) / h if h != 0.0 else 1.0)
    return np.array([x + chord * math.cos(mid), y + chord * math.sin(mid),
                     math.atan2(math.sin(th2), math.cos(th2))])


def test_straight_line_exact():
    r = SimRobot((1.0, 2.0, math.pi / 2), FREE, watchdog_timeout=None)
    r.connect()
    r.drive(0.25, 0.0)
    for _ in range(40):
        r.step(0.05)
    assert r.time == pytest.approx(2.0)
    np.testing.assert_allclose(r.pose_array(), [1.0, 2.5, math.pi / 2], atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(
    x=st.floats(-5, 5), y=st.floats(-5, 5), th=st.floats(-3.1, 3.1),
    v=st.floats(-1.0, 1.0), omega=st.floats(-3.0, 3.0), t=st.floats(0.05, 3.0),
)
@example(x=0.0, y=0.0, th=1.0, v=1.0, omega=1.2879332243171596e-12, t=1.0)  # the cancellation case
@example(x=0.0, y=0.0, th=0.0, v=1.0, omega=2.2250738585e-313, t=1.0)  # subnormal: v / omega overflowed
@example(x=0.0, y=0.0, th=0.0, v=1.0, omega=3.0, t=3.0)  # 9 rad: more than a full turn
def test_arcs_match_the_closed_form(x, y, th, v, omega, t):
    r = SimRobot((x, y, th), FREE, watchdog_timeout=None)
    r.connect()
    r.drive(v, omega)
    r.step(t)
    want = arc((x, y, th), v, omega, t)
    got = r.pose_array()
    np.testing.assert_allclose(got[:2], want[:2], atol=1e-9)
    assert math.cos(got[2] - want[2]) == pytest.approx(1.0, abs=1e-9)
    assert -math.pi < got[2] <= math.pi


def test_speed_limits_are_clipped_and_reported():
    r = SimRobot(limits=CREATE_LIKE_LIMITS)
    r.connect()
    cmd = r.drive(1.0, 0.0)
    assert cmd.clipped and cmd.v == pytest.approx(0.5)
    cmd = r.drive(0.5, 2.0)  # outer wheel 0.5 + 2 * 0.129 > 0.5 m/s: scaled, same arc
    assert cmd.clipped and cmd.omega / cmd.v == pytest.approx(4.0)
    assert abs(cmd.v) + abs(cmd.omega) * 0.129 == pytest.approx(0.5)
    cmd = r.drive(0.1, 0.2)
    assert not cmd.clipped


def test_acceleration_limits():
    lim = Limits(max_v=1.0, max_omega=2.0, max_accel=0.5, max_alpha=1.0)
    r = SimRobot(limits=lim, watchdog_timeout=None)
    r.connect()
    r.drive(1.0, 2.0)
    r.step(0.4)
    assert r.velocity == pytest.approx((0.2, 0.4))
    r.step(10.0)
    assert r.velocity == pytest.approx((1.0, 2.0))
    r.drive(0.0, 0.0)
    r.step(1.0)
    assert r.velocity == pytest.approx((0.5, 1.0))  # braking takes time too


def test_watchdog_in_simulated_time():
    r = SimRobot(limits=FREE, watchdog_timeout=0.5)
    r.connect()
    r.drive(0.2, 0.0)
    r.step(0.49)
    assert r.command == (0.2, 0.0)
    r.step(0.03)
    assert r.command == (0.0, 0.0) and r.watchdog_stops == 1
    x = r.pose_array()[0]
    assert x == pytest.approx(0.2 * 0.5, abs=0.2 * 0.011)  # it moved only until the watchdog fired


def test_the_watchdog_is_the_base_classs_on_simulated_time_without_a_thread():
    import threading

    r = SimRobot(limits=FREE, watchdog_timeout=0.2)
    before = threading.active_count()
    r.connect()
    assert threading.active_count() == before  # no watchdog thread: simulated time only
    r.drive(0.1, 0.0)
    assert r.moving and not r.check_watchdog()  # 0 simulated seconds have passed
    r.step(0.25)
    assert not r.moving and r.command == (0.0, 0.0) and r.watchdog_stops == 1
    r.drive(0.1, 0.0)
    for _ in range(10):  # commands every 0.1 s: no stop
        r.step(0.1)
        r.drive(0.1, 0.0)
    assert r.watchdog_stops == 1 and r.moving
    r.close()
    assert not r.moving and r.velocity == (0.0, 0.0)


def test_deterministic():
    def run():
        r = SimRobot((0.1, -0.2, 0.3))
        r.connect()
        for k in range(100):
            r.drive(0.3 * math.sin(k / 7), math.cos(k / 5))
            r.step(0.05)
        return r.pose_array(), r.time

    (a, ta), (b, tb) = run(), run()
    assert ta == tb and np.array_equal(a, b)


def test_obstacle_presses_the_bumper_and_blocks():
    r = SimRobot((0.0, 0.0, 0.0), FREE, radius=0.17, obstacles=[(1.0, 0.05, 0.2)])
    r.connect()
    for _ in range(100):
        r.drive(0.3, 0.0)
        r.step(0.05)
    s = r.read_sensors()
    assert s.bump_left and not s.bump_right
    x, y, _ = r.pose_array()
    assert math.hypot(1.0 - x, 0.05 - y) == pytest.approx(0.37, abs=1e-3)  # at the contact, not through it
    r.drive(-0.2, 0.0)
    r.step(0.5)
    assert not r.read_sensors().bumped


def test_life_cycle_and_errors():
    r = SimRobot()
    with pytest.raises(NotConnectedError):
        r.drive(0.1, 0.0)
    with r:
        r.drive(0.1, 0.0)
        r.step(0.1)
    r.close()  # idempotent
    assert r.velocity == (0.0, 0.0) and not r.is_connected
    with pytest.raises(ValueError, match="pose"):
        SimRobot((0.0, 0.0))
    with pytest.raises(ValueError, match="dt"):
        SimRobot().step(-0.1)
    with pytest.raises(ValueError, match="max_v"):
        Limits(max_v=0.0, max_omega=1.0)
    r.forced_sensors["wheel_drop_left"] = True
    r.connect()
    assert r.read_sensors().wheel_dropped


def test_every_public_member_of_simrobot_is_documented():
    import inspect

    from gazesel.hw.twin import SimRobot

    for name, member in vars(SimRobot).items():
        if name.startswith("_"):
            continue
        target = member.fget if isinstance(member, property) else getattr(SimRobot, name)
        if callable(target):
            assert inspect.getdoc(target), name
