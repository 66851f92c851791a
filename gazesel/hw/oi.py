"""The iRobot Open Interface (OI): byte encoding and decoding, no I/O.

Everything here is a pure function of its arguments, shared by the driver
(:class:`gazesel.hw.create.CreateRobot`) and the emulator in the tests.

Sources (every opcode, byte layout, range and rate below is taken from these):

* *iRobot Create Open Interface (OI) Specification* (the original Create, the paper's
  robot), iRobot 2006: Serial Port Settings (57600 baud, 8N1, no flow control); Start
  (128), Safe (131), Full (132) "available in modes: Passive, Safe, or Full"; Drive (137)
  "[137] [Velocity high byte] [Velocity low byte] [Radius high byte] [Radius low byte]",
  velocity -500..500 mm/s, radius -2000..2000 mm, "Straight = 32768 or 32767 = hex 8000
  or 7FFF, Turn in place clockwise = hex FFFF, Turn in place counter-clockwise = hex
  0001", example -200 mm/s at 500 mm = [137][255][56][1][244]; Drive Direct (145) right
  wheel velocity first, then left, -500..500 mm/s each; Sensors (142), Query List (149),
  Stream (148) "[19][N-bytes][Packet ID 1][Packet 1 data...]...[Checksum]", Pause/Resume
  Stream (150); sensor packets 7 (bumps and wheel drops, bits 0 bump right, 1 bump left,
  2 wheel drop right, 3 wheel drop left, 4 caster wheel drop, range 0-31), 8 (wall),
  9-12 (cliff left, front left, front right, right: 0-1), 13 (virtual wall), 21 (charging
  state 0-5), 22 (voltage, mV, unsigned 16), 23 (current, mA, signed 16), 24 (battery
  temperature, degrees C, signed 8), 25 (charge, mAh, unsigned 16), 26 (capacity, mAh,
  unsigned 16), 28-31 (cliff signals, unsigned 16, 0-4095), 35 (OI mode 0-3); packet ids 0-42.
  Read via the manual's pages 5-24 (manualslib.com/manual/396738, pages 9, 13, 14, 17-19, 22).
* *iRobot Create 2 Open Interface (OI) Specification based on the iRobot Roomba 600*
  (2015/2016): 115200 baud; the same opcodes and layouts for the commands above, Stop
  (173); packet 7 has no caster bit (range 0-15); packet ids 0-58 and 100-107; the stream
  checksum example "19 5 29 2 25 13 0 163 ... (19 + 5 + 29 + 2 + 25 + 13 + 0 + 163) = 256".
* Wheel bases: 235 mm for the Create 2 (Create 2 OI spec, physical dimensions; also
  libcreate's ``RobotModel::CREATE_2``); 258 mm for the original Create, which its OI
  spec does not state: taken from libcreate (AutonomyLab, ``RobotModel::CREATE_1``) and
  configurable.

Stream checksum. The Create 2 spec is explicit: the low byte of the sum of *all* bytes
of a frame, header (19) included, plus the checksum, is 0. The original Create's text
says "the 8-bit complement of all of the bytes between the header and the checksum",
which would leave the header out; libcreate, which drives both models, includes the
header for both (``SerialStream::processByte``) and is in field use with the original
Create. We follow the Create 2 spec and libcreate for both models
(``header_in_checksum=True``) and keep the other reading as an option of
:class:`StreamParser` and :func:`encode_stream_frame`.

Units: the wire is in mm and mm/s; the functions that convert from SI say so in their
names (``twist_to_drive``, ``twist_to_wheels``) and take metres and radians.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Any, SupportsIndex

from .._validate import check_int, check_number
from .base import SensorState

__all__ = [
    "Opcode",
    "OIMode",
    "OIProtocolError",
    "PacketSpec",
    "OIModel",
    "MODELS",
    "get_model",
    "STREAM_HEADER",
    "MAX_VELOCITY_MM_S",
    "MAX_RADIUS_MM",
    "RADIUS_STRAIGHT",
    "RADIUS_STRAIGHT_ALT",
    "RADIUS_TURN_CW",
    "RADIUS_TURN_CCW",
    "encode_start",
    "encode_safe",
    "encode_full",
    "encode_stop_oi",
    "encode_drive",
    "decode_drive",
    "encode_drive_direct",
    "decode_drive_direct",
    "encode_sensors",
    "encode_query_list",
    "encode_stream",
    "encode_pause_stream",
    "twist_to_drive",
    "drive_to_twist",
    "twist_to_wheels",
    "wheels_to_twist",
    "encode_packet_value",
    "decode_packets",
    "sensor_state",
    "checksum",
    "encode_stream_frame",
    "StreamParser",
    "STATE_PACKETS",
]


class Opcode(IntEnum):
    """The Open Interface command opcodes gazesel sends."""

    START = 128
    BAUD = 129
    SAFE = 131
    FULL = 132
    DRIVE = 137
    SENSORS = 142
    DRIVE_DIRECT = 145
    STREAM = 148
    QUERY_LIST = 149
    PAUSE_RESUME_STREAM = 150
    STOP = 173  # Create 2 only


class OIMode(IntEnum):
    """The values of sensor packet 35 (OI mode)."""

    OFF = 0
    PASSIVE = 1
    SAFE = 2
    FULL = 3


class OIProtocolError(ValueError):
    """Bytes that do not follow the Open Interface specification."""


STREAM_HEADER = 19
"""The first byte of every sensor stream frame."""
MAX_VELOCITY_MM_S = 500
"""Largest wheel or drive velocity the OI accepts, mm/s (either sign)."""
MAX_RADIUS_MM = 2000
"""Largest turn radius of Drive (137), mm (either sign), besides the special radii."""
RADIUS_STRAIGHT = 0x8000
"""Drive's special radius for "straight" (the bytes 0x80 0x00, -32768 as a signed value)."""
RADIUS_STRAIGHT_ALT = 0x7FFF
"""Drive's other "straight" radius (0x7FFF)."""
RADIUS_TURN_CW = -1
"""Drive's special radius for turning in place clockwise (0xFFFF)."""
RADIUS_TURN_CCW = 1
"""Drive's special radius for turning in place counter-clockwise (0x0001)."""


