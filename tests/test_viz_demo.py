"""`gazesel demo --foxglove` and `gazesel demo --record`: the true world beside the server's belief.

(a) `gazesel.viz.truth.scene_from_frame` on hand-built frames and the paper's scenario a;
(b) a real `gazesel demo --foxglove` process and a headless WebSocket client (the `websockets`
package, subprotocol foxglove.sdk.v1) that subscribes to every advertised channel and decodes the
scenes with foxglove-schemas-protobuf; (c) `demo --record` files read back with `mcap` and
replayed by `gazesel replay`; (d) one-line errors, and the demo without the `viz` extra.
Loopback only; every wait is bounded; every process is stopped.
"""

from __future__ import annotations

import asyncio
import json
import math
import signal
import socket
import struct
import subprocess
import sys
import time
from typing import Any

import numpy as np
import pytest

from gazesel.cli import main
from gazesel.sim import GazeChange, Person, Scenario, paper_scenarios
from gazesel.viz import TRUTH_LAYER, scene_from_frame

from fleet_helpers import REPO, Procs, free_port

SC_A = paper_scenarios()["a"]
NAMES = tuple(SC_A.robot_names or ())


def _robot(scene: Any, name: str) -> Any:
    out = scene.robot(name)
    assert out is not None, name
    return out


def _person(scene: Any, identity: str) -> Any:
    out = scene.person(identity)
    assert out is not None, identity
    return out


def _frame(sc: Scenario, t: float = 0.0, poses: Any = None, faces: bool = True) -> dict[str, Any]:
    p = np.array(sc.robots if poses is None else poses, dtype=float)
    info: dict[str, Any] = {"t": t, "poses": p}
    if faces:
        info["faces"] = sc.people_poses(p, t)
    return info


# ---------------------------------------------------------------------- (a) the truth as a scene
def test_the_truth_of_scenario_a_has_every_robot_and_person_where_they_are():
    scene = scene_from_frame(_frame(SC_A), SC_A)
    assert scene.layer == TRUTH_LAYER == "truth" and scene.time == 0.0
    assert [r.name for r in scene.robots] == list(NAMES)
    assert [p.identity for p in scene.people] == list(SC_A.identities)
    for r, pose in zip(scene.robots, SC_A.robots, strict=True):
        assert (r.x, r.y, r.yaw) == pytest.approx(tuple(pose)) and r.placed and r.alive
        assert r.fov_rad == pytest.approx(SC_A.fov) and r.range_m == pytest.approx(SC_A.detection_range)
    where = SC_A.people_positions(0.0)
    gaze = SC_A.people_headings(SC_A.robots, 0.0)
    for j, p in enumerate(scene.people):
        assert (p.x, p.y) == pytest.approx(tuple(where[j])) and p.placed
        assert p.gaze_yaw is not None and math.cos(p.gaze_yaw - gaze[j]) == pytest.approx(1.0)
    # the intent: who truly looks at whom, as the layer's selection, each at the true score 100
    intent = {NAMES[r]: SC_A.identities[j] for r, j in SC_A.expected(0.0).items() if j is not None}
    assert {(s.robot, s.identity) for s in scene.selections} == set(intent.items())
    assert all(s.score == pytest.approx(100.0) for s in scene.selections)
    assert {r.name: r.selected_by for r in scene.robots if r.selected_by} == intent
    assert {p.selected: p.identity for p in scene.people if p.selected} == intent


