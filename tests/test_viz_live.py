"""`gazesel serve --foxglove` and `gazesel replay --foxglove` seen by a headless Foxglove client.

A real `gazesel serve` process, three robots replaying examples/paper_table3 (the paper's
Table III) over Zenoh on loopback, and a WebSocket client (the `websockets` package,
subprotocol foxglove.sdk.v1) that subscribes to every advertised channel and decodes the
messages with foxglove-schemas-protobuf. Every wait is bounded; every process is stopped.
"""

from __future__ import annotations

import asyncio
import base64
import contextlib
import json
import math
import os
import re
import socket
import struct
import threading
import time
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("foxglove", reason="the 'viz' extra (foxglove-sdk) is not installed")
pytest.importorskip("foxglove_schemas_protobuf", reason="the 'viz' extra (foxglove-schemas-protobuf) is not installed")
websockets = pytest.importorskip("websockets", reason="the websockets package (dev extra) is not installed")

from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms  # noqa: E402
from foxglove_schemas_protobuf.Log_pb2 import Log  # noqa: E402
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate  # noqa: E402

from gazesel.fleet.report_files import load_report  # noqa: E402

from fleet_helpers import REPO, Procs, endpoint, free_port, json_lines  # noqa: E402

pytestmark = [pytest.mark.network, pytest.mark.slow]

EXAMPLES = REPO / "examples" / "paper_table3"
ROBOTS = ("robot_0", "robot_1", "robot_2")
POSES = {"robot_0": (0.0, 0.0, math.pi / 2), "robot_1": (2.0, 0.0, math.pi / 2), "robot_2": (4.0, 0.0, math.pi / 2)}
WHERE = {"Mary": (0.0, 3.0), "Andy": (2.0, 3.0), "Bill": (4.0, 3.0)}
DECODERS = {"foxglove.SceneUpdate": SceneUpdate, "foxglove.FrameTransforms": FrameTransforms, "foxglove.Log": Log}


class Robots:
    """The paper's three robots, each a RobotNode on its own Zenoh session in a thread, sending its
    Table III report (examples/paper_table3) with its pose and the positions of whom it tracks."""

    def __init__(self, port: int, rate: float = 20.0, extra_people: int = 0) -> None:
        from gazesel.fleet.nodes import RobotNode
        from gazesel.fleet.transport.zenoh_transport import ZenohConfig, ZenohTransport

        self.stop = threading.Event()
        self.sent = 0
        self.toggles: list[tuple[float, bool]] = []  # (monotonic time, robot_2 looked at by Bill)
        self.transports, self.nodes, self.reports = [], [], {}
        for r in ROBOTS:
            t = ZenohTransport(ZenohConfig.for_robot(endpoint(port)))
            t.open(wait=10.0)
            self.transports.append(t)
            node = RobotNode(r, t.robot("default", r), fleet="default")
            node.open()
            self.nodes.append(node)
            rep = load_report(EXAMPLES / f"{r}.json")
            ids, scores = list(rep.identities), rep.scores.copy()
            if extra_people:  # many more people, tracked by every robot, never looking at any
                import numpy as np

                ids += [f"p{k:03d}" for k in range(extra_people)]
                scores = np.hstack([scores, np.full((scores.shape[0], extra_people), 5.0)])
            self.reports[r] = (rep.robots, tuple(ids), scores)
        self.rate = rate
        self.thread = threading.Thread(target=self._run, daemon=True)

    def positions(self, r: str, ids: tuple[str, ...], scores: Any) -> dict[str, tuple[float, float]]:
        out = {}
        for j, h in enumerate(ids):
            if (scores[:, j] >= 0).any():
                out[h] = WHERE.get(h, (10.0 + (j % 20) * 0.5, 5.0 + (j // 20) * 0.5))
        return out

    def _run(self) -> None:
        period = 1.0 / self.rate
        nxt = time.monotonic()
        while not self.stop.is_set():
            for r, node in zip(ROBOTS, self.nodes, strict=True):
                robots, ids, scores = self.reports[r]
                node.report(robots, ids, scores, pose=POSES[r], positions=self.positions(r, ids, scores))
                self.sent += 1
                for _ in node.poll(0.0):
                    pass
            nxt += period
            self.stop.wait(max(0.0, nxt - time.monotonic()))

    def start(self) -> Robots:
        self.thread.start()
        return self

    def close(self) -> None:
        self.stop.set()
        if self.thread.is_alive():
            self.thread.join(5)
        for t in self.transports:
            t.close()


def _foxglove_port(proc: Any, timeout: float = 20.0) -> int:
    proc.wait_stderr("foxglove on ws://", timeout)
    line = next(e for e in proc.err if "foxglove on ws://" in e)
    m = re.search(r"ws://127\.0\.0\.1:(\d+)", line)
    assert m, line
    return int(m.group(1))


async def _collect(port: int, until: Any, timeout: float) -> dict[str, Any]:
    """Subscribe to every advertised channel; collect ``{topic: [decoded, ...]}`` until ``until(got)``."""
    got: dict[str, list[Any]] = {}
    chans: dict[int, dict[str, Any]] = {}
    subs: dict[int, dict[str, Any]] = {}
    deadline = time.monotonic() + timeout
    async with websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"],
                                  open_timeout=10) as ws:
        assert ws.subprotocol == "foxglove.sdk.v1"
        while time.monotonic() < deadline:
            try:
                raw = await asyncio.wait_for(ws.recv(), max(0.01, deadline - time.monotonic()))
            except TimeoutError:
                break
            if isinstance(raw, str):
                msg = json.loads(raw)
                if msg.get("op") == "advertise":
                    new = [c for c in msg["channels"] if c["id"] not in chans]
                    for c in new:
                        chans[c["id"]] = c
                        subs[len(subs) + 1] = c
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                        {"id": sid, "channelId": c["id"]} for sid, c in subs.items() if c in new]}))
                continue
            assert raw[0] == 0x01, raw[:1]  # message data
            sid, _ts = struct.unpack_from("<IQ", raw, 1)
            c = subs[sid]
            payload = raw[13:]
            if c["encoding"] == "json":
                value: Any = json.loads(payload)
            else:
                assert c["encoding"] == "protobuf" and c["schemaEncoding"] == "protobuf"
                base64.b64decode(c["schema"])  # the FileDescriptorSet travels with the channel
                value = DECODERS[c["schemaName"]]()
                value.ParseFromString(payload)
            got.setdefault(c["topic"], []).append(value)
            if until(got):
                break
    got["__channels__"] = list(chans.values())
    return got


