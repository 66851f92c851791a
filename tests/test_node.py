"""RobotLoop end to end: the real Perception (stand-in camera stages), the real fleet
(in-process transport, SelectionServer), the real feedback (ApproachController, silent
speech) driving SimRobots on a deterministic simulated clock.

The stand-in camera sees the people of a small world from the simulated robot's true pose:
a face in the 60 degree field of view gets a box, and its head pose is the exact
``(dx, dy, theta)`` (Eqs 1-3 inverted); the embedder returns each person's enrolled vector.
Everything downstream of the camera is gazesel's own code.
"""

from __future__ import annotations

import json
import math
import threading

import numpy as np
import pytest

from gazesel.fleet.nodes import RobotNode, ServerNode
from gazesel.fleet.server import SelectionServer
from gazesel.fleet.transport import InProcessBus
from gazesel.geometry import gaze_offset
from gazesel.hw.approach import ApproachState
from gazesel.hw.feedback import SelectionFeedback, Speaker
from gazesel.hw.pose import PoseUnavailableError, SimPoseSource, StaticPoseSource
from gazesel.hw.twin import SimRobot
from gazesel.methods import GAZESEL, PAPER
from gazesel.robot import FleetPoseSource, ReportingNode, RobotLoop, check_port, load_fleet_poses, port_members
from gazesel.robot.reporter import ReportingConfig
from gazesel.vision.detect import Detections
from gazesel.vision.identity import IdentityGallery
from gazesel.vision.pipeline import Perception, PerceptionConfig
from gazesel.vision.runtime import IN_PROCESS

W, H = 320, 240
HFOV = math.radians(60.0)
FOCAL = (W / 2) / math.tan(HFOV / 2)
FRAME = np.zeros((H, W, 3), dtype=np.uint8)
DT = 0.05  # 20 Hz


class StandInCamera:
    """detector + landmarks + head pose + embedder of one robot, from the world's truth."""

    def __init__(self, world: World, robot: SimRobot) -> None:
        self.world, self.robot = world, robot
        self._seen: list[tuple[str, float, float, float]] = []

    def detect(self, image, roi=None):
        self._seen = self.world.seen(self.robot.pose_array())
        boxes = []
        for _name, dx, dy, _theta in self._seen:
            cx = W / 2 - FOCAL * dy / dx
            w = FOCAL * 0.16 / dx
            boxes.append([cx - w / 2, H / 2 - w / 2, cx + w / 2, H / 2 + w / 2])
        return Detections(np.array(boxes).reshape(-1, 4), np.ones(len(boxes)))

    def locate(self, image, boxes):
        lm = np.zeros((len(boxes), 68, 2))
        lm[:, 0, 0] = np.arange(len(boxes))  # which detection: read back by estimate() and embed()
        return lm

    def estimate(self, landmarks68):
        _name, dx, dy, theta = self._seen[int(landmarks68[0, 0])]
        return _HeadPose(dx, dy, theta)

    def embed(self, image, boxes, landmarks68):
        return np.stack([self.world.vectors[self._seen[int(lm[0, 0])][0]] for lm in landmarks68])


class _HeadPose:  # truthy, with the fields Perception reads
    def __init__(self, dx: float, dy: float, theta: float) -> None:
        self.dx, self.dy, self.theta = dx, dy, theta


class World:
    def __init__(self, people: dict[str, tuple[float, float, float]]) -> None:
        self.people = {k: np.array(v, dtype=float) for k, v in people.items()}
        rng = np.random.default_rng(7)
        self.vectors = {k: rng.normal(0, 0.1, 128) for k in self.people}
        self.gallery = IdentityGallery()
        for k, v in self.vectors.items():
            self.gallery.enroll(k, v)

    def seen(self, robot_pose: np.ndarray) -> list[tuple[str, float, float, float]]:
        out = []
        x0, y0, yaw0 = robot_pose
        c, s = math.cos(yaw0), math.sin(yaw0)
        for name, face in self.people.items():
            ex, ey = face[0] - x0, face[1] - y0
            dx, dy = c * ex + s * ey, -s * ex + c * ey
            if dx > 0.1 and abs(math.atan2(dy, dx)) < HFOV / 2 and math.hypot(dx, dy) < 6.0:
                out.append((name, dx, dy, float(gaze_offset(face, robot_pose))))
        return out


