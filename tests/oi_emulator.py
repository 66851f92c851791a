"""An iRobot Open Interface emulator on a pseudo-terminal, for the driver's tests.

It plays the robot's side of the serial link: the driver opens ``emulator.port`` (the
pty's slave device) with pyserial, and a thread reads the master side and checks every
byte against the OI specifications (see ``gazesel/hw/oi.py`` for the sources). The
tables here are written out again from the specs, independently of ``gazesel.hw.oi``,
so that a mistake there is not mirrored here.

Checked: known opcodes and their data lengths (Create 2-only opcodes refused on the
original Create), mode preconditions (Start before Safe/Full; Drive and Drive Direct
only in Safe or Full; sensors in Passive, Safe or Full), value ranges (velocity and
wheel speeds -500..500 mm/s, radius -2000..2000 or a special value, packet ids, pause
0/1), the baud rate the pty was configured with, and incomplete commands. Violations are
recorded in ``errors`` (a test asserts it is empty), not raised in the thread.

Robot behaviour: Start -> Passive, Safe -> Safe, Full -> Full; in Safe mode a wheel drop
or cliff stops the wheels and reverts to Passive (the spec's safety). Sensors (142) and
Query List (149) are answered with the raw packet bytes; Stream (148) sends a frame
``[19][n][id][data]...[checksum]`` every 15 ms with the Create 2 spec's checksum (all
bytes, header included, sum to 0 mod 256).
"""

from __future__ import annotations

import contextlib
import os
import select
import termios
import threading
import time
import tty
from typing import Any

# Opcode -> number of data bytes (None: variable, a count byte then that many ids).
_LENGTHS = {128: 0, 129: 1, 130: 0, 131: 0, 132: 0, 137: 4, 142: 1, 145: 4, 148: None, 149: None, 150: 1}
_CREATE2_ONLY = {173: 0}
_MODE_OFF, _MODE_PASSIVE, _MODE_SAFE, _MODE_FULL = 0, 1, 2, 3
# Single-value packets: id -> (bytes, signed, lo, hi) as in the specs' sensor tables.
_PACKETS = {
    7: (1, False, 0, 31), 8: (1, False, 0, 1), 9: (1, False, 0, 1), 10: (1, False, 0, 1),
    11: (1, False, 0, 1), 12: (1, False, 0, 1), 13: (1, False, 0, 1), 21: (1, False, 0, 5),
    22: (2, False, 0, 65535), 23: (2, True, -32768, 32767), 24: (1, True, -128, 127),
    25: (2, False, 0, 65535), 26: (2, False, 0, 65535), 28: (2, False, 0, 4095), 29: (2, False, 0, 4095),
    30: (2, False, 0, 4095), 31: (2, False, 0, 4095), 35: (1, False, 0, 3),
}
_BAUD = {"create": (57600, termios.B57600, 42), "create2": (115200, termios.B115200, 58)}
_WHEEL_BASE_MM = {"create": 258.0, "create2": 235.0}


def _s16(hi: int, lo: int) -> int:
    v = hi * 256 + lo
    return v - 65536 if v >= 32768 else v


