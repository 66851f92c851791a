"""``gazesel replay``: what is not a recording, and bad overrides, end with one line naming it."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from gazesel.cli import main

pytest.importorskip("mcap")


def _one_error_line(capsys):
    out, err = capsys.readouterr()
    assert out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return lines[0]


@pytest.fixture()
def recording(tmp_path):
    from test_server_recording import record_run

    path = tmp_path / "run.mcap"
    record_run(path)
    return path


@pytest.mark.parametrize("content, what", [
    (b"", "it is empty"),
    (b"hello\n", r"it starts with b'hello\n'"),
    (b'{"robot": "robot_0"}', "it starts with b'{\"robot\"'"),
])
def test_a_file_that_is_not_mcap_is_one_line_exit_2(tmp_path, capsys, content, what):
    path = tmp_path / "x.mcap"
    path.write_bytes(content)
    assert main(["replay", str(path)]) == 2
    assert _one_error_line(capsys) == (f"gazesel replay: error: {path}: not an MCAP recording ({what}; "
                                       "expected one written by gazesel serve --record)")


def test_only_the_magic_is_a_damaged_recording_not_a_traceback(tmp_path, capsys):
    path = tmp_path / "magic-only.mcap"
    path.write_bytes(b"\x89MCAP0\r\n")  # the MCAP reader's seek to the footer raised OSError here
    assert main(["replay", str(path)]) == 2
    line = _one_error_line(capsys)
    assert line.startswith(f"gazesel replay: error: {path}: not a readable MCAP")


def test_a_truncated_recording_is_never_reported_as_a_plain_success(recording, tmp_path, capsys):
    whole = recording.read_bytes()
    assert main(["replay", str(recording)]) == 0
    out, err = capsys.readouterr()
    assert err == "" and "identical: every recorded selection was reproduced" in out
    for n in (300, len(whole) // 3, len(whole) // 2, len(whole) - 40):
        cut = tmp_path / f"cut{n}.mcap"
        cut.write_bytes(whole[:n])
        status = main(["replay", str(cut)])
        out, err = capsys.readouterr()
        lines = err.strip().splitlines()
        assert len(lines) == 1 and "Traceback" not in err, err
        if status == 2:  # nothing recoverable: one error line
            assert out == "" and lines[0].startswith(f"gazesel replay: error: {cut}: ")
        else:  # read up to the break: said on stderr, and the verdict says "up to the break"
            assert lines[0].startswith(f"gazesel replay: warning: {cut}: the recording is cut short")
            assert "up to the break" in out and "identical: every" not in out
        status = main(["replay", "--json", str(cut)])
        out, err = capsys.readouterr()
        if status != 2:
            doc = json.loads(out)
            assert doc["truncated"] is True and doc["note"].startswith(f"{cut}: the recording is cut short")


@pytest.mark.parametrize("argv, line", [
    (["--ttl", "-1"], "--ttl: expected a positive number of seconds (inf allowed), got -1.0"),
    (["--threshold", "nan"], "--threshold: expected score points in [0, 100], got nan"),
    (["--hysteresis", "-3"], "--hysteresis: expected score points in [0, 100], got -3.0"),
])
def test_a_bad_override_names_its_flag_once(recording, capsys, argv, line):
    assert main(["replay", *argv, str(recording)]) == 2
    assert _one_error_line(capsys) == f"gazesel replay: error: {line}"


def test_console_script_on_a_text_file_has_no_traceback(tmp_path):
    path = tmp_path / "notes.txt"
    path.write_text("hello\n")
    proc = subprocess.run([sys.executable, "-m", "gazesel", "replay", str(path)],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and proc.stdout == ""
    assert "Traceback" not in proc.stderr and proc.stderr.count("\n") == 1