class Fleet:
    """Robots running RobotLoop, the server on the same in-process bus, one shared clock."""

    def __init__(self, world: World, starts: dict[str, tuple[float, float, float]], *, feedback: bool = True,
                 reporting=None, method=None) -> None:
        """``method``: a :class:`~gazesel.methods.Method` whose tracker, smoothing, reporting,
        server and approach every part uses (``None``: each part's defaults, gazesel's)."""
        self.t = [0.0]

        def clock() -> float:
            return self.t[0]

        self.world = world
        self.bus = InProcessBus()
        self.server = SelectionServer("lab", None if method is None else method.server, clock=clock, liveliness=True)
        self.server_node = ServerNode(self.server, self.bus.server("lab"), republish=None)
        self.server_node.open()
        self.sims = {r: SimRobot(p, name=r) for r, p in starts.items()}
        for s in self.sims.values():
            s.connect()
        poses = SimPoseSource(self.sims)
        self.loops: dict[str, RobotLoop] = {}
        self.nodes: dict[str, RobotNode] = {}
        self.feedbacks: dict[str, SelectionFeedback] = {}
        self.steps: dict[str, list] = {r: [] for r in starts}
        for i, r in enumerate(starts):
            node = RobotNode(r, self.bus.robot("lab", r), fleet="lab", clock=clock, epoch=i + 1)
            node.open()
            self.nodes[r] = node
            cam = StandInCamera(world, self.sims[r])
            parts = {} if method is None else dict(tracker=method.tracker, smoothing=method.smoothing)
            perception = Perception(None, world.gallery, PerceptionConfig(detect_every=1), runtime=IN_PROCESS,
                                    detector=cam,
                                    roi_detector=cam, landmarks=cam, headpose=cam, embedder=cam, **parts)
            controller = None if method is None else method.build_controller()
            fb = SelectionFeedback(self.sims[r], speaker=Speaker("silent"), controller=controller) if feedback else None
            if fb is not None:
                self.feedbacks[r] = fb
            if method is not None and reporting is None:
                reporting = method.reporting
            self.loops[r] = RobotLoop(node, perception, poses, robots=list(starts), feedback=fb,
                                      sim=self.sims[r], clock=clock, reporting=reporting)

    def tick(self, n: int = 1) -> None:
        for _ in range(n):
            for r, loop in self.loops.items():
                self.steps[r].append(loop.step(FRAME))
            self.server_node.step(0.0)
            self.t[0] += DT

    def run_until(self, pred, limit: int) -> int:
        for i in range(limit):
            if pred():
                return i
            self.tick()
        raise AssertionError(f"condition not reached within {limit} steps ({limit * DT:g} s simulated)")

    def distance(self, robot: str, person: str) -> float:
        p = self.sims[robot].pose_array()
        return float(math.hypot(*(self.world.people[person][:2] - p[:2])))

    def spoken(self, robot: str) -> list[str]:
        return [s.text for s in self.feedbacks[robot].speaker.history]

    def close(self) -> None:
        for node in self.nodes.values():
            node.close()
        self.server_node.close()