@dataclass(frozen=True)
class PacketSpec:
    """One single-value sensor packet: id, name, data bytes, signedness and valid range."""

    id: int
    name: str
    size: int
    signed: bool
    lo: int
    hi: int


def _packets(bumps_hi: int) -> dict[int, PacketSpec]:
    specs = [
        PacketSpec(7, "bumps_wheel_drops", 1, False, 0, bumps_hi),
        PacketSpec(8, "wall", 1, False, 0, 1),
        PacketSpec(9, "cliff_left", 1, False, 0, 1),
        PacketSpec(10, "cliff_front_left", 1, False, 0, 1),
        PacketSpec(11, "cliff_front_right", 1, False, 0, 1),
        PacketSpec(12, "cliff_right", 1, False, 0, 1),
        PacketSpec(13, "virtual_wall", 1, False, 0, 1),
        PacketSpec(21, "charging_state", 1, False, 0, 5),
        PacketSpec(22, "voltage", 2, False, 0, 65535),
        PacketSpec(23, "current", 2, True, -32768, 32767),
        PacketSpec(24, "temperature", 1, True, -128, 127),
        PacketSpec(25, "charge", 2, False, 0, 65535),
        PacketSpec(26, "capacity", 2, False, 0, 65535),
        PacketSpec(28, "cliff_left_signal", 2, False, 0, 4095),
        PacketSpec(29, "cliff_front_left_signal", 2, False, 0, 4095),
        PacketSpec(30, "cliff_front_right_signal", 2, False, 0, 4095),
        PacketSpec(31, "cliff_right_signal", 2, False, 0, 4095),
        PacketSpec(35, "oi_mode", 1, False, 0, 3),
    ]
    return {p.id: p for p in specs}


@dataclass(frozen=True)
class OIModel:
    """What differs between the original Create and the Create 2."""

    name: str
    baudrate: int
    wheel_base: float  # metres
    max_packet_id: int
    has_caster_drop: bool
    packets: Mapping[int, PacketSpec] = field(repr=False)
    has_stop_opcode: bool = False

    def packet(self, packet_id: int) -> PacketSpec:
        try:
            return self.packets[packet_id]
        except KeyError:
            raise OIProtocolError(
                f"packet id {packet_id}: not one of the packets gazesel decodes for the {self.name} "
                f"({sorted(self.packets)})"
            ) from None


