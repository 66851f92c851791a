"""gazesel against real ROS 2: rclpy from the Jazzy wheels on PyPI (Fast DDS), on loopback.

The ROS side runs in its own interpreter (``GAZESEL_ROS_PYTHON``, default ``.venv-ros/bin/python``
in the repo; ``.ci/run`` builds it) as ``tests/rclpy_peer.py``, one process per test, driven by
JSON lines. Without that interpreter (or without rclpy in it) every test here is skipped with
the reason, unless ``GAZESEL_REQUIRE_ROS=1`` (``.ci/run``), which makes a missing one an error.

Discovery without multicast: gazesel's Cyclone DDS runs on ``lo`` with multicast off and
``localhost`` as its peer (:data:`ros2_helpers.LOOPBACK_URI`), so it sends its participant
announcements to the unicast discovery ports of participant indices 0-40 on 127.0.0.1, which
is where Fast DDS listens (both use port 7400 + 250 domain + 10 + 2 index). rclpy runs with
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` (Fast DDS on loopback, announcing to localhost),
and a Fast DDS profile (:data:`FASTDDS_PROFILE`) that turns off type propagation: Fast DDS 3
(Kilted) sends XTypes type objects that Cyclone DDS refuses ("invalid type object"), after
which the endpoints of that type never match; Fast DDS 2 (Jazzy) ignores the property.

tf2_msgs, hri_msgs and gazesel_msgs have no wheel on PyPI: :func:`ros_msgs` builds them for
rclpy once per session with the wheels' own rosidl generators (``rclpy_peer.py --build-msgs``).
On Fast DDS 3 the graph tests pin the known limit (endpoints attributed to no node) as xfail.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import queue
import subprocess
import threading
import time
from pathlib import Path
from typing import Any

import pytest

from ros2_helpers import REPO, dds_env, fresh_domain, terminate

pytest.importorskip("cyclonedds", reason="the 'ros2' extra (cyclonedds) is not installed")

pytestmark = [pytest.mark.network, pytest.mark.ros2_real]

PEER = REPO / "tests" / "rclpy_peer.py"
ROS_PYTHON = Path(os.environ.get("GAZESEL_ROS_PYTHON", str(REPO / ".venv-ros" / "bin" / "python")))

FASTDDS_PROFILE = """<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <participant profile_name="gazesel_tests" is_default_profile="true">
      <rtps>
        <propertiesPolicy><properties>
          <property><name>fastdds.type_propagation</name><value>disabled</value></property>
        </properties></propertiesPolicy>
      </rtps>
    </participant>
  </profiles>
</dds>
"""
"""The rclpy side's Fast DDS profile (see the module docstring)."""


def _ros_python_problem() -> str | None:
    if not ROS_PYTHON.exists():
        return f"no ROS 2 python at {ROS_PYTHON} (set GAZESEL_ROS_PYTHON; .ci/run builds .venv-ros)"
    try:
        out = subprocess.run([str(ROS_PYTHON), "-c", "import rclpy"], capture_output=True, text=True, timeout=60)
    except (OSError, subprocess.TimeoutExpired) as exc:
        return f"{ROS_PYTHON}: {exc}"
    if out.returncode != 0:
        return f"{ROS_PYTHON} cannot import rclpy: {out.stderr.strip()[-300:]}"
    return None


_PROBLEM = _ros_python_problem()
if _PROBLEM is not None and os.environ.get("GAZESEL_REQUIRE_ROS") == "1":
    raise RuntimeError(f"GAZESEL_REQUIRE_ROS=1 (.ci/run) but {_PROBLEM}")
if _PROBLEM is not None:
    pytest.skip(_PROBLEM, allow_module_level=True)

from gazesel.hw import Ros2Base  # noqa: E402 - after the skips
from gazesel.hw.pose import PoseUnavailableError  # noqa: E402
from gazesel.ros2 import Ros2Participant  # noqa: E402