def test_a_robot_that_sees_a_person_looking_at_it_is_selected_and_drives_up_to_35_cm():
    # Mary at (2, 0) looks at robot_0 (origin, facing +x); robot_1 at (0, 2) faces away from her.
    world = World({"Mary": (2.0, 0.0, math.pi)})
    fleet = Fleet(world, {"robot_0": (0.0, 0.0, 0.0), "robot_1": (0.0, 2.0, math.pi / 2)})
    try:
        fleet.tick(5)
        assert all(s.identity is None for s in fleet.steps["robot_0"])  # the tracker confirms after 5 frames
        fleet.run_until(lambda: fleet.steps["robot_0"][-1].identity == "Mary", 80)  # the belief: 2-3 s
        # what robot_0 reported: both robots scored (Eqs 4-6), Mary's world position (Eqs 1-2)
        rep = fleet.steps["robot_0"][-1].report
        assert rep.robots == ("robot_0", "robot_1") and rep.identities == ("Mary",)
        np.testing.assert_allclose(rep.scores[:, 0], [100.0, 55.0], atol=1e-6)  # theta 0 and 45 degrees
        np.testing.assert_allclose(rep.positions["Mary"], (2.0, 0.0), atol=1e-9)
        # robot_1 sees nobody: its report lists nobody (an identity it does not track is left out,
        # as good as its -1; issue 28 row 12)
        assert fleet.steps["robot_1"][-1].report.identities == ()
        assert fleet.steps["robot_1"][-1].report.scores.shape == (2, 0)
        fleet.run_until(lambda: fleet.steps["robot_0"][-1].feedback.approach.state == ApproachState.ARRIVED, 400)
        fleet.tick(20)  # it stays there
        d = fleet.distance("robot_0", "Mary")
        assert abs(d - 0.35) < 0.03, d
        assert fleet.sims["robot_0"].velocity == (0.0, 0.0)
        face_steps = [s for s in fleet.steps["robot_0"] if s.feedback.approach.state == ApproachState.APPROACHING]
        assert face_steps and all(s.feedback.approach.source == "face" for s in face_steps)
        assert fleet.spoken("robot_0") == ["Mary"]  # once per selection, not per frame
        assert fleet.spoken("robot_1") == []
        np.testing.assert_array_equal(fleet.sims["robot_1"].pose_array(), [0.0, 2.0, math.pi / 2])
        assert all(s.identity is None for s in fleet.steps["robot_1"])
    finally:
        fleet.close()


def test_a_robot_that_cannot_see_its_person_turns_to_the_forwarded_position_and_drives():
    # Mary at (1.5, 0) looks at robot_1 at (1.5, -1.5), which faces away from her (-y):
    # only robot_0 (origin) sees her; the server forwards her position to robot_1 (Eq 7).
    world = World({"Mary": (1.5, 0.0, -math.pi / 2)})
    fleet = Fleet(world, {"robot_0": (0.0, 0.0, 0.0), "robot_1": (1.5, -1.5, -math.pi / 2)})
    try:
        # robot_0 sees her face 90 degrees off its axis: a vague observation (observation_std), ~6 s
        fleet.run_until(lambda: fleet.steps["robot_1"] and fleet.steps["robot_1"][-1].identity == "Mary", 240)
        first = fleet.steps["robot_1"][-1]
        assert first.face is None and first.position == pytest.approx((1.5, 0.0), abs=1e-9)
        assert first.feedback.approach.source == "world"
        assert first.feedback.approach.state == ApproachState.TURNING
        assert abs(first.feedback.approach.alpha) == pytest.approx(math.pi, abs=1e-6)  # Eq 7: she is behind
        assert fleet.steps["robot_0"][-1].identity is None  # her gaze at robot_0 is 90 degrees off
        fleet.run_until(lambda: fleet.steps["robot_1"][-1].feedback.approach.state == ApproachState.ARRIVED, 600)
        fleet.tick(10)
        d = fleet.distance("robot_1", "Mary")
        assert abs(d - 0.35) < 0.03, d
        sources = [s.feedback.approach.source for s in fleet.steps["robot_1"] if s.identity == "Mary"]
        assert sources[0] == "world" and sources[-1] == "face"  # found her face once turned toward her
        # it drove while searching too, when |alpha| < 10 degrees before the face was confirmed
        yaw = fleet.sims["robot_1"].pose_array()[2]
        assert yaw == pytest.approx(math.pi / 2, abs=math.radians(10))
        assert fleet.spoken("robot_1") == ["Mary"] and fleet.spoken("robot_0") == []
        np.testing.assert_array_equal(fleet.sims["robot_0"].pose_array(), [0.0, 0.0, 0.0])
    finally:
        fleet.close()


@pytest.mark.parametrize("method, deselected, released_within, back_within, goes_home",
                         [(PAPER, ApproachState.IDLE, 10, 10, False), (None, ApproachState.WAITING, 200, 300, True)],
                         ids=["paper", "default"])
