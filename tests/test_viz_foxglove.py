"""gazesel.viz.foxglove in process: the scene's messages, the server view's log and rate, the
MCAP sink beside a recording, the replay's pacing; the CLI's one-line errors (port in use, bad
host, the extra missing)."""

from __future__ import annotations

import math
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

pytest.importorskip("foxglove", reason="the 'viz' extra (foxglove-sdk) is not installed")
pytest.importorskip("foxglove_schemas_protobuf", reason="the 'viz' extra (foxglove-schemas-protobuf) is not installed")

from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms  # noqa: E402
from foxglove_schemas_protobuf.Log_pb2 import Log  # noqa: E402
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate  # noqa: E402

from gazesel.cli import main  # noqa: E402
from gazesel.fleet.messages import ScoreReport  # noqa: E402
from gazesel.fleet.recording import Recorder, read_recording, replay  # noqa: E402
from gazesel.fleet.server import SelectionServer, ServerConfig  # noqa: E402
from gazesel.viz import PersonView, RobotView, Scene, SelectionLine  # noqa: E402
from gazesel.viz.foxglove import (  # noqa: E402
    COLOURS,
    FoxgloveView,
    LiveSink,
    RecorderSink,
    ReplayView,
    ServerView,
    VizError,
    frame_transforms,
    scene_update,
    score_colour,
)

from fleet_helpers import REPO  # noqa: E402
from paper_reference import IDENTITIES, ROBOTS, TABLE_III  # noqa: E402


def _decode(msg, cls=SceneUpdate):
    out = cls()
    out.ParseFromString(msg.encode())
    return out


def _rgba(c):
    return (round(c.r, 3), round(c.g, 3), round(c.b, 3), round(c.a, 3))


SCENE = Scene(5.0, (RobotView("a", 0, 0, 0.0, selected_by="Mary"), RobotView("b", 2, 0, math.pi / 2),
                    RobotView("c", 0, 0, placed=False)),
              (PersonView("Mary", 0, 3, -math.pi / 2, selected="a", gaze_score=90),
               PersonView("Zoe", 0, 0, placed=False)),
              (SelectionLine("a", "Mary", 90.0),))


def test_the_scene_as_a_scene_update():
    msg, ids = scene_update(SCENE)
    up = _decode(msg)
    ents = {e.id: e for e in up.entities}
    assert set(ents) == set(ids) == {"robot/a", "robot/b", "robot/c", "person/Mary", "person/Zoe", "selection/a"}
    a, b = ents["robot/a"], ents["robot/b"]
    assert a.frame_id == "world" and a.texts[0].text == "a <- Mary" and b.texts[0].text == "b"
    assert _rgba(a.cubes[0].color) == pytest.approx(COLOURS["robot_selected"], abs=1e-3)
    assert _rgba(b.cubes[0].color) == pytest.approx(COLOURS["robot_free"], abs=1e-3)
    assert _rgba(a.cubes[0].color) != _rgba(b.cubes[0].color)
    assert len(a.lines) == 1 and len(a.lines[0].points) >= 4  # the field of view: apex and arc
    apex, first = a.lines[0].points[0], a.lines[0].points[1]
    assert (apex.x, apex.y) == (0.0, 0.0) and math.hypot(first.x, first.y) == pytest.approx(3.0)
    assert b.cubes[0].pose.orientation.z == pytest.approx(math.sin(math.pi / 4))  # yaw 90 deg
    mary = ents["person/Mary"]
    assert mary.arrows and mary.arrows[0].pose.orientation.z == pytest.approx(math.sin(-math.pi / 4))
    assert (mary.spheres[0].pose.position.x, mary.spheres[0].pose.position.y) == (0.0, 3.0)
    assert not ents["robot/c"].cubes and "(no pose)" in ents["robot/c"].texts[0].text
    assert not ents["person/Zoe"].spheres and "(position unknown)" in ents["person/Zoe"].texts[0].text
    line = ents["selection/a"].lines[0]
    assert [(p.x, p.y) for p in line.points] == [(0.0, 0.0), (0.0, 3.0)]
    assert _rgba(line.color) == pytest.approx(score_colour(90.0), abs=1e-3)
    tf = _decode(frame_transforms(SCENE), FrameTransforms)
    assert [(t.parent_frame_id, t.child_frame_id) for t in tf.transforms] == [("world", "a"), ("world", "b")]


