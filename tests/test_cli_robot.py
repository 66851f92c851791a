"""`gazesel robot --camera N | --video FILE`: one-line errors, and a real video end to end
over Zenoh loopback (`gazesel serve` + `gazesel robot` processes, 127.0.0.1 only, every wait
bounded). The end-to-end tests need ``../shared/data`` and skip with the reason without it.
"""

from __future__ import annotations

import json
import math
import signal
import threading
import time
from pathlib import Path

import pytest

from gazesel.assign import DEFAULT_THRESHOLD
from gazesel.cli import main

from fleet_helpers import Procs, endpoint, free_port, json_lines

DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data"
VIDEO = DATA / "3ddfa" / "demo@obama" / "obama.mp4"
EXAMPLES = DATA / "face_recognition" / "examples"


def _need(path: Path) -> Path:
    if not path.exists():
        pytest.skip(f"real data not found: {path} (../shared/data relative to the repository root)")
    return path


@pytest.fixture
def poses(tmp_path):
    p = tmp_path / "poses.json"
    p.write_text(json.dumps({"robot_0": [0.0, 0.0, 0.0], "robot_1": [0.0, 1.5, -math.pi / 2]}))
    return p


def test_perception_options_are_checked_in_one_line(tmp_path, poses, capsys):
    video = tmp_path / "v.mp4"
    video.write_bytes(b"not a video")
    bad = tmp_path / "bad.json"
    bad.write_text('{"robot_0": [0, 0]}')
    base = ["robot", "--connect", endpoint(free_port()), "--id", "robot_0"]
    cases = [
        (["--video", str(tmp_path / "none.mp4")], "--video: no such file", 2),
        (["--video", str(video), "--poses", str(bad)], "--poses:", 2),
        (["--video", str(video), "--poses", str(tmp_path / "none.json")], "no such poses file", 2),
        (["--video", str(video), "--robots", "robot_1,robot_2"], "--robots: expected this robot 'robot_0'", 2),
        (["--video", str(video), "--robots", "robot_0,robot_0"], "--robots: expected distinct", 2),
        (["--video", str(video), "--robots", "robot_0,a/b"], "--robots", 2),
        (["--video", str(video), "--gallery", str(tmp_path / "none.npz")], "--gallery", 2),
        (["--video", str(video), "--calibration", str(tmp_path / "none.yaml")], "--calibration", 2),
        (["--video", str(video), "--hfov-deg", "0"], "--hfov-deg", 2),
        (["--video", str(video), "--detect-every", "0"], "--detect-every", 2),
        (["--video", str(video), "--count", "0"], "--count", 2),
        (["--video", str(video), "--rate", "-1"], "--rate", 2),
        (["--video", str(video), "--driver", "create"], "--port", 2),
        (["--video", str(video)], "--video: source: cannot open video", 1),
        (["--camera", "-1"], "--camera: expected a camera index >= 0", 2),
        (["--video", str(video), "--method", "nope"],
         "--method: method: expected gazesel or paper or a method file", 2),
        # approach numbers are checked before anything is opened, with every source of scores
        (["--video", str(video), "--center-tolerance-deg", "200"], "--center-tolerance-deg: expected", 2),
        (["--video", str(video), "--max-turn-rate", "nan"], "--max-turn-rate: expected", 2),
        (["--replay", str(tmp_path / "none.json"), "--max-speed", "-1"], "--max-speed: expected", 2),
        (["--replay", str(tmp_path / "none.json"), "--stop-distance", "0"], "--stop-distance: expected", 2),
    ]
    for extra, words, status in cases:
        assert main(base + extra) == status, extra
        err = capsys.readouterr().err.strip().splitlines()
        assert err and err[-1].startswith("gazesel robot: error:") and words in err[-1], (extra, err)


@pytest.fixture(scope="module")
def gallery_file(tmp_path_factory):
    _need(DATA)
    from gazesel.vision.identity import FaceEmbedder, IdentityGallery

    g = IdentityGallery()
    emb = FaceEmbedder()
    g.enroll_images("obama", [_need(EXAMPLES / "obama_small.jpg"), _need(EXAMPLES / "obama-480p.jpg")], emb)
    g.enroll_images("biden", sorted(_need(EXAMPLES / "knn_examples" / "train" / "biden").iterdir())[:1], emb)
    path = tmp_path_factory.mktemp("gallery") / "people.npz"
    g.save(path)
    return path


