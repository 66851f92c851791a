"""``gazesel demo``: tables beside the paper's numbers, JSON, PNGs, and one-line errors."""

from __future__ import annotations

import json

import pytest

from gazesel.cli import main
from gazesel.sim.stats import sign_test, wilson_interval


def test_demo_prints_table_ix_and_x_analogues_beside_the_papers_numbers(capsys):
    assert main(["demo", "--trials", "1", "--scenarios", "ad", "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "Table IX analogue" in out and "Table X analogue" in out
    # the paper's own rows: Table IX times of a, Table X success of a and d
    assert "35s" in out and "32s" in out and "5/5" in out and "4/5" in out
    for m in ("paper (sim)", "gazesel (sim)"):
        assert m in out
    assert "first correct" in out and "strict" in out
    # every success rate carries its interval, in the row under it
    lines = out.splitlines()
    start = next(i for i, x in enumerate(lines) if x.startswith("Table X analogue"))
    end = next(i for i, x in enumerate(lines) if x.startswith("* strict"))
    table = lines[start + 2:end]
    rates = [i for i, x in enumerate(table) if "/" in x]
    assert len(rates) == 5  # the paper's robots, two methods, two strict rows
    for i in rates:
        assert table[i + 1].strip().startswith("95% interval")
    assert table[rates[0] + 1].split()[2:] == ["57-100%", "38-96%", "60-98%"]  # Wilson: 5/5, 4/5, 9/10
    assert lines[end + 1].startswith("paired trials (the same scenario and seed, so the same noise)")
    comparison = [x for x in lines if x.startswith("  gazesel vs paper: gazesel alone ")]
    assert len(comparison) == 1 and " of 2 paired trials; p = " in comparison[0]
    steady = [x for x in lines if x.startswith("  no flicker, gazesel vs paper: gazesel alone ")]
    assert len(steady) == 1 and " of 2 paired trials; p = " in steady[0]


def test_demo_json_has_every_run_and_a_summary_per_method(capsys):
    assert main(["demo", "--trials", "2", "--scenarios", "e", "--json", "--no-progress", "--seed", "3"]) == 0
    obj = json.loads(capsys.readouterr().out)
    assert obj["trials"] == 2 and obj["noise"] == "paper" and obj["transport"] == "inproc"
    assert len(obj["runs"]) == 4
    assert {r["method"] for r in obj["runs"]} == {"paper", "gazesel"}
    assert sorted(r["seed"] for r in obj["runs"]) == [3, 3, 4, 4]
    for m in ("paper", "gazesel"):
        s = obj["summary"][m]
        assert s["trials"] == 2
        assert s["successes"] == sum(r["success"] for r in obj["runs"] if r["method"] == m)
        assert s["success_interval"] == list(wilson_interval(s["successes"], 2))
        assert s["scenarios"]["e"]["success_interval"] == s["success_interval"]
    assert obj["paper"]["success"] == {"e": 5}
    # the paired comparison: trials paired by scenario and seed, the exact sign test on the discordant ones
    (c,) = obj["comparisons"]
    ok = {(r["method"], r["scenario"], r["seed"]): r["success"] for r in obj["runs"]}
    g_only = sum(ok["gazesel", "e", s] and not ok["paper", "e", s] for s in (3, 4))
    p_only = sum(ok["paper", "e", s] and not ok["gazesel", "e", s] for s in (3, 4))
    assert (c["a"], c["b"], c["a_only"], c["b_only"]) == ("gazesel", "paper", g_only, p_only)
    assert c["a_only"] + c["b_only"] + c["both"] + c["neither"] == 2
    assert c["p_value"] == sign_test(g_only, p_only)


def test_demo_is_deterministic_for_a_seed(capsys):
    argv = ["demo", "--trials", "1", "--scenarios", "b", "--json", "--no-progress", "--seed", "7",
            "--methods", "gazesel"]
    main(argv)
    a = json.loads(capsys.readouterr().out)["runs"]
    main(argv)
    b = json.loads(capsys.readouterr().out)["runs"]
    assert a == b


def test_demo_writes_a_png_per_scenario_and_a_summary(tmp_path, capsys):
    assert main(["demo", "--trials", "1", "--scenarios", "d", "--no-progress", "--out", str(tmp_path)]) == 0
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == ["scenario_d_gazesel.png", "scenario_d_paper.png", "summary.png"]
    for p in tmp_path.iterdir():
        data = p.read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000
    assert "wrote 3 PNG" in capsys.readouterr().out


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--trials", "0"], "--trials"),
        (["--seed", "-1"], "--seed"),
        (["--scenarios", "ax"], "--scenarios"),
        (["--scenarios", "aa"], "--scenarios"),
        (["--methods", "paper,best"], "--methods"),
    ],
)
def test_demo_rejects_bad_arguments_with_one_line(argv, message, capsys):
    assert main(["demo", "--no-progress"] + argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("gazesel demo: error: ") and message in err
    assert err.count("\n") == 1


def test_demo_choices_are_checked_by_argparse(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["demo", "--noise", "loud"])
    assert exc.value.code == 2
    assert "--noise" in capsys.readouterr().err