def test_deselection_stops_the_robot_and_a_new_selection_speaks_again(method, deselected, released_within, back_within,
                                                                      goes_home):
    # the paper's robot stops where it is (IDLE) and, with per-frame poses, is selected again
    # within 0.5 s of her looking back. gazesel's (the defaults) stands still for return_delay
    # (2 s, WAITING) before it drives home; its reporting averages each identity's pose over
    # ~3 s, so a gaze that turns back by 90 degrees 1 s into the wait is followed only after
    # about 2 s (38 frames of 50 ms): by then the robot is on its way home, and it is selected
    # again once it has turned back toward her (about 7.5 s)
    world = World({"Mary": (3.0, 0.0, math.pi)})
    fleet = Fleet(world, {"robot_0": (0.0, 0.0, 0.0)}, method=method)
    try:
        fleet.run_until(lambda: fleet.steps["robot_0"] and fleet.steps["robot_0"][-1].feedback.approach.v > 0.2, 100)
        fleet.tick(5)
        assert fleet.sims["robot_0"].velocity[0] > 0.1
        world.people["Mary"][2] = math.pi / 2  # she looks away: 90 degrees off, score 10, below the threshold
        fleet.run_until(lambda: fleet.steps["robot_0"][-1].identity is None, released_within)
        assert fleet.steps["robot_0"][-1].feedback.approach.state == deselected
        assert fleet.steps["robot_0"][-1].feedback.applied.is_stop
        fleet.tick(10)  # 0.5 s: the acceleration limit has brought it to rest
        assert fleet.sims["robot_0"].velocity == (0.0, 0.0)
        here = fleet.sims["robot_0"].pose_array()
        fleet.tick(10)
        np.testing.assert_array_equal(fleet.sims["robot_0"].pose_array(), here)
        assert {s.feedback.approach.state for s in fleet.steps["robot_0"][-20:]} == {deselected}
        assert fleet.distance("robot_0", "Mary") > 1.0
        world.people["Mary"][2] = math.pi  # she looks back
        took = fleet.run_until(lambda: fleet.steps["robot_0"][-1].identity == "Mary", back_within)
        between = {s.feedback.approach.state for s in fleet.steps["robot_0"][-took - 1:]}
        assert (ApproachState.RETURNING in between) is goes_home
        assert fleet.spoken("robot_0") == ["Mary", "Mary"]
    finally:
        fleet.close()


def test_without_feedback_the_loop_only_reports_and_receives():
    world = World({"Mary": (2.0, 0.0, math.pi)})
    fleet = Fleet(world, {"robot_0": (0.0, 0.0, 0.0)}, feedback=False)
    try:
        fleet.run_until(lambda: fleet.steps["robot_0"] and fleet.steps["robot_0"][-1].identity == "Mary", 80)
        got = [u for s in fleet.steps["robot_0"] for u in s.updates]
        assert [u.entry("robot_0").identity for u in got] == [None, "Mary"]  # alive, then selected
        fleet.tick(20)
        assert all(s.feedback is None for s in fleet.steps["robot_0"])
        np.testing.assert_array_equal(fleet.sims["robot_0"].pose_array(), [0.0, 0.0, 0.0])
    finally:
        fleet.close()


class _Said:
    def __init__(self) -> None:
        self.said: list[str] = []

    def say(self, text):
        self.said.append(text)
        return text


def test_a_speaker_without_a_robot_says_each_new_selection_once():
    world = World({"Mary": (2.0, 0.0, math.pi)})
    fleet = Fleet(world, {"robot_0": (0.0, 0.0, 0.0)}, feedback=False)
    said = _Said()
    fleet.loops["robot_0"].speaker = said
    try:
        fleet.run_until(lambda: fleet.steps["robot_0"] and fleet.steps["robot_0"][-1].identity == "Mary", 80)
        fleet.tick(10)
        assert said.said == ["Mary"]
        assert fleet.steps["robot_0"][-11].spoken == "Mary"
    finally:
        fleet.close()


