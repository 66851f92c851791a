"""Reports that carry their observations' uncertainty: version-2 frames beside version 1.

A report without ``gaze_std`` and ``identity_confidence`` is written as before (version 1, the
same bytes), so older servers and recordings read it; one with them is a version-2 frame. Both
are read, by the fast path and by msgpack alike, and a version-1 frame may not carry the fields.
"""

from __future__ import annotations

import math
from typing import Any

import msgpack
import numpy as np
import pytest

from gazesel.fleet.messages import (
    MessageError,
    ReportDecoder,
    ScoreReport,
    decode_report,
    encode_report,
)
from gazesel.robot.reporter import MAX_IDENTITY_CONFIDENCE, VOTE_ACCURACY, identity_confidence
from gazesel.scoring import HEAD_STD_FRONTAL, observation_std

SECRET = b"0123456789abcdef-secret"


def report(**kw: Any) -> ScoreReport:
    base: dict[str, Any] = dict(fleet="lab", robot="robot_0", seq=3, stamp=12.5, robots=("robot_0", "robot_1"),
                identities=("Mary", "Andy", "Bill"), scores=[[95.0, 20.0, -1.0], [72.0, 48.0, -1.0]], epoch=7)
    base.update(kw)
    return ScoreReport(**base)


STD = [[0.26, 0.3, math.pi], [0.27, 0.31, math.pi]]
CONF = [0.9, 0.6, 0.0]


@pytest.mark.parametrize("secret", [None, SECRET])
def test_a_report_with_uncertainty_is_a_version_2_frame_and_round_trips(secret):
    rep = report(gaze_std=STD, identity_confidence=CONF)
    data = encode_report(rep, secret)
    frame = msgpack.unpackb(data, raw=False)
    assert frame["v"] == 2
    body = msgpack.unpackb(frame["body"], raw=False)
    np.testing.assert_array_equal(np.frombuffer(body["gaze_std"], "<f8").reshape(2, 3), STD)
    np.testing.assert_array_equal(np.frombuffer(body["identity_confidence"], "<f8"), CONF)
    for got in (decode_report(data, secret), ReportDecoder(secret).decode(data),
                decode_report(bytearray(data), secret)):  # the fast path and the full unpack
        assert got == rep
        assert got.gaze_std is not None and got.identity_confidence is not None
        np.testing.assert_array_equal(got.gaze_std, STD)
        assert not got.gaze_std.flags.writeable and not got.identity_confidence.flags.writeable
    assert ScoreReport.from_dict(rep.to_dict()) == rep  # the recording format


def test_a_report_without_uncertainty_is_version_1_as_before():
    data = encode_report(report())
    assert msgpack.unpackb(data, raw=False)["v"] == 1
    assert "gaze_std" not in report().to_dict()
    assert decode_report(data).gaze_std is None


def test_a_version_1_frame_that_carries_the_new_fields_is_malformed():
    frame = msgpack.unpackb(encode_report(report(gaze_std=STD, identity_confidence=CONF)), raw=False)
    frame["v"] = 1
    with pytest.raises(MessageError, match="version-1 frame carries no gaze_std") as info:
        decode_report(msgpack.packb(frame, use_bin_type=True))
    assert info.value.reason == "malformed"


@pytest.mark.parametrize(("kw", "words"), [
    ({"gaze_std": STD}, "both or neither"),
    ({"identity_confidence": CONF}, "both or neither"),
    ({"gaze_std": [[0.2, 0.2, 0.2]], "identity_confidence": CONF}, r"gaze_std: expected shape \(2, 3\)"),
    ({"gaze_std": [[0.0, 0.2, 0.2], [0.2, 0.2, 0.2]], "identity_confidence": CONF}, "gaze_std: expected values in"),
    ({"gaze_std": [[np.nan, 0.2, 0.2], [0.2, 0.2, 0.2]], "identity_confidence": CONF}, "gaze_std: expected values"),
    ({"gaze_std": [[4.0, 0.2, 0.2], [0.2, 0.2, 0.2]], "identity_confidence": CONF}, "gaze_std: expected values"),
    ({"gaze_std": STD, "identity_confidence": [0.5, 1.5, 0.0]}, "identity_confidence: expected values in"),
    ({"gaze_std": STD, "identity_confidence": [0.5]}, r"identity_confidence: expected shape \(3,\)"),
    ({"gaze_std": "wide", "identity_confidence": CONF}, "gaze_std: expected an array"),
])
def test_bad_uncertainty_is_refused_by_name(kw, words):
    with pytest.raises((ValueError, TypeError), match=words):
        report(**kw)


def test_bad_uncertainty_on_the_wire_is_malformed():
    frame = msgpack.unpackb(encode_report(report(gaze_std=STD, identity_confidence=CONF)), raw=False)
    body = msgpack.unpackb(frame["body"], raw=False)
    for key, value, words in (("gaze_std", b"\x00" * 8, "gaze_std: expected 48 bytes"),
                              ("identity_confidence", np.array([0.5, 2.0, 0.0]).tobytes(), "expected values in"),
                              ("gaze_std", np.full(6, np.inf).tobytes(), "gaze_std: expected values")):
        bad = dict(body, **{key: value})
        data = msgpack.packb({"v": 2, "kind": "report", "body": msgpack.packb(bad, use_bin_type=True)},
                             use_bin_type=True)
        with pytest.raises(MessageError, match=words):
            decode_report(data)