def test_the_truth_follows_the_robots_and_the_changes_of_gaze():
    sc = Scenario(robots=[(0.0, 0.0, 0.0), (0.0, 2.0, 0.0)], robot_names=["r0", "r1"], people=[
        Person("Ann", (2.0, 0.0), looks_at=0, changes=(GazeChange(at=1.0, looks_at=1),)),
        Person("Bob", (2.0, 2.0), heading=0.0)])  # looks away from every robot
    moved = np.array([[0.5, 0.0, 0.1], [0.0, 2.0, 0.0]])
    before = scene_from_frame(_frame(sc, 0.5, moved), sc)
    after = scene_from_frame(_frame(sc, 1.5, moved, faces=False), sc)  # faces: from the scenario
    assert _robot(before, "r0").x == 0.5 and _robot(before, "r0").yaw == pytest.approx(0.1)
    assert [(s.robot, s.identity) for s in before.selections] == [("r0", "Ann")]
    assert [(s.robot, s.identity) for s in after.selections] == [("r1", "Ann")]
    assert _person(after, "Ann").selected == "r1" and _robot(after, "r1").selected_by == "Ann"
    assert _robot(after, "r0").selected_by is None
    ann = _person(after, "Ann")  # she faces r1 at (0, 2) from (2, 0): 135 degrees
    assert ann.gaze_yaw == pytest.approx(math.atan2(2.0, -2.0)) and ann.gaze_score == pytest.approx(100.0)
    bob = _person(after, "Bob")  # heading 0 (+x), both robots behind him: no score, no line
    assert bob.selected is None and bob.gaze_yaw == pytest.approx(0.0) and bob.gaze_score == 0.0
    assert (bob.x, bob.y) == (2.0, 2.0)


def test_a_bad_frame_is_refused_with_its_key():
    with pytest.raises(ValueError, match="'poses'"):
        scene_from_frame({"t": 0.0}, SC_A)
    with pytest.raises(ValueError, match=r"info\['poses'\]: expected shape \(3, 3\)"):
        scene_from_frame({"t": 0.0, "poses": np.zeros((2, 3))}, SC_A)
    with pytest.raises(ValueError, match="finite"):
        scene_from_frame({"t": 0.0, "poses": np.full((3, 3), np.nan)}, SC_A)


def test_the_truth_is_drawn_on_its_own_topic_with_gaze_arrows():
    pytest.importorskip("foxglove", reason="the 'viz' extra (foxglove-sdk) is not installed")
    pb = pytest.importorskip("foxglove_schemas_protobuf.SceneUpdate_pb2")
    from gazesel.viz.foxglove import FoxgloveView

    class Sink:
        def __init__(self):
            self.got = []

        def wants(self, topic):
            return True

        def write(self, topic, t, msg):
            self.got.append((topic, t, msg))

        def close(self):
            pass

    sink = Sink()
    FoxgloveView([sink]).publish(scene_from_frame(_frame(SC_A, 0.3), SC_A))
    assert [topic for topic, _t, _m in sink.got] == ["/gazesel/truth/scene"]  # no /tf: the world frame only
    update = pb.SceneUpdate()
    update.ParseFromString(sink.got[0][2].encode())
    ents = {e.id: e for e in update.entities}
    assert {f"robot/{r}" for r in NAMES} | {f"person/{h}" for h in SC_A.identities} <= set(ents)
    assert all(len(ents[f"person/{h}"].arrows) == 1 for h in SC_A.identities)
    assert sum(i.startswith("selection/") for i in ents) == 3


# ---------------------------------------------------------------------- (b) live, a headless client
async def _collect(port: int, proc: Any, timeout: float) -> dict[str, list[Any]]:
    """Every message of every channel (advertised now or later), decoded, until the demo closes
    the connection or ``timeout`` s pass; connects as soon as the demo listens."""
    websockets: Any = pytest.importorskip("websockets")
    from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
    from foxglove_schemas_protobuf.Log_pb2 import Log
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

    decoders = {"foxglove.SceneUpdate": SceneUpdate, "foxglove.FrameTransforms": FrameTransforms, "foxglove.Log": Log}
    got: dict[str, list[Any]] = {"__order__": []}
    deadline = time.monotonic() + timeout
    ws = None
    while ws is None and time.monotonic() < deadline and proc.popen.poll() is None:
        try:
            ws = await websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"], open_timeout=5)
        except OSError:
            await asyncio.sleep(0.02)
    assert ws is not None, "could not connect to the demo's viewer"
    subs: dict[int, dict[str, Any]] = {}
    try:
        assert ws.subprotocol == "foxglove.sdk.v1"
        while time.monotonic() < deadline:
            try:
                raw = await asyncio.wait_for(ws.recv(), max(0.01, deadline - time.monotonic()))
            except (TimeoutError, websockets.ConnectionClosed):
                break
            if isinstance(raw, str):
                msg = json.loads(raw)
                if msg.get("op") == "advertise":
                    new = {len(subs) + 1 + k: c for k, c in enumerate(msg["channels"])}
                    subs.update(new)
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                        {"id": sid, "channelId": c["id"]} for sid, c in new.items()]}))
                continue
            assert raw[0] == 0x01, raw[:1]  # message data
            sid, _ts = struct.unpack_from("<IQ", raw, 1)
            c = subs[sid]
            if c["encoding"] == "json":
                value: Any = json.loads(raw[13:])
            else:
                value = decoders[c["schemaName"]]()
                value.ParseFromString(raw[13:])
            got.setdefault(c["topic"], []).append(value)
            got["__order__"].append((c["topic"], value))
    finally:
        await ws.close()
    got["__channels__"] = list(subs.values())
    return got


