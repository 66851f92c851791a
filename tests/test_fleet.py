"""The fleet as real processes on loopback: `gazesel serve` and three `gazesel robot` processes.

Loopback (127.0.0.1) only, a free port per test, every wait bounded, every process killed in
a fixture's ``finally``. Timing bounds are the issue's (TTL, lease, 2 s after a restart) plus
a margin for this shared 2-core machine; the measured times are printed.
"""

from __future__ import annotations

import json
import signal
import time

import msgpack
import numpy as np
import pytest

from gazesel.fleet.messages import ScoreReport, encode_report
from gazesel.fleet.server import SelectionServer, ServerConfig
from gazesel.fleet.transport import ZenohConfig, ZenohTransport

from fleet_helpers import endpoint, free_port, json_lines, write_table_iii
from paper_reference import IDENTITIES, ROBOTS, TABLE_III, TABLE_V

pytestmark = [pytest.mark.network, pytest.mark.slow]

SECRET = b"fleet-test-secret-0123456789"
MARGIN = 0.5  # s, for a loaded machine


def table_v_line(line: str) -> bool:
    try:
        obj = json.loads(line)
    except json.JSONDecodeError:
        return False
    sel = {e["identity"]: e["robot"] for e in obj.get("selection", [])}
    return sel == TABLE_V and obj.get("alive") == ROBOTS


def in_process_table_v() -> list[dict]:
    """Table V with the mean scores of Table IV (the pairs and scores do not depend on the decision)."""
    srv = SelectionServer("lab", ServerConfig(decision="score"))
    for r in ROBOTS:
        srv.submit(ScoreReport("lab", r, 1, time.time(), tuple(ROBOTS), tuple(IDENTITIES), np.array(TABLE_III[r])))
    return [{"robot": e.robot, "identity": e.identity, "score": e.score} for e in srv.selection.entries if e.identity]


def start_fleet(procs, tmp_path, port, *server_args, robot_args=(), robots=ROBOTS):
    files = write_table_iii(tmp_path)
    server = procs.start("serve", "--fleet", "lab", "--listen", endpoint(port), "--json", *server_args)
    server.wait_stderr("listening", 20)
    nodes = {
        r: procs.start("robot", "--id", r, "--fleet", "lab", "--connect", endpoint(port), "--replay", str(files[r]),
                       "--rate", "20", "--json", *robot_args)
        for r in robots
    }
    return server, nodes


def test_three_robot_processes_give_table_v_and_a_killed_robot_leaves_within_the_ttl(procs, tmp_path):
    port = free_port()
    run = tmp_path / "run.mcap"
    server, nodes = start_fleet(procs, tmp_path, port, "--ttl", "1", "--record", str(run))
    _t, line = server.wait_line(table_v_line, 30)
    assert json.loads(line)["selection"] == in_process_table_v()  # identical, scores included
    for r, node in nodes.items():
        _t, got = node.wait_line(lambda s, r=r: json.loads(s)["identity"] == {v: k for k, v in TABLE_V.items()}[r], 10)
        assert json.loads(got)["robot"] == r

    nodes["robot_2"].signal(signal.SIGKILL)
    t_kill = time.monotonic()
    t_left, line = server.wait_line(lambda s: "robot_2" not in json.loads(s).get("alive", ["robot_2"]), 5)
    elapsed = t_left - t_kill
    print(f"SIGKILL -> left the selection in {elapsed:.3f} s (TTL 1 s)")
    assert elapsed < 1.0 + MARGIN
    assert json.loads(line)["alive"] == ["robot_0", "robot_1"]

    for r in ("robot_0", "robot_1"):
        nodes[r].stop()
    assert server.stop() == 0
    lines = server.drain()
    counters = json_lines(lines)[-1]["counters"]
    assert counters["accepted"] > 0 and sum(counters["rejected"].values()) == 0

    # the recording reproduces offline
    from gazesel.cli import main

    assert main(["replay", str(run)]) == 0
    assert main(["replay", str(run), "--level", "0.999"]) == 1  # another level: other selections


def test_a_stopped_robot_leaves_within_the_lease_and_rejoins(procs, tmp_path):
    port = free_port()
    # a long TTL so that only the Zenoh lease (1 s) can notice the hung robot
    server, nodes = start_fleet(procs, tmp_path, port, "--ttl", "5", "--max-age", "inf")
    server.wait_line(table_v_line, 30)
    nodes["robot_1"].signal(signal.SIGSTOP)
    t_stop = time.monotonic()
    t_left, line = server.wait_line(lambda s: "robot_1" not in json.loads(s).get("alive", ["robot_1"]), 6)
    elapsed = t_left - t_stop
    print(f"SIGSTOP -> left the selection in {elapsed:.3f} s (lease 1 s, TTL 5 s)")
    assert elapsed < 2.0
    nodes["robot_1"].signal(signal.SIGCONT)
    t_cont = time.monotonic()
    t_back, _ = server.wait_line(table_v_line, 10)
    print(f"SIGCONT -> back in the selection in {t_back - t_cont:.3f} s")