def test_the_observation_std_grows_as_measured_with_the_off_axis_angle_and_small_faces():
    gaze = math.radians(15.0)
    frontal = observation_std(0.0, 120.0, 0.0)
    assert frontal == pytest.approx(HEAD_STD_FRONTAL)
    # the AFLW2000-3D bins: 1.13 deg mean error at 0-15, 3.05 at 15-30 (ratio 2.7 at their centres)
    ratio = observation_std(math.radians(22.5), 120.0, 0.0) / observation_std(math.radians(7.5), 120.0, 0.0)
    assert ratio == pytest.approx(3.05 / 1.13, rel=0.01)
    # 52 px against 90 px: 2.16 against 1.56 deg
    assert observation_std(0.0, 52.0, 0.0) / observation_std(0.0, 90.0, 0.0) == pytest.approx(2.16 / 1.56, rel=0.01)
    # independent errors add in quadrature, never past pi
    assert observation_std(0.0, 120.0, gaze, 0.1) == pytest.approx(math.sqrt(gaze**2 + frontal**2 + 0.01))
    assert observation_std(math.pi, 1.0, 3.0, 3.0) == math.pi
    assert np.all(np.diff(observation_std(np.linspace(0, 1.5, 20), 90.0, gaze)) > 0)


def test_the_reporter_gives_each_score_its_std_and_each_identity_its_confidence_and_the_node_keeps_them():
    from types import SimpleNamespace

    from gazesel.fleet.nodes import RobotNode
    from gazesel.fleet.transport import InProcessBus
    from gazesel.robot.reporter import ReportingConfig, ScoreReporter

    fleet = np.array([[0.0, 0.45, 0.0], [0.0, 0.0, 0.0], [0.0, -0.45, 0.0]])
    face = np.array([1.6, 0.0, math.pi])
    tr = SimpleNamespace(id=1, detected=True, confirmed=True, identity="Andy", pose=face, theta=math.radians(20.0),
                         box=np.array([100.0, 80.0, 160.0, 140.0]), confidences=np.array([0.0, 2.0, 1.0]),
                         identity_index=1)
    cfg = ReportingConfig(pose_average=0.0, uncertainty=True)
    out = ScoreReporter(("Mary", "Andy", "Bill"), cfg).update(SimpleNamespace(tracks=(tr,), removed=()), fleet, 0.1)
    dist = np.hypot(fleet[:, 0] - face[0], fleet[:, 1] - face[1])
    want = observation_std(math.radians(20.0), 60.0, cfg.gaze_std, cfg.position_std / dist)
    assert out.gaze_std is not None and out.identity_confidence is not None
    np.testing.assert_allclose(out.gaze_std[:, 1], want)
    assert np.all(out.gaze_std[:, [0, 2]] == math.pi)
    c = 1.0 / (1.0 + (1.0 - VOTE_ACCURACY) / VOTE_ACCURACY)  # a lead of one vote over Bill
    np.testing.assert_allclose(out.identity_confidence, [0.0, min(c, MAX_IDENTITY_CONFIDENCE), 0.0])
    off = ScoreReporter(("Mary", "Andy", "Bill"), ReportingConfig(pose_average=0.0, uncertainty=False))
    assert off.update(SimpleNamespace(tracks=(tr,), removed=()), fleet, 0.1).gaze_std is None
    # the node leaves out the untracked identities, and their uncertainty with them
    node = RobotNode("robot_1", InProcessBus().robot("lab", "robot_1"), fleet="lab", clock=lambda: 0.0)
    rep = node.make_report(("robot_0", "robot_1", "robot_2"), ("Mary", "Andy", "Bill"), out.scores,
                           gaze_std=out.gaze_std, identity_confidence=out.identity_confidence)
    assert rep.identities == ("Andy",)
    assert rep.gaze_std is not None and rep.identity_confidence is not None
    np.testing.assert_allclose(rep.gaze_std[:, 0], want)
    np.testing.assert_allclose(rep.identity_confidence, [min(c, MAX_IDENTITY_CONFIDENCE)])


def test_identity_confidence_grows_with_the_lead_of_the_votes_and_is_capped():
    assert identity_confidence([3.0, 3.0, 0.0], 0) == 0.5  # an even window
    assert identity_confidence([0.0, 0.0], -1) == 0.0  # no identity held
    assert identity_confidence([1.0, 0.0, 0.0], 0) == min(VOTE_ACCURACY, MAX_IDENTITY_CONFIDENCE)
    assert identity_confidence([15.0, 0.0, 0.0], 0) == MAX_IDENTITY_CONFIDENCE
    assert identity_confidence([1.0, 2.0], 0) < 0.5 < identity_confidence([2.0, 1.0], 0)
    assert identity_confidence([4.0], 0) == MAX_IDENTITY_CONFIDENCE  # a gallery of one