def _pairs(update: Any) -> set[tuple[str, str]]:
    """(robot, identity) of a scene's selection lines."""
    out = set()
    for e in update.entities:
        if e.id.startswith("selection/"):
            meta = {kv.key: kv.value for kv in e.metadata}
            out.add((e.id.removeprefix("selection/"), meta["identity"]))
    return out


def _json_pairs(sel: dict[str, Any]) -> set[tuple[str, str]]:
    return {(e["robot"], e["identity"]) for e in sel["selection"]}


@pytest.mark.network
@pytest.mark.slow
def test_demo_foxglove_draws_the_belief_and_the_truth_to_a_headless_client():
    pytest.importorskip("foxglove", reason="the 'viz' extra (foxglove-sdk) is not installed")
    pytest.importorskip("foxglove_schemas_protobuf", reason="the 'viz' extra is not installed")
    pytest.importorskip("websockets", reason="the websockets package (dev extra) is not installed")
    port = free_port()
    procs = Procs()
    try:
        proc = procs.start("demo", "--scenarios", "a", "--trials", "1", "--methods", "gazesel", "--no-progress",
                           "--json", "--foxglove", f"127.0.0.1:{port}", "--speed", "20")
        proc.wait_stderr(f"foxglove on ws://127.0.0.1:{port}", 60)
        got = asyncio.run(_collect(port, proc, 60.0))
        assert proc.popen.wait(60) == 0, proc.err[-5:]
        out = json.loads(proc.drain()[-1])
    finally:
        procs.close()
    topics = {c["topic"]: c["schemaName"] for c in got["__channels__"]}
    assert topics["/gazesel/scene"] == topics["/gazesel/truth/scene"] == "foxglove.SceneUpdate"
    assert {"/tf", "/gazesel/log", "/gazesel/scores", "/gazesel/selection"} <= set(topics)
    robots, people = [f"robot/{r}" for r in NAMES], [f"person/{h}" for h in SC_A.identities]
    for layer in ("/gazesel/scene", "/gazesel/truth/scene"):
        last = {e.id: e for e in got[layer][-1].entities}
        assert set(robots) | set(people) <= set(last), (layer, sorted(last))
        assert all(len(last[p].arrows) == 1 for p in people), layer  # gaze arrows
    # the truth: the people where the scenario puts them; the intent as its selection
    truth = {e.id: e for e in got["/gazesel/truth/scene"][-1].entities}
    for h, (x, y) in zip(SC_A.identities, SC_A.people_positions(0.0), strict=True):
        pos = truth[f"person/{h}"].spheres[0].pose.position
        assert (pos.x, pos.y) == pytest.approx((x, y))
    intent = {(NAMES[r], SC_A.identities[j]) for r, j in SC_A.expected().items() if j is not None}
    assert _pairs(got["/gazesel/truth/scene"][-1]) == intent
    # the belief's selection lines are the JSON selection's: scene by scene, the last selection before it
    latest, compared = None, 0
    for topic, value in got["__order__"]:
        if topic == "/gazesel/selection":
            latest = value
        elif topic == "/gazesel/scene" and latest is not None:
            assert _pairs(value) == _json_pairs(latest)
            compared += 1
    assert latest is not None and compared >= 5
    assert _json_pairs(latest) == intent  # the gazesel method gets scenario a right
    assert out["summary"]["gazesel"]["successes"] == 1
    logs = [m.message for m in got.get("/gazesel/log", [])]
    assert any("scenario a, method gazesel, seed 0: ended" in m and "success" in m for m in logs), logs