MODELS: dict[str, OIModel] = {
    "create": OIModel("create", 57600, 0.258, 42, True, _packets(31)),
    "create2": OIModel("create2", 115200, 0.235, 58, False, _packets(15), has_stop_opcode=True),
}
"""The supported robots by name: the original iRobot Create and the Create 2."""

STATE_PACKETS: tuple[int, ...] = (7, 9, 10, 11, 12, 21, 22, 23, 24, 25, 26, 35)
"""The packets :func:`sensor_state` reads: bumps, wheel drops, cliffs, battery, OI mode."""


def get_model(model: Any) -> OIModel:
    """The :class:`OIModel` named ``model`` (``"create"`` or ``"create2"``), or ``model`` itself."""
    if isinstance(model, OIModel):
        return model
    if not isinstance(model, str) or model not in MODELS:
        raise ValueError(f"model: expected one of {sorted(MODELS)}, got {model!r}")
    return MODELS[model]


# -- commands --------------------------------------------------------------------
def _s16(value: int) -> bytes:
    return (value & 0xFFFF).to_bytes(2, "big")


def _from_s16(hi: int, lo: int) -> int:
    v = (hi << 8) | lo
    return v - 0x10000 if v >= 0x8000 else v


def encode_start() -> bytes:
    """Start (128): open the OI; the robot enters Passive mode."""
    return bytes([Opcode.START])


def encode_safe() -> bytes:
    """Safe (131): motors allowed; a cliff, a wheel drop or the charger returns the robot to Passive."""
    return bytes([Opcode.SAFE])


def encode_full() -> bytes:
    """Full (132): motors allowed with the safety reflexes off."""
    return bytes([Opcode.FULL])


def encode_stop_oi() -> bytes:
    """Stop (173): the Create 2 leaves the OI (not in the original Create's spec)."""
    return bytes([Opcode.STOP])


def encode_drive(velocity_mm_s: SupportsIndex, radius_mm: SupportsIndex) -> bytes:
    """Drive (137): ``velocity_mm_s`` in -500..500, ``radius_mm`` in -2000..2000 or special.

    Special radii: :data:`RADIUS_STRAIGHT` (0x8000) or :data:`RADIUS_STRAIGHT_ALT`
    (0x7FFF) drive straight, :data:`RADIUS_TURN_CW` (-1) and :data:`RADIUS_TURN_CCW` (1)
    turn in place. Both values go high byte first, as 16-bit two's complement.
    """
    vel = check_int(velocity_mm_s, "velocity_mm_s", -MAX_VELOCITY_MM_S, MAX_VELOCITY_MM_S)
    if isinstance(radius_mm, int) and not isinstance(radius_mm, bool) and radius_mm in (
        RADIUS_STRAIGHT, RADIUS_STRAIGHT_ALT, -32768
    ):
        rad_bytes = _s16(int(radius_mm))
    else:
        rad = check_int(radius_mm, "radius_mm", -MAX_RADIUS_MM, MAX_RADIUS_MM)
        rad_bytes = _s16(rad)
    return bytes([Opcode.DRIVE]) + _s16(vel) + rad_bytes


def decode_drive(data: bytes) -> tuple[int, int]:
    """The 4 data bytes of Drive -> ``(velocity_mm_s, radius_mm)`` as signed values.

    The straight radii come back as ``-32768`` (0x8000) and ``32767`` (0x7FFF).
    """
    if len(data) != 4:
        raise OIProtocolError(f"Drive: expected 4 data bytes, got {len(data)}")
    return _from_s16(data[0], data[1]), _from_s16(data[2], data[3])


def encode_drive_direct(*, left_mm_s: SupportsIndex, right_mm_s: SupportsIndex) -> bytes:
    """Drive Direct (145). Keyword-only: the wire order is RIGHT wheel, then LEFT."""
    left = check_int(left_mm_s, "left_mm_s", -MAX_VELOCITY_MM_S, MAX_VELOCITY_MM_S)
    right = check_int(right_mm_s, "right_mm_s", -MAX_VELOCITY_MM_S, MAX_VELOCITY_MM_S)
    return bytes([Opcode.DRIVE_DIRECT]) + _s16(right) + _s16(left)


