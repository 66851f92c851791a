"""`gazesel serve` / `robot` / `replay`: one-line errors for bad input, clean shutdown on signals."""

from __future__ import annotations

import json
import signal

import pytest

from gazesel.cli import main

from fleet_helpers import Procs, endpoint, free_port, json_lines, write_table_iii


@pytest.fixture
def files(tmp_path):
    return write_table_iii(tmp_path)


@pytest.mark.parametrize(
    "args, words",
    [
        (["serve", "--ttl", "0"], "ttl"),
        (["serve", "--threshold", "120"], "threshold"),
        (["serve", "--listen", "127.0.0.1:7447"], "listen"),
        (["serve", "--fleet", "a/b"], "--fleet"),
        (["serve", "--secret-file", "/nonexistent/k"], "--secret-file"),
        (["serve", "--duration", "0"], "--duration"),
        (["serve", "--zenoh-config", "/nonexistent/z.json5"], "config_file"),
        (["serve", "--lease-ms", "0"], "lease_ms"),
        (["serve", "--stats", "-1"], "--stats: expected a finite number of seconds >= 0"),
        (["serve", "--max-identities", "0"], "--max-identities: expected a positive integer, got 0"),
        (["serve", "--max-robots", "-3"], "--max-robots: expected a positive integer, got -3"),
    ],
)
def test_serve_refuses_bad_options_in_one_line(args, words, capsys):
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("gazesel serve: error:") and words in err and "\n" not in err


def test_robot_refuses_bad_options_in_one_line(files, tmp_path, capsys):
    base = ["robot", "--connect", endpoint(free_port())]
    cases = [
        (base + ["--id", "robot_0", "--video", str(tmp_path / "x.mp4")], "--video: no such file"),
        (base + ["--id", "robot_1", "--replay", str(files["robot_0"])], "report of robot 'robot_0'"),
        (base + ["--id", "robot_0", "--replay", str(files["robot_0"]), "--rate", "0"], "--rate"),
        (base + ["--id", "robot_0", "--replay", str(tmp_path / "none.json")], "cannot read"),
        (base + ["--id", "bad id", "--replay", str(files["robot_0"])], "--id"),
        (["robot", "--connect", "nowhere", "--id", "robot_0", "--replay", str(files["robot_0"])], "connect"),
        (base + ["--id", "robot_0", "--replay", str(files["robot_0"]), "--zenoh-config", str(tmp_path / "no.json5")],
         "config_file"),
    ]
    for args, words in cases:
        assert main(args) == 2, args
        err = capsys.readouterr().err.strip()
        assert err.startswith("gazesel robot: error:") and words in err, (args, err)


@pytest.mark.network
def test_robot_without_a_server_gives_up_after_wait(files, capsys):
    args = ["robot", "--connect", endpoint(free_port()), "--id", "robot_0", "--replay", str(files["robot_0"]),
            "--wait", "0.5"]
    assert main(args) == 1
    assert "cannot open" in capsys.readouterr().err


@pytest.mark.network
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_serve_shuts_down_cleanly_on_signals_and_prints_counters(sig, files):
    procs = Procs()
    try:
        port = free_port()
        server = procs.start("serve", "--listen", endpoint(port), "--json")
        server.wait_stderr("listening", 20)
        robot = procs.start("robot", "--id", "robot_0", "--connect", endpoint(port), "--replay",
                            str(files["robot_0"]), "--rate", "20")
        server.wait_line(lambda s: json.loads(s).get("alive") == ["robot_0"], 20)
        _t, line = robot.wait_line(lambda s: "selected by Mary" in s, 10)
        assert line.startswith("seq ") and "robot_0 is selected by Mary (95)" in line
        robot.signal(sig)
        assert robot.stop() == 0
        server.signal(sig)
        assert server.stop() == 0
        last = json_lines(server.drain())[-1]
        assert last["counters"]["accepted"] >= 1 and last["counters"]["updates"] >= 1
    finally:
        procs.close()


@pytest.mark.network
def test_serve_human_output(files):
    procs = Procs()
    try:
        port = free_port()
        server = procs.start("serve", "--listen", endpoint(port), "--duration", "20", "--decision", "score")
        server.wait_stderr("listening", 20)
        procs.start("robot", "--id", "robot_0", "--connect", endpoint(port), "--replay", str(files["robot_0"]),
                    "--count", "5", "--rate", "20")
        _t, line = server.wait_line(lambda s: "robot_0 <- Mary" in s, 20)
        assert line == "seq 1: robot_0 <- Mary (95); alive: robot_0"
        server.signal(signal.SIGINT)
        assert server.stop() == 0
        assert any(s.startswith("received ") and "accepted" in s for s in server.drain())
    finally:
        procs.close()


@pytest.mark.network
def test_robot_with_the_simulated_driver_reports_its_pose(files, tmp_path):
    pytest.importorskip("gazesel.cli.hw_options", reason="the robot layer (gazesel.cli.hw_options) is not there")
    from gazesel.fleet.recording import read_recording

    procs = Procs()
    run = tmp_path / "run.mcap"
    try:
        port = free_port()
        server = procs.start("serve", "--listen", endpoint(port), "--json", "--record", str(run))
        server.wait_stderr("listening", 20)
        robot = procs.start("robot", "--id", "robot_0", "--connect", endpoint(port), "--replay", str(files["robot_0"]),
                            "--rate", "20", "--count", "5", "--driver", "sim", "--start-pose", "1,2,90")
        server.wait_line(lambda s: json.loads(s).get("alive") == ["robot_0"], 20)
        assert robot.popen.wait(20) == 0
        assert server.stop() == 0
    finally:
        procs.close()
    poses = [v.pose for kind, _t, v in read_recording(run).events if kind == "report"]
    assert poses and all(p == pytest.approx((1.0, 2.0, 1.5707963267948966)) for p in poses)