# ---------------------------------------------------------------------- (c) recordings
def test_demo_record_writes_one_replayable_file_per_trial_with_both_layers(tmp_path, capsys):
    pytest.importorskip("foxglove", reason="the 'viz' extra (foxglove-sdk) is not installed")
    from mcap.reader import make_reader

    run = tmp_path / "run.mcap"
    assert main(["demo", "--scenarios", "a", "--trials", "1", "--methods", "paper,gazesel", "--no-progress",
                 "--record", str(run)]) == 0
    out = capsys.readouterr().out
    files = [tmp_path / "run-a-paper-0.mcap", tmp_path / "run-a-gazesel-0.mcap"]
    assert "recorded 2 trial(s)" in out and all(str(f) in out for f in files)
    assert not run.exists()
    for f in files:
        with open(f, "rb") as fh:
            reader = make_reader(fh)
            summary = reader.get_summary()
            assert summary is not None and summary.statistics is not None
            chans = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
            counts = {c.topic: summary.statistics.channel_message_counts.get(c.id, 0)
                      for c in summary.channels.values()}
            logs = []
            from foxglove_schemas_protobuf.Log_pb2 import Log

            for _s, _c, m in reader.iter_messages(topics=["/gazesel/log"]):
                line = Log()
                line.ParseFromString(m.data)
                logs.append(line.message)
        assert chans["/gazesel/scene"] == chans["/gazesel/truth/scene"] == "foxglove.SceneUpdate"
        assert chans["/tf"] == "foxglove.FrameTransforms" and chans["/gazesel/log"] == "foxglove.Log"
        assert {"/gazesel/sim/reports", "/gazesel/sim/alive", "/gazesel/sim/selection"} <= set(chans)
        assert counts["/gazesel/scene"] == counts["/gazesel/truth/scene"] > 10  # one of each per frame
        assert "started" in logs[0] and "ended" in logs[-1]
        assert main(["replay", str(f)]) == 0
        assert "identical" in capsys.readouterr().out