def decode_drive_direct(data: bytes) -> dict[str, int]:
    """The 4 data bytes of Drive Direct -> ``{"left_mm_s": .., "right_mm_s": ..}``."""
    if len(data) != 4:
        raise OIProtocolError(f"Drive Direct: expected 4 data bytes, got {len(data)}")
    return {"right_mm_s": _from_s16(data[0], data[1]), "left_mm_s": _from_s16(data[2], data[3])}


def _check_ids(ids: Iterable[Any], model: OIModel, name: str) -> list[int]:
    out = [check_int(i, name, 0, 255) for i in ids]
    for i in out:
        model.packet(i)  # only packets we can decode
    return out


def encode_sensors(packet_id: int, model: Any = "create") -> bytes:
    """Sensors (142): ask once for one packet (an id ``model`` can decode)."""
    m = get_model(model)
    (pid,) = _check_ids([packet_id], m, "packet_id")
    return bytes([Opcode.SENSORS, pid])


def encode_query_list(ids: Sequence[int], model: Any = "create") -> bytes:
    """Query List (149): ask once for 1..255 packets, answered in the order of ``ids``."""
    m = get_model(model)
    lst = _check_ids(ids, m, "ids")
    if not 1 <= len(lst) <= 255:
        raise ValueError(f"ids: expected 1..255 packet ids, got {len(lst)}")
    return bytes([Opcode.QUERY_LIST, len(lst), *lst])


def encode_stream(ids: Sequence[int], model: Any = "create") -> bytes:
    """Stream (148); at most 43 packets on the original Create (its spec's limit)."""
    m = get_model(model)
    lst = _check_ids(ids, m, "ids")
    limit = 43 if m.name == "create" else 255
    if not 0 <= len(lst) <= limit:
        raise ValueError(f"ids: expected 0..{limit} packet ids for the {m.name}, got {len(lst)}")
    return bytes([Opcode.STREAM, len(lst), *lst])


def encode_pause_stream(resume: bool) -> bytes:
    """Pause/Resume Stream (150): 0 pauses, 1 resumes the last requested list."""
    return bytes([Opcode.PAUSE_RESUME_STREAM, 1 if resume else 0])


# -- (v, omega) <-> wire ----------------------------------------------------------
def twist_to_wheels(v: float, omega: float, wheel_base: float) -> tuple[int, int]:
    """``(v m/s, omega rad/s)`` -> ``(left_mm_s, right_mm_s)``, rounded and within +-500.

    ``left = v - omega * b / 2``, ``right = v + omega * b / 2`` (counter-clockwise turns
    speed up the right wheel). A pair beyond +-500 mm/s is scaled down as a whole, which
    keeps the arc.
    """
    wb = check_number(wheel_base, "wheel_base", unit="metres")
    left = (v - omega * wb / 2.0) * 1000.0
    right = (v + omega * wb / 2.0) * 1000.0
    peak = max(abs(left), abs(right))
    if peak > MAX_VELOCITY_MM_S:
        left *= MAX_VELOCITY_MM_S / peak
        right *= MAX_VELOCITY_MM_S / peak
    return int(round(left)), int(round(right))


def wheels_to_twist(left_mm_s: int, right_mm_s: int, wheel_base: float) -> tuple[float, float]:
    """Inverse of :func:`twist_to_wheels`: ``(v m/s, omega rad/s)``."""
    wb = check_number(wheel_base, "wheel_base", unit="metres")
    return (left_mm_s + right_mm_s) / 2000.0, (right_mm_s - left_mm_s) / 1000.0 / wb