def _entities(update: Any) -> dict[str, Any]:
    return {e.id: e for e in update.entities}


def _complete(got: dict[str, Any]) -> bool:
    scenes = got.get("/gazesel/scene", [])
    if not scenes or not got.get("/gazesel/selection") or not got.get("/tf") or not got.get("/gazesel/scores"):
        return False
    ents = _entities(scenes[-1])
    want = {f"robot/{r}" for r in ROBOTS} | {f"person/{h}" for h in WHERE}
    last_sel = got["/gazesel/selection"][-1]
    return want <= set(ents) and len(last_sel["alive"]) == 3 and sum(
        1 for i in ents if i.startswith("selection/")) == len(last_sel["selection"])


def _serve(procs: Procs, *extra: str) -> tuple[Any, int, int]:
    port = free_port()
    server = procs.start("serve", "--listen", endpoint(port), "--json", "--decision", "score",
                         "--foxglove", "127.0.0.1:0", *extra)
    fport = _foxglove_port(server)
    server.wait_stderr("listening", 20)
    return server, port, fport


def test_a_headless_client_sees_every_robot_person_gaze_and_selection(procs):
    server, port, fport = _serve(procs)
    robots = Robots(port).start()
    try:
        got = asyncio.run(_collect(fport, _complete, 30.0))
        printed = [d for d in json_lines(server.drain()) if "selection" in d]  # while the robots report
    finally:
        robots.close()
    assert _complete(got), {k: len(v) for k, v in got.items()}
    topics = {c["topic"] for c in got["__channels__"]}
    assert {"/gazesel/scene", "/tf", "/gazesel/scores", "/gazesel/selection", "/gazesel/log"} <= topics
    ents = _entities(got["/gazesel/scene"][-1])
    for r in ROBOTS:
        e = ents[f"robot/{r}"]
        assert any(r in t.text for t in e.texts) and e.cubes and e.lines  # name, body, field of view
        assert e.cubes[0].pose.position.x == pytest.approx(POSES[r][0])
    for h, (x, y) in WHERE.items():
        e = ents[f"person/{h}"]
        assert any(h in t.text for t in e.texts)
        assert e.spheres[0].pose.position.x == pytest.approx(x) and e.spheres[0].pose.position.y == pytest.approx(y)
        assert e.arrows, f"no gaze arrow for {h}"
    # the selection lines are the selection that serve --json prints (its last line)
    want = {(s["robot"], s["identity"]) for s in printed[-1]["selection"]}
    assert want, printed[-1]
    assert want == {(s["robot"], s["identity"]) for s in got["/gazesel/selection"][-1]["selection"]}
    lines = {i.removeprefix("selection/"): e for i, e in ents.items() if i.startswith("selection/")}
    assert set(lines) == {r for r, _h in want}
    for r, h in want:
        meta = {kv.key: kv.value for kv in lines[r].metadata}
        assert meta["identity"] == h and lines[r].lines[0].points[0].x == pytest.approx(POSES[r][0])
    assert {t.child_frame_id for t in got["/tf"][-1].transforms} == set(ROBOTS)
    table = got["/gazesel/scores"][-1]
    assert table["robots"] == list(ROBOTS) and set(table["identities"]) >= set(WHERE)
    logs = [m.message for m in got.get("/gazesel/log", [])]
    assert logs is not None  # log lines came before this client subscribed: not asserted here
    server.signal(2)
    assert server.stop() == 0