def test_demo_json_lists_the_recordings(tmp_path, capsys):
    assert main(["demo", "--scenarios", "b", "--trials", "2", "--methods", "gazesel", "--json", "--no-progress",
                 "--seed", "3", "--record", str(tmp_path / "r")]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["recordings"] == [str(tmp_path / "r-b-gazesel-3.mcap"), str(tmp_path / "r-b-gazesel-4.mcap")]
    assert len(out["runs"]) == 2


@pytest.mark.slow
def test_a_demo_stopped_by_sigterm_leaves_a_complete_recording(tmp_path):
    pytest.importorskip("foxglove", reason="the 'viz' extra (foxglove-sdk) is not installed")
    from gazesel.fleet.recording import read_recording

    procs = Procs()
    try:  # paced at wall-clock speed: the trial is still running when it is stopped
        proc = procs.start("demo", "--scenarios", "a", "--trials", "1", "--methods", "gazesel", "--no-progress",
                           "--foxglove", "127.0.0.1:0", "--speed", "1", "--record", str(tmp_path / "run.mcap"))
        proc.wait_stderr("foxglove on ws://", 60)
        time.sleep(2.0)
        proc.signal(signal.SIGTERM)
        assert proc.popen.wait(20) == 130
    finally:
        procs.close()
    path = tmp_path / "run-a-gazesel-0.mcap"
    rec = read_recording(path)
    assert not rec.truncated and rec.messages > 0
    out = subprocess.run([sys.executable, "-m", "gazesel", "replay", str(path)], capture_output=True, text=True,
                         timeout=60, cwd=str(REPO))
    assert out.returncode == 0, out.stderr


@pytest.mark.slow
def test_a_demo_killed_outright_leaves_a_readable_recording(tmp_path):
    pytest.importorskip("foxglove", reason="the 'viz' extra (foxglove-sdk) is not installed")
    from gazesel.fleet.recording import read_recording

    procs = Procs()
    try:
        proc = procs.start("demo", "--scenarios", "a", "--trials", "1", "--methods", "gazesel", "--no-progress",
                           "--foxglove", "127.0.0.1:0", "--speed", "1", "--record", str(tmp_path / "run.mcap"))
        proc.wait_stderr("foxglove on ws://", 60)
        time.sleep(3.0)
        proc.signal(signal.SIGKILL)
        assert proc.popen.wait(20) == -signal.SIGKILL
    finally:
        procs.close()
    path = tmp_path / "run-a-gazesel-0.mcap"
    rec = read_recording(path)  # up to the recorder's last flush (0.5 s at most before the kill)
    assert rec.truncated and rec.messages > 0
    assert max(t for _k, t, _v in rec.events) > 1.5
    out = subprocess.run([sys.executable, "-m", "gazesel", "replay", str(path)], capture_output=True, text=True,
                         timeout=60, cwd=str(REPO))
    assert out.returncode == 0 and "cut short" in out.stderr, out.stderr


# ---------------------------------------------------------------------- (d) errors, and no viz extra
@pytest.mark.parametrize("argv, message", [
    (["--speed", "2"], "--speed: needs --foxglove"),
    (["--foxglove", "0", "--speed", "0"], "--speed: expected a positive finite factor"),
    (["--foxglove", "0", "--speed", "nan"], "--speed: expected a positive finite factor"),
    (["--foxglove", "0", "--speed", "-1"], "--speed: expected a positive finite factor"),
    (["--foxglove", "0", "--jobs", "2"], "--jobs: --foxglove plays the trials one after another"),
    (["--record", "x.mcap", "--jobs", "3"], "--jobs: --record plays the trials one after another"),
    (["--foxglove", "example.com:8765"], "--foxglove: expected an IP address or 'localhost'"),
    (["--foxglove", "99999"], "--foxglove: expected a port in [0, 65535]"),
])
def test_demo_view_options_are_checked_in_one_line(argv, message, capsys):
    assert main(["demo", "--scenarios", "a", "--trials", "1", "--no-progress", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err


def test_demo_foxglove_on_a_port_in_use_or_a_foreign_host_is_one_line_exit_2(capsys):
    pytest.importorskip("foxglove", reason="the 'viz' extra (foxglove-sdk) is not installed")
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        s.listen(1)
        busy = s.getsockname()[1]
        assert main(["demo", "--scenarios", "a", "--trials", "1", "--foxglove", f"127.0.0.1:{busy}"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and f"--foxglove: cannot listen on 127.0.0.1:{busy}" in err[0], err
    assert main(["demo", "--scenarios", "a", "--trials", "1", "--foxglove", "192.0.2.1:0"]) == 2  # TEST-NET-1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--foxglove: cannot listen on 192.0.2.1:0" in err[0], err


_BLOCKED = "import sys; sys.modules['foxglove'] = None; from gazesel.cli import main; sys.exit(main(sys.argv[1:]))"


def _without_the_extra(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", _BLOCKED, *args], capture_output=True, text=True, timeout=120,
                          cwd=str(REPO))


def test_without_the_extra_demo_foxglove_is_one_line_and_the_rest_works(tmp_path):
    from gazesel.fleet.recording import read_recording

    out = _without_the_extra("demo", "--scenarios", "a", "--trials", "1", "--foxglove", "0")
    lines = out.stderr.strip().splitlines()
    assert out.returncode == 2 and len(lines) == 1, out.stderr
    assert "--foxglove" in lines[0] and "pip install 'gazesel[viz]'" in lines[0]
    out = _without_the_extra("demo", "--scenarios", "a", "--trials", "1", "--methods", "gazesel", "--no-progress",
                             "--json", "--record", str(tmp_path / "run.mcap"))
    assert out.returncode == 0, out.stderr
    path = tmp_path / "run-a-gazesel-0.mcap"
    assert json.loads(out.stdout)["recordings"] == [str(path)]
    rec = read_recording(path)  # the server's channels only (no scene without the extra)
    assert rec.messages > 0 and not rec.truncated
    out = _without_the_extra("replay", str(path))
    assert out.returncode == 0 and "identical" in out.stdout, out.stderr