def test_robots_resume_within_2_s_of_a_server_restart(procs, tmp_path):
    port = free_port()
    server, nodes = start_fleet(procs, tmp_path, port, "--ttl", "1")
    server.wait_line(table_v_line, 30)
    old_epoch = {r: json.loads(n.wait_line(lambda s: json.loads(s)["identity"] is not None, 10)[1])["epoch"]
                 for r, n in nodes.items()}
    assert server.stop() == 0
    time.sleep(0.5)  # robots are now without a server
    server2 = procs.start("serve", "--fleet", "lab", "--listen", endpoint(port), "--json", "--ttl", "1")
    server2.wait_stderr("listening", 20)
    t_ready = time.monotonic()
    t_back, _ = server2.wait_line(table_v_line, 10)
    elapsed = t_back - t_ready
    print(f"server restart -> Table V again in {elapsed:.3f} s")
    assert elapsed < 2.0
    for r, node in nodes.items():  # the robots were not restarted and hear the new server
        assert node.popen.poll() is None
        want = {v: k for k, v in TABLE_V.items()}[r]
        node.wait_line(lambda s, r=r, want=want: json.loads(s)["epoch"] != old_epoch[r]
                       and json.loads(s)["identity"] == want, 5)


def _signed(robot: str, seq: int, stamp: float, secret: bytes | None = SECRET, epoch: int = 1) -> bytes:
    rep = ScoreReport("lab", robot, seq, stamp, (), (), np.zeros((0, 0)), epoch=epoch)
    return encode_report(rep, secret)


def test_bad_reports_are_rejected_and_counted_while_the_server_keeps_serving(procs, tmp_path):
    port = free_port()
    key = tmp_path / "secret"
    key.write_bytes(SECRET + b"\n")
    server, nodes = start_fleet(procs, tmp_path, port, "--ttl", "1", "--secret-file", str(key),
                                robot_args=("--secret-file", str(key)))
    server.wait_line(table_v_line, 30)

    wrong_version = msgpack.unpackb(_signed("intruder", 1, time.time()), raw=False)
    wrong_version["v"] = 99
    attacker = ZenohTransport(ZenohConfig.for_robot(endpoint(port)))
    try:
        attacker.open(wait=10)
        ep = attacker.robot("lab", "intruder")
        ep.open()
        now = time.time()
        frames = [
            b"\x00not msgpack at all",                            # malformed
            b"\x00" * ((1 << 20) + 1),                            # oversized (dropped unread)
            msgpack.packb(wrong_version, use_bin_type=True),      # version
            _signed("intruder", 1, now - 30.0),                   # stale
            _signed("intruder", 5, now),                          # accepted
            _signed("intruder", 5, now),                          # duplicate
            _signed("intruder", 4, now),                          # out of order
            _signed("intruder", 6, now, secret=None),             # unauthenticated
            _signed("intruder", 7, now, secret=b"not-the-fleet-secret!"),  # unauthenticated
            _signed("robot_0", 8, now),                           # wrong robot for this key
        ]
        for f in frames:
            ep.send_report(f)
            time.sleep(0.02)  # keep the order: Zenoh keeps it per publisher anyway
        time.sleep(0.5)
    finally:
        attacker.close()

    # still serving: it notices a robot that dies after the attack
    nodes["robot_2"].signal(signal.SIGKILL)
    server.wait_line(lambda s: json.loads(s).get("alive") == ["robot_0", "robot_1"], 5)
    for r in ("robot_0", "robot_1"):
        nodes[r].stop()
    assert server.stop() == 0
    counters = json_lines(server.drain())[-1]["counters"]
    rej = counters["rejected"]
    print("rejected:", {k: v for k, v in rej.items() if v})
    assert rej == {"oversized": 1, "malformed": 1, "version": 1, "unauthenticated": 2, "wrong_fleet": 0,
                   "wrong_robot": 1, "stale": 1, "future": 0, "duplicate": 1, "out_of_order": 1, "over_limit": 0,
                   "invalid_id": 0}
    assert counters["accepted"] > 10