def test_another_layer_is_drawn_in_the_same_colours_translucent():
    import dataclasses

    from gazesel.viz.foxglove import LAYER_ALPHA

    truth = _decode(scene_update(dataclasses.replace(SCENE, layer="truth"))[0])
    belief = _decode(scene_update(SCENE)[0])
    for t, b in zip(truth.entities, belief.entities, strict=True):
        assert t.id == b.id
        for kind in ("cubes", "spheres", "arrows", "lines"):
            for pt, pb in zip(getattr(t, kind), getattr(b, kind), strict=True):
                r, g, bl, a = _rgba(pb.color)
                assert _rgba(pt.color) == pytest.approx((r, g, bl, a * LAYER_ALPHA), abs=1e-3)
    assert 0 < LAYER_ALPHA < 1


def test_what_goes_away_is_deleted():
    _msg, ids = scene_update(SCENE)
    later = Scene(6.0, (RobotView("a", 0, 0),))
    up = _decode(scene_update(later, ids)[0])
    assert {d.id for d in up.deletions} == set(ids) - {"robot/a"}
    assert [e.id for e in up.entities] == ["robot/a"]


def test_score_colours_go_from_red_to_green():
    assert score_colour(0) == score_colour(50) == (1.0, 0.0, 0.1, 1.0)
    assert score_colour(100) == (0.0, 1.0, 0.1, 1.0)
    greens = [score_colour(s)[1] for s in range(50, 101, 5)]
    reds = [score_colour(s)[0] for s in range(50, 101, 5)]
    assert greens == sorted(greens) and reds == sorted(reds, reverse=True)


class Capture:
    """A sink that takes everything."""

    def __init__(self, topics=None):
        self.got: list[tuple[str, float, object]] = []
        self.topics = topics

    def wants(self, topic):
        return self.topics is None or topic in self.topics

    def write(self, topic, t, msg):
        self.got.append((topic, t, msg))

    def close(self):
        pass

    def on(self, topic):
        return [m for tp, _t, m in self.got if tp == topic]


def _server(now):
    return SelectionServer("f", ServerConfig(decision="score", threshold=80.0, hysteresis=0.0), clock=lambda: now[0])


def _report(robot, seq, t, scores=None):
    m = np.array(TABLE_III[robot] if scores is None else scores, dtype=float)
    return ScoreReport("f", robot, seq, t, tuple(ROBOTS), tuple(IDENTITIES), m, pose=(float(seq % 3), 0.0, 0.0))


def test_the_server_view_logs_and_keeps_its_rate():
    now = [100.0]
    s = _server(now)
    cap = Capture()
    sv = ServerView(s, FoxgloveView([cap]), rate=10.0, budget=1.0)  # the rate alone (the budget: below)
    for k in range(30):  # 3 s of reports at 10 Hz per robot, the view stepped at 100 Hz
        now[0] = 100.0 + k * 0.1
        for r in ROBOTS:
            s.submit(_report(r, k + 1, now[0]), now=now[0])
        for i in range(10):
            sv.step(now[0] + i * 0.01)
    s.submit(_report("robot_0", 1, now[0]), now=now[0])  # an old seq
    now[0] += 2.0  # every report expires
    s.tick()
    sv.step(now[0])
    scenes = cap.on("/gazesel/scene")
    assert 30 <= len(scenes) <= 32  # 10 per second of the server's clock
    logs = [_decode(m, Log).message for m in cap.on("/gazesel/log")]
    assert any(m.startswith("robot_0 joined") for m in logs)
    assert any(m.startswith("robot_0 selected by Mary") for m in logs)
    assert any(m.startswith("robot_0 released by Mary") for m in logs) and any("lost" in m for m in logs)
    assert any("rejected 1 report(s): out_of_order 1 (a seq older" in m for m in logs)
    sels = [m for m in cap.on("/gazesel/selection")]
    assert sels and all(isinstance(m, bytes) for m in sels)
    assert cap.on("/gazesel/scores") and cap.on("/tf")


class Burning(Capture):
    """A sink whose scenes cost 5 ms of CPU each (a huge fleet, in effect)."""

    def write(self, topic, t, msg):
        super().write(topic, t, msg)
        if topic == "/gazesel/scene":
            end = time.thread_time() + 0.005
            while time.thread_time() < end:
                pass