def _one_robot():
    """robot_0 alone on an in-process bus, with the stand-in camera of a world where Mary looks at it."""
    world = World({"Mary": (2.0, 0.0, math.pi)})
    sim = SimRobot((0.0, 0.0, 0.0), name="robot_0")
    sim.connect()
    node = RobotNode("robot_0", InProcessBus().robot("lab", "robot_0"), fleet="lab", clock=lambda: 0.0)
    node.open()
    cam = StandInCamera(world, sim)
    perception = Perception(None, world.gallery, PerceptionConfig(detect_every=1), runtime=IN_PROCESS, detector=cam,
                            roi_detector=cam, landmarks=cam, headpose=cam, embedder=cam)
    return node, sim, perception


def test_without_its_own_pose_the_robot_reports_nothing_tracked_and_stands_still():
    node, sim, perception = _one_robot()
    loop = RobotLoop(node, perception, StaticPoseSource({"robot_1": (1, 1, 0)}), robots=["robot_0", "robot_1"],
                     feedback=SelectionFeedback(sim, speaker=Speaker("silent")), clock=lambda: 0.0)
    for _ in range(8):
        st = loop.step(FRAME)
    assert st.pose is None and st.robots == () and st.report.identities == () and st.report.scores.shape == (0, 0)
    assert st.perception.faces and st.perception.faces[0].confirmed  # still tracking
    assert st.feedback.approach.state == ApproachState.IDLE
    node.close()


class _HostilePoses:
    """A pose source gone bad: every other reading of this robot's pose is finite but beyond any
    world, and the other robot's source raises a plain ValueError (as a rotated huge odometry did)."""

    class _Huge:
        def as_array(self):
            return np.array([1.7e308, -1.7e308, 0.5])

    def __init__(self) -> None:
        self.own_calls = 0
        self.good = StaticPoseSource({"robot_0": (0.0, 0.0, 0.0)})

    def get(self, robot):
        if robot == "robot_1":
            raise ValueError("a pose source that failed")
        self.own_calls += 1
        return self.good.get(robot) if self.own_calls % 2 else self._Huge()


def test_a_bad_pose_is_a_skipped_step_not_the_end_of_the_robot(caplog):
    """Huge finite poses and a source that raises ValueError make a pose unknown for that step:
    the loop goes on, counts each refusal, warns once per robot, and never lets a non-finite
    number into the faces or the report."""
    node, sim, perception = _one_robot()
    t = [0.0]
    loop = RobotLoop(node, perception, _HostilePoses(), robots=["robot_0", "robot_1"], clock=lambda: t[0])
    with caplog.at_level("WARNING", logger="gazesel.robot.loop"):
        steps = []
        for _ in range(12):
            t[0] += DT
            steps.append(loop.step(FRAME))
    assert loop.steps == 12
    assert loop.pose_errors == 6 + 6  # ours at every other step, robot_1's at each step with a pose of our own
    warned = [r.getMessage() for r in caplog.records]
    assert len(warned) == 2 and any("robot_0" in m and "at most 100000 m" in m for m in warned), warned
    good = [st for st in steps if st.pose is not None]
    assert len(good) == 6 and all(st.robots == ("robot_0",) for st in good)
    assert all(st.pose is None and st.robots == () for st in steps if st not in good)
    for st in steps:
        assert np.all(np.isfinite(st.report.scores))
        assert all(np.all(np.isfinite(p)) for p in (st.report.positions or {}).values())
    node.close()


def test_run_stops_on_the_event_and_at_max_steps_and_halts_the_robot():
    world = World({"Mary": (2.0, 0.0, math.pi)})
    fleet = Fleet(world, {"robot_0": (0.0, 0.0, 0.0)})
    loop = fleet.loops["robot_0"]
    try:
        fleet.run_until(lambda: fleet.steps["robot_0"] and fleet.steps["robot_0"][-1].feedback.approach.v > 0, 40)
        assert loop.run(iter([FRAME] * 100), max_steps=3) == 3
        assert fleet.sims["robot_0"].command == (0.0, 0.0)  # halted at the end of run
        stop = threading.Event()
        stop.set()
        assert loop.run(iter([FRAME] * 5), stop=stop) == 0
        assert loop.run(iter([FRAME] * 4)) == 4  # to the end of the frames
        with pytest.raises(ValueError, match="max_steps"):
            loop.run([FRAME], max_steps=0)
    finally:
        fleet.close()


