"""The public API's types, checked from the outside: mypy (strict) on a user's script.

tests/typing/user_script.py composes the API as docs/tutorial.md does and must type-check
and run; tests/typing/wrong_script.py holds three mistakes a user could make, and mypy must
report each of them at its line (so the public annotations say something, not ``Any``).
"""

from __future__ import annotations

import importlib.util
import re
import subprocess
import sys
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent / "typing"
pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(importlib.util.find_spec("mypy") is None, reason="mypy is not installed (the dev extra has it)"),
]


def _mypy(script: Path, tmp_path: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "mypy", "--strict", "--follow-imports=silent", "--ignore-missing-imports",
         "--no-error-summary", "--cache-dir", str(tmp_path / "cache"), str(script)],
        capture_output=True, text=True, timeout=600,
    )


def test_a_users_script_type_checks_and_runs(tmp_path):
    r = _mypy(HERE / "user_script.py", tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    run = subprocess.run([sys.executable, str(HERE / "user_script.py")], capture_output=True, text=True,
                         timeout=120, cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    assert [line.split()[0] for line in run.stdout.splitlines()[:3]] == ["paper", "gazesel", "slow"]


def test_a_users_mistakes_are_reported_where_they_are(tmp_path):
    r = _mypy(HERE / "wrong_script.py", tmp_path)
    assert r.returncode == 1
    lines = sorted(int(m.group(1)) for m in re.finditer(r"wrong_script\.py:(\d+): error", r.stdout))
    assert lines == [8, 9, 10], r.stdout
