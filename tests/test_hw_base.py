"""The robot interface's values: Limits.clip, DriveCommand, SensorState, the error hierarchy."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from gazesel.hw.base import DriveCommand, Limits, NotConnectedError, RobotConnectionError, SensorState, check_speed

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
    import inspect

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