def test_the_view_keeps_within_its_cpu_budget():
    now = [100.0]
    s = _server(now)
    sink = Burning()
    sv = ServerView(s, FoxgloveView([sink]), rate=10.0, budget=0.02)  # 5 ms / 0.02: a scene every 0.25 s at most
    for r in ROBOTS:
        s.submit(_report(r, 1, 100.0), now=100.0)
    for k in range(300):  # 3 s of the server's clock
        sv.step(100.0 + 0.01 * k)
    n = len(sink.on("/gazesel/scene"))
    assert 3 <= n <= 3.0 / 0.25 + 1, n
    with pytest.raises(ValueError, match=r"budget: expected a share of one core in \(0, 1\]"):
        ServerView(s, FoxgloveView([]), budget=0)


def test_nothing_is_built_for_channels_nobody_wants():
    now = [100.0]
    s = _server(now)
    cap = Capture(topics={"/gazesel/log"})
    sv = ServerView(s, FoxgloveView([cap]))
    s.submit(_report("robot_0", 1, 100.0), now=100.0)
    sv.step()
    assert {tp for tp, _t, _m in cap.got} == {"/gazesel/log"}


def test_the_recorder_sink_adds_the_scene_to_a_recording_that_still_replays(tmp_path):
    now = [100.0]
    s = _server(now)
    path = tmp_path / "run.mcap"
    with Recorder(path, s) as rec:
        with pytest.raises(ValueError, match="topic: expected a topic that is not one of gazesel's"):
            rec.add_channel("/gazesel/f/selection", message_encoding="json", schema_name="x", schema_encoding="",
                            schema_data=b"")
        with pytest.raises(ValueError, match="channel: expected an id returned by add_channel"):
            rec.write_message(99, 0.0, b"")
        sv = ServerView(s, FoxgloveView([RecorderSink(rec)]))
        for k in range(20):
            now[0] = 100.0 + k * 0.1
            for r in ROBOTS:
                s.submit(_report(r, k + 1, now[0]), now=now[0])
            sv.step()
    recording = read_recording(path)
    assert not recording.damaged and not recording.truncated
    assert recording.messages == len(recording.events) == 60 + sum(1 for e in recording.events if e[0] != "report")
    res = replay(path)
    assert res.ok and res.recorded_updates >= 1
    from mcap.reader import make_reader

    with open(path, "rb") as fh:
        summary = make_reader(fh).get_summary()
        assert summary is not None
        topics = {c.topic for c in summary.channels.values()}
    assert {"/gazesel/scene", "/tf", "/gazesel/log", "/gazesel/f/reports"} <= topics
    assert "/gazesel/scores" not in topics and "/gazesel/selection" not in topics


def test_the_replay_view_paces_at_the_recorded_clock(tmp_path):
    now = [100.0]
    s = _server(now)
    path = tmp_path / "run.mcap"
    with Recorder(path, s):
        for k in range(20):  # 2 s of the recorded clock
            now[0] = 100.0 + k * 0.1
            for r in ROBOTS:
                s.submit(_report(r, k + 1, now[0]), now=now[0])
    wall = [0.0]
    cap = Capture()
    pacer = ReplayView(FoxgloveView([cap]), speed=2.0, clock=lambda: wall[0],
                       sleep=lambda dt: wall.__setitem__(0, wall[0] + dt))
    res = replay(path, observe=pacer)
    pacer.finish()
    assert res.ok
    assert wall[0] == pytest.approx(1.9 / 2.0, abs=0.01)  # the recording's 1.9 s at twice its speed
    scenes = cap.on("/gazesel/scene")
    assert 18 <= len(scenes) <= 22  # 10 scenes per second of the recorded clock
    with pytest.raises(ValueError, match="speed: expected a positive finite factor"):
        ReplayView(FoxgloveView([]), speed=0)


def test_a_live_sink_on_a_port_in_use_is_one_error():
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        with pytest.raises(VizError, match=f"cannot listen on 127.0.0.1:{port}: .*in use"):
            LiveSink("127.0.0.1", port).open()