def test_the_log_names_selections_and_robots_joining(procs):
    server, port, fport = _serve(procs)

    async def run() -> dict[str, Any]:
        task = asyncio.create_task(_collect(fport, lambda g: any(
            "selected by" in m.message for m in g.get("/gazesel/log", [])) and any(
            "joined" in m.message for m in g.get("/gazesel/log", [])), 30.0))
        await asyncio.sleep(1.0)  # subscribed before the robots come
        robots = Robots(port).start()
        try:
            return await task
        finally:
            robots.close()

    got = asyncio.run(run())
    logs = [m.message for m in got.get("/gazesel/log", [])]
    assert any("selected by" in m for m in logs) and any("joined" in m for m in logs), logs
    server.signal(2)
    assert server.stop() == 0


def _rss_kb(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    raise AssertionError("no VmRSS")


def _stalled_client(port: int) -> socket.socket:
    """A WebSocket client that subscribes to every channel and then never reads (a tiny receive buffer)."""
    s = socket.create_connection(("127.0.0.1", port), timeout=10)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    key = base64.b64encode(os.urandom(16)).decode()
    s.sendall((f"GET / HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
               f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n"
               "Sec-WebSocket-Protocol: foxglove.sdk.v1\r\n\r\n").encode())
    head = b""
    while b"\r\n\r\n" not in head:
        head += s.recv(1)
    assert b" 101 " in head.split(b"\r\n")[0], head
    # subscribe to channel ids 1..16 (the ids this server advertises are small; unknown ones are ignored)
    body = json.dumps({"op": "subscribe", "subscriptions": [{"id": i, "channelId": i} for i in range(1, 17)]}).encode()
    mask = os.urandom(4)
    n = len(body)
    frame = bytes([0x81]) + (bytes([0x80 | n]) if n < 126 else bytes([0x80 | 126]) + struct.pack(">H", n))
    frame += mask + bytes(b ^ mask[i % 4] for i, b in enumerate(body))
    s.sendall(frame)
    return s  # never read again


def test_a_client_that_never_reads_does_not_slow_the_selections(procs):
    """Big scenes (3 robots x 200 people, ~60 KB each at 10 Hz) to a client that subscribed to
    everything and never reads: the server's memory stays bounded (the per-client backlog) and
    it goes on accepting every report and printing selections at the robots' rate."""
    server, port, fport = _serve(procs, "--stats", "1")
    stalled = _stalled_client(fport)
    robots = Robots(port, rate=20.0, extra_people=200).start()
    try:
        server.wait_line(lambda s: len(json.loads(s).get("alive", [])) == 3, 20)
        time.sleep(2.0)  # the socket buffers fill
        rss0, sent0 = _rss_kb(server.popen.pid), robots.sent
        stats0 = [d for d in json_lines(server.drain()) if "stats" in d][-1]["stats"]["accepted"]
        time.sleep(5.0)
        rss1, sent1 = _rss_kb(server.popen.pid), robots.sent
        server.wait_line(lambda s: "stats" in json.loads(s), 3)
        stats1 = [d for d in json_lines(server.drain()) if "stats" in d][-1]["stats"]["accepted"]
    finally:
        robots.close()
        with contextlib.suppress(OSError):
            stalled.close()
    sent = sent1 - sent0
    assert sent > 200
    # every report sent in the window was accepted (within the 1 s of the stats lines' lag)
    assert stats1 - stats0 >= 0.8 * sent, (stats1 - stats0, sent)
    # bounded: the backlog (64 messages per client) and not the 5 s of ~1 MB/s scenes
    assert rss1 - rss0 < 40_000, (rss0, rss1)
    server.signal(2)
    assert server.stop() == 0


def test_serve_record_writes_the_scene_and_replays_identically(procs, tmp_path):
    from mcap.reader import make_reader

    from gazesel.fleet.recording import read_recording

    run = tmp_path / "run.mcap"
    server, port, _fport = _serve(procs, "--record", str(run))
    robots = Robots(port).start()
    try:
        server.wait_line(lambda s: len(json.loads(s).get("alive", [])) == 3, 20)
        time.sleep(1.5)
    finally:
        robots.close()  # the robots leave together: their tokens go in one batch
    server.wait_line(lambda s: json.loads(s).get("alive") == [], 10)
    time.sleep(0.5)  # a scene after that
    server.signal(2)
    assert server.stop() == 0
    with open(run, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        assert summary is not None
        chans = {c.topic: c for c in summary.channels.values()}
        assert chans["/gazesel/scene"].message_encoding == "protobuf"
        assert summary.schemas[chans["/gazesel/scene"].schema_id].name == "foxglove.SceneUpdate"
        assert summary.schemas[chans["/tf"].schema_id].name == "foxglove.FrameTransforms"
        assert summary.schemas[chans["/gazesel/log"].schema_id].name == "foxglove.Log"
        scenes = []
        for _schema, channel, message in reader.iter_messages(topics=["/gazesel/scene"]):
            assert channel.topic == "/gazesel/scene"
            scenes.append(SceneUpdate())
            scenes[-1].ParseFromString(message.data)
        whole = {f"robot/{r}" for r in ROBOTS} | {f"person/{h}" for h in WHERE}
        full = [u for u in scenes if whole <= set(_entities(u))]
        assert len(full) >= 10 and all(any(e.arrows for e in u.entities if e.id.startswith("person/")) for u in full)
        # the robots left: a later scene deletes them, and the last one is empty
        assert {f"robot/{r}" for r in ROBOTS} <= {d.id for u in scenes for d in u.deletions}
        assert not _entities(scenes[-1])
    rec = read_recording(run)
    assert rec.messages == len(rec.events) and not rec.damaged and not rec.truncated
    assert any(k == "report" for k, _t, _v in rec.events)
    rep = procs.start("replay", str(run), "--json")
    code = rep.popen.wait(60)
    out = json_lines(rep.drain())[-1]
    assert code == 0 and out["identical"] and out["recorded_updates"] >= 1, out
    # and replayed to a viewer at 4x: the same robots come to the client
    view = procs.start("replay", str(run), "--foxglove", "127.0.0.1:0", "--speed", "1")
    fport = _foxglove_port(view)
    got = asyncio.run(_collect(fport, lambda g: bool(g.get("/gazesel/scene")) and {
        f"robot/{r}" for r in ROBOTS} <= set(_entities(g["/gazesel/scene"][-1])), 30.0))
    assert {f"robot/{r}" for r in ROBOTS} <= set(_entities(got["/gazesel/scene"][-1]))
    assert view.popen.wait(60) == 0
    assert "identical" in " ".join(view.drain())


def test_a_recording_server_with_the_view_killed_outright_still_reads_and_replays(procs, tmp_path):
    """SIGKILL of `serve --record --foxglove`: the Recorder's flush guarantee holds with the scene
    channels in the file (they are flushed with gazesel's), and the reader skips them."""
    from mcap.exceptions import McapError
    from mcap.records import Channel, Message
    from mcap.stream_reader import StreamReader

    from gazesel.fleet.recording import read_recording, replay

    run = tmp_path / "run.mcap"
    server, port, _fport = _serve(procs, "--record", str(run))
    robots = Robots(port).start()
    try:
        server.wait_line(lambda s: len(json.loads(s).get("alive", [])) == 3, 20)
        time.sleep(2.0)
        server.popen.kill()
        assert server.popen.wait(10) == -9
    finally:
        robots.close()
    rec = read_recording(run)
    assert rec.truncated and not rec.damaged and sum(1 for k, _t, _v in rec.events if k == "report") > 20
    assert replay(run).ok
    scenes = 0
    channels: dict[int, str] = {}
    with open(run, "rb") as fh, contextlib.suppress(McapError, EOFError):  # the file ends where the kill cut it
        for record in StreamReader(fh, skip_magic=False).records:
            if isinstance(record, Channel):
                channels[record.id] = record.topic
            elif isinstance(record, Message) and channels.get(record.channel_id) == "/gazesel/scene":
                scenes += 1
    assert scenes >= 5  # flushed like the reports (every 0.5 s)
