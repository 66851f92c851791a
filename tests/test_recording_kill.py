"""A recording server killed outright keeps all but its last flush interval, and replays.

The fleet test runs real processes on loopback (127.0.0.1): ``gazesel serve --record``,
three ``gazesel robot --replay`` reporting at 20 Hz, then a real SIGKILL of the server and
``gazesel replay`` on what is left of the file.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time

import numpy as np
import pytest

from gazesel.fleet.messages import ScoreReport
from gazesel.fleet.recording import DEFAULT_FLUSH_INTERVAL, Recorder, read_recording, replay
from gazesel.fleet.server import SelectionServer, ServerConfig

from fleet_helpers import REPO, Procs, endpoint, free_port, write_table_iii
from paper_reference import IDENTITIES, ROBOTS, TABLE_III

RATE = 20.0  # reports per second and robot
SLACK = 0.5
"""Seconds allowed beyond the flush interval between a report's arrival and its flush to
disk: the report period (0.05 s), a flush of the chunk, the thread's wake-up on a shared
2-core machine. Flush interval (0.5 s) + slack = the "about one second" of the target."""


def _doc(line):
    try:
        doc = json.loads(line)
    except json.JSONDecodeError:
        return {}
    return doc if isinstance(doc, dict) else {}


@pytest.mark.network
def test_a_recording_server_killed_with_sigkill_loses_at_most_its_last_second(tmp_path):
    files = write_table_iii(tmp_path)
    run = tmp_path / "run.mcap"
    procs = Procs()
    try:
        port = free_port()
        server = procs.start("serve", "--listen", endpoint(port), "--json", "--record", str(run))
        server.wait_stderr("listening", 20)
        for r in ROBOTS:
            procs.start("robot", "--id", r, "--connect", endpoint(port), "--replay", str(files[r]),
                        "--rate", str(RATE), "--json")
        server.wait_line(lambda s: len(_doc(s).get("alive", [])) == len(ROBOTS), 30)
        started = time.time()
        deadline = started + 3.0  # the robots report for three seconds (a bounded wait, not a timing check)
        while time.time() < deadline and server.popen.poll() is None:
            time.sleep(0.1)
        assert server.popen.poll() is None, server.err[-5:]
        killed_at = time.time()
        server.popen.kill()  # SIGKILL: no handler runs, the MCAP summary and footer are never written
        assert server.popen.wait(10) == -9
    finally:
        procs.close()

    rec = read_recording(run)
    assert rec.truncated and "cut short" in rec.note and f"{rec.messages} messages were recovered" in rec.note
    alive = [v for kind, _t, v in rec.events if kind == "alive"]
    assert sorted(alive) == sorted((r, True) for r in ROBOTS)
    reports = [(t, v) for kind, t, v in rec.events if kind == "report"]
    assert any(kind == "selection" for kind, _t, _v in rec.events)
    bound = DEFAULT_FLUSH_INTERVAL + SLACK
    assert bound <= 1.0  # the target: at most about one second lost
    for r in ROBOTS:
        mine = [(t, v.seq) for t, v in reports if v.robot == r]
        seqs = [s for _t, s in mine]
        # nothing lost in the middle: one run of consecutive sequence numbers ...
        assert seqs == list(range(seqs[0], seqs[0] + len(seqs))), r
        # ... that reaches to within the flush interval (+ slack) of the kill: every report the
        # server received before killed_at - bound is in the file
        last_received = max(t for t, _s in mine)
        assert last_received >= killed_at - bound, (r, killed_at - last_received)
        # and the count matches the robot's rate over the time it reported before that point
        # (received at least from `started`, one report every 1/RATE s; -2 for the ends)
        assert len(mine) >= RATE * (killed_at - bound - started) - 2, (r, len(mine))

    # gazesel replay reads what is there, says it was cut short and how much it read, and agrees
    proc = subprocess.run([sys.executable, "-m", "gazesel", "replay", "--json", str(run)],
                          capture_output=True, text=True, timeout=120, cwd=str(REPO))
    assert "Traceback" not in proc.stderr
    assert proc.returncode == 0, (proc.stdout, proc.stderr)
    doc = json.loads(proc.stdout)
    assert doc["truncated"] is True and doc["identical"] is True
    assert doc["messages"] == rec.messages and doc["reports"] == len(reports)
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"gazesel replay: warning: {run}: the recording is cut short")
    assert f"{rec.messages} messages were recovered" in lines[0]


def _report(robot, seq, t):
    return ScoreReport("lab", robot, seq, t, tuple(ROBOTS), tuple(IDENTITIES), np.array(TABLE_III[robot]))


def test_the_recorder_flushes_a_quiet_chunk_by_itself(tmp_path):
    """Messages followed by silence reach the file within the interval, without close()."""
    path = tmp_path / "run.mcap"
    t = [100.0]
    srv = SelectionServer("lab", ServerConfig(decision="score"), clock=lambda: t[0], liveliness=True)  # at once
    rec = Recorder(path, srv, flush_interval=0.05)
    rec.open()
    try:
        header = path.stat().st_size
        assert header > 0  # header, channels and settings are on disk before any message
        srv.set_alive("robot_0", True)
        srv.submit(_report("robot_0", 1, t[0]))
        deadline = time.monotonic() + 10.0
        while rec.flushes == 0 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert rec.flushes >= 1
        # a copy of the file as a killed process would leave it: no summary, no footer
        copy = tmp_path / "copy.mcap"
        copy.write_bytes(path.read_bytes())
        got = read_recording(copy)
        assert got.truncated and [k for k, _t, _v in got.events] == ["alive", "report", "selection"]
        assert replay(copy).ok
    finally:
        rec.close()
    whole = read_recording(path)
    assert not whole.truncated and len(whole.events) == 3


def test_the_recorder_checks_its_flush_interval(tmp_path):
    srv = SelectionServer("lab")
    for bad in (0, -1.0, float("nan"), float("inf"), True, "1"):
        with pytest.raises(ValueError, match="flush_interval"):
            # the wrong type (True, "1") is the point of the test
            Recorder(tmp_path / "r.mcap", srv, flush_interval=bad)  # type: ignore[arg-type]  # the point of the test
