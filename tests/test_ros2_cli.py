"""`gazesel robot --driver ros2`: the options, the one-line errors, gazesel without the extra, and
a real `gazesel robot --driver ros2 --video ...` process driving the scripted ROS 2 base of
tests/ros2_peer.py on loopback (Cyclone DDS on ``lo`` only, no multicast; Zenoh on 127.0.0.1),
with every wait bounded and every process stopped."""

from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
import time
from itertools import pairwise
from pathlib import Path

import pytest

from fleet_helpers import Procs, endpoint, free_port

REPO = Path(__file__).resolve().parents[1]
DATA = REPO.parent / "shared" / "data"
VIDEO = DATA / "3ddfa" / "demo@obama" / "obama.mp4"
EXAMPLES = DATA / "face_recognition" / "examples"

_NO_EXTRA = "import sys; sys.modules['cyclonedds'] = None\n"  # an environment without the ros2 extra


def _run_without_cyclonedds(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", _NO_EXTRA + code], capture_output=True, text=True, timeout=120,
                          cwd=REPO)


def test_gazesel_imports_and_its_clis_work_without_the_ros2_extra():
    r = _run_without_cyclonedds(
        "import gazesel, gazesel.hw, gazesel.ros2, gazesel.cli.hw_options\n"
        "from gazesel.hw import Ros2Base\n"
        "b = Ros2Base()\n"  # construction needs no DDS
        "try:\n    b.connect()\nexcept ImportError as e:\n    print('connect:', e)\n"
        "from gazesel.cli import main\n"
        "try:\n    main(['robot', '--help'])\nexcept SystemExit as e:\n    print('help exit', e.code)\n"
    )
    assert r.returncode == 0, r.stderr
    assert "connect: Ros2Base needs the 'ros2' extra (cyclonedds): pip install 'gazesel[ros2]'" in r.stdout
    assert "--driver {none,sim,create,ros2}" in r.stdout and "--cmd-vel TOPIC" in r.stdout
    assert "help exit 0" in r.stdout


def _report(tmp_path: Path) -> Path:
    report = tmp_path / "r.json"
    report.write_text(json.dumps({"robot": "r0", "robots": ["r0"], "identities": ["a"], "scores": [[90.0]]}))
    return report


