"""The README's Python tour runs and prints what its comments say."""

from __future__ import annotations

import contextlib
import io
import re
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def test_readme_python_tour_runs_and_prints_what_it_says():
    text = README.read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert len(blocks) == 1, "the README has one Python tour"
    out = io.StringIO()
    namespace: dict = {}
    with contextlib.redirect_stdout(out):
        exec(compile(blocks[0], str(README), "exec"), namespace)
    lines = out.getvalue().splitlines()
    assert " ".join(lines[0].split()).startswith("[10. 36.5")  # the comment rounds to [10. 36.6 63.1]
    assert lines[1] == "{'r0': 'Mary'} 88.0"
    assert "[10.  36.6  63.1]" in blocks[0] and "{'r0': 'Mary'} 88.0" in blocks[0]


def test_readme_setup_block_has_exactly_two_commands():
    text = README.read_text()
    block = text.split("<!-- setup -->", 1)[1].split("```sh\n", 1)[1].split("```", 1)[0]
    commands = [line for line in block.splitlines() if line.strip()]
    assert len(commands) == 2
    assert "pip install" in commands[0] and "pytest" in commands[1]


def test_readme_select_output_is_what_the_command_prints(capsys):
    from gazesel.cli import main

    text = README.read_text()
    block = text.split("$ gazesel select examples/paper_table3/*.json\n", 1)[1].split("```", 1)[0]
    shown = block.rstrip("\n").splitlines()
    root = README.parent
    assert main(["select", *(str(root / "examples" / "paper_table3" / f"robot_{k}.json") for k in range(3))]) == 0
    printed = capsys.readouterr().out.splitlines()
    assert len(shown) >= 10 and printed[: len(shown)] == shown  # the README may stop early, never differ


def test_docs_name_only_tests_that_exist():
    """Every ``test_x.py::test_y`` (and bare ``test_y`` after it) in the docs' tables is a real test."""
    docs = README.parent / "docs"
    tests = README.parent / "tests"
    missing, checked = [], 0
    for doc in ("paper-map.md", "conventions.md"):
        for line in (docs / doc).read_text().splitlines():
            for cell in line.split("|"):
                current = None
                for file, func, bare in re.findall(r"(test_\w+\.py)(?:::(\w+))?|`(test_\w+)`", cell):
                    if file:
                        current = file
                        if not (tests / file).is_file():
                            missing.append(f"{doc}: {file}")
                            continue
                    name = func or bare
                    if name and current:
                        checked += 1
                        if f"def {name}(" not in (tests / current).read_text():
                            missing.append(f"{doc}: {current}::{name}")
    assert missing == [] and checked >= 20