@pytest.mark.network
@pytest.mark.data
def test_a_video_robot_over_zenoh_is_selected_and_scores_a_robot_whose_pose_comes_from_the_network(
        gallery_file, tmp_path):
    from gazesel.fleet.nodes import PosePublisher
    from gazesel.fleet.recording import read_recording
    from gazesel.fleet.transport import ZenohConfig, ZenohTransport

    video = _need(VIDEO)
    only_me = tmp_path / "me.json"
    only_me.write_text(json.dumps({"robot_0": {"x": 0.0, "y": 0.0, "yaw_deg": 0.0}}))
    run = tmp_path / "run.mcap"
    procs = Procs()
    done = threading.Event()
    pub_thread = None
    try:
        port = free_port()
        server = procs.start("serve", "--fleet", "lab", "--listen", endpoint(port), "--json", "--decision", "score",
                             "--record", str(run), "--ttl", "2")
        server.wait_stderr("listening", 20)
        # robot_1's pose (a motion-capture bridge, say) on gazesel/lab/pose/robot_1
        bridge = ZenohTransport(ZenohConfig.for_robot(endpoint(port)))
        pub = PosePublisher("robot_1", bridge.poses("lab", ()), transport=bridge)

        def publish() -> None:
            with pub:
                deadline = time.monotonic() + 60
                while not done.is_set() and time.monotonic() < deadline:
                    pub.publish((0.0, 1.5, -math.pi / 2), time.time())
                    done.wait(0.05)

        pub_thread = threading.Thread(target=publish, daemon=True)
        pub_thread.start()
        robot = procs.start("robot", "--fleet", "lab", "--id", "robot_0", "--connect", endpoint(port),
                            "--video", str(video), "--gallery", str(gallery_file), "--poses", str(only_me),
                            "--robots", "robot_0,robot_1", "--rate", "10", "--json",
                            "--driver", "sim", "--no-speak")
        robot.wait_stderr("scoring robot_0, robot_1", 30)
        _t, line = robot.wait_line(lambda s: json.loads(s).get("identity") == "obama", 40)
        sel = json.loads(line)
        assert sel["robot"] == "robot_0" and DEFAULT_THRESHOLD <= sel["score"] <= 100
        x, y = sel["position"]
        assert 0.3 < x < 2.0 and abs(y) < 0.3
        assert robot.popen.wait(40) == 0  # the end of the video ends the node
        assert server.stop() == 0
    finally:
        done.set()
        if pub_thread is not None:
            pub_thread.join(5)
        procs.close()
    assert any(s.get("selection") == [{"robot": "robot_0", "identity": "obama", "score": pytest.approx(sel["score"])}]
               for s in json_lines(server.drain()))
    reports = [v for kind, _t, v in read_recording(run).events if kind == "report"]
    assert len(reports) >= 40
    # the pose is the simulated robot's (--pose-source auto = sim): it starts at the origin and
    # drives toward obama while he selects it
    assert reports[0].pose == (0.0, 0.0, 0.0)
    assert max(r.pose[0] for r in reports) > 0.01 and all(abs(r.pose[1]) < 0.1 for r in reports)
    both = [r for r in reports if r.robots == ("robot_0", "robot_1")]
    assert len(both) >= len(reports) // 2  # robot_1 scored once its pose arrived over the network
    tracked = [r for r in both if r.identities]
    # a report lists the identities the robot tracks: obama, never the other enrolled name
    assert tracked and all(r.identities == ("obama",) for r in tracked)
    assert all(r.scores[0, 0] >= 0 and r.scores[1, 0] >= 0 for r in tracked)
    assert all(set(r.positions) == {"obama"} for r in tracked)