def twist_to_drive(v: float, omega: float, wheel_base: float) -> tuple[int, int]:
    """``(v m/s, omega rad/s)`` -> Drive's ``(velocity_mm_s, radius_mm)``.

    * ``omega == 0`` (or an arc wider than the 2000 mm the protocol can express) drives
      straight (radius 0x8000): the turn is lost, which :func:`drive_to_twist` reports;
    * ``v`` below 1 mm/s with a turn, or an arc of at most 1 mm, turns in place: radius
      +1 (counter-clockwise) or -1 (clockwise), velocity = the wheel speed
      ``|omega| * b / 2``;
    * otherwise velocity = ``v`` and radius = ``v / omega`` (positive = centre on the
      left), both rounded to the millimetre, and the velocity lowered (by a mm/s or so)
      if the rounding would put the outer wheel above 500 mm/s.
    """
    wb = check_number(wheel_base, "wheel_base", unit="metres")
    vel = int(round(max(-MAX_VELOCITY_MM_S / 1000.0, min(MAX_VELOCITY_MM_S / 1000.0, v)) * 1000.0))
    if omega == 0.0:
        return vel, RADIUS_STRAIGHT
    radius = v / omega * 1000.0
    if vel == 0 or abs(radius) <= 1.0:
        wheel = int(round(min(abs(omega) * wb / 2.0 * 1000.0, MAX_VELOCITY_MM_S)))
        return wheel, RADIUS_TURN_CCW if omega > 0 else RADIUS_TURN_CW
    if abs(radius) > MAX_RADIUS_MM:
        return vel, RADIUS_STRAIGHT
    r = int(round(radius))
    if abs(r) <= 1:  # would read as the turn-in-place codes
        r = 2 if r >= 0 else -2
    # rounding may push the outer wheel, |vel| (|r| + b/2) / |r|, past 500 mm/s: back off
    vel_max = int(math.floor(MAX_VELOCITY_MM_S * abs(r) / (abs(r) + wb * 500.0) + 1e-9))
    if abs(vel) > vel_max:
        vel = vel_max if vel > 0 else -vel_max
    return vel, r


def drive_to_twist(velocity_mm_s: int, radius_mm: int, wheel_base: float) -> tuple[float, float]:
    """What Drive ``(velocity_mm_s, radius_mm)`` does, as ``(v m/s, omega rad/s)``."""
    wb = check_number(wheel_base, "wheel_base", unit="metres")
    if radius_mm in (RADIUS_STRAIGHT, RADIUS_STRAIGHT_ALT, -32768):
        return velocity_mm_s / 1000.0, 0.0
    if radius_mm in (RADIUS_TURN_CCW, RADIUS_TURN_CW):
        return 0.0, math.copysign(velocity_mm_s / 1000.0 / (wb / 2.0), radius_mm)
    if radius_mm == 0:  # not a special value; the arc degenerates to a spin
        return 0.0, 0.0
    return velocity_mm_s / 1000.0, velocity_mm_s / radius_mm


# -- sensor packets -----------------------------------------------------------------
def encode_packet_value(spec: PacketSpec, value: int) -> bytes:
    """``value`` as the data bytes of packet ``spec`` (big-endian, in the packet's range)."""
    v = check_int(value, spec.name, spec.lo, spec.hi)
    return (v & ((1 << (8 * spec.size)) - 1)).to_bytes(spec.size, "big")


def _decode_value(spec: PacketSpec, raw: bytes) -> int:
    v = int.from_bytes(raw, "big", signed=spec.signed)
    if not spec.lo <= v <= spec.hi:
        raise OIProtocolError(f"packet {spec.id} ({spec.name}): value {v} outside the spec's range "
                              f"[{spec.lo}, {spec.hi}]")
    return v


def decode_packets(ids: Sequence[int], data: bytes, model: Any = "create") -> dict[int, int]:
    """Decode the answer to Query List (149) or Sensors (142): values in request order.

    The answer has no framing, so its length is the check: exactly the sum of the
    requested packets' sizes. Each value is checked against its range in the spec.
    """
    m = get_model(model)
    specs = [m.packet(i) for i in ids]
    need = sum(s.size for s in specs)
    if len(data) != need:
        raise OIProtocolError(f"sensor answer: expected {need} bytes for packets {list(ids)}, got {len(data)}")
    out: dict[int, int] = {}
    pos = 0
    for s in specs:
        out[s.id] = _decode_value(s, bytes(data[pos : pos + s.size]))
        pos += s.size
    return out


