"""RobotLoop on a real video: the real perception (dlib, OpenCV), the in-process fleet with a
real SelectionServer, a SimRobot with the real feedback. Needs ``../shared/data``
(skipped with the reason when absent); about 5-10 s.
"""

from __future__ import annotations

import math
from itertools import pairwise
from pathlib import Path

import pytest

pytestmark = pytest.mark.data

DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data"
VIDEO = DATA / "3ddfa" / "demo@obama" / "obama.mp4"
EXAMPLES = DATA / "face_recognition" / "examples"


def _need(path: Path) -> Path:
    if not path.exists():
        pytest.skip(f"real data not found: {path} (../shared/data relative to the repository root)")
    return path


@pytest.fixture(scope="module")
def gallery_and_embedder():
    _need(DATA)
    from gazesel.vision.identity import FaceEmbedder, IdentityGallery

    obama = [_need(EXAMPLES / "obama_small.jpg"), _need(EXAMPLES / "obama-480p.jpg")]
    biden = sorted(_need(EXAMPLES / "knn_examples" / "train" / "biden").iterdir())[:1]
    emb = FaceEmbedder()
    g = IdentityGallery()
    g.enroll_images("obama", obama, emb)
    g.enroll_images("biden", biden, emb)
    return g, emb


def test_a_real_video_robot_reports_scores_and_positions_is_selected_and_approaches(gallery_and_embedder):
    from gazesel.fleet.nodes import RobotNode, ServerNode
    from gazesel.fleet.server import SelectionServer, ServerConfig
    from gazesel.fleet.transport import InProcessBus
    from gazesel.hw.approach import ApproachState
    from gazesel.hw.feedback import SelectionFeedback, Speaker
    from gazesel.hw.pose import SimPoseSource, StaticPoseSource
    from gazesel.hw.twin import SimRobot
    from gazesel.robot import FleetPoseSource, RobotLoop
    from gazesel.vision.camera import PinholeCamera
    from gazesel.vision.capture import CaptureFrames
    from gazesel.vision.pipeline import IN_PROCESS, Perception

    gallery, emb = gallery_and_embedder
    frames = CaptureFrames(_need(VIDEO), max_frames=80)
    frames.open()
    assert frames.size is not None  # known once open
    w, h = frames.size
    t = [0.0]

    def clock() -> float:
        return t[0]

    bus = InProcessBus()
    # the score decision (the paper's way): selected at every frame he looks at the camera enough
    server = SelectionServer("lab", ServerConfig(decision="score"), clock=clock, liveliness=True)
    srv = ServerNode(server, bus.server("lab"), republish=None)
    srv.open()
    node = RobotNode("robot_0", bus.robot("lab", "robot_0"), fleet="lab", clock=clock)
    node.open()
    sim = SimRobot((0.0, 0.0, 0.0), name="robot_0")
    sim.connect()
    # this robot's pose from the simulation, robot_1's from a static file
    poses = FleetPoseSource(SimPoseSource({"robot_0": sim}), StaticPoseSource({"robot_1": (0.0, 1.5, -math.pi / 2)}))
    speaker = Speaker("silent")
    # in process (workers=0): the frames go by the test's own clock, each with its own answer
    perception = Perception(PinholeCamera.from_fov(w, h, math.radians(60)), gallery, runtime=IN_PROCESS,
                            embedder=emb)
    loop = RobotLoop(node, perception,
                     poses, robots=["robot_0", "robot_1"], feedback=SelectionFeedback(sim, speaker=speaker),
                     sim=sim, clock=clock)
    steps = []
    try:
        for frame in frames:
            steps.append(loop.step(frame))
            srv.step(0.0)
            t[0] += 1.0 / 25
    finally:
        loop.halt()
        frames.close()
        node.close()
        srv.close()
    assert len(steps) >= 50
    reports = [s.report for s in steps]
    assert all(r.robots == ("robot_0", "robot_1") for r in reports)
    # a report lists the identities tracked: obama once confirmed, never biden (enrolled, never in
    # the video), who is as good as -1 for the server (issue 28 row 12)
    assert all(r.identities in ((), ("obama",)) for r in reports)
    tracked = [r for r in reports if r.identities and r.scores[0, 0] >= 0]
    assert len(tracked) >= len(reports) - 10  # obama confirmed within a few frames, then every frame
    for r in tracked:
        assert set(r.positions) == {"obama"}
        x, y = r.positions["obama"]  # a talking head about an arm's length in front of the camera
        assert 0.3 < x < 2.0 and abs(y) < 0.3, (x, y)
    # selected by obama whenever he looks at this camera enough (score >= the server's threshold),
    # through the real server
    chosen = [s for s in steps if s.identity == "obama"]
    assert chosen, "obama never selected robot_0"
    for s in chosen:
        assert s.position is not None and 0.3 < s.position[0] < 2.0
        assert s.face is not None and s.feedback.approach.source == "face"
        assert s.feedback.approach.state in (ApproachState.APPROACHING, ApproachState.TURNING)
    assert any(s.feedback.approach.v > 0 for s in chosen)
    assert speaker.history and all(r.text == "obama" for r in speaker.history)
    news = sum(1 for a, b in pairwise([None, *steps])
               if b is not None and b.identity == "obama" and (a is None or a.identity != "obama"))
    assert len(speaker.history) == news  # once per new selection
    assert sim.command == (0.0, 0.0)  # halted
