"""REP-155 output and selections on ROS 2, read by an independent ROS 2 tool: tests/ros2_peer.py
``--listen`` in its own process (cyclonedds and rosbags only) discovers gazesel's writers,
logs their topic and type names and QoS from DDS discovery, subscribes with the writers' QoS
and decodes every sample with rosbags; each sample's bytes must re-encode identically with
rosbags. Cyclone DDS on ``lo`` only, no multicast, one domain per test; waits bounded."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from gazesel.fleet.messages import Assignment, SelectionUpdate
from gazesel.ros2 import Ros2Participant
from gazesel.ros2.rep155 import OPTICAL_FROM_BODY, Rep155Publisher
from gazesel.ros2.selection import SelectionPublisher
from gazesel.vision.pipeline import TrackedFace

from ros2_helpers import Peer
from ros2_peer import make_typestore

# the modules above import cyclonedds only when a participant opens: the module skips here
pytest.importorskip("cyclonedds", reason="the 'ros2' extra (cyclonedds) is not installed")
pytest.importorskip("rosbags", reason="rosbags (the independent CDR decoder) is not installed")

pytestmark = pytest.mark.network


class _Step:
    def __init__(self, faces, pose=(0.0, 0.0, 0.0)):
        self.perception = type("P", (), {"faces": tuple(faces)})()
        self.pose = np.array(pose)


def _face(track, identity, conf, confirmed, box, dx, dy, yaw):
    return TrackedFace(track, identity, conf, confirmed, np.array(box, dtype=float), dx, dy, 0.0,
                       np.array([dx, dy, yaw]))


def _records(listener, topic):
    return [r for r in listener.records() if r.get("topic") == topic]


def _check_bytes(records):
    ts = make_typestore()
    for r in records:
        raw = bytes.fromhex(r["hex"])
        again = bytes(ts.serialize_cdr(ts.deserialize_cdr(raw, r["type"]), r["type"]))
        assert raw == again.ljust(len(raw), b"\0"), r["topic"]


def _wait(pred, timeout):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return
        time.sleep(0.05)
    raise AssertionError(f"not seen within {timeout} s")


def test_rep155_topics_frames_types_and_qos_as_a_ros2_tool_sees_them(tmp_path, domain):
    listener = Peer(tmp_path / "hri.log", domain, "--listen", "rt/robot_0/", "--listen", "rt/tf")
    dp = Ros2Participant()
    dp.open()
    rep = Rep155Publisher(dp, "robot_0", (640, 480), camera_frame="camera", base_frame="base_link",
                          camera_pose=(0.1, 0.0, 0.3, 0.0), session="a1b2")
    try:
        rep.open()
        fixed = ["rt/robot_0/humans/faces/tracked", "rt/robot_0/humans/persons/tracked",
                 "rt/robot_0/humans/candidate_matches", "rt/tf"]
        _wait(lambda: {r.get("discovered") for r in listener.records()} >= set(fixed), 20)
        _wait(lambda: all(n >= 1 for n in rep.subscribers().values()), 20)  # and the tool's readers matched
        obama = _face(3, "obama", 0.9, True, (100, 50, 200, 170), 1.5, 0.2, math.pi)
        other = _face(4, None, 0.0, False, (600, 400, 700, 500), 2.0, -0.5, math.pi / 2)  # past the image edge
        ns = "rt/robot_0/humans/"
        t_end = time.monotonic() + 20
        while time.monotonic() < t_end:  # a 10 Hz stream until the tool has heard every topic
            rep.publish(_Step([obama, other]))
            time.sleep(0.1)
            if _records(listener, ns + "faces/fa1b2_3/roi") and _records(listener, ns + "faces/fa1b2_4/roi") \
                    and _records(listener, ns + "candidate_matches") and _records(listener, "rt/tf"):
                break
        for _ in range(5):  # obama's face is gone; track 4 stays
            rep.publish(_Step([other]))
            time.sleep(0.1)
        _wait(lambda: any(r["msg"]["confidence"] == 0.0 for r in _records(listener, ns + "candidate_matches")), 10)
        _wait(lambda: any(r["msg"]["data"] == "" for r in _records(listener, ns + "persons/obama/face_id")), 10)
    finally:
        rep.close()
        dp.close()
        listener.stop()
    recs = listener.records()
    found = {r["discovered"]: r for r in recs if "discovered" in r}
    expect = {
        ns + "faces/tracked": ("hri_msgs::msg::dds_::IdsList_", True, False),
        ns + "faces/fa1b2_3/roi": ("hri_msgs::msg::dds_::NormalizedRegionOfInterest2D_", False, False),
        ns + "faces/fa1b2_4/roi": ("hri_msgs::msg::dds_::NormalizedRegionOfInterest2D_", False, False),
        ns + "persons/tracked": ("hri_msgs::msg::dds_::IdsList_", True, False),
        ns + "persons/obama/face_id": ("std_msgs::msg::dds_::String_", True, True),
        ns + "candidate_matches": ("hri_msgs::msg::dds_::IdsMatch_", True, False),
        "rt/tf": ("tf2_msgs::msg::dds_::TFMessage_", True, False),
        "rt/tf_static": ("tf2_msgs::msg::dds_::TFMessage_", True, True),
    }
    for topic, (type_name, reliable, latched) in expect.items():
        assert topic in found, (topic, sorted(found))
        assert (found[topic]["type"], found[topic]["reliable"], found[topic]["transient_local"]) == \
            (type_name, reliable, latched), found[topic]
    samples = [r for r in recs if "topic" in r]
    _check_bytes(samples)

    tracked = [r["msg"] for r in _records(listener, ns + "faces/tracked")]
    assert {"ids": ["fa1b2_3", "fa1b2_4"]}.items() <= tracked[0].items()
    assert tracked[-1]["ids"] == ["fa1b2_4"] and tracked[0]["header"]["frame_id"] == "robot_0/camera"
    roi = _records(listener, ns + "faces/fa1b2_3/roi")[0]["msg"]
    assert [roi[k] for k in ("xmin", "ymin", "xmax", "ymax", "c")] == pytest.approx(
        [100 / 640, 50 / 480, 200 / 640, 170 / 480, 0.9], abs=1e-6)
    edge = _records(listener, ns + "faces/fa1b2_4/roi")[0]["msg"]
    assert [edge[k] for k in ("xmin", "ymin", "xmax", "ymax")] == pytest.approx([600 / 640, 400 / 480, 1.0, 1.0])
    persons = [r["msg"]["ids"] for r in _records(listener, ns + "persons/tracked")]
    assert ["obama"] in persons and persons[-1] == []
    matches = [r["msg"] for r in _records(listener, ns + "candidate_matches")]
    assert matches[0] == {"id1": "fa1b2_3", "id1_type": 2, "id2": "obama", "id2_type": 1,
                          "confidence": pytest.approx(0.9)}
    assert matches[-1]["confidence"] == 0.0 and matches[-1]["id1"] == "fa1b2_3"
    assert len(matches) == 2  # a pair is announced once, and ended once
    face_ids = [r["msg"]["data"] for r in _records(listener, ns + "persons/obama/face_id")]
    assert face_ids[0] == "fa1b2_3" and face_ids[-1] == ""
    tf = [t for r in _records(listener, "rt/tf") for t in r["msg"]["transforms"]]
    face = next(t for t in tf if t["child_frame_id"] == "robot_0/face_fa1b2_3")
    gaze = next(t for t in tf if t["child_frame_id"] == "robot_0/gaze_fa1b2_3")
    assert face["header"]["frame_id"] == gaze["header"]["frame_id"] == "robot_0/camera"
    tr = face["transform"]["translation"]
    assert (tr["x"], tr["y"], tr["z"]) == pytest.approx((1.4, 0.2, 0.0))  # the camera sits 0.1 m ahead of the base
    q = face["transform"]["rotation"]
    assert (q["x"], q["y"], abs(q["z"]), q["w"]) == pytest.approx((0.0, 0.0, 1.0, 0.0), abs=1e-12)  # facing back
    # the gaze frame's z axis is the face frame's x axis: rotate (0, 0, 1) by the gaze rotation
    g = gaze["transform"]["rotation"]
    gx, gy, gz, gw = g["x"], g["y"], g["z"], g["w"]
    z_axis = (2 * (gx * gz + gw * gy), 2 * (gy * gz - gw * gx), 1 - 2 * (gx * gx + gy * gy))
    assert z_axis == pytest.approx((-1.0, 0.0, 0.0), abs=1e-9)
    static = _records(listener, "rt/tf_static")[0]["msg"]["transforms"][0]
    assert (static["header"]["frame_id"], static["child_frame_id"]) == ("robot_0/base_link", "robot_0/camera")
    assert static["transform"]["translation"] == {"x": 0.1, "y": 0.0, "z": 0.3}
    assert OPTICAL_FROM_BODY == (-0.5, 0.5, -0.5, 0.5)


def test_selections_are_latched_for_a_late_ros2_subscriber(tmp_path, domain):
    dp = Ros2Participant()
    dp.open()
    pub = SelectionPublisher(dp, frame_id="map")
    pub.open()
    now = time.time()
    first = SelectionUpdate("lab", 1, now, (Assignment("robot_0", "obama", 91.5, (1.2, -0.3)),
                                             Assignment("robot-1", None, None)), ("robot_0", "robot-1"), epoch=77)
    second = SelectionUpdate("lab", 2, now + 0.5, (Assignment("robot_0", None, None),), ("robot_0",), epoch=77)
    pub.publish(first)
    pub.publish(second)
    # the tool joins only now: transient-local gives it the current state
    listener = Peer(tmp_path / "sel.log", domain, "--listen", "rt/gazesel/", "--listen", "rt/robot_0/gazesel/",
                    "--listen", "rt/xrobot_2d1/gazesel/")
    try:
        _wait(lambda: len([r for r in listener.records() if "topic" in r]) >= 3, 20)
        time.sleep(0.3)
    finally:
        pub.close()
        dp.close()
        listener.stop()
    recs = listener.records()
    found = {r["discovered"]: r for r in recs if "discovered" in r}
    for topic, type_name in (("rt/gazesel/selection", "gazesel_msgs::msg::dds_::Selection_"),
                             ("rt/robot_0/gazesel/assignment", "gazesel_msgs::msg::dds_::AssignmentStamped_"),
                             ("rt/xrobot_2d1/gazesel/assignment", "gazesel_msgs::msg::dds_::AssignmentStamped_")):
        assert (found[topic]["type"], found[topic]["reliable"], found[topic]["transient_local"]) == \
            (type_name, True, True)
    samples = [r for r in recs if "topic" in r]
    _check_bytes(samples)
    sel = [r["msg"] for r in samples if r["topic"] == "rt/gazesel/selection"]
    assert len(sel) == 1  # keep-last 1: only the current selection
    s = sel[0]
    assert (s["fleet"], s["epoch"], s["seq"], s["alive"], s["header"]["frame_id"]) == ("lab", 77, 2, ["robot_0"], "map")
    assert s["entries"] == [{"robot": "robot_0", "selected": False, "identity": "", "score": 0.0,
                             "has_position": False, "x": 0.0, "y": 0.0}]
    stamp = s["header"]["stamp"]
    assert stamp["sec"] + stamp["nanosec"] * 1e-9 == pytest.approx(now + 0.5, abs=1e-6)
    mine = [r["msg"] for r in samples if r["topic"] == "rt/robot_0/gazesel/assignment"]
    assert [m["seq"] for m in mine] == [2] and mine[0]["assignment"]["selected"] is False
    gone = [r["msg"] for r in samples if r["topic"] == "rt/xrobot_2d1/gazesel/assignment"]
    assert len(gone) == 1 and gone[0]["assignment"] == {"robot": "robot-1", "selected": False, "identity": "",
                                                       "score": 0.0, "has_position": False, "x": 0.0, "y": 0.0}


def test_a_selected_entry_carries_identity_score_and_position():
    a = SelectionPublisher.assignment(Assignment("robot_0", "obama", 91.5, (1.2, -0.3)))
    assert (a.robot, a.selected, a.identity, a.score, a.has_position, a.x, a.y) == \
        ("robot_0", True, "obama", 91.5, True, 1.2, -0.3)


def test_namespaces_frames_and_ids_follow_the_one_id_rule():
    fleet = Rep155Publisher(None, "robot-1", (640, 480), session="00ff")
    assert fleet.namespace == "/xrobot_2d1" and fleet.prefix == "xrobot_2d1/"
    assert fleet.topic("humans", "faces", "tracked") == "/xrobot_2d1/humans/faces/tracked"
    assert fleet.face_id(12) == "f00ff_12"
    root = Rep155Publisher(None, "robot-1", (640, 480), namespace="/")
    assert root.prefix == "" and root.topic("humans", "persons", "tracked") == "/humans/persons/tracked"
    assert len(root.session) == 4 and all(c in "0123456789abcdef" for c in root.session)  # drawn per run
    for kw, words in (({"namespace": "robots/"}, "namespace:"), ({"camera_frame": "/camera"}, "camera_frame:"),
                      ({"camera_pose": (0, 0, 0)}, "camera_pose:"), ({"session": "XYZ1"}, "session:")):
        with pytest.raises(ValueError, match=words):
            Rep155Publisher(None, "robot_0", (640, 480), **kw)
    with pytest.raises(ValueError, match=r"image_size\[0\]: expected an integer >= 1, got 0"):
        Rep155Publisher(None, "robot_0", (0, 480))
    with pytest.raises(TypeError, match=r"image_size: expected \(width, height\) in pixels, got 640"):
        Rep155Publisher(None, "robot_0", 640)  # type: ignore[arg-type]  # the wrong type is the point of the test
