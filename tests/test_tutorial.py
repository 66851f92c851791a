"""docs/tutorial.md runs as written and shows what it says.

Every ```python block of the tutorial is run, as a newcomer would run the page: the blocks of a
section (and those of the sections it builds on, in the page's order) in one namespace, as one
script in a fresh interpreter (``-W error``), in a temporary working directory whose
``../shared/data`` is the real data, with a time-out. The blocks assert their own claims (the
selection, where the robots stopped, who was recognised), so a drift of the API or of the
behaviour fails here. The ```sh commands of the tutorial are run too, in the same directory,
after the blocks that write the files they use.

Section 1 needs ``../shared/data`` (skipped with the reason when absent); section 3 opens Zenoh
sessions on 127.0.0.1 (skipped with the reason when Zenoh cannot open a loopback session).
"""

from __future__ import annotations

import json
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from fleet_helpers import zenoh_loopback_problem

REPO = Path(__file__).resolve().parents[1]
TUTORIAL = REPO / "docs" / "tutorial.md"
TIMEOUT = 180.0  # seconds per script: a bound on a stall, far above the few seconds a section takes


def _sections() -> dict[int, dict[str, list[str]]]:
    """``{n: {"python": [blocks], "sh": [command lines]}}`` for each ``## n. ...`` section."""
    out: dict[int, dict[str, list[str]]] = {}
    for part in re.split(r"^## ", TUTORIAL.read_text(), flags=re.M)[1:]:
        m = re.match(r"(\d+)\. ", part)
        assert m, f"a tutorial section heading should start with its number: {part.splitlines()[0]!r}"
        blocks = re.findall(r"^```(\w+)\n(.*?)^```$", part, flags=re.S | re.M)
        out[int(m.group(1))] = {
            "python": [code for lang, code in blocks if lang == "python"],
            "sh": [line for lang, code in blocks if lang == "sh" for line in code.splitlines() if line.strip()],
        }
    return out


def _workdir(tmp_path: Path) -> Path:
    """``tmp_path/work``, with ``tmp_path/shared/data`` the real data (when it exists), so the
    tutorial's ``../shared/data`` resolves as it does from the repository root."""
    work = tmp_path / "work"
    work.mkdir()
    data = REPO.parent / "shared" / "data"
    if data.is_dir():
        (tmp_path / "shared").mkdir()
        (tmp_path / "shared" / "data").symlink_to(data)
    return work


def _run(sections: tuple[int, ...], cwd: Path) -> str:
    """Run the python blocks of ``sections`` (in that order) as one script; returns its output."""
    found = _sections()
    code = "\n".join(block for n in sections for block in found[n]["python"])
    script = cwd / "tutorial_sections.py"
    script.write_text(code)
    proc = subprocess.run([sys.executable, "-W", "error", str(script)], cwd=cwd, capture_output=True, text=True,
                          timeout=TIMEOUT)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-5000:]
    return proc.stdout


def test_the_tutorial_has_four_sections_each_with_one_program():
    found = _sections()
    assert sorted(found) == [1, 2, 3, 4]
    assert [len(found[n]["python"]) for n in (1, 2, 3, 4)] == [1, 1, 1, 1]  # every block is run below
    assert all(not found[n]["sh"] for n in (1, 2, 3)) and found[4]["sh"]
    assert all(line.startswith("gazesel ") for line in found[4]["sh"])
    total = len(re.findall(r"^```python$", TUTORIAL.read_text(), flags=re.M))
    assert total == 4, "a python block outside the numbered sections would not be run"


@pytest.mark.data
@pytest.mark.slow
def test_section_1_one_robot_on_a_video_file(tmp_path, shared_data):
    out = _run((1,), _workdir(tmp_path))
    assert "Lin-Manuel Miranda, confirmed=True" in out
    assert "Alex Lacamoire" not in out.split("scores")[0]  # named in the scores line only (not tracked: -1)


@pytest.mark.slow
def test_sections_2_and_4_in_process_fleet_and_a_method_file(tmp_path):
    from gazesel.methods import load_method

    work = _workdir(tmp_path)
    out = _run((2, 4), work)
    assert "selection: {'robot_0': 'Mary', 'robot_1': 'Andy', 'robot_2': 'Bill'}" in out
    variant = load_method(work / "variant.json")
    for line in _sections()[4]["sh"]:
        args = shlex.split(line)[1:]
        proc = subprocess.run([sys.executable, "-m", "gazesel", *args], cwd=work, capture_output=True, text=True,
                              timeout=TIMEOUT)
        assert proc.returncode == 0, line + "\n" + proc.stdout[-2000:] + proc.stderr[-3000:]
        if "--print-method" in args:
            assert json.loads(proc.stdout) == variant.to_dict(), line
        else:  # gazesel demo: both methods compared on the same trials
            assert re.search(rf"^\s*{variant.name}\b", proc.stdout, flags=re.M), proc.stdout[-2000:]
            assert re.search(r"^\s*gazesel\b", proc.stdout, flags=re.M), proc.stdout[-2000:]


@pytest.mark.network
def test_section_3_the_same_fleet_over_zenoh(tmp_path):
    why = zenoh_loopback_problem()
    if why:
        pytest.skip(why)
    out = _run((2, 3), _workdir(tmp_path))
    assert "selection over Zenoh: {'robot_0': 'Mary', 'robot_1': 'Andy', 'robot_2': 'Bill'}" in out