@pytest.mark.network
@pytest.mark.parametrize("where, words", [
    ("busy", "cannot listen on 127.0.0.1:"),
    ("192.0.2.1:0", "--foxglove: cannot listen on 192.0.2.1:0"),  # TEST-NET: no such local address
    ("nohost:8765", "--foxglove: expected an IP address or 'localhost'"),
    ("127.0.0.1:99999", "--foxglove: expected a port in [0, 65535]"),
    ("8765x", "--foxglove: expected a port in [0, 65535]"),
])
def test_serve_foxglove_refuses_in_one_line_with_exit_2(where, words, capsys):
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        arg = f"127.0.0.1:{busy.getsockname()[1]}" if where == "busy" else where
        assert main(["serve", "--listen", "tcp/127.0.0.1:0", "--foxglove", arg, "--duration", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("gazesel serve: error: --foxglove:") and words in err and "\n" not in err, err


def test_replay_speed_needs_foxglove(tmp_path, capsys):
    now = [100.0]
    path = tmp_path / "run.mcap"
    with Recorder(path, _server(now)):
        pass
    assert main(["replay", str(path), "--speed", "2"]) == 2
    assert "--speed: needs --foxglove" in capsys.readouterr().err


_BLOCKED = "import sys; sys.modules['foxglove'] = None; from gazesel.cli import main; sys.exit(main(sys.argv[1:]))"


def _without_the_extra(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", _BLOCKED, *args], capture_output=True, text=True, timeout=60,
                          cwd=str(REPO))


def test_without_the_extra_foxglove_is_one_line_naming_it(tmp_path):
    for cmd in (["serve", "--foxglove", "8765"], ["replay", str(tmp_path / "x.mcap"), "--foxglove", "0"]):
        if cmd[0] == "replay":
            with Recorder(tmp_path / "x.mcap", _server([100.0])):
                pass
        out = _without_the_extra(*cmd)
        lines = out.stderr.strip().splitlines()
        assert out.returncode == 2 and len(lines) == 1, out.stderr
        assert "--foxglove" in lines[0] and "pip install 'gazesel[viz]'" in lines[0]


def test_without_the_extra_everything_else_works(tmp_path):
    path = tmp_path / "run.mcap"
    now = [100.0]
    s = _server(now)
    with Recorder(path, s):
        for k in range(5):
            now[0] = 100.0 + 0.1 * k
            s.submit(_report("robot_0", k + 1, now[0]), now=now[0])
    out = _without_the_extra("replay", str(path))
    assert out.returncode == 0 and "identical" in out.stdout, out.stderr
    out = _without_the_extra("select", *sorted(str(p) for p in (REPO / "examples" / "paper_table3").glob("*.json")))
    assert out.returncode == 0, out.stderr
    out = _without_the_extra("serve", "--listen", "tcp/127.0.0.1:0", "--duration", "0.5", "--record",
                             str(tmp_path / "b.mcap"))
    assert out.returncode == 0, out.stderr
    assert read_recording(tmp_path / "b.mcap").messages == 0


def test_the_shipped_layout_is_the_one_the_code_makes():
    import json

    from gazesel.viz.foxglove import TOPICS, layout

    shipped = (REPO / "docs" / "foxglove-layout.json").read_text()
    assert shipped == layout(), "docs/foxglove-layout.json is stale: write gazesel.viz.foxglove.layout() to it"
    text = json.dumps(json.loads(shipped))
    for key in ("scene", "scores", "selection", "log"):
        assert TOPICS[key] in text
    assert '"followTf": "world"' in text and '"panelType": "ThreeDee"' in text and '"panelType": "Log"' in text


def test_the_primitives_of_what_did_not_change_are_reused():
    cache: dict = {}
    first, ids = scene_update(SCENE, (), cache)
    assert len(cache) == len(ids)
    again, _ = scene_update(Scene(6.0, SCENE.robots, SCENE.people, SCENE.selections), ids, cache)
    a, b = _decode(first), _decode(again)
    for e in list(a.entities) + list(b.entities):
        e.ClearField("timestamp")
    assert a == b  # the same scene drawn again: the same entities (a new time)
    moved = Scene(7.0, (RobotView("a", 1.0, 0, 0.0, selected_by="Mary"),) + SCENE.robots[1:], SCENE.people,
                  SCENE.selections)
    up = {e.id: e for e in _decode(scene_update(moved, ids, cache)[0]).entities}
    assert up["robot/a"].cubes[0].pose.position.x == 1.0
    assert up["selection/a"].lines[0].points[0].x == 1.0  # the line follows its robot
    assert len(cache) == len(ids)  # one scene's worth, never more
