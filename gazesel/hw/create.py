"""An iRobot Create (original or Create 2) over its Open Interface, with pyserial.

The paper's robots are original iRobot Creates (57600 baud); the Create 2 (115200 baud)
speaks the same commands. Opcodes, layouts and sources: :mod:`gazesel.hw.oi`.

Safety:

* the motors are stopped on :meth:`CreateRobot.close`, by the base class's **watchdog**
  (:class:`~gazesel.hw.base.Robot`) when no drive command has arrived for
  ``watchdog_timeout`` seconds (default 0.5 s; a background thread that sleeps on an
  event, not a busy loop), and on any serial error, after which the robot closes itself
  and raises :class:`CreateSerialError` (a ``ConnectionError``);
* Safe mode (the default) keeps the robot's own cliff, wheel-drop and charger safety:
  on such an event the robot stops and falls back to Passive mode, where it ignores
  drive commands. :meth:`CreateRobot.read_sensors` (or a stream with packet 35) reports
  the OI mode; once Passive has been seen, :meth:`drive` raises :class:`SafetyStopError`
  instead of sending commands the robot would ignore, and :meth:`CreateRobot.resume_safe`
  puts it back into Safe mode.

Nothing happens at construction: the port opens in :meth:`CreateRobot.connect`.
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

from .._validate import check_count, check_number
from . import oi
from .base import Limits, NotConnectedError, Robot, RobotConnectionError, RobotError, SensorState

__all__ = ["CreateRobot", "CreateSerialError", "SafetyStopError", "create_limits"]


class CreateSerialError(RobotConnectionError):
    """The serial link to the Create failed or the robot broke the protocol."""


class SafetyStopError(RobotError):
    """The Create stopped itself (Safe mode: wheel drop, cliff or charger) and is in Passive
    mode, where it ignores drive commands; :meth:`CreateRobot.resume_safe` re-enables them."""


def create_limits(model: str = "create", max_v: float = 0.5, max_omega: float | None = None) -> Limits:
    """Limits of a Create: each wheel at most 500 mm/s (Drive and Drive Direct's range).

    ``max_omega`` defaults to the turn in place at full wheel speed, ``0.5 / (b / 2)``.
    """
    m = oi.get_model(model)
    wheel = oi.MAX_VELOCITY_MM_S / 1000.0
    if max_omega is None:
        max_omega = wheel / (m.wheel_base / 2.0)
    return Limits(max_v=min(max_v, wheel), max_omega=max_omega, max_wheel_speed=wheel, wheel_base=m.wheel_base)


def _serial_module() -> Any:
    try:
        import serial  # pyserial
    except ImportError as exc:  # pragma: no cover - pyserial is in the hw extra
        raise ImportError("CreateRobot needs pyserial: pip install 'gazesel[hw]'") from exc
    return serial


class CreateRobot(Robot):
    """An iRobot Create driven over its serial Open Interface.

    ``port`` is a device (``/dev/ttyUSB0``) or any pyserial URL (``loop://``,
    ``socket://127.0.0.1:port``). ``model`` is ``"create"`` (57600 baud, 258 mm wheel
    base) or ``"create2"`` (115200 baud, 235 mm); ``baudrate`` and ``wheel_base``
    override the model's values. ``mode`` is ``"safe"`` or ``"full"``. ``command`` picks
    the wire command for :meth:`drive`: ``"drive_direct"`` (145, wheel speeds: any
    ``(v, omega)`` within the limits, default) or ``"drive"`` (137, velocity and radius,
    with the special radii for straight and turning in place; arcs wider than 2 m go
    straight, which the returned command shows).

    ``watchdog_timeout`` (s, ``None`` disables it) stops the motors when no drive command
    arrives in time. ``timeout`` bounds every serial read (s). ``settle_time`` is a pause
    after the mode commands, as drivers such as libcreate and pycreate2 make; it is not a
    value from the OI specification.
    """

    def __init__(
        self,
        port: str,
        model: str = "create",
        *,
        baudrate: int | None = None,
        wheel_base: float | None = None,
        mode: str = "safe",
        command: str = "drive_direct",
        watchdog_timeout: float | None = 0.5,
        timeout: float = 0.5,
        settle_time: float = 0.05,
        limits: Limits | None = None,
        serial_factory: Callable[..., Any] | None = None,
    ) -> None:
        if not isinstance(port, str) or not port:
            raise TypeError(f"port: expected a device path or pyserial URL, got {port!r}")
        self.model = oi.get_model(model)
        if mode not in ("safe", "full"):
            raise ValueError(f"mode: expected 'safe' or 'full', got {mode!r}")
        if command not in ("drive_direct", "drive"):
            raise ValueError(f"command: expected 'drive_direct' or 'drive', got {command!r}")
        if baudrate is not None:
            check_count(baudrate, "baudrate")
        for name, val in (("timeout", timeout), ("settle_time", settle_time)):
            check_number(val, name, allow_zero=True, unit="seconds")
        self.wheel_base = check_number(self.model.wheel_base if wheel_base is None else wheel_base,
                                       "wheel_base", unit="metres")
        if limits is None:
            wheel = oi.MAX_VELOCITY_MM_S / 1000.0
            limits = Limits(max_v=wheel, max_omega=wheel / (self.wheel_base / 2.0),
                            max_wheel_speed=wheel, wheel_base=self.wheel_base)
        super().__init__(limits, watchdog_timeout=watchdog_timeout)
        self.port = port
        self.baudrate = int(baudrate or self.model.baudrate)
        self.mode = mode
        self.command = command
        self.timeout = float(timeout)
        self.settle_time = float(settle_time)
        self._serial_factory = serial_factory
        self._ser: Any = None
        self._lock = threading.RLock()  # the serial port (inside the base class's command lock)
        self._stream: oi.StreamParser | None = None
        self._passive = False  # the robot reported Passive mode (its own safety stop)

    # -- life cycle ---------------------------------------------------------------
    @property
    def is_connected(self) -> bool:
        """True while the serial port is open (between :meth:`connect` and :meth:`close`)."""
        return self._ser is not None

    def open_link(self) -> None:
        """Open the port, send Start and Safe (or Full); :meth:`connect` calls it."""
        with self._lock:
            if self._ser is not None:
                return
            factory = self._serial_factory
            if factory is None:
                factory = _serial_module().serial_for_url
            try:
                ser = factory(self.port, baudrate=self.baudrate, bytesize=8, parity="N", stopbits=1,
                              xonxoff=False, rtscts=False, timeout=self.timeout, write_timeout=self.timeout)
            except Exception as exc:  # SerialException, OSError, ValueError from the URL parser
                raise CreateSerialError(f"CreateRobot: cannot open {self.port!r}: {exc}") from exc
            self._ser = ser
            try:
                ser.reset_input_buffer()
            except Exception as exc:
                raise self._fail("serial reset failed", exc) from exc
            self._write(oi.encode_start())
            self._pause()
            self._write(oi.encode_safe() if self.mode == "safe" else oi.encode_full())
            self._pause()
            self._passive = False

    def _pause(self) -> None:
        if self.settle_time > 0:
            time.sleep(self.settle_time)

    def close_link(self) -> None:
        """Stop the motors, stop any stream, return the OI to Passive and close the port
        (:meth:`close` calls it after stopping the watchdog)."""
        with self._lock:
            ser = self._ser
            if ser is None:
                return
            try:
                if not self._passive:  # in Passive the robot has stopped itself and takes no drive
                    ser.write(oi.encode_drive_direct(left_mm_s=0, right_mm_s=0))
                if self._stream is not None:
                    ser.write(oi.encode_pause_stream(False))
                ser.write(oi.encode_start())  # Start from Safe/Full -> Passive
                ser.flush()
            except Exception:
                pass  # closing anyway; the robot's own safety and our stop attempt are all we have
            finally:
                self._stream = None
                self._ser = None
                self.note_stopped()
                with contextlib.suppress(Exception):
                    ser.close()

    # -- serial I/O ---------------------------------------------------------------------
    def _fail(self, what: str, exc: BaseException | None) -> CreateSerialError:
        """Try to stop the motors, close the port, and return the error to raise."""
        with self._lock:
            ser = self._ser
            if ser is not None and not self._passive:
                with contextlib.suppress(Exception):
                    ser.write(oi.encode_drive_direct(left_mm_s=0, right_mm_s=0))
            self._stream = None
            self._ser = None  # the watchdog thread sees it and ends
            self.note_stopped()
            if ser is not None:
                with contextlib.suppress(Exception):
                    ser.close()
        detail = f": {exc}" if exc is not None else ""
        return CreateSerialError(
            f"CreateRobot({self.port!r}): {what}{detail}; "
            "a stop was sent if the link allowed it, and the robot is closed"
        )

    def _write(self, data: bytes) -> None:
        ser = self._ser
        if ser is None:
            raise NotConnectedError("CreateRobot: not connected; call connect() first")
        try:
            n = ser.write(data)
            ser.flush()
        except Exception as exc:
            raise self._fail("serial write failed", exc) from exc
        if n is not None and n != len(data):
            raise self._fail(f"serial write sent {n} of {len(data)} bytes", None)

    def _read_exact(self, n: int) -> bytes:
        ser = self._ser
        deadline = time.monotonic() + self.timeout
        buf = bytearray()
        try:
            while len(buf) < n and time.monotonic() < deadline:
                chunk = ser.read(n - len(buf))
                if chunk:
                    buf += chunk
        except Exception as exc:
            raise self._fail("serial read failed", exc) from exc
        if len(buf) != n:
            raise self._fail(f"expected {n} bytes within {self.timeout:g} s, got {len(buf)}", None)
        return bytes(buf)

    # -- motion ---------------------------------------------------------------------------
    def apply_velocity(self, v: float, omega: float) -> tuple[float, float]:
        """Send Drive Direct (145) or Drive (137); returns the command after the protocol's
        mm/s and mm rounding. In Passive mode a stop is a no-op and any other command raises
        :class:`SafetyStopError`."""
        if self.command == "drive_direct":
            left, right = oi.twist_to_wheels(v, omega, self.wheel_base)
            data = oi.encode_drive_direct(left_mm_s=left, right_mm_s=right)
            applied = oi.wheels_to_twist(left, right, self.wheel_base)
        else:
            vel, rad = oi.twist_to_drive(v, omega, self.wheel_base)
            data = oi.encode_drive(vel, rad)
            applied = oi.drive_to_twist(vel, rad, self.wheel_base)
        with self._lock:
            self._require_connected()
            if self._passive:
                if applied == (0.0, 0.0):
                    return applied  # stopped already: the robot's own safety stopped it
                raise SafetyStopError(
                    "CreateRobot: the robot reported Passive mode after a safety stop (wheel drop, cliff "
                    "or charger) and ignores drive commands; clear the cause and call resume_safe()"
                )
            self._write(data)
        return applied

    def resume_safe(self) -> None:
        """Send Safe (or Full) again, e.g. after a wheel drop put the robot in Passive mode."""
        with self._lock:
            self._require_connected()
            self._write(oi.encode_safe() if self.mode == "safe" else oi.encode_full())
            self._passive = False
            self.note_stopped()

    def _note_mode(self, values: dict[int, int]) -> dict[int, int]:
        if 35 in values:
            passive = values[35] == oi.OIMode.PASSIVE
            if passive and not self._passive:
                self.note_stopped()  # the robot stopped its wheels itself
            self._passive = passive
        return values

    # -- sensors ----------------------------------------------------------------------------
    def query(self, ids: Sequence[int]) -> dict[int, int]:
        """Query List (149): the raw values of the packets ``ids``, length and range checked."""
        data = oi.encode_query_list(ids, self.model)
        with self._lock:
            self._require_connected()
            if self._stream is not None:
                raise RuntimeError("CreateRobot.query: a sensor stream is running; use read_stream() or stop_stream()")
            try:
                self._ser.reset_input_buffer()  # drop stale bytes so the answer lines up
            except Exception as exc:
                raise self._fail("serial reset failed", exc) from exc
            self._write(data)
            need = sum(self.model.packet(i).size for i in ids)
            raw = self._read_exact(need)
            try:
                return self._note_mode(oi.decode_packets(ids, raw, self.model))
            except oi.OIProtocolError as exc:
                raise self._fail("bad sensor answer", exc) from exc

    def read_sensors(self) -> SensorState:
        """Bumps, wheel drops, cliffs, battery and OI mode (packets 7, 9-12, 21-26, 35).

        With a stream running (:meth:`start_stream`) the newest good frame is used (its
        packets only); otherwise one Query List (149) is sent.
        """
        if self._stream is not None:
            return oi.sensor_state(self.read_stream(), self.model)
        return oi.sensor_state(self.query(oi.STATE_PACKETS), self.model)

    def start_stream(self, ids: Sequence[int] = oi.STATE_PACKETS) -> None:
        """Stream (148): the robot sends the packets every 15 ms in checksummed frames."""
        parser = oi.StreamParser(ids, self.model)
        with self._lock:
            self._require_connected()
            self._write(oi.encode_stream(ids, self.model))
            self._stream = parser

    def stop_stream(self) -> None:
        """Pause/Resume Stream (150) with 0: the robot stops streaming."""
        with self._lock:
            self._require_connected()
            if self._stream is None:
                return
            self._write(oi.encode_pause_stream(False))
            self._stream = None
            time.sleep(0.03)  # let the frame in flight (every 15 ms) arrive, then drop it
            try:
                self._ser.reset_input_buffer()
            except Exception as exc:
                raise self._fail("serial reset failed", exc) from exc

    def read_stream(self, timeout: float | None = None) -> dict[int, int]:
        """The newest good stream frame as ``{packet_id: value}``.

        Frames with a bad checksum, n-bytes or packet id are dropped (counted in
        :attr:`stream_errors`); no good frame within ``timeout`` (default: the serial
        time-out) is a :class:`CreateSerialError`.
        """
        limit = self.timeout if timeout is None else check_number(timeout, "timeout", allow_zero=True, unit="seconds")
        deadline = time.monotonic() + limit
        with self._lock:
            self._require_connected()
            parser, ser = self._stream, self._ser
            if parser is None:
                raise RuntimeError("CreateRobot.read_stream: no stream; call start_stream() first")
        # Read without holding the lock, so drive() and the watchdog are never held up.
        while time.monotonic() < deadline:
            if self._stream is not parser:
                raise RuntimeError("CreateRobot.read_stream: the stream was stopped or the robot closed")
            try:
                chunk = ser.read(max(1, ser.in_waiting or 1))
            except Exception as exc:
                raise self._fail("serial read failed", exc) from exc
            frames = parser.feed(chunk) if chunk else []
            if frames:
                with self._lock:
                    return self._note_mode(frames[-1])
        raise self._fail(f"no good stream frame within {limit:g} s "
                         f"({parser.bad_frames} bad: {parser.last_error})", None)

    @property
    def stream_errors(self) -> int:
        """Sensor-stream frames dropped so far for a bad checksum or framing (0 without a stream)."""
        return 0 if self._stream is None else self._stream.bad_frames

    def __repr__(self) -> str:
        state = "connected" if self.is_connected else "not connected"
        return f"CreateRobot({self.port!r}, model={self.model.name!r}, {self.baudrate} baud, {state})"
