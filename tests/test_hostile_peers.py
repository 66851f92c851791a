"""A hostile peer in a separate process (tests/hostile_peer.py) against real `gazesel serve` and
`gazesel robot` processes on loopback: invalid liveliness names, an identity flood, selections
replayed from an earlier server run, a forged sequence number.

Everything runs on 127.0.0.1; every process is killed by the ``procs`` fixture; every wait is
bounded.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from fleet_helpers import REPO, endpoint, free_port, json_lines, write_table_iii
from paper_reference import ROBOTS, TABLE_V

pytestmark = [pytest.mark.network, pytest.mark.slow]
pytest.importorskip("zenoh")

SECRET = b"fleet-test-secret-0123456789"
PEER = str(Path(__file__).with_name("hostile_peer.py"))


class Peer:
    """The hostile peer's process; ``stop()`` waits for it (it ends by itself) or kills it."""

    def __init__(self, *args: str) -> None:
        self.popen = subprocess.Popen([sys.executable, PEER, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                      text=True, cwd=str(REPO), env={**os.environ, "PYTHONPATH": str(REPO)})

    def stop(self, timeout: float = 30.0) -> list[dict]:
        try:
            out, err = self.popen.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.popen.kill()
            out, err = self.popen.communicate(timeout=5)
        assert self.popen.returncode == 0, f"hostile peer failed: {err[-2000:]}"
        return json_lines(out.splitlines())


def honest(line: str) -> dict | None:
    """The honest robots' part of a server selection line, or None for another line."""
    try:
        obj = json.loads(line)
    except json.JSONDecodeError:
        return None
    if "selection" not in obj:
        return None
    return {"selection": {e["identity"]: e["robot"] for e in obj["selection"] if e["robot"] in ROBOTS},
            "alive": [r for r in obj["alive"] if r in ROBOTS]}


def is_table_v(line: str) -> bool:
    h = honest(line)
    return h is not None and h["selection"] == TABLE_V and h["alive"] == ROBOTS


def start_server(procs, port, *args):
    server = procs.start("serve", "--fleet", "lab", "--listen", endpoint(port), "--json", "--stats", "0.5", *args)
    server.wait_stderr("listening", 20)
    return server


def start_robots(procs, tmp_path, port, *args, robots=ROBOTS):
    files = write_table_iii(tmp_path)
    return {r: procs.start("robot", "--id", r, "--fleet", "lab", "--connect", endpoint(port), "--replay",
                           str(files[r]), "--rate", "20", "--json", *args) for r in robots}


def stats_lines(lines):
    return [o["stats"] for o in json_lines(lines) if "stats" in o]


def test_liveliness_tokens_with_invalid_names_are_counted_and_never_stop_the_server(procs, tmp_path):
    port = free_port()
    server = start_server(procs, port)
    robots = start_robots(procs, tmp_path, port)
    server.wait_line(is_table_v, 30)
    # valid Zenoh key chunks, invalid robot ids
    peer = Peer("tokens", "--connect", endpoint(port), "--seconds", "12", "--names=-evil,.dot," + "r" * 70)
    server.wait_line(lambda s: json.loads(s).get("stats", {}).get("rejected", {}).get("invalid_id", 0) >= 3, 10)
    assert server.popen.poll() is None

    # a server started while the tokens exist starts, counts them and serves
    assert server.stop() == 0
    again = start_server(procs, port)
    again.wait_line(is_table_v, 20)
    again.wait_line(lambda s: json.loads(s).get("stats", {}).get("rejected", {}).get("invalid_id", 0) >= 3, 10)
    peer.stop()
    for r in robots.values():
        r.stop()
    assert again.stop() == 0
    assert not any("Traceback" in e for e in server.err + again.err)


def _peak_rss_mb(pid: int) -> float:
    with open(f"/proc/{pid}/status") as fh:
        for line in fh:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    raise AssertionError("no VmHWM in /proc/PID/status")


def test_an_identity_flood_is_bounded_and_never_moves_the_honest_selection(procs, tmp_path):
    port = free_port()
    server = start_server(procs, port)
    robots = start_robots(procs, tmp_path, port)
    server.wait_line(is_table_v, 30)
    before = len(server.drain())

    # the flood: 60 made-up robots with tokens, 5000 new identities each (over the limit) ...
    Peer("flood", "--connect", endpoint(port), "--robots", "60", "--identities", "5000", "--seconds", "3").stop()
    # ... and within the per-report limit, new identities on every report (churn)
    Peer("flood", "--connect", endpoint(port), "--robots", "60", "--identities", "1000", "--churn",
         "--seconds", "5", "--period", "0.3").stop()
    time.sleep(1.5)  # the ghosts' reports expire
    rss = _peak_rss_mb(server.popen.pid)
    lines = server.drain()[before:]
    for r in robots.values():
        r.stop()
    assert server.stop() == 0
    stats = stats_lines(lines)
    assert stats and stats[-1]["rejected"]["over_limit"] >= 60, stats[-1:]
    changes = [h for h in map(honest, lines) if h is not None]
    assert changes, "no selection line during the flood (the ghosts come and go)"
    moved = [h for h in changes if h["selection"] != TABLE_V or h["alive"] != ROBOTS]
    assert not moved, moved[:3]
    assert rss < 250.0, f"peak RSS {rss:.0f} MB"


def test_a_junk_flood_is_bounded_and_the_fleet_recovers_when_it_ends(procs, tmp_path):
    """Frames of 1 MB (just under the cap) and 4 MB (over it) as fast as a peer can send them:
    the server's memory stays bounded, it counts them and keeps serving. (A flood at the
    link's full rate can delay the robots' Zenoh keep-alives on a small machine: their tokens
    may go for a moment; see docs/protocol.md, trust model.)"""
    port = free_port()
    server = start_server(procs, port)
    robots = start_robots(procs, tmp_path, port)
    server.wait_line(is_table_v, 30)
    for size in (1_000_000, 4_000_000):
        Peer("junk", "--connect", endpoint(port), "--robots", "4", "--size", str(size), "--seconds", "3").stop()
    assert server.popen.poll() is None
    rss = _peak_rss_mb(server.popen.pid)
    changes = [line for line in server.drain() if honest(line) is not None]
    if not is_table_v(changes[-1]):  # the robots' tokens went during the flood: they come back
        server.wait_line(is_table_v, 10)
    stats = server.wait_line(lambda s: "stats" in json.loads(s), 5)[1]
    rejected = json.loads(stats)["stats"]["rejected"]
    assert rejected["malformed"] + rejected["oversized"] > 100, rejected
    for r in robots.values():
        r.stop()
    assert server.stop() == 0
    assert rss < 250.0, f"peak RSS {rss:.0f} MB"


def _robot_lines(proc):
    return json_lines(proc.drain())


def test_a_signed_selection_from_an_earlier_server_run_is_refused(procs, tmp_path):
    port = free_port()
    key = tmp_path / "secret"
    key.write_bytes(SECRET + b"\n")
    server = start_server(procs, port, "--secret-file", str(key))
    robot = start_robots(procs, tmp_path, port, "--secret-file", str(key), robots=["robot_0"])["robot_0"]
    _t, line = robot.wait_line(lambda s: json.loads(s).get("identity") == "Mary", 30)
    first_epoch = json.loads(line)["epoch"]
    frames = tmp_path / "frames.bin"
    captured = Peer("capture", "--connect", endpoint(port), "--seconds", "2.5", "--out", str(frames)).stop()
    assert captured[-1]["frames"] >= 1

    # a new server run that selects nobody (the score decision at threshold 99); the captured frames say "Mary"
    assert server.stop() == 0
    server = start_server(procs, port, "--secret-file", str(key), "--decision", "score", "--threshold", "99")
    _t, line = robot.wait_line(lambda s: json.loads(s).get("epoch") != first_epoch, 20)
    assert json.loads(line)["identity"] is None
    seen = len(robot.drain())
    Peer("replay", "--connect", endpoint(port), "--frames", str(frames), "--seconds", "4").stop()
    robot.stop()
    later = [o for o in json_lines(robot.drain()[seen:]) if "epoch" in o]
    assert not [o for o in later if o["epoch"] == first_epoch or o["identity"] is not None], later[:3]
    assert server.stop() == 0


def test_one_forged_sequence_number_does_not_pin_a_robot(procs, tmp_path):
    port = free_port()
    server = start_server(procs, port)
    robot = start_robots(procs, tmp_path, port, robots=["robot_0"])["robot_0"]
    robot.wait_line(lambda s: json.loads(s).get("identity") == "Mary", 30)

    # seq = 2**64 - 1 of the current epoch: an implausible jump, refused outright
    Peer("forge", "--connect", endpoint(port), "--seconds", "5").stop()
    time.sleep(0.5)
    assert not [o for o in _robot_lines(robot) if o.get("identity") == "Mallory"]

    # a jump within the window is taken, and the server's re-sends take the robot back
    forged = Peer("forge", "--connect", endpoint(port), "--jump", "1000", "--seconds", "5").stop()[-1]
    t0, _ = robot.wait_line(lambda s: json.loads(s).get("identity") == "Mallory", 5)
    t1, line = robot.wait_line(lambda s: json.loads(s).get("identity") == "Mary", 8)
    back = json.loads(line)
    assert back["epoch"] == forged["epoch"] and back["seq"] < forged["seq"]
    assert t1 - t0 < 2.0 + 1.0 + 2.0  # resync_after + one re-send period + a loaded machine's margin
    robot.stop()
    assert server.stop() == 0