def test_bad_arguments_name_themselves():
    world = World({"Mary": (2.0, 0.0, math.pi)})
    fleet = Fleet(world, {"robot_0": (0.0, 0.0, 0.0)})
    loop = fleet.loops["robot_0"]
    try:
        with pytest.raises(TypeError, match="node"):
            RobotLoop(object(), loop.perception, loop.poses)  # type: ignore[arg-type]  # the wrong type is the point of the test
        with pytest.raises(TypeError, match="perception"):
            RobotLoop(loop.node, object(), loop.poses)  # type: ignore[arg-type]  # the wrong type is the point of the test
        with pytest.raises(TypeError, match="poses"):
            RobotLoop(loop.node, loop.perception, object())  # type: ignore[arg-type]  # the wrong type is the point of the test
        with pytest.raises(ValueError, match="robots: expected this robot 'robot_0'"):
            RobotLoop(loop.node, loop.perception, loop.poses, robots=["robot_1"])
        with pytest.raises(ValueError, match="distinct"):
            RobotLoop(loop.node, loop.perception, loop.poses, robots=["robot_0", "robot_0"])
        with pytest.raises(TypeError, match="robots"):
            RobotLoop(loop.node, loop.perception, loop.poses, robots="robot_0")
        with pytest.raises(TypeError, match="feedback"):
            RobotLoop(loop.node, loop.perception, loop.poses, feedback=object())  # type: ignore[arg-type]  # the wrong type is the point of the test
        with pytest.raises(TypeError, match="sim"):
            RobotLoop(loop.node, loop.perception, loop.poses, sim=object())  # type: ignore[arg-type]  # the wrong type is the point of the test
        with pytest.raises(TypeError, match="clock"):
            RobotLoop(loop.node, loop.perception, loop.poses, clock=1.0)  # type: ignore[arg-type]  # the wrong type is the point of the test
        with pytest.raises(TypeError, match=r"ros2: expected a StepPublisher \(publish\(\)\), got object without "
                                            r"publish\(\)$"):
            RobotLoop(loop.node, loop.perception, loop.poses, ros2=object())  # type: ignore[arg-type]  # the wrong type is the point of the test
    finally:
        fleet.close()


def test_each_port_is_checked_once_at_construction_naming_what_is_missing():
    """A part that lacks a member the loop reads fails when the loop is built, naming the member:
    a node without ``assignment`` would otherwise tell the robot "nobody" at every step."""
    world = World({"Mary": (2.0, 0.0, math.pi)})
    fleet = Fleet(world, {"robot_0": (0.0, 0.0, 0.0)})
    loop = fleet.loops["robot_0"]

    class NodeWithoutAssignment:
        robot = "robot_0"

        def report(self, *a, **k):
            return None

        def poll(self, timeout=0.0):
            return ()

    class NotCallable:
        get = 3

    try:
        with pytest.raises(TypeError, match=r"^node: expected a ReportingNode \(robot, assignment, report\(\), "
                                            r"poll\(\)\), got NodeWithoutAssignment without assignment$"):
            RobotLoop(NodeWithoutAssignment(), loop.perception, loop.poses)  # type: ignore[arg-type]  # the point
        with pytest.raises(TypeError, match=r"^poses: .* got NotCallable without get\(\) \(not callable\)$"):
            RobotLoop(loop.node, loop.perception, NotCallable())  # type: ignore[arg-type]  # the point
        with pytest.raises(TypeError, match=r"^perception: expected a PerceptionSource \(process\(\)\)"):
            RobotLoop(loop.node, object(), loop.poses)  # type: ignore[arg-type]  # the point
        assert port_members(ReportingNode) == {"robot": False, "assignment": False, "report": True, "poll": True}
        node = NodeWithoutAssignment()
        node.assignment = None  # type: ignore[attr-defined]  # now it is a whole node
        assert check_port(node, ReportingNode, "node") is node
    finally:
        fleet.close()


