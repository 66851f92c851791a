"""docs/embedding.md runs as written: a robot on a lab's own base, bus and camera.

The page's one ```python block is run as a script in a fresh interpreter (``-W error``), in a
working directory whose ``../shared/data`` is the real data (skipped with the reason when it is
absent), with a time-out; the block asserts what the page says (the person tracked, every report
accepted by the server over the lab's bus, the base stopped at the end). The error line the page
shows for a node without ``assignment`` is checked against the loop's own message.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest
from test_tutorial import _workdir

REPO = Path(__file__).resolve().parents[1]
PAGE = REPO / "docs" / "embedding.md"
DATA = REPO.parent / "shared" / "data"


def _blocks(lang: str) -> list[str]:
    return re.findall(rf"^```{lang}\n(.*?)^```$", PAGE.read_text(), flags=re.S | re.M)


def test_the_page_has_one_program_of_about_a_hundred_lines():
    (code,) = _blocks("python")
    assert len(code.splitlines()) <= 100


@pytest.mark.data
def test_the_program_runs_and_asserts_what_it_says(tmp_path):
    if not (DATA / "face_recognition" / "examples" / "short_hamilton_clip.mp4").is_file():
        pytest.skip(f"the real video is absent: {DATA}/face_recognition/examples (see ../shared/data/SOURCES.md)")
    cwd = _workdir(tmp_path)
    script = cwd / "embedding.py"
    script.write_text(_blocks("python")[0])
    proc = subprocess.run([sys.executable, "-W", "error", str(script)], cwd=cwd, capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-5000:]
    assert "tracked: {'Lin-Manuel Miranda'}" in proc.stdout


def test_the_error_it_shows_is_the_loops_own():
    from gazesel.robot import ReportingNode, check_port

    class LabNode:
        robot = "robot_0"

        def report(self, *args, **kwargs):
            return None

        def poll(self, timeout=0.0):
            return ()

    (shown,) = _blocks("text")
    with pytest.raises(TypeError) as err:
        check_port(LabNode(), ReportingNode, "node")
    assert shown.strip() == f"TypeError: {err.value}"
