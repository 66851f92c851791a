"""Open Interface bytes against the iRobot Create / Create 2 OI specifications' own examples."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gazesel.hw import oi
from gazesel.hw.base import SensorState

B1 = oi.MODELS["create"].wheel_base
B2 = oi.MODELS["create2"].wheel_base


# -- model constants --------------------------------------------------------------
def test_model_constants_from_the_specs():
    assert oi.MODELS["create"].baudrate == 57600
    assert oi.MODELS["create2"].baudrate == 115200
    assert pytest.approx(0.258) == B1 and pytest.approx(0.235) == B2
    assert oi.Opcode.START == 128 and oi.Opcode.SAFE == 131 and oi.Opcode.FULL == 132
    assert oi.Opcode.DRIVE == 137 and oi.Opcode.DRIVE_DIRECT == 145
    assert oi.Opcode.SENSORS == 142 and oi.Opcode.STREAM == 148 and oi.Opcode.QUERY_LIST == 149
    assert oi.Opcode.PAUSE_RESUME_STREAM == 150
    with pytest.raises(ValueError, match="model"):
        oi.get_model("roomba")


# -- Drive (137) -------------------------------------------------------------------
def test_drive_spec_example():
    # "To drive in reverse at a velocity of -200 mm/s while turning at a radius of 500mm,
    #  send [137] [255] [56] [1] [244]" (both specs)
    assert oi.encode_drive(-200, 500) == bytes([137, 255, 56, 1, 244])
    assert oi.decode_drive(bytes([255, 56, 1, 244])) == (-200, 500)


def test_drive_special_radii():
    assert oi.encode_drive(100, oi.RADIUS_STRAIGHT) == bytes([137, 0, 100, 0x80, 0x00])
    assert oi.encode_drive(100, oi.RADIUS_STRAIGHT_ALT) == bytes([137, 0, 100, 0x7F, 0xFF])
    assert oi.encode_drive(100, oi.RADIUS_TURN_CW) == bytes([137, 0, 100, 0xFF, 0xFF])
    assert oi.encode_drive(100, oi.RADIUS_TURN_CCW) == bytes([137, 0, 100, 0x00, 0x01])
    # the blog's worked examples of the same spec: 137 0 100 128 0 / 137 255 156 128 0
    assert oi.encode_drive(-100, oi.RADIUS_STRAIGHT) == bytes([137, 255, 156, 128, 0])


@pytest.mark.parametrize("vel,rad", [(501, 0), (-501, 0), (0, 2001), (0, -2001), (0, 32766)])
def test_drive_out_of_range(vel, rad):
    with pytest.raises(ValueError, match="velocity_mm_s|radius_mm"):
        oi.encode_drive(vel, rad)


@pytest.mark.parametrize("bad", [True, "100", None])
def test_drive_wrong_types(bad):
    with pytest.raises(TypeError, match="velocity_mm_s: expected an integer in"):
        oi.encode_drive(bad, 100)


@pytest.mark.parametrize("bad", [1.5, 100.0, np.float64(2.0)])
def test_drive_refuses_floats_even_whole_ones(bad):
    with pytest.raises(ValueError, match=r"velocity_mm_s: expected an integer in \[-500, 500\], got"):
        oi.encode_drive(bad, 100)


def test_drive_accepts_numpy_integers():
    # numpy integers are accepted at run time (the point of the test); encode_drive is annotated int
    assert oi.encode_drive(np.int16(-200), np.int64(500)) == bytes([137, 255, 56, 1, 244])


# -- Drive Direct (145) -------------------------------------------------------------
def test_drive_direct_wire_order_is_right_then_left():
    data = oi.encode_drive_direct(left_mm_s=-100, right_mm_s=250)
    assert data == bytes([145, 0, 250, 0xFF, 0x9C])
    assert oi.decode_drive_direct(data[1:]) == {"left_mm_s": -100, "right_mm_s": 250}


def test_drive_direct_is_keyword_only():
    with pytest.raises(TypeError):
        oi.encode_drive_direct(100, 200)  # type: ignore[misc]  # positional arguments on purpose: they must be refused
    with pytest.raises(ValueError, match="left_mm_s"):
        oi.encode_drive_direct(left_mm_s=501, right_mm_s=0)
    with pytest.raises(ValueError, match="right_mm_s"):
        oi.encode_drive_direct(left_mm_s=0, right_mm_s=-501)


# -- (v, omega) conversions -----------------------------------------------------------
def test_twist_to_wheels_directions():
    left, right = oi.twist_to_wheels(0.0, 1.0, B1)  # counter-clockwise: right wheel forward
    assert right > 0 > left and right == -left == round(129)
    assert oi.twist_to_wheels(0.2, 0.0, B1) == (200, 200)


@settings(max_examples=300, deadline=None)
@given(v=st.floats(-0.5, 0.5), omega=st.floats(-3.0, 3.0), model=st.sampled_from(["create", "create2"]))
def test_twist_to_wheels_round_trip(v, omega, model):
    b = oi.MODELS[model].wheel_base
    left, right = oi.twist_to_wheels(v, omega, b)
    assert abs(left) <= 500 and abs(right) <= 500
    v2, w2 = oi.wheels_to_twist(left, right, b)
    wheel = max(abs(v - omega * b / 2), abs(v + omega * b / 2))
    if wheel <= 0.4995:  # not scaled: only the millimetre rounding remains
        assert v2 == pytest.approx(v, abs=0.0005 + 1e-12)
        assert w2 == pytest.approx(omega, abs=0.001 / b + 1e-12)
    else:  # scaled as a whole by 0.5 / wheel (same arc, peak wheel at 500 mm/s), then rounded
        assert max(abs(left), abs(right)) == 500
        s = 0.5 / wheel
        assert v2 == pytest.approx(v * s, abs=0.0005 + 1e-12)
        assert w2 == pytest.approx(omega * s, abs=0.001 / b + 1e-12)


def test_twist_to_drive_special_cases():
    assert oi.twist_to_drive(0.2, 0.0, B1) == (200, oi.RADIUS_STRAIGHT)
    assert oi.twist_to_drive(0.0, 1.0, B1) == (129, oi.RADIUS_TURN_CCW)
    assert oi.twist_to_drive(0.0, -1.0, B1) == (129, oi.RADIUS_TURN_CW)
    assert oi.twist_to_drive(0.2, 0.4, B1) == (200, 500)
    assert oi.twist_to_drive(-0.2, 0.4, B1) == (-200, -500)
    # wider than 2 m: the protocol cannot say it; straight, and drive_to_twist tells
    vel, rad = oi.twist_to_drive(0.3, 0.1, B1)
    assert rad == oi.RADIUS_STRAIGHT and oi.drive_to_twist(vel, rad, B1) == (0.3, 0.0)


@settings(max_examples=300, deadline=None)
@given(v=st.floats(-0.5, 0.5), omega=st.floats(-3.0, 3.0))
def test_drive_round_trip(v, omega):
    vel, rad = oi.twist_to_drive(v, omega, B1)
    oi.encode_drive(vel, rad)  # always a valid command
    v2, w2 = oi.drive_to_twist(vel, rad, B1)
    if omega == 0.0:
        assert rad == oi.RADIUS_STRAIGHT and v2 == pytest.approx(v, abs=5e-4 + 1e-12)  # 0.5 mm, in float64
    elif rad in (oi.RADIUS_TURN_CCW, oi.RADIUS_TURN_CW):
        assert v2 == 0.0 and math.copysign(1, w2) == math.copysign(1, omega)
    elif rad != oi.RADIUS_STRAIGHT:
        outer = abs(vel) * (abs(rad) + B1 * 500.0) / abs(rad)
        assert outer <= 500.0 + 1e-9  # the outer wheel stays within the spec's range
        wheel = abs(v) + abs(omega) * B1 / 2.0
        if wheel <= 0.499:
            assert v2 == pytest.approx(v, abs=5e-4 + 1e-12)
        assert rad == pytest.approx(v / omega * 1000.0, abs=1.0)


# -- sensor packets -------------------------------------------------------------------------
def test_query_list_encoding_and_unknown_ids():
    assert oi.encode_query_list([9, 13], "create") == bytes([149, 2, 9, 13])
    assert oi.encode_stream([29, 13], "create") == bytes([148, 2, 29, 13])
    assert oi.encode_pause_stream(False) == bytes([150, 0])
    with pytest.raises(oi.OIProtocolError, match="packet id 200"):
        oi.encode_query_list([200], "create")


def test_decode_packets_length_range_and_sign():
    ids = [7, 22, 23, 24]
    data = bytes([0b00011, 0x3D, 0xB8, 0xFE, 0x5C, 0xE7])  # 15800 mV, -420 mA, -25 C
    assert oi.decode_packets(ids, data) == {7: 3, 22: 15800, 23: -420, 24: -25}
    with pytest.raises(oi.OIProtocolError, match="expected 6 bytes"):
        oi.decode_packets(ids, data[:-1])
    with pytest.raises(oi.OIProtocolError, match="outside"):
        oi.decode_packets([9], bytes([2]))  # a cliff is 0 or 1
    with pytest.raises(oi.OIProtocolError, match="outside"):
        oi.decode_packets([7], bytes([16]), "create2")  # no caster bit on the Create 2


@given(st.integers(0, 31))
def test_bump_and_drop_bits(bits):
    s = oi.sensor_state({7: bits}, "create")
    assert s.bump_right == bool(bits & 1) and s.bump_left == bool(bits & 2)
    assert s.wheel_drop_right == bool(bits & 4) and s.wheel_drop_left == bool(bits & 8)
    assert s.wheel_drop_caster == bool(bits & 16)
    assert s.bumped == bool(bits & 3) and s.wheel_dropped == bool(bits & 28)
    if bits < 16:
        assert oi.sensor_state({7: bits}, "create2").wheel_drop_caster is None


def test_sensor_state_units():
    s = oi.sensor_state({21: 2, 22: 15800, 23: -420, 24: 27, 25: 2100, 26: 2700, 35: 2, 11: 1})
    assert s == SensorState(charging_state=2, voltage=15.8, current=-0.42, temperature=27.0, charge=2.1,
                            capacity=2.7, oi_mode=2, cliff_front_right=True)
    assert s.battery_fraction == pytest.approx(2100 / 2700)
    assert s.cliff and not s.safe_to_drive


# -- stream frames and the checksum -------------------------------------------------------------
SPEC_FRAME = bytes([19, 5, 29, 2, 25, 13, 0, 163])  # Create 2 spec, Stream example


def test_stream_checksum_create2_example():
    assert oi.checksum(SPEC_FRAME[:-1]) == 163
    assert sum(SPEC_FRAME) % 256 == 0
    assert oi.encode_stream_frame([(29, 2 * 256 + 25), (13, 0)], "create2") == SPEC_FRAME
    # The spec's prose calls the value "549 (0x0225)", but its bytes are decimal 2, 25:
    # 0x0219 = 537, and only 2, 25 make its checksum 163 come out.
    assert oi.StreamParser([29, 13], "create2").feed(SPEC_FRAME) == [{29: 537, 13: 0}]


def test_stream_checksum_other_reading():
    # The original Create's text leaves the header out of the checksum: then its example
    # would end in 182 (5 + 29 + 2 + 25 + 13 + 0 + 182 = 256); available as an option.
    assert oi.checksum(SPEC_FRAME[:-1], header_in_checksum=False) == 182
    frame = oi.encode_stream_frame([(29, 537), (13, 0)], "create", header_in_checksum=False)
    assert frame[-1] == 182
    assert oi.StreamParser([29, 13], "create", header_in_checksum=False).feed(frame) == [{29: 537, 13: 0}]
    assert oi.StreamParser([29, 13], "create").feed(frame) == []  # not valid under the default


@settings(max_examples=100, deadline=None)
@given(
    values=st.lists(st.tuples(st.integers(0, 31), st.integers(-32768, 32767), st.integers(0, 1)),
                    min_size=1, max_size=6),
    junk=st.binary(max_size=12),
    cuts=st.lists(st.integers(1, 7), max_size=40),
)
def test_stream_parser_resynchronises_and_accepts_any_chunking(values, junk, cuts):
    ids = [7, 23, 9]
    frames = [oi.encode_stream_frame([(7, b), (23, c), (9, k)]) for b, c, k in values]
    bad = bytearray(frames[0])
    bad[-1] = (bad[-1] + 1) % 256  # a corrupted checksum
    data = junk.replace(bytes([19]), b"") + bytes(bad) + b"".join(frames)
    parser = oi.StreamParser(ids)
    got: list[dict[int, int]] = []
    pos = 0
    for c in cuts:
        got += parser.feed(data[pos : pos + c])
        pos += c
    got += parser.feed(data[pos:])
    assert got == [{7: b, 23: c, 9: k} for b, c, k in values]
    assert parser.bad_frames >= 1