def test_fleet_pose_source_asks_in_order():
    a = StaticPoseSource({"robot_0": (1.0, 2.0, 0.5)})
    b = StaticPoseSource({"robot_0": (9.0, 9.0, 0.0), "robot_1": (3.0, 4.0, -1.0)})
    src = FleetPoseSource(a, b)
    with src:
        np.testing.assert_array_equal(src.get("robot_0").as_array(), [1.0, 2.0, 0.5])
        np.testing.assert_array_equal(src.get("robot_1").as_array(), [3.0, 4.0, -1.0])
        with pytest.raises(PoseUnavailableError, match="robot_2"):
            src.get("robot_2")
    with pytest.raises(ValueError, match="at least one"):
        FleetPoseSource()
    with pytest.raises(TypeError, match=r"sources\[1\]"):
        FleetPoseSource(a, object())


def test_load_fleet_poses(tmp_path):
    p = tmp_path / "poses.json"
    p.write_text(json.dumps({"robot_0": [0, 0, 0], "robot_1": [2.0, 0.5, 3.0],
                             "robot_2": {"x": 1, "y": 2, "yaw_deg": 90}, "robot_3": {"x": 1, "y": 2, "yaw": 1.0}}))
    got = load_fleet_poses(p)
    assert got == {"robot_0": (0.0, 0.0, 0.0), "robot_1": (2.0, 0.5, 3.0), "robot_2": (1.0, 2.0, math.pi / 2),
                   "robot_3": (1.0, 2.0, 1.0)}
    for text, words in [
        ("[1, 2]", "JSON object"),
        ("{}", "non-empty"),
        ('{"robot_0": [0, 0]}', r"robot_0: expected \[x, y, yaw\]"),
        ('{"robot_0": [0, 0, NaN]}', "finite"),
        ('{"robot_0": [0, 0, true]}', "finite"),
        ('{"robot_0": {"x": 0, "y": 0}}', "yaw"),
        ('{"a/b": [0, 0, 0]}', "robot"),
        ("{not json", "not valid JSON"),
    ]:
        p.write_text(text)
        with pytest.raises(ValueError, match=words):
            load_fleet_poses(p)
    with pytest.raises(ValueError, match="no such poses file"):
        load_fleet_poses(tmp_path / "missing.json")


def test_the_loop_reports_through_its_score_reporter():
    # the default is gazesel's reporting (the simulation's gazesel method); a missed face
    # keeps its last detected pose in the report, as in the simulation
    world = World({"Mary": (2.0, 0.0, math.pi)})
    fleet = Fleet(world, {"robot_0": (0.0, 0.0, 0.0)}, feedback=False)
    try:
        loop = fleet.loops["robot_0"]
        assert loop.reporting == ReportingConfig() == GAZESEL.reporting
        fleet.run_until(
            lambda: fleet.steps["robot_0"] and "Mary" in (fleet.steps["robot_0"][-1].report.positions or {}), 20)
        st = fleet.steps["robot_0"][-1]
        assert st.report.positions["Mary"] == pytest.approx((2.0, 0.0), abs=1e-9)
        assert loop.reporter.identities == tuple(world.gallery.names)
    finally:
        fleet.close()
    with pytest.raises(TypeError, match="reporting: expected a gazesel.robot.ReportingConfig"):
        RobotLoop(loop.node, loop.perception, loop.poses, reporting={"hold_missed": True})


def test_the_ros2_option_publishes_every_step_the_loop_makes():
    world = World({"Mary": (2.0, 0.0, math.pi)})
    fleet = Fleet(world, {"robot_0": (0.0, 0.0, 0.0)})
    old = fleet.loops["robot_0"]

    class Collector:
        def __init__(self):
            self.steps = []

        def publish(self, step):
            self.steps.append(step)

    out = Collector()
    loop = RobotLoop(old.node, old.perception, old.poses, robots=old.robots, feedback=old.feedback,
                     clock=old.clock, ros2=out)
    try:
        made = [loop.step(FRAME) for _ in range(5)]
        assert out.steps == made  # the very steps step() returns, in order, once each
        assert any(f.confirmed for f in made[-1].perception.faces)
    finally:
        fleet.close()
