"""Each example script runs headless, start to end, as a research user would run it."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from fleet_helpers import zenoh_loopback_problem

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
SCRIPTS = sorted(p.name for p in EXAMPLES.glob("*.py"))


def test_every_example_is_a_notebook_as_script():
    assert {"paper_tables.py", "single_robot_loop.py", "fleet_over_zenoh.py", "scenario_study.py"} <= set(SCRIPTS)
    for name in SCRIPTS:
        assert "# %%" in (EXAMPLES / name).read_text(), name


@pytest.mark.parametrize("name", SCRIPTS)
def test_example_runs_headless(name, tmp_path):
    if "zenoh" in name:
        why = zenoh_loopback_problem()
        if why:
            pytest.skip(why)
    env = dict(os.environ, MPLBACKEND="Agg", GAZESEL_EXAMPLE_OUT=str(tmp_path / "out"))
    proc = subprocess.run([sys.executable, str(EXAMPLES / name)], cwd=tmp_path, env=env, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-4000:]
    assert proc.stdout.strip(), "an example should show its results"
    if name == "scenario_study.py":
        # the study says what was expected and how each run ended, in readable numbers
        expected = "expected selection: {'robot_0': 'Ann', 'robot_1': None, 'robot_2': None, 'robot_3': 'Cat'}"
        assert expected in proc.stdout
        assert sum(line.startswith("  seed ") for line in proc.stdout.splitlines()) == 4
        assert "00000000" not in proc.stdout
        assert sorted(p.name for p in (tmp_path / "out").glob("*.png")) == ["study_gazesel.png", "study_summary.png"]
