"""``gazesel select``: the paper's Table III files, name matching, bad files."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from gazesel.cli import main

import paper_reference as ref

EXAMPLES = Path(__file__).resolve().parents[1] / "examples" / "paper_table3"
FILES = [str(EXAMPLES / f"{r}.json") for r in ref.ROBOTS]


def run(capsys, *argv):
    status = main(list(argv))
    out, err = capsys.readouterr()
    return status, out, err


def test_paper_table_iii_gives_tables_iv_and_v(capsys):
    status, out, err = run(capsys, "select", "--json", *FILES)
    assert status == 0, err
    doc = json.loads(out)
    assert doc["aggregate"]["robots"] == ref.ROBOTS
    assert doc["aggregate"]["identities"] == ref.IDENTITIES
    assert doc["aggregate"]["scores"] == ref.TABLE_IV
    assert {s["identity"]: s["robot"] for s in doc["selection"]} == ref.TABLE_V


def test_tables_are_aligned(capsys):
    status, out, _ = run(capsys, "select", *FILES)
    assert status == 0
    lines = out.splitlines()
    assert lines[1].split() == ["robot", "Mary", "Andy", "Bill"]
    assert lines[2].split() == ["robot_0", "94", "22", "71"]
    assert len({len(line) for line in lines[1:5]}) == 1  # right-aligned columns
    assert "robot_2  Andy         92" in out


def test_reports_matched_by_name_in_any_order_and_subset(tmp_path, capsys):
    # robot_2 lists identities and robots in another order and only the ones it tracks
    (tmp_path / "r2.json").write_text(json.dumps({
        "robot": "robot_2", "robots": ["robot_2", "robot_1", "robot_0"], "identities": ["Bill"],
        "scores": [[44], [88], [72]]}))
    files = FILES[:2] + [str(tmp_path / "r2.json")]
    status, out, _ = run(capsys, "select", "--json", *files)
    assert status == 0
    assert json.loads(out)["aggregate"]["scores"] == ref.TABLE_IV


def test_threshold_and_order_flags(capsys):
    status, out, _ = run(capsys, "select", "--json", "--threshold", "93", *FILES)
    doc = json.loads(out)
    assert [s["identity"] for s in doc["selection"]] == ["Mary"]
    status, out, err = run(capsys, "select", "--threshold", "120", *FILES)
    assert status == 2 and "--threshold" in err
    for bad in ("-5", "nan", "inf"):
        status, out, err = run(capsys, "select", "--threshold", bad, *FILES)
        assert status == 2 and out == ""
        assert err.strip().splitlines() == [f"gazesel select: error: --threshold: expected score points in [0, 100], "
                                            f"got {float(bad)}"]


def test_unknown_option_shows_the_select_usage(capsys):
    with pytest.raises(SystemExit) as info:
        main(["select", "--bogus", *FILES])
    assert info.value.code == 2
    out, err = capsys.readouterr()
    assert out == "" and err.startswith("usage: gazesel select ")
    assert err.strip().splitlines()[-1] == "gazesel select: error: unrecognized arguments: --bogus"


@pytest.mark.parametrize(
    "content, message",
    [
        ("{not json", "not valid JSON"),
        ("[]", "expected a JSON object, got list"),
        ('{"robot": "r", "robots": ["r"], "identities": ["a"]}', "missing key 'scores'"),
        ('{"robot": "r", "robots": ["r"], "identities": ["a"], "scores": [[101]]}', "above the maximum 100"),
        ('{"robot": "r", "robots": ["r"], "identities": ["a", "b"], "scores": [[1]]}',
         "must have one value per identity (2), got 1"),
        ('{"robot": "r", "robots": ["r", "r"], "identities": ["a"], "scores": [[1], [2]]}',
         "'robots' lists 'r' more than once"),
        ('{"robot": "r", "robots": ["r"], "identities": ["a"], "scores": [["x"]]}',
         'scores[0][0] must be a finite number, got "x"'),
        ('{"robot": "r", "robots": ["r"], "identities": ["a"], "scores": [[1]], "extra": 1}', "unknown key(s) 'extra'"),
    ],
)
def test_bad_file_is_one_line_exit_2(tmp_path, capsys, content, message):
    bad = tmp_path / "bad.json"
    bad.write_text(content)
    status, out, err = run(capsys, "select", FILES[0], str(bad))
    assert status == 2
    assert err.count("\n") == 1 and str(bad) in err and message in err
    assert "Traceback" not in err


def test_missing_file_and_duplicate_robot(tmp_path, capsys):
    status, _, err = run(capsys, "select", str(tmp_path / "nope.json"))
    assert status == 2 and "nope.json: cannot read" in err
    status, _, err = run(capsys, "select", FILES[0], FILES[0])
    assert status == 2 and "a second report from robot 'robot_0'" in err


def test_console_script_has_no_traceback(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_bytes(b"\xff\xfe")
    proc = subprocess.run([sys.executable, "-m", "gazesel", "select", str(bad)],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert proc.stderr.strip() == f"gazesel select: error: {bad}: not UTF-8 text"


def test_a_missing_optional_extra_is_one_line_not_a_traceback(monkeypatch, capsys):
    import gazesel.cli.select_cmd as select_cmd

    def needs_an_extra(args):
        raise ImportError("the Zenoh transport needs eclipse-zenoh: pip install 'gazesel[fleet]'")

    monkeypatch.setattr(select_cmd, "run", needs_an_extra)  # register() binds the patched run
    status, out, err = run(capsys, "select", FILES[0])
    assert status == 2
    assert err == "gazesel select: error: the Zenoh transport needs eclipse-zenoh: pip install 'gazesel[fleet]'\n"