def test_driver_ros2_without_the_extra_ends_with_one_line_naming_it(tmp_path):
    r = _run_without_cyclonedds(
        "from gazesel.cli import main\n"
        f"sys.exit(main(['robot', '--id', 'r0', '--connect', 'tcp/127.0.0.1:1', '--wait', '0.1', '--replay', "
        f"{str(_report(tmp_path))!r}, '--driver', 'ros2']))\n"
    )
    assert r.returncode == 2, (r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr
    assert lines[0].startswith("gazesel robot: error:")
    assert "--driver ros2" in lines[0] and "pip install 'gazesel[ros2]'" in lines[0], lines


@pytest.mark.parametrize("extra, words", [
    (["--cmd-vel", "cmd_vel"], "--cmd-vel: expected an absolute ROS 2 topic name"),
    (["--odom", "/odom/"], "--odom: expected an absolute ROS 2 topic name"),
    (["--ros-domain", "300"], "--ros-domain: expected an integer domain id in [0, 232], got 300"),
    (["--odom-origin", "1,2"], "--odom-origin: expected X,Y,YAW_DEG"),
    (["--connect-timeout", "-1"], "--connect-timeout: expected a number of seconds >= 0"),
    (["--ros-namespace", "robot_0"], "--ros-namespace: expected an absolute ROS 2 topic name"),  # the base's node
])
def test_ros2_options_are_checked_in_one_line(extra, words, tmp_path, capsys):
    pytest.importorskip("cyclonedds", reason="the 'ros2' extra (cyclonedds) is not installed")
    from gazesel.cli import main

    args = ["robot", "--id", "r0", "--connect", "tcp/127.0.0.1:1", "--wait", "0.1", "--replay", str(_report(tmp_path))]
    if "--driver" not in extra:
        args += ["--driver", "ros2"]
    assert main(args + extra) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err and err[-1].startswith("gazesel robot: error:") and words in err[-1], err


def test_the_odom_pose_source_needs_the_ros2_driver_and_is_its_odometry():
    import argparse

    from gazesel.cli.hw_options import add_driver_arguments, build_pose_source, build_robot
    from gazesel.hw import Ros2Base

    parser = argparse.ArgumentParser()
    add_driver_arguments(parser)
    sim_args = parser.parse_args(["--driver", "sim", "--pose-source", "odom"])
    with pytest.raises(ValueError, match="^--pose-source: odom needs --driver ros2"):
        build_pose_source(sim_args, build_robot(sim_args))
    pytest.importorskip("cyclonedds", reason="the 'ros2' extra (cyclonedds) is not installed")
    args = parser.parse_args(["--driver", "ros2", "--cmd-vel", "/base/cmd_vel", "--odom", "/base/odom",
                              "--twist-stamped", "--ros-domain", "7", "--odom-origin", "1,2,90", "--watchdog", "0.3"])
    base = build_robot(args)
    assert isinstance(base, Ros2Base) and not base.is_connected
    assert (base.cmd_vel, base.odom, base.stamped, base.domain_id, base.watchdog_timeout) == \
        ("/base/cmd_vel", "/base/odom", True, 7, 0.3)
    source = build_pose_source(args, base, name="robot_0")  # auto = odom with --driver ros2
    assert source.name == "robot_0" and source.origin.yaw == pytest.approx(math.pi / 2)
    assert (source.origin.x, source.origin.y) == (1.0, 2.0)
    # the base's ROS 2 node: in the robot's namespace, or --ros-namespace's
    assert (base.node_namespace, base.node_name) == ("/robot", "gazesel_base")  # build_robot's default name
    assert build_robot(args, name="robot-1").node_namespace == "/xrobot_2d1"
    args.ros_namespace = "/"
    assert build_robot(args, name="robot-1").node_namespace == "/"


def _need(path: Path) -> Path:
    if not path.exists():
        pytest.skip(f"real data not found: {path} (../shared/data relative to the repository root)")
    return path


@pytest.fixture(scope="module")
def gallery_file(tmp_path_factory):
    _need(DATA)
    from gazesel.vision.identity import FaceEmbedder, IdentityGallery

    g = IdentityGallery()
    emb = FaceEmbedder()
    g.enroll_images("obama", [_need(EXAMPLES / "obama_small.jpg"), _need(EXAMPLES / "obama-480p.jpg")], emb)
    path = tmp_path_factory.mktemp("gallery") / "people.npz"
    g.save(path)
    return path


def _watchdog_stops(cmds: list) -> int:
    """Stops that came at least the 0.2 s watchdog time-out after a moving command: a silence of the
    loop ended by a stop (the watchdog's; tests/test_ros2_base.py tells the two apart in process)."""
    return sum(1 for a, b in pairwise(cmds) if (a["v"], a["omega"]) != (0.0, 0.0)
               and (b["v"], b["omega"]) == (0.0, 0.0) and b["src"] - a["src"] >= 0.2)


@pytest.mark.network
@pytest.mark.data
@pytest.mark.slow
def test_a_video_robot_drives_a_ros2_base_stops_when_silent_and_on_sigterm_and_publishes_rep155(
        gallery_file, tmp_path):
    """The robot runs at 2 frames a second with a 0.2 s watchdog: between two frames the loop is
    silent for up to 0.5 s, so after a moving command the base must hear a stop (the watchdog's)
    unless the next command comes first, always within 0.5 s; on SIGTERM the process stops the base
    and exits 0. With --ros2 on the robot and the server, a ROS 2 tool (the peer in --listen mode)
    hears the REP-155 topics of the real perception and the selection."""
    pytest.importorskip("cyclonedds", reason="the 'ros2' extra (cyclonedds) is not installed")
    pytest.importorskip("rosbags", reason="rosbags (the independent CDR decoder) is not installed")
    from ros2_helpers import Peer, dds_env, fresh_domain

    video = _need(VIDEO)
    domain = fresh_domain()
    env = dds_env(domain)
    env.pop("ROS_DOMAIN_ID")  # the robot gets its domain from --ros-domain
    peer = Peer(tmp_path / "base.log", domain, "--rate", "20")
    tool = Peer(tmp_path / "tool.log", domain, "--listen", "rt/robot_0/humans/", "--listen", "rt/gazesel/",
                "--listen", "rt/robot_0/gazesel/")
    graph = Peer(tmp_path / "graph.log", domain, "--graph")
    procs = Procs()
    try:
        port = free_port()
        server = procs.start("serve", "--fleet", "lab", "--listen", endpoint(port), "--json", "--ttl", "3",
                             "--ros2", "--ros-domain", str(domain), env=env)
        server.wait_stderr("listening", 20)
        robot = procs.start("robot", "--fleet", "lab", "--id", "robot_0", "--connect", endpoint(port),
                            "--video", str(video), "--gallery", str(gallery_file), "--robots", "robot_0",
                            "--rate", "2", "--json", "--no-speak", "--driver", "ros2", "--ros-domain", str(domain),
                            "--cmd-vel", "/cmd_vel", "--odom", "/odom", "--watchdog", "0.2", "--ros2", env=env)
        robot.wait_stderr("scoring robot_0", 60)
        robot.wait_line(lambda s: json.loads(s).get("identity") == "obama", 60)
        cmds = peer.wait_for(lambda c: sum(1 for x in c if x["v"] > 0) >= 3 and _watchdog_stops(c) >= 1, 60)
        running = _graph(graph.records())
        t_sig = time.time()
        robot.signal(signal.SIGTERM)
        assert robot.popen.wait(15) == 0
        assert not any("Traceback" in e for e in robot.err), robot.err
        cmds = peer.commands()
        assert server.stop() == 0
        time.sleep(0.5)
    finally:
        procs.close()
        peer.stop()
        tool.stop()
        graph.stop()
    # the ROS 2 graph: the three nodes a ROS user expects, every gazesel writer and reader in one
    # of them, with a type hash; after the stop no gazesel participant lists a node
    nodes, owned, endpoints = running
    assert sorted(n for ns in nodes.values() for n in ns) == ["/gazesel_server", "/robot_0/gazesel_base",
                                                              "/robot_0/gazesel_robot"]
    assert endpoints and {g for g, e in endpoints.items() if e["topic"] != "ros_discovery_info"} <= owned
    assert all(e["user_data"].startswith("typehash=RIHS01_") for e in endpoints.values())
    after_stop, _, _ = _graph(graph.records())
    assert set(after_stop) == set(nodes) and not any(after_stop.values())
    # a ROS 2 tool heard the REP-155 topics and the selection (decoded by rosbags)
    heard = tool.records()
    types = {r["discovered"]: r["type"] for r in heard if "discovered" in r}
    assert types["rt/robot_0/humans/faces/tracked"] == "hri_msgs::msg::dds_::IdsList_"
    assert types["rt/robot_0/humans/persons/obama/face_id"] == "std_msgs::msg::dds_::String_"
    assert types["rt/gazesel/selection"] == "gazesel_msgs::msg::dds_::Selection_"
    samples = [r for r in heard if "topic" in r]
    assert any(r["topic"] == "rt/robot_0/humans/persons/tracked" and r["msg"]["ids"] == ["obama"] for r in samples)
    assert any(r["topic"] == "rt/robot_0/humans/candidate_matches" and r["msg"]["id2"] == "obama"
               and r["msg"]["confidence"] > 0 for r in samples)
    assert any(r["topic"].endswith("/roi") and 0 <= r["msg"]["xmin"] < r["msg"]["xmax"] <= 1 for r in samples)
    selections = [r["msg"] for r in samples if r["topic"] == "rt/gazesel/selection"]
    assert any(e["robot"] == "robot_0" and e["identity"] == "obama" and e["selected"]
               for m in selections for e in m["entries"])
    assert any(r["topic"] == "rt/robot_0/gazesel/assignment" and r["msg"]["assignment"]["selected"] for r in samples)
    # commands arrived, decoded by rosbags in the peer: forward toward obama, within the limits
    moving = [i for i, c in enumerate(cmds) if c["v"] != 0 or c["omega"] != 0]
    assert len(moving) >= 3
    assert all(0 <= cmds[i]["v"] <= 0.3 and abs(cmds[i]["omega"]) <= 1.5 for i in moving)
    # after every moving command the base hears again within 0.5 s: the loop's next command, or,
    # when the loop stays silent past the 0.2 s watchdog (+ its 0.05 s period), a stop
    for i in moving:
        if i + 1 < len(cmds) and cmds[i + 1]["src"] < t_sig:
            nxt = cmds[i + 1]
            gap = nxt["src"] - cmds[i]["src"]
            assert gap < 0.5, (cmds[i], nxt)
            if gap > 0.2 + 0.05 + 0.05:
                assert (nxt["v"], nxt["omega"]) == (0.0, 0.0), (cmds[i], nxt)
    assert _watchdog_stops([c for c in cmds if c["src"] < t_sig]) >= 1  # the silent loop was exercised
    # SIGTERM: a stop was sent after the signal, and it is the last command the base got
    after = [c for c in cmds if c["src"] >= t_sig]
    assert after and (after[-1]["v"], after[-1]["omega"]) == (0.0, 0.0)
    # the robot's pose came from the base's odometry, which followed the commands
    odom = [r["odom"] for r in peer.records() if "odom" in r]
    assert max(o[0] for o in odom) > 0.0 and all(math.isfinite(v) for o in odom for v in o)


def _graph(records: list) -> tuple[dict[str, list[str]], set[str], dict[str, dict]]:
    """From a ``ros2_peer.py --graph`` log: ``{participant gid: [node fqn]}`` of the gazesel
    participants (user data ``enclave=/;``) by their last ``ros_discovery_info``, the GIDs their
    nodes own, and their discovered endpoints by GUID."""
    gazesel = {r["participant"] for r in records if "participant" in r and r.get("user_data") == "enclave=/;"}
    nodes: dict[str, list[str]] = {}
    owned: dict[str, set[str]] = {}
    for r in records:
        gid = bytes(r["info"]["gid"]["data"]).hex() if "info" in r else ""
        if gid in gazesel:
            seq = r["info"]["node_entities_info_seq"]
            nodes[gid] = sorted(("" if n["node_namespace"] == "/" else n["node_namespace"]) + "/" + n["node_name"]
                                for n in seq)
            owned[gid] = {bytes(g["data"]).hex() for n in seq for g in n["reader_gid_seq"] + n["writer_gid_seq"]}
    endpoints = {e["guid"]: e for r in records for k in ("publication", "subscription") if k in r
                 for e in [r[k]] if e["participant"] in gazesel}
    return nodes, set().union(*owned.values()) if owned else set(), endpoints


@pytest.mark.network
def _alice_report(tmp_path: Path) -> Path:
    """robot_0's report file: alice looks at it (score 90)."""
    report = tmp_path / "r.json"
    report.write_text(json.dumps({"robot": "robot_0", "robots": ["robot_0"], "identities": ["alice"],
                                  "scores": [[90.0]]}))
    return report


def test_serve_ros2_latches_the_selection_for_a_late_ros2_subscriber(tmp_path):
    pytest.importorskip("cyclonedds", reason="the 'ros2' extra (cyclonedds) is not installed")
    pytest.importorskip("rosbags", reason="rosbags (the independent CDR decoder) is not installed")
    from ros2_helpers import Peer, dds_env, fresh_domain

    domain = fresh_domain()
    report = _alice_report(tmp_path)
    procs = Procs()
    tool = None
    try:
        port = free_port()
        server = procs.start("serve", "--fleet", "lab", "--listen", endpoint(port), "--json", "--ros2",
                             "--ros-frame", "world", env=dds_env(domain))
        server.wait_stderr("listening", 20)
        robot = procs.start("robot", "--fleet", "lab", "--id", "robot_0", "--connect", endpoint(port),
                            "--replay", str(report), "--rate", "10", "--json")
        robot.wait_line(lambda s: json.loads(s).get("identity") == "alice", 30)
        tool = Peer(tmp_path / "tool.log", domain, "--listen", "rt/gazesel/", "--listen", "rt/robot_0/gazesel/")
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline and not any(
                r.get("topic") == "rt/robot_0/gazesel/assignment" for r in tool.records()):
            time.sleep(0.05)
        robot.signal(signal.SIGTERM)
        assert robot.popen.wait(15) == 0
        assert server.stop() == 0
    finally:
        procs.close()
        if tool is not None:
            tool.stop()
    heard = tool.records()
    found = {r["discovered"]: r for r in heard if "discovered" in r}
    assert (found["rt/gazesel/selection"]["reliable"], found["rt/gazesel/selection"]["transient_local"]) == (True, True)
    sel = [r["msg"] for r in heard if r.get("topic") == "rt/gazesel/selection"]
    assert sel and sel[0]["fleet"] == "lab" and sel[0]["header"]["frame_id"] == "world"
    assert sel[0]["entries"] == [{"robot": "robot_0", "selected": True, "identity": "alice", "score": 90.0,
                                  "has_position": False, "x": 0.0, "y": 0.0}]
    mine = [r["msg"] for r in heard if r.get("topic") == "rt/robot_0/gazesel/assignment"]
    assert mine[0]["assignment"]["identity"] == "alice" and mine[0]["seq"] == sel[0]["seq"]


def test_serve_and_robot_ros2_without_the_extra_end_with_one_line_naming_it(tmp_path):
    r = _run_without_cyclonedds(
        "from gazesel.cli import main\n"
        "sys.exit(main(['serve', '--listen', 'tcp/127.0.0.1:1', '--ros2']))\n"
    )
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1, (r.stdout, r.stderr)
    assert lines[0].startswith("gazesel serve: error: --ros2:") and "pip install 'gazesel[ros2]'" in lines[0]
    r = _run_without_cyclonedds(
        "from gazesel.cli import main\n"
        f"sys.exit(main(['robot', '--id', 'r0', '--connect', 'tcp/127.0.0.1:1', '--video', {str(tmp_path / 'v.mp4')!r},"
        " '--ros2']))\n"
    )
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1, (r.stdout, r.stderr)
    assert lines[0].startswith("gazesel robot: error: --ros2:") and "pip install 'gazesel[ros2]'" in lines[0]


@pytest.mark.network
def test_driver_ros2_without_a_base_ends_with_one_line_naming_the_topic(tmp_path):
    pytest.importorskip("cyclonedds", reason="the 'ros2' extra (cyclonedds) is not installed")
    from ros2_helpers import dds_env, fresh_domain

    domain = fresh_domain()
    procs = Procs()
    try:
        port = free_port()
        server = procs.start("serve", "--listen", endpoint(port), "--json")
        server.wait_stderr("listening", 20)
        robot = procs.start("robot", "--id", "r0", "--connect", endpoint(port), "--replay", str(_report(tmp_path)),
                            "--driver", "ros2", "--cmd-vel", "/nobody/cmd_vel", "--connect-timeout", "0.5",
                            env=dds_env(domain))
        assert robot.popen.wait(30) == 1
        assert server.stop() == 0
    finally:
        procs.close()
    err = [e for e in robot.err if e.strip()]
    assert len(err) == 1 and err[0].startswith("gazesel robot: error: --driver ros2:"), err
    assert f"no ROS 2 base subscribes to /nobody/cmd_vel on domain {domain} within 0.5 s" in err[0]


@pytest.mark.network
def test_a_hostile_odom_publisher_of_huge_finite_poses_never_ends_the_robot(tmp_path):
    """A DDS peer publishes finite but huge odometry (+-1.7e308, valid quaternion) on the robot's
    /odom, with a rotated --odom-origin: the robot keeps reporting (without a pose) and keeps being
    selected, and stops cleanly on SIGTERM, never with a traceback."""
    pytest.importorskip("cyclonedds", reason="the 'ros2' extra (cyclonedds) is not installed")
    pytest.importorskip("rosbags", reason="rosbags (the independent CDR decoder) is not installed")
    from ros2_helpers import Peer, dds_env, fresh_domain

    domain = fresh_domain()
    report = _alice_report(tmp_path)
    peer = Peer(tmp_path / "odom.log", domain, "--huge-odom", "--rate", "100")
    procs = Procs()
    try:
        port = free_port()
        server = procs.start("serve", "--fleet", "lab", "--listen", endpoint(port), "--json")
        server.wait_stderr("listening", 20)
        robot = procs.start("robot", "--fleet", "lab", "--id", "robot_0", "--connect", endpoint(port),
                            "--replay", str(report), "--rate", "20", "--json", "--driver", "ros2",
                            "--odom-origin", "1,2,45", "--watchdog", "0.2", env=dds_env(domain))
        robot.wait_line(lambda s: json.loads(s).get("identity") == "alice", 30)
        t_end = time.monotonic() + 3.0  # 300 hostile samples at 100 Hz
        while time.monotonic() < t_end:
            assert robot.popen.poll() is None, robot.err
            time.sleep(0.1)
        assert sum(1 for r in peer.records() if "huge_odom" in r) >= 100
        robot.signal(signal.SIGTERM)
        assert robot.popen.wait(15) == 0
        assert not any("Traceback" in e for e in robot.err), robot.err
        assert server.stop() == 0
    finally:
        procs.close()
        peer.stop()
