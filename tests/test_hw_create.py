"""CreateRobot against the Open Interface emulator on a pseudo-terminal (tests/oi_emulator.py)."""

from __future__ import annotations

import math
import sys
import time

import numpy as np
import pytest

from gazesel.hw import oi
from gazesel.hw.base import NotConnectedError, RobotConnectionError
from gazesel.hw.create import CreateRobot, CreateSerialError, SafetyStopError

from oi_emulator import OIEmulator  # tests/ is on sys.path (conftest.py)

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="needs Linux pseudo-terminals")

MODELS = ["create", "create2"]


def wait_for(cond, timeout=2.0, step=0.005):
    """Poll *cond* until it holds or *timeout* seconds pass (bounded)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(step)
    return bool(cond())


@pytest.fixture(params=MODELS)
def emu(request):
    with OIEmulator(request.param) as e:
        yield e
        # the emulator checked every byte it received against the spec
        assert e.errors == []
        assert e.pending == b""


def robot_for(emu, **kw):
    kw.setdefault("settle_time", 0.0)
    return CreateRobot(emu.port, emu.model, **kw)


def test_construction_does_no_io():
    r = CreateRobot("/dev/gazesel-no-such-port", "create2")
    assert not r.is_connected and r.baudrate == 115200
    with pytest.raises(CreateSerialError, match="cannot open") as info:
        r.connect()
    assert isinstance(info.value, ConnectionError)


def test_bad_arguments():
    with pytest.raises(ValueError, match="model"):
        CreateRobot("loop://", "roomba")
    with pytest.raises(ValueError, match="mode"):
        CreateRobot("loop://", mode="passive")
    with pytest.raises(ValueError, match="watchdog_timeout"):
        CreateRobot("loop://", watchdog_timeout=-1)
    with pytest.raises(ValueError, match="command"):
        CreateRobot("loop://", command="pwm")


def test_connect_sends_start_then_safe_at_the_models_baud(emu):
    with robot_for(emu) as r:
        assert r.baudrate == emu.expected_baud
        assert wait_for(lambda: emu.mode == 2)
        ops = [op for _, op, _ in emu.commands]
        assert ops[:2] == [128, 131]
    assert wait_for(lambda: emu.mode == 1)  # close: Start again -> Passive


def test_full_mode(emu):
    with robot_for(emu, mode="full"):
        assert wait_for(lambda: emu.mode == 3)


def test_unconnected_robot_raises_a_connection_error(emu):
    r = robot_for(emu)
    with pytest.raises(NotConnectedError) as info:
        r.drive(0.1, 0.0)
    assert isinstance(info.value, ConnectionError)
    r.connect()
    r.connect()  # idempotent
    r.close()
    r.close()  # idempotent
    with pytest.raises(NotConnectedError):
        r.stop()
    with pytest.raises(NotConnectedError):
        r.read_sensors()


@pytest.mark.parametrize("command", ["drive_direct", "drive"])
@pytest.mark.parametrize("v,omega", [(0.2, 0.0), (0.0, 1.0), (0.0, -1.0), (0.2, 0.5), (-0.15, 0.3), (0.1, -0.8)])
def test_applied_command_matches_what_the_robot_does(emu, command, v, omega):
    # no watchdog: on a loaded machine it may stop the wheels before the reading (it has its own tests)
    with robot_for(emu, command=command, watchdog_timeout=None) as r:
        cmd = r.drive(v, omega)
        assert wait_for(lambda: len(emu.drives) >= 3)  # Start, Safe, then the command
        ev, eo = emu.wheel_twist()
        assert ev == pytest.approx(cmd.v, abs=1e-3)
        assert eo == pytest.approx(cmd.omega, abs=0.01)
        assert cmd.v == pytest.approx(v, abs=1e-3) and cmd.omega == pytest.approx(omega, abs=0.01)
        if omega > 0:
            assert emu.right_mm_s > emu.left_mm_s  # counter-clockwise: right wheel faster
        if omega < 0:
            assert emu.left_mm_s > emu.right_mm_s


@pytest.mark.parametrize("command", ["drive_direct", "drive"])
def test_random_commands_agree_with_the_emulators_reading_of_the_bytes(emu, command):
    """The emulator decodes the bytes with its own tables; the returned command must be what it does."""
    rng = np.random.default_rng(5)
    # no watchdog: a loaded machine can take longer than its 0.5 s between a command and its reading,
    # and its stop would then be what the emulator reads (the watchdog has its own tests)
    with robot_for(emu, command=command, watchdog_timeout=None) as r:
        # the open's Start and Safe stop the wheels when the emulator reads them: wait for those first,
        # or the first command's "a drive arrived" could be one of their stops
        assert wait_for(lambda: emu.mode == 2 and len(emu.drives) >= 2)  # Start's stop, then Safe's
        for _ in range(25):
            v, omega = rng.uniform(-0.6, 0.6), rng.uniform(-4.0, 4.0) * rng.integers(0, 2)
            n = len(emu.drives)
            cmd = r.drive(v, omega)
            assert wait_for(lambda n=n: len(emu.drives) > n)
            ev, eo = emu.wheel_twist()
            assert ev == pytest.approx(cmd.v, abs=1.5e-3) and eo == pytest.approx(cmd.omega, abs=0.02)
            assert max(abs(emu.left_mm_s), abs(emu.right_mm_s)) <= 500


def test_drive_uses_the_special_radii(emu):
    with robot_for(emu, command="drive") as r:
        r.drive(0.2, 0.0)
        r.drive(0.0, 1.0)
        r.drive(0.0, -1.0)
        assert wait_for(lambda: sum(op == 137 for _, op, _ in emu.commands) == 3)
        radii = [a[2] * 256 + a[3] for _, op, a in emu.commands if op == 137]
        assert radii == [0x8000, 0x0001, 0xFFFF]


def test_speed_is_clipped_to_500_mm_s_and_reported(emu):
    with robot_for(emu) as r:
        cmd = r.drive(2.0, 0.0)
        assert cmd.clipped and cmd.v == pytest.approx(0.5) and cmd.requested_v == 2.0
        assert wait_for(lambda: emu.left_mm_s == 500 and emu.right_mm_s == 500)
        cmd = r.drive(0.5, 2.0)  # outer wheel would exceed 500 mm/s: scaled, same arc
        assert cmd.clipped and cmd.omega / cmd.v == pytest.approx(4.0, rel=0.01)
        assert wait_for(lambda: max(abs(emu.left_mm_s), abs(emu.right_mm_s)) == 500)
        with pytest.raises(ValueError, match="v"):
            r.drive(math.nan, 0.0)
        with pytest.raises(TypeError, match="omega"):
            r.drive(0.1, "fast")


def test_close_stops_the_motors(emu):
    r = robot_for(emu)
    r.connect()
    r.drive(0.3, 0.0)
    assert wait_for(lambda: emu.left_mm_s == 300)
    r.close()
    assert wait_for(lambda: emu.left_mm_s == 0 and emu.right_mm_s == 0 and emu.mode == 1)


def test_watchdog_stops_after_the_timeout(emu):
    with robot_for(emu, watchdog_timeout=0.2) as r:
        r.drive(0.2, 0.0)
        assert wait_for(lambda: emu.left_mm_s == 200)
        t_cmd = emu.drives[-1][0]  # when the robot got the command
        assert wait_for(lambda: emu.left_mm_s == 0, timeout=2.0)
        t_stop = emu.drives[-1][0]
        assert 0.18 <= t_stop - t_cmd <= 0.6
        assert r.watchdog_stops == 1 and not r.moving


def test_watchdog_default_is_half_a_second(emu):
    with robot_for(emu) as r:
        assert r.watchdog_timeout == 0.5
        r.drive(0.1, 0.0)
        assert wait_for(lambda: emu.left_mm_s == 100)
        t_cmd = emu.drives[-1][0]
        assert wait_for(lambda: emu.left_mm_s == 0, timeout=3.0)
        assert 0.48 <= emu.drives[-1][0] - t_cmd <= 1.0


def test_watchdog_does_not_fire_while_commands_arrive(emu):
    with robot_for(emu, watchdog_timeout=0.4) as r:
        for _ in range(10):
            r.drive(0.1, 0.0)
            time.sleep(0.05)
        assert r.watchdog_stops == 0 and emu.left_mm_s == 100


def test_watchdog_stops_with_the_drive_command_too(emu):
    with robot_for(emu, command="drive", watchdog_timeout=0.2) as r:
        r.drive(0.2, 0.0)
        assert wait_for(lambda: emu.left_mm_s == 200 and emu.right_mm_s == 200)
        assert wait_for(lambda: emu.left_mm_s == 0 and emu.right_mm_s == 0, timeout=2.0)
        assert r.watchdog_stops == 1 and not r.moving


def test_no_watchdog_stop_after_the_robots_own_safety_stop(emu):
    with robot_for(emu, watchdog_timeout=0.2) as r:
        r.drive(0.2, 0.0)
        assert wait_for(lambda: emu.left_mm_s == 200)
        emu.set_sensor(9, 1)  # cliff left: the robot stops and goes Passive
        assert r.read_sensors().oi_mode == 1 and not r.moving  # the driver learns of the stop
        n = len(emu.drives)
        time.sleep(0.5)  # past the time-out: nothing is sent in Passive (the fixture checks for violations)
        assert r.watchdog_stops == 0 and len(emu.drives) == n


def test_read_sensors(emu):
    with robot_for(emu) as r:
        assert wait_for(lambda: emu.mode == 2)  # Safe has arrived
        emu.set_sensor(7, 0b00010)  # bump left
        emu.set_sensor(10, 1)  # cliff front left ... in Safe mode this stops the robot
        s = r.read_sensors()
        assert s.bump_left and not s.bump_right and s.cliff_front_left
        assert s.voltage == pytest.approx(15.8) and s.current == pytest.approx(-0.42)
        assert s.charge == pytest.approx(2.1) and s.capacity == pytest.approx(2.7)
        assert s.oi_mode == 1  # the spec's Safe-mode safety: cliff -> Passive
        assert (s.wheel_drop_caster is None) == (emu.model == "create2")
        emu.set_sensor(10, 0)
        r.resume_safe()
        assert r.read_sensors().oi_mode == 2


def test_wheel_drop_in_safe_mode_stops_and_drops_to_passive(emu):
    with robot_for(emu) as r:
        r.drive(0.2, 0.0)
        assert wait_for(lambda: emu.left_mm_s == 200)
        emu.set_sensor(7, 0b01000)  # left wheel drop
        assert emu.left_mm_s == 0
        s = r.read_sensors()
        assert s.wheel_drop_left and s.oi_mode == 1 and not s.safe_to_drive
        emu.set_sensor(7, 0)
        r.resume_safe()
        r.drive(0.1, 0.0)
        assert wait_for(lambda: emu.left_mm_s == 100)


def test_after_a_safety_stop_drive_refuses_instead_of_being_ignored(emu):
    r = robot_for(emu)
    r.connect()
    r.drive(0.2, 0.0)
    assert wait_for(lambda: emu.left_mm_s == 200)
    emu.set_sensor(9, 1)  # cliff left: the robot stops and goes Passive
    assert r.read_sensors().oi_mode == 1
    with pytest.raises(SafetyStopError, match="resume_safe"):
        r.drive(0.1, 0.0)
    assert r.stop().is_stop  # stopping is already true; nothing is sent
    r.close()  # no Drive Direct in Passive mode (the fixture checks the emulator saw no violation)
    assert wait_for(lambda: emu.mode == 1)


def test_stream_with_checksums(emu):
    with robot_for(emu) as r:
        r.start_stream([7, 29, 22])
        emu.set_sensor(7, 1)
        assert wait_for(lambda: emu.frames_sent >= 2)
        frame = r.read_stream(timeout=1.0)
        assert frame == {7: 1, 29: 537, 22: 15800}
        emu.corrupt_next = 3
        before = emu.frames_sent
        assert wait_for(lambda: emu.frames_sent >= before + 5)
        r.read_stream(timeout=1.0)
        assert r.stream_errors >= 1  # the corrupted frames were dropped, not decoded
        with pytest.raises(RuntimeError, match="stream"):
            r.query([7])  # a Query List answer would be mixed into the stream
        s = r.read_sensors()  # from the stream instead
        assert s.bump_right and s.voltage == pytest.approx(15.8)
        r.stop_stream()
        assert not emu.streaming
        assert r.read_sensors().bump_right  # Query List works again


def test_short_answer_is_a_connection_error_and_stops(emu):
    r = robot_for(emu, timeout=0.2)
    r.connect()
    r.drive(0.2, 0.0)
    emu.answer_short = True
    with pytest.raises(CreateSerialError, match="expected") as info:
        r.read_sensors()
    assert isinstance(info.value, RobotConnectionError) and isinstance(info.value, ConnectionError)
    assert not r.is_connected
    assert wait_for(lambda: emu.left_mm_s == 0)  # the driver's best-effort stop arrived
    r.close()  # still fine


def test_serial_error_raises_connection_error():
    with OIEmulator("create") as emu:
        r = CreateRobot(emu.port, "create", settle_time=0.0)
        r.connect()
        emu.hang_up()  # the cable is pulled
        with pytest.raises(CreateSerialError) as info:
            for _ in range(50):  # the first writes may still land in the pty buffer
                r.drive(0.1, 0.0)
                r.read_sensors()
        assert isinstance(info.value, ConnectionError)
        assert not r.is_connected
        with pytest.raises(NotConnectedError):
            r.drive(0.1, 0.0)
        r.close()


def test_emulator_catches_protocol_violations():
    """The harness itself: bytes that break the spec are reported, not accepted."""
    import serial

    with OIEmulator("create") as emu:
        with serial.Serial(emu.port, 57600, timeout=0.2) as s:
            s.write(bytes([131]))  # Safe before Start
            s.write(bytes([128]) + oi.encode_drive(100, 0x8000))  # Drive in Passive
            s.write(bytes([128, 131, 137, 0x01, 0xF5, 0x80, 0x00]))  # 501 mm/s
            s.write(bytes([173]))  # Create 2 only
            assert wait_for(lambda: len(emu.errors) >= 4)
        text = "\n".join(emu.errors)
        assert "131 sent in Off mode" in text and "137 sent in Passive mode" in text
        assert "501" in text and "unknown opcode 173" in text
    with OIEmulator("create2") as emu:
        with serial.Serial(emu.port, 57600, timeout=0.2) as s:  # wrong baud for a Create 2
            s.write(bytes([128]))
            assert wait_for(lambda: len(emu.errors) >= 1)
        assert "baud" in emu.errors[0]