def sensor_state(values: Mapping[int, int], model: Any = "create") -> SensorState:
    """A :class:`~gazesel.hw.base.SensorState` from decoded packet values (SI units)."""
    m = get_model(model)
    kw: dict[str, Any] = {}
    if 7 in values:
        b = values[7]
        kw.update(
            bump_right=bool(b & 0x01),
            bump_left=bool(b & 0x02),
            wheel_drop_right=bool(b & 0x04),
            wheel_drop_left=bool(b & 0x08),
            wheel_drop_caster=bool(b & 0x10) if m.has_caster_drop else None,
        )
    for pid, name in ((9, "cliff_left"), (10, "cliff_front_left"), (11, "cliff_front_right"), (12, "cliff_right")):
        if pid in values:
            kw[name] = bool(values[pid])
    if 21 in values:
        kw["charging_state"] = int(values[21])
    if 22 in values:
        kw["voltage"] = values[22] / 1000.0
    if 23 in values:
        kw["current"] = values[23] / 1000.0
    if 24 in values:
        kw["temperature"] = float(values[24])
    if 25 in values:
        kw["charge"] = values[25] / 1000.0
    if 26 in values:
        kw["capacity"] = values[26] / 1000.0
    if 35 in values:
        kw["oi_mode"] = int(values[35])
    return SensorState(**kw)


def checksum(frame: bytes, header_in_checksum: bool = True) -> int:
    """The stream checksum byte for *frame* (header .. last data byte, no checksum)."""
    body = frame if header_in_checksum else frame[1:]
    return (-sum(body)) & 0xFF


def encode_stream_frame(
    values: Sequence[tuple[int, int]], model: Any = "create", header_in_checksum: bool = True
) -> bytes:
    """One stream frame ``[19][n][id][data..]..[checksum]`` (what the robot sends)."""
    m = get_model(model)
    body = bytearray()
    for pid, value in values:
        body.append(pid)
        body += encode_packet_value(m.packet(pid), value)
    if len(body) > 255:
        raise ValueError(f"values: a stream frame holds at most 255 bytes, got {len(body)}")
    frame = bytes([STREAM_HEADER, len(body)]) + bytes(body)
    return frame + bytes([checksum(frame, header_in_checksum)])


class StreamParser:
    """Incremental parser of Stream (148) frames for a known list of packet ids.

    :meth:`feed` takes any chunk of bytes and returns the frames completed by it as
    ``{packet_id: value}`` dicts. Frames whose n-bytes, packet ids, ranges or checksum
    do not match are dropped and counted (``bad_frames``); the parser then resynchronises
    on the next header byte, as the spec suggests ("the header byte and checksum can be
    used to align your receiving program with the data").
    """

    def __init__(self, ids: Sequence[int], model: Any = "create", header_in_checksum: bool = True) -> None:
        self.model = get_model(model)
        self.ids = _check_ids(ids, self.model, "ids")
        self.header_in_checksum = bool(header_in_checksum)
        self._n = sum(1 + self.model.packet(i).size for i in self.ids)
        self._buf = bytearray()
        self.good_frames = 0
        self.bad_frames = 0
        self.last_error: str | None = None

    @property
    def frame_size(self) -> int:
        return self._n + 3

    def _parse(self, frame: bytes) -> dict[int, int]:
        if frame[1] != self._n:
            raise OIProtocolError(f"stream: n-bytes {frame[1]}, expected {self._n}")
        if (sum(frame if self.header_in_checksum else frame[1:]) & 0xFF) != 0:
            raise OIProtocolError("stream: checksum mismatch")
        out: dict[int, int] = {}
        pos = 2
        for pid in self.ids:
            if frame[pos] != pid:
                raise OIProtocolError(f"stream: packet id {frame[pos]} where {pid} was requested")
            spec = self.model.packet(pid)
            out[pid] = _decode_value(spec, bytes(frame[pos + 1 : pos + 1 + spec.size]))
            pos += 1 + spec.size
        return out

    def feed(self, data: bytes) -> list[dict[int, int]]:
        self._buf += data
        frames: list[dict[int, int]] = []
        size = self.frame_size
        while True:
            start = self._buf.find(STREAM_HEADER)
            if start < 0:
                self._buf.clear()
                break
            del self._buf[:start]
            if len(self._buf) < size:
                break
            frame = bytes(self._buf[:size])
            try:
                frames.append(self._parse(frame))
            except OIProtocolError as exc:
                self.bad_frames += 1
                self.last_error = str(exc)
                del self._buf[:1]  # resynchronise on the next header byte
                continue
            self.good_frames += 1
            del self._buf[:size]
        return frames