@pytest.mark.network
@pytest.mark.data
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_video_robot_stops_cleanly_on_signals(sig, gallery_file, poses):
    video = _need(VIDEO)
    procs = Procs()
    try:
        port = free_port()
        server = procs.start("serve", "--listen", endpoint(port), "--json")
        server.wait_stderr("listening", 20)
        robot = procs.start("robot", "--id", "robot_0", "--connect", endpoint(port), "--video", str(video),
                            "--gallery", str(gallery_file), "--poses", str(poses), "--rate", "2", "--driver", "sim")
        robot.wait_stderr("connected", 30)
        server.wait_line(lambda s: json.loads(s).get("alive") == ["robot_0"], 20)
        t0 = time.monotonic()
        robot.signal(sig)
        assert robot.popen.wait(10) == 0
        assert time.monotonic() - t0 < 5  # not the rest of the 27 s the paced video would take
        assert not any("Traceback" in e for e in robot.err), robot.err
        server.wait_line(lambda s: "alive" in json.loads(s) and json.loads(s)["alive"] == [], 10)
        assert server.stop() == 0
    finally:
        procs.close()


@pytest.mark.network
def test_a_video_robot_at_rate_0_runs_every_frame_unpaced_and_rejects_bad_rates(tmp_path, poses):
    import subprocess
    import sys

    import cv2
    import numpy as np

    from gazesel.fleet.recording import read_recording
    from gazesel.vision.capture import CaptureFrames

    from fleet_helpers import REPO

    # a short synthetic clip whose container says 0.5 fps: paced, its 12 frames would take 22 s
    n_frames, fps = 12, 0.5
    video = tmp_path / "slow.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter.fourcc(*"MJPG"), fps, (160, 120))
    rng = np.random.default_rng(0)
    for _ in range(n_frames):
        writer.write(rng.integers(0, 256, (120, 160, 3), dtype=np.uint8))
    writer.release()
    probe = CaptureFrames(str(video))
    probe.open()
    try:
        assert probe.fps == pytest.approx(fps)  # the premise: without --rate 0 the robot would pace at 0.5 Hz
    finally:
        probe.close()

    def cli(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run([sys.executable, "-m", "gazesel", *args], capture_output=True, text=True,
                              cwd=str(REPO), timeout=60)

    base = ["robot", "--connect", endpoint(free_port()), "--id", "robot_0", "--poses", str(poses)]
    for value, words in [("-1", "--rate: expected a rate in [0, 1000] Hz (0: unpaced), got -1"),
                         ("nan", "--rate: expected a rate in [0, 1000] Hz (0: unpaced), got nan"),
                         ("inf", "--rate: expected a rate in [0, 1000] Hz (0: unpaced), got inf"),
                         ("fast", "argument --rate: invalid float value: 'fast'")]:
        done = cli(*base, "--video", str(video), f"--rate={value}")
        err = done.stderr.strip().splitlines()
        assert done.returncode == 2 and err[-1].startswith("gazesel robot: error:") and words in err[-1], (value, err)
        assert "Traceback" not in done.stderr
    done = cli(*base, "--replay", str(tmp_path / "any.json"), "--rate", "0")
    assert done.returncode == 2 and "--rate: 0 (unpaced) is for --camera/--video" in done.stderr, done.stderr

    run = tmp_path / "run.mcap"
    procs = Procs()
    try:
        port = free_port()
        server = procs.start("serve", "--listen", endpoint(port), "--json", "--record", str(run))
        server.wait_stderr("listening", 20)
        robot = procs.start("robot", "--id", "robot_0", "--connect", endpoint(port), "--video", str(video),
                            "--poses", str(poses), "--rate", "0", "--wait", "20")
        assert robot.popen.wait(60) == 0, robot.err  # the end of the video ends the node
        assert not any("Traceback" in e for e in robot.err), robot.err
        time.sleep(0.3)  # the server reads what is still on the wire
        assert server.stop() == 0
    finally:
        procs.close()
    reports = [v for kind, _t, v in read_recording(run).events if kind == "report" and v.robot == "robot_0"]
    assert [r.seq for r in reports] == list(range(1, n_frames + 1))  # one report per frame, none skipped
    # unpaced: all twelve frames within less than one frame period of the container's rate
    assert reports[-1].stamp - reports[0].stamp < 1.0 / fps