class OIEmulator:
    """The robot end of a pty pair. Use as a context manager; ``port`` is the device path."""

    def __init__(self, model: str = "create", stream_period: float = 0.015) -> None:
        if model not in _BAUD:
            raise ValueError(model)
        self.model = model
        self.expected_baud, self._baud_const, self.max_packet_id = _BAUD[model]
        self.stream_period = stream_period
        self.mode = _MODE_OFF
        self.left_mm_s = 0
        self.right_mm_s = 0
        self.commands: list[tuple[float, int, tuple[int, ...]]] = []
        self.drives: list[tuple[float, int, int]] = []  # (time, left, right) after each motion command
        self.errors: list[str] = []
        self.sensors: dict[int, int] = {7: 0, 8: 0, 9: 0, 10: 0, 11: 0, 12: 0, 13: 0, 21: 0, 22: 15800,
                                        23: -420, 24: 27, 25: 2100, 26: 2700,
                                        28: 900, 29: 537, 30: 610, 31: 1200}
        self.stream_ids: list[int] = []
        self.streaming = False
        self.frames_sent = 0
        self.corrupt_next = 0
        self.answer_short = False
        self.mute = False
        self._buf = bytearray()
        self._master, self._slave = os.openpty()
        tty.setraw(self._master)
        self.port = os.ttyname(self._slave)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="oi-emulator", daemon=True)
        self._next_frame = 0.0
        self._closed = False

    # -- life cycle ---------------------------------------------------------------------
    def __enter__(self) -> OIEmulator:
        self._thread.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5.0)
        if not self._closed:
            self._closed = True
            for fd in (self._master, self._slave):
                with contextlib.suppress(OSError):
                    os.close(fd)

    def hang_up(self) -> None:
        """Close both ends: the driver's next write or read fails (a pulled cable)."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5.0)
        self.close()

    # -- robot state ----------------------------------------------------------------------
    def set_sensor(self, packet_id: int, value: int) -> None:
        with self._lock:
            self.sensors[packet_id] = value
            if self.mode == _MODE_SAFE:
                drops = self.sensors[7] & 0x1C
                cliffs = any(self.sensors[i] for i in (9, 10, 11, 12))
                if drops or cliffs:  # Safe mode's safety: stop and fall back to Passive
                    self.mode = _MODE_PASSIVE
                    self._set_wheels(0, 0)

    def wheel_twist(self) -> tuple[float, float]:
        """``(v m/s, omega rad/s)`` of the current wheel speeds."""
        b = _WHEEL_BASE_MM[self.model]
        return (self.left_mm_s + self.right_mm_s) / 2000.0, (self.right_mm_s - self.left_mm_s) / b

    def _set_wheels(self, left: int, right: int) -> None:
        self.left_mm_s, self.right_mm_s = left, right
        self.drives.append((time.monotonic(), left, right))

    def _error(self, msg: str) -> None:
        self.errors.append(msg)

    # -- the serial loop --------------------------------------------------------------------
    def _check_baud(self) -> None:
        try:
            attrs = termios.tcgetattr(self._slave)
        except termios.error as exc:
            self._error(f"cannot read the line settings: {exc}")
            return
        ispeed, ospeed = attrs[4], attrs[5]
        if ispeed != self._baud_const or ospeed != self._baud_const:
            self._error(f"baud: the {self.model} talks at {self.expected_baud}; the port is set to "
                        f"ispeed={ispeed}, ospeed={ospeed} (termios codes)")
        cflag = attrs[2]
        if (cflag & termios.CSIZE) != termios.CS8 or cflag & termios.PARENB or cflag & termios.CSTOPB:
            self._error("serial format: expected 8 data bits, no parity, 1 stop bit")

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                ready, _, _ = select.select([self._master], [], [], 0.003)
            except (OSError, ValueError):
                return
            if ready:
                try:
                    data = os.read(self._master, 1024)
                except OSError:
                    return
                if data:
                    self._check_baud()
                    with self._lock:
                        self._buf += data
                        self._process()
            with self._lock:
                if self.streaming and time.monotonic() >= self._next_frame:
                    self._next_frame = time.monotonic() + self.stream_period
                    self._send_frame()

    def _write(self, data: bytes) -> None:
        if self.mute:
            return
        try:
            os.write(self._master, data)
        except OSError as exc:
            self._error(f"emulator write failed: {exc}")

    def _process(self) -> None:
        while self._buf:
            op = self._buf[0]
            if op in _LENGTHS:
                n = _LENGTHS[op]
            elif op in _CREATE2_ONLY and self.model == "create2":
                n = _CREATE2_ONLY[op]
            else:
                self._error(f"unknown opcode {op} for the {self.model}")
                del self._buf[0]
                continue
            if n is None:
                if len(self._buf) < 2:
                    return
                n = 1 + self._buf[1]
            if len(self._buf) < 1 + n:
                return  # wait for the rest (a test checks nothing is left over)
            args = tuple(self._buf[1 : 1 + n])
            del self._buf[: 1 + n]
            self.commands.append((time.monotonic(), op, args))
            self._execute(op, args)

    def _need_mode(self, op: int, modes: tuple[int, ...], what: str) -> bool:
        if self.mode not in modes:
            names = {0: "Off", 1: "Passive", 2: "Safe", 3: "Full"}
            self._error(f"opcode {op} sent in {names[self.mode]} mode; it is available in {what}")
            return False
        return True

    def _check_ids(self, op: int, ids: tuple[int, ...]) -> bool:
        ok = True
        for i in ids:
            if i > self.max_packet_id and not (self.model == "create2" and 100 <= i <= 107):
                self._error(f"opcode {op}: packet id {i} does not exist on the {self.model}")
                ok = False
            elif i not in _PACKETS:
                self._error(f"opcode {op}: packet id {i} is not emulated")
                ok = False
        return ok

    def _execute(self, op: int, args: tuple[int, ...]) -> None:
        sensing = (_MODE_PASSIVE, _MODE_SAFE, _MODE_FULL)
        if op == 128:  # Start: any mode -> Passive
            self.mode = _MODE_PASSIVE
            self._set_wheels(0, 0)
        elif op in (130, 131):  # Control (Create) / Safe
            if self._need_mode(op, sensing, "Passive, Safe or Full (send Start first)"):
                self.mode = _MODE_SAFE
                self._set_wheels(0, 0)
        elif op == 132:
            if self._need_mode(op, sensing, "Passive, Safe or Full (send Start first)"):
                self.mode = _MODE_FULL
                self._set_wheels(0, 0)
        elif op == 129:
            if not 0 <= args[0] <= 11:
                self._error(f"Baud: code {args[0]} outside 0..11")
        elif op == 137:
            if not self._need_mode(op, (_MODE_SAFE, _MODE_FULL), "Safe or Full"):
                return
            vel, rad_raw = _s16(args[0], args[1]), args[2] * 256 + args[3]
            rad = _s16(args[2], args[3])
            if not -500 <= vel <= 500:
                self._error(f"Drive: velocity {vel} mm/s outside -500..500")
                return
            b = _WHEEL_BASE_MM[self.model]
            if rad_raw in (0x8000, 0x7FFF):
                self._set_wheels(vel, vel)
            elif rad_raw == 0xFFFF:  # clockwise in place
                self._set_wheels(vel, -vel)
            elif rad_raw == 0x0001:  # counter-clockwise in place
                self._set_wheels(-vel, vel)
            elif -2000 <= rad <= 2000 and rad != 0:
                left = vel * (rad - b / 2) / rad
                right = vel * (rad + b / 2) / rad
                self._set_wheels(int(round(left)), int(round(right)))
            else:
                self._error(f"Drive: radius {rad} mm outside -2000..2000 and not a special value")
        elif op == 145:
            if not self._need_mode(op, (_MODE_SAFE, _MODE_FULL), "Safe or Full"):
                return
            right, left = _s16(args[0], args[1]), _s16(args[2], args[3])  # wire order: right, left
            if not (-500 <= right <= 500 and -500 <= left <= 500):
                self._error(f"Drive Direct: wheel speeds right={right}, left={left} outside -500..500")
                return
            self._set_wheels(left, right)
        elif op == 142:
            if self._need_mode(op, sensing, "Passive, Safe or Full") and self._check_ids(op, args):
                self._answer(args)
        elif op == 149:
            ids = args[1:]
            if not ids:
                self._error("Query List: zero packets requested")
            elif self._need_mode(op, sensing, "Passive, Safe or Full") and self._check_ids(op, ids):
                self._answer(ids)
        elif op == 148:
            ids = args[1:]
            limit = 43 if self.model == "create" else 255
            if len(ids) > limit:
                self._error(f"Stream: {len(ids)} packets, the {self.model} takes at most {limit}")
            elif self._need_mode(op, sensing, "Passive, Safe or Full") and self._check_ids(op, ids):
                self.stream_ids = list(ids)
                self.streaming = bool(ids)
                self._next_frame = 0.0
        elif op == 150:
            if args[0] not in (0, 1):
                self._error(f"Pause/Resume Stream: argument {args[0]} is not 0 or 1")
            elif self._need_mode(op, sensing, "Passive, Safe or Full"):
                self.streaming = args[0] == 1 and bool(self.stream_ids)
        elif op == 173:
            self.mode = _MODE_OFF
            self.streaming = False
            self._set_wheels(0, 0)

    def _value_bytes(self, pid: int) -> bytes:
        size, signed, lo, hi = _PACKETS[pid]
        value = self.mode if pid == 35 else self.sensors[pid]
        if pid == 7 and self.model == "create2":
            hi = 15
        if not lo <= value <= hi:
            raise AssertionError(f"test set packet {pid} to {value}, outside {lo}..{hi}")
        return value.to_bytes(size, "big", signed=signed)

    def _answer(self, ids: tuple[int, ...]) -> None:
        data = b"".join(self._value_bytes(i) for i in ids)
        if self.answer_short:
            data = data[:-1]
        self._write(data)

    def _send_frame(self) -> None:
        body = b"".join(bytes([i]) + self._value_bytes(i) for i in self.stream_ids)
        frame = bytes([19, len(body)]) + body
        chk = (256 - sum(frame) % 256) % 256
        if self.corrupt_next > 0:
            self.corrupt_next -= 1
            chk = (chk + 1) % 256
        self._write(frame + bytes([chk]))
        self.frames_sent += 1

    @property
    def pending(self) -> bytes:
        """Bytes received but not yet a complete command."""
        with self._lock:
            return bytes(self._buf)