class RclpyPeer:
    """``tests/rclpy_peer.py`` under the ROS python: requests in, JSON lines out (all waits bounded)."""

    def __init__(self, tmp: Path, domain: int, node: str = "rclpy_peer", timeout: float = 30.0,
                 msgs: Path | None = None) -> None:
        profile = tmp / "fastdds.xml"
        profile.write_text(FASTDDS_PROFILE)
        env = dds_env(domain)
        env.update(ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", RMW_IMPLEMENTATION="rmw_fastrtps_cpp")
        for k in ("ROS_STATIC_PEERS", "FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE"):
            env.pop(k, None)
        env["GAZESEL_FASTDDS_PROFILE"] = str(profile)
        if msgs is not None:  # tf2_msgs, hri_msgs, gazesel_msgs built by rclpy_peer.py --build-msgs
            for var, sub in (("PYTHONPATH", "python"), ("LD_LIBRARY_PATH", "lib")):
                env[var] = os.pathsep.join([str(msgs / sub), *filter(None, [env.get(var)])])
        self.stderr_path = tmp / f"{node}.stderr"
        self._stderr = self.stderr_path.open("w")
        self.popen = subprocess.Popen([str(ROS_PYTHON), str(PEER), "--node", node, "--duration", "120"],
                                      env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self._stderr,
                                      text=True)
        self.lines: list[dict[str, Any]] = []
        self.limits: set[str] = set()  # known limits of this distribution met by the test (xfail at the end)
        self._replies: queue.Queue[dict[str, Any]] = queue.Queue()
        self._cond = threading.Condition()
        self._ids = 0
        threading.Thread(target=self._read, daemon=True).start()
        try:
            self.ready = self.wait_line(lambda r: "ready" in r, timeout)
        except AssertionError:
            self.stop()
            raise RuntimeError(f"rclpy peer did not start within {timeout} s: {self.stderr()}") from None

    def _read(self) -> None:
        assert self.popen.stdout is not None
        for line in self.popen.stdout:
            try:
                rec = json.loads(line)
            except ValueError:
                continue
            if "id" in rec:
                self._replies.put(rec)
            with self._cond:
                self.lines.append(rec)
                self._cond.notify_all()

    def stderr(self) -> str:
        self._stderr.flush()
        return self.stderr_path.read_text()[-2000:]

    def request(self, op: str, timeout: float = 20.0, **fields: Any) -> dict[str, Any]:
        self._ids += 1
        assert self.popen.stdin is not None
        self.popen.stdin.write(json.dumps({"op": op, "id": self._ids, **fields}) + "\n")
        self.popen.stdin.flush()
        deadline = time.monotonic() + timeout
        while True:
            try:
                rep = self._replies.get(timeout=max(0.01, deadline - time.monotonic()))
            except queue.Empty:
                raise AssertionError(f"rclpy peer: no answer to {op} in {timeout} s: {self.stderr()}") from None
            if rep.get("id") == self._ids:
                assert "error" not in rep, rep["error"]
                return rep

    def records(self, key: str) -> list[Any]:
        with self._cond:
            return [r[key] for r in self.lines if key in r]

    def samples(self, topic: str) -> list[dict[str, Any]]:
        """The messages received on *topic* by a ``subscribe`` request, as the peer decoded them."""
        with self._cond:
            return [r["data"] for r in self.lines if r.get("msg") == topic]

    def wait_line(self, pred: Any, timeout: float) -> dict[str, Any]:
        deadline = time.monotonic() + timeout
        with self._cond:
            while True:
                for r in self.lines:
                    if pred(r):
                        return r
                left = deadline - time.monotonic()
                if left <= 0:
                    raise AssertionError(f"rclpy peer: no such line within {timeout} s")
                self._cond.wait(min(left, 0.05))

    def wait(self, key: str, pred: Any, timeout: float) -> list[Any]:
        deadline = time.monotonic() + timeout
        while True:
            got = self.records(key)
            if pred(got):
                return got
            if time.monotonic() > deadline:
                raise AssertionError(f"rclpy peer: {key} records did not show it within {timeout} s: {got[-5:]}")
            time.sleep(0.01)

    def graph(self, *topics: str) -> dict[str, Any]:
        return self.request("graph", topics=list(topics))

    def own_hash(self, rostype: str) -> str:
        h = self.request("own_hash", type=rostype)["type_hash"]
        assert isinstance(h, str) and h.startswith("RIHS01_"), h
        return h

    def stop(self) -> int:
        if self.popen.poll() is None:
            try:
                assert self.popen.stdin is not None
                self.popen.stdin.write('{"op": "quit"}\n')
                self.popen.stdin.flush()
                self.popen.wait(10)
            except (OSError, subprocess.TimeoutExpired):
                terminate(self.popen)
        for s in (self.popen.stdin, self.popen.stdout):
            if s is not None:
                with contextlib.suppress(OSError):
                    s.close()
        self._stderr.close()
        return self.popen.returncode


@pytest.fixture
def domain(monkeypatch):
    d = fresh_domain()
    for k, v in dds_env(d).items():
        if k in ("CYCLONEDDS_URI", "ROS_DOMAIN_ID"):
            monkeypatch.setenv(k, v)
    monkeypatch.delenv("ROS_LOCALHOST_ONLY", raising=False)
    return d


@pytest.fixture(scope="session")
def ros_msgs(tmp_path_factory) -> Path:
    """tf2_msgs, hri_msgs and gazesel_msgs for rclpy, built once per session from this repo's .msg files
    with the wheels' rosidl generators (``tests/rclpy_peer.py --build-msgs``; about 15 s)."""
    out = tmp_path_factory.mktemp("ros_msgs")
    run = subprocess.run([str(ROS_PYTHON), str(PEER), "--build-msgs", str(out)], capture_output=True, text=True,
                         timeout=600)
    if run.returncode != 0:
        why = f"building tf2_msgs/hri_msgs/gazesel_msgs for rclpy failed: {run.stderr.strip()[-800:]}"
        if os.environ.get("GAZESEL_REQUIRE_ROS") == "1":
            pytest.fail(why)
        pytest.skip(why)
    return out


@pytest.fixture
def rclpy_peer(tmp_path, domain):
    peers: list[RclpyPeer] = []

    def start(node: str = "rclpy_peer", msgs: Path | None = None) -> RclpyPeer:
        p = RclpyPeer(tmp_path, domain, node, msgs=msgs)
        peers.append(p)
        return p

    yield start
    for p in peers:
        assert p.stop() == 0, p.stderr()


def _percentile(xs: list[float], q: float) -> float:
    s = sorted(xs)
    return s[min(len(s) - 1, max(0, math.ceil(q / 100 * len(s)) - 1))]


def _yaw(qz: float, qw: float) -> float:
    return math.atan2(2.0 * qw * qz, 1.0 - 2.0 * qz * qz)


# ---------------------------------------------------------------------------------------------
# Ros2Base drives a real rclpy base
# ---------------------------------------------------------------------------------------------

N_COMMANDS = 40


def test_ros2base_drives_a_real_rclpy_base_in_order_on_time_and_reads_its_odom_exactly(rclpy_peer, capsys):
    peer = rclpy_peer("rclpy_base")
    half = 0.35  # yaw 0.7 rad
    pose = [1.25, -2.5, 0.0, 0.0, 0.0, math.sin(half), math.cos(half)]
    peer.request("base", pose=pose, rate=50)
    sent: list[tuple[float, float, float]] = []
    with Ros2Base(connect_timeout=10) as base:
        deadline = time.monotonic() + 5
        odom = None
        while time.monotonic() < deadline:
            try:
                odom = base.odometry()
                break
            except PoseUnavailableError:
                time.sleep(0.02)
        assert odom is not None, "no /odom from the rclpy base within 5 s"
        # exact: the doubles rclpy wrote, and the yaw of its quaternion
        assert (odom.pose.x, odom.pose.y) == (1.25, -2.5)
        assert odom.pose.yaw == pytest.approx(_yaw(pose[5], pose[6]), abs=1e-12)
        assert base.odom_rejected == 0
        for i in range(N_COMMANDS):
            v, w = round(0.005 * (i + 1), 6), round(-0.01 * i, 6)
            t = time.time()
            base.drive(v, w)
            sent.append((t, v, w))
            time.sleep(0.05)
        cmds = peer.wait("cmd", lambda c: len(c) >= N_COMMANDS, 5)
        silent_from = time.time()
        stops = peer.wait("cmd", lambda c: len(c) >= N_COMMANDS + 1, 3)
        assert base.watchdog_stops == 1 and not base.moving
    cmds = peer.records("cmd")
    # N of N, in order, exact values, nothing else moving
    assert [(c["v"], c["omega"]) for c in cmds[:N_COMMANDS]] == [(v, w) for _, v, w in sent]
    assert all(c["others"] == [0.0, 0.0, 0.0, 0.0] for c in cmds)
    lat = [c["t"] - s[0] for c, s in zip(cmds[:N_COMMANDS], sent, strict=True)]
    p50, p99 = _percentile(lat, 50) * 1e3, _percentile(lat, 99) * 1e3
    watchdog = stops[N_COMMANDS]["t"] - cmds[N_COMMANDS - 1]["t"]
    assert (stops[N_COMMANDS]["v"], stops[N_COMMANDS]["omega"]) == (0.0, 0.0)
    with capsys.disabled():
        print(f"\n/cmd_vel gazesel Ros2Base -> rclpy (Fast DDS), {N_COMMANDS} commands at 20 Hz on loopback:\n"
              f"| arrived | p50 ms | p99 ms | max ms | watchdog stop after silence s |\n"
              f"| {len(lat)}/{N_COMMANDS} | {p50:.2f} | {p99:.2f} | {max(lat) * 1e3:.2f} | {watchdog:.3f} |")
    assert p99 <= 100.0, f"p99 {p99:.1f} ms (target 10 ms; asserted generously on a shared machine)"
    assert 0.45 <= watchdog <= 1.0, watchdog
    assert silent_from - cmds[N_COMMANDS - 1]["t"] < 0.5  # the silence had begun before the stop
    assert (cmds[-1]["v"], cmds[-1]["omega"]) == (0.0, 0.0)  # and close() sent its own stop last


# ---------------------------------------------------------------------------------------------
# bad input from the ROS side
# ---------------------------------------------------------------------------------------------

def _odom(x: Any = 0.0, y: Any = 0.0, qz: Any = 0.0, qw: Any = 1.0) -> dict[str, Any]:
    return {"pose": {"pose": {"position": {"x": x, "y": y}, "orientation": {"z": qz, "w": qw}}}}


def test_hostile_ros_input_non_finite_odometry_a_wrong_type_and_a_flood_never_reach_the_commands(rclpy_peer,
                                                                                                  capsys):
    base_peer = rclpy_peer("rclpy_base")
    base_peer.request("base", odom="", depth=1000)  # the base subscribes /cmd_vel; /odom comes from the attacker
    attacker = rclpy_peer("rclpy_attacker")
    wrong = rclpy_peer("rclpy_wrong_type")  # Fast DDS keeps one type per topic name in a participant
    with Ros2Base(connect_timeout=10) as base:
        # non-finite odometry (NaN, inf, a zero quaternion), sent reliably: counted, never used
        bad = [_odom(x="nan"), _odom(y="inf"), _odom(qz="nan"), _odom(qw=0.0), _odom(x="-inf", qz="inf")]
        deadline = time.monotonic() + 10
        while base.odom_rejected < 2 * len(bad) and time.monotonic() < deadline:  # until gazesel hears them
            for data in bad:
                attacker.request("publish", topic="/odom", type="nav_msgs/msg/Odometry", data=data, count=1,
                                 min_matched=1)
            time.sleep(0.05)
        assert base.odom_rejected >= 2 * len(bad), base.odom_last_error
        with pytest.raises(PoseUnavailableError):
            base.odometry()
        # a wrong type on gazesel's topic names: no match, nothing delivered, nothing breaks
        for topic in ("/odom", "/cmd_vel"):
            wrong.request("publish", topic=topic, type="std_msgs/msg/String", data={"data": "not a twist"},
                             count=20, rate=200)
        assert base.subscribers() == 1  # the String reader on /cmd_vel matched nothing of gazesel's
        # a flood on /odom while gazesel drives at 20 Hz
        flood: dict[str, Any] = {}
        flooder = threading.Thread(target=lambda: flood.update(attacker.request(
            "publish", topic="/odom", type="nav_msgs/msg/Odometry", data=_odom(x=3.0, y=4.0), count=20000,
            rate=0, best_effort=True, timeout=60)), daemon=True)
        flooder.start()
        sent = []
        for i in range(30):
            t = time.time()
            base.drive(0.01 * (i + 1), 0.1)
            sent.append(t)
            time.sleep(0.05)
        flooder.join(60)
        assert flood.get("sent") == 20000, flood
        cmds = base_peer.wait("cmd", lambda c: len(c) >= 30, 5)
        base_peer.wait("cmd", lambda c: len(c) >= 31, 3)  # the watchdog's stop, during or after the flood
        assert base.watchdog_stops == 1 and not base.moving and base.is_connected
        pose = base.odometry()
        assert (pose.pose.x, pose.pose.y, pose.pose.yaw) == (3.0, 4.0, 0.0)  # the flood's (valid) pose
        rejected = base.odom_rejected
    cmds = base_peer.records("cmd")
    values = [v for c in cmds for v in (c["v"], c["omega"], *c["others"])]
    assert all(math.isfinite(v) for v in values)  # no NaN command, ever
    assert [c["v"] for c in cmds[:30]] == [round(0.01 * (i + 1), 10) for i in range(30)] or \
        [c["v"] for c in cmds[:30]] == [0.01 * (i + 1) for i in range(30)]
    assert [c["v"] for c in cmds[30:]] == [0.0] * len(cmds[30:])  # the watchdog's stop, then close()'s
    lat = sorted((c["t"] - t) * 1e3 for c, t in zip(cmds[:30], sent, strict=True))
    with capsys.disabled():
        print(f"\nbad ROS input: odometry rejected {rejected}; {flood['sent']} /odom in {flood['seconds']:.2f} s "
              f"during 30 commands: p99 {_percentile(lat, 99):.2f} ms, max {lat[-1]:.2f} ms")
    assert _percentile(lat, 99) <= 250.0  # generous: the flood shares the two cores


# ---------------------------------------------------------------------------------------------
# the graph: nodes, endpoints, type hashes, QoS as rclpy sees them
# ---------------------------------------------------------------------------------------------

def _gazesel_nodes(graph: dict[str, Any]) -> set[tuple[str, str]]:
    return {(n, ns) for n, ns in graph["nodes"] if n.startswith("gazesel")}


def _wait_graph(peer: RclpyPeer, pred: Any, timeout: float, *topics: str) -> tuple[float, dict[str, Any]]:
    t0 = time.monotonic()
    while True:
        g = peer.graph(*topics)
        if pred(g):
            return time.monotonic() - t0, g
        if time.monotonic() - t0 > timeout:
            raise AssertionError(f"rclpy's graph did not show it within {timeout} s: nodes {g['nodes']}, "
                                 f"endpoints {json.dumps(g['endpoints'])[:1500]}")
        time.sleep(0.02)


KILTED_LIMIT = ("Fast DDS 3 (Kilted) lists gazesel's nodes but attributes their endpoints to "
                "_CREATED_BY_BARE_DDS_APP_ (docs/ros2.md, Tested against real ROS 2)")


def _check_attributed(peer: RclpyPeer, owner: tuple[str, str], nodes: set[tuple[str, str]], what: Any) -> None:
    """The endpoint belongs to one of *nodes*; on Fast DDS 3 the known limit is pinned instead."""
    if str(peer.ready.get("fastdds") or "2").split(".")[0] >= "3" and owner not in nodes:
        assert owner == ("_CREATED_BY_BARE_DDS_APP_", "_CREATED_BY_BARE_DDS_APP_"), what
        peer.limits.add(KILTED_LIMIT)
        return
    assert owner in nodes, what


def _reference_hashes() -> dict[str, str]:
    """rosidl's own hashes of the types PyPI lacks (tests/ros2_type_hashes.json, made with the reference)."""
    path = REPO / "tests" / "ros2_type_hashes.json"
    if not path.exists():
        return {}
    return {k: v["hash"] for k, v in json.loads(path.read_text()).get("types", {}).items()}


def test_gazesel_nodes_join_and_leave_rclpys_graph_and_own_their_endpoints_with_rclpys_hashes(rclpy_peer, capsys):
    probe = rclpy_peer("rclpy_probe")
    probe.request("subscribe", topic="/cmd_vel", type="geometry_msgs/msg/Twist")
    twist, odom = probe.own_hash("geometry_msgs/msg/Twist"), probe.own_hash("nav_msgs/msg/Odometry")
    assert _gazesel_nodes(probe.graph()) == set()
    t0 = time.monotonic()
    base = Ros2Base(connect_timeout=10)
    base.connect()
    try:
        _, g = _wait_graph(probe, lambda g: _gazesel_nodes(g), 5, "/cmd_vel", "/odom")
        appeared = time.monotonic() - t0
        nodes = _gazesel_nodes(g)
        # every endpoint that is not rclpy's own belongs to a gazesel node that the graph lists
        _, g = _wait_graph(probe, lambda g: g["endpoints"]["/cmd_vel"]["publishers"]
                           and g["endpoints"]["/odom"]["subscriptions"], 5, "/cmd_vel", "/odom")
        ends = [("/cmd_vel", "publishers", twist, "reliable"), ("/odom", "subscriptions", odom, "best_effort")]
        for topic, kind, want_hash, reliability in ends:
            (e,) = g["endpoints"][topic][kind]
            _check_attributed(probe, (e["node_name"], e["node_namespace"]), nodes, e)
            assert e["type_hash"] == want_hash != "INVALID", (topic, e["type_hash"], want_hash)
            assert e["qos"]["reliability"] == reliability and e["qos"]["durability"] == "volatile", e
    finally:
        base.close()
    t1 = time.monotonic()
    left, g = _wait_graph(probe, lambda g: not _gazesel_nodes(g), 5)
    with capsys.disabled():
        print(f"\nrclpy's graph: gazesel node(s) {sorted(nodes)} listed {appeared:.2f} s after Ros2Base.connect() "
              f"began, gone {left:.2f} s after close(); hashes {twist[:16]}... {odom[:16]}... equal rclpy's")
    assert appeared <= 2.0  # the target: within 2 s of start
    assert time.monotonic() - t1 <= 2.5 and left <= 2.0
    if probe.limits:  # everything else held: the distribution's known limit is the only failure
        pytest.xfail("; ".join(sorted(probe.limits)))


def test_rclpy_receives_every_rep155_and_selection_topic_and_sees_their_nodes_types_hashes_and_qos(
        rclpy_peer, ros_msgs, capsys):
    """rclpy subscribes to every topic gazesel's REP-155 and selection publishers write: std_msgs with
    the wheels' types, tf2_msgs/hri_msgs/gazesel_msgs with the types built from the .msg files by the
    wheels' own rosidl (:func:`ros_msgs`); what it decodes is what gazesel sent. Its graph lists the
    node, type, hash (rclpy's own for the same type) and QoS of every writer."""
    import numpy as np

    from gazesel.fleet.messages import Assignment, SelectionUpdate
    from gazesel.ros2.rep155 import Rep155Publisher
    from gazesel.ros2.selection import SelectionPublisher
    from gazesel.vision.pipeline import TrackedFace

    probe = rclpy_peer("rclpy_probe", msgs=ros_msgs)
    ns = "/robot_0/humans/"
    face_topic = ns + "persons/obama/face_id"
    expect = {  # topic: (node, namespace, type, reliability, durability)
        ns + "faces/tracked": ("gazesel_robot", "/robot_0", "hri_msgs/msg/IdsList", "reliable", "volatile"),
        ns + "persons/tracked": ("gazesel_robot", "/robot_0", "hri_msgs/msg/IdsList", "reliable", "volatile"),
        ns + "candidate_matches": ("gazesel_robot", "/robot_0", "hri_msgs/msg/IdsMatch", "reliable", "volatile"),
        ns + "faces/fa1b2_3/roi": ("gazesel_robot", "/robot_0", "hri_msgs/msg/NormalizedRegionOfInterest2D",
                                   "best_effort", "volatile"),
        face_topic: ("gazesel_robot", "/robot_0", "std_msgs/msg/String", "reliable", "transient_local"),
        "/tf": ("gazesel_robot", "/robot_0", "tf2_msgs/msg/TFMessage", "reliable", "volatile"),
        "/tf_static": ("gazesel_robot", "/robot_0", "tf2_msgs/msg/TFMessage", "reliable", "transient_local"),
        "/gazesel/selection": ("gazesel_server", "/", "gazesel_msgs/msg/Selection", "reliable", "transient_local"),
        "/robot_0/gazesel/assignment": ("gazesel_server", "/", "gazesel_msgs/msg/AssignmentStamped", "reliable",
                                        "transient_local"),
    }
    have = probe.request("types", types=sorted({v[2] for v in expect.values()}))["types"]
    assert all(have.values()), have
    ref = _reference_hashes()
    for rostype in sorted({v[2] for v in expect.values()}):
        ref[rostype] = probe.own_hash(rostype)  # rclpy's own, for the wheels' and the built types alike
    for topic, (_, _, rostype, reliability, durability) in expect.items():
        probe.request("subscribe", topic=topic, type=rostype, reliability=reliability, durability=durability)
    step = type("Step", (), {"perception": type("P", (), {"faces": (TrackedFace(
        3, "obama", 0.9, True, np.array([100.0, 50.0, 200.0, 170.0]), 1.5, 0.2, 0.0, np.array([1.5, 0.2, math.pi])),
    )})(), "pose": np.zeros(3)})()
    dp = Ros2Participant()
    dp.open()
    rep = Rep155Publisher(dp, "robot_0", (640, 480), session="a1b2", camera_pose=(0.1, 0.0, 0.3, 0.0))
    sel = SelectionPublisher(dp, frame_id="map")
    try:
        t0 = time.monotonic()
        rep.open()
        sel.open()
        deadline = time.monotonic() + 10  # rclpy's readers matched: what follows reaches them (reliable)
        while not all(n >= 1 for n in rep.subscribers().values()) and time.monotonic() < deadline:
            time.sleep(0.02)
        assert all(n >= 1 for n in rep.subscribers().values()), rep.subscribers()
        sel.publish(SelectionUpdate("lab", 1, time.time(), (Assignment("robot_0", "obama", 91.5, (1.2, -0.3)),),
                                    ("robot_0",), epoch=7))
        deadline = time.monotonic() + 10
        while not all(probe.samples(t) for t in expect) and time.monotonic() < deadline:
            rep.publish(step)
            time.sleep(0.05)
        missing = [t for t in expect if not probe.samples(t)]
        assert not missing, f"rclpy received nothing on {missing}"
        _, g = _wait_graph(probe, lambda g: {("gazesel_robot", "/robot_0"), ("gazesel_server", "/")}
                           <= _gazesel_nodes(g) and all(g["endpoints"][t]["publishers"] for t in expect), 5, *expect)
        appeared = time.monotonic() - t0
    finally:
        sel.close()
        rep.close()
        t1 = time.monotonic()
        dp.close()
    # what rclpy decoded is what gazesel sent
    assert probe.samples(face_topic)[0] == {"data": "fa1b2_3"}
    tracked = probe.samples(ns + "faces/tracked")[0]
    assert tracked["ids"] == ["fa1b2_3"] and tracked["header"]["frame_id"] == "robot_0/camera"
    assert probe.samples(ns + "persons/tracked")[0]["ids"] == ["obama"]
    match = probe.samples(ns + "candidate_matches")[0]
    assert {k: match[k] for k in ("id1", "id1_type", "id2", "id2_type")} == \
        {"id1": "fa1b2_3", "id1_type": 2, "id2": "obama", "id2_type": 1}
    assert match["confidence"] == pytest.approx(0.9)
    roi = probe.samples(ns + "faces/fa1b2_3/roi")[0]
    assert [roi[k] for k in ("xmin", "ymin", "xmax", "ymax", "c")] == pytest.approx(
        [100 / 640, 50 / 480, 200 / 640, 170 / 480, 0.9], abs=1e-6)
    tf = [t for m in probe.samples("/tf") for t in m["transforms"]]
    face = next(t for t in tf if t["child_frame_id"] == "robot_0/face_fa1b2_3")
    assert face["header"]["frame_id"] == "robot_0/camera"
    tr = face["transform"]["translation"]
    assert (tr["x"], tr["y"], tr["z"]) == pytest.approx((1.4, 0.2, 0.0))
    assert any(t["child_frame_id"] == "robot_0/gaze_fa1b2_3" for t in tf)
    (static,) = probe.samples("/tf_static")[0]["transforms"]
    assert (static["header"]["frame_id"], static["child_frame_id"]) == ("robot_0/base_link", "robot_0/camera")
    assert static["transform"]["translation"] == {"x": 0.1, "y": 0.0, "z": 0.3}
    selection = probe.samples("/gazesel/selection")[0]
    assert (selection["fleet"], selection["epoch"], selection["seq"], selection["alive"]) == ("lab", 7, 1, ["robot_0"])
    (entry,) = selection["entries"]
    assert (entry["robot"], entry["selected"], entry["identity"], entry["has_position"]) == \
        ("robot_0", True, "obama", True)
    assert (entry["score"], entry["x"], entry["y"]) == pytest.approx((91.5, 1.2, -0.3))
    mine = probe.samples("/robot_0/gazesel/assignment")[0]
    assert mine["seq"] == 1 and mine["assignment"]["identity"] == "obama" and mine["assignment"]["selected"]
    rows = []
    for topic, (node, namespace, rostype, reliability, durability) in expect.items():
        (e,) = g["endpoints"][topic]["publishers"]
        _check_attributed(probe, (e["node_name"], e["node_namespace"]), {(node, namespace)}, (topic, e))
        assert e["topic_type"] == rostype, (topic, e)
        assert (e["qos"]["reliability"], e["qos"]["durability"]) == (reliability, durability), (topic, e)
        assert e["type_hash"] == ref[rostype] != "INVALID", (topic, e["type_hash"], ref[rostype])
        rows.append(f"| `{topic}` | `{namespace.rstrip('/')}/{node}` | {rostype} | {e['type_hash'][:15]}... |")
    left, _ = _wait_graph(probe, lambda g: not _gazesel_nodes(g), 5)
    with capsys.disabled():
        print(f"\nrclpy received all {len(expect)} topics; REP-155 and selection nodes listed {appeared:.2f} s "
              f"after open, gone {time.monotonic() - t1:.2f} s after close\n" + "\n".join(rows))
    assert left <= 2.0
    if probe.limits:  # everything else held: the distribution's known limit is the only failure
        pytest.xfail("; ".join(sorted(probe.limits)))
