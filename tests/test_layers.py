"""The layers of docs/architecture.md: no module imports a layer above its own.

Read from the source (every ``import`` and ``from ... import`` in gazesel/, lazy ones
inside functions included), so a new upward import fails here before it ships.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "gazesel"

# bottom to top, as in docs/architecture.md; a module may import its own layer and those below
LAYERS = {
    "geometry": 0, "scoring": 0, "assign": 0, "_validate": 0, "_json": 0, "_zenoh": 0,
    "ros2": 1,
    "vision": 2, "tracking": 2,
    "hw": 3,
    "fleet": 4,
    "robot": 5,
    "methods": 6,
    "sim": 7,
    "viz": 8,
    "cli": 9, "__main__": 9,
}


def _imports(path: Path) -> list[tuple[int, str]]:
    """``(line, top-level gazesel module)`` of every import of another gazesel module."""
    rel = path.relative_to(PACKAGE).parts
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.level:
            here = list(rel[:-1])
            base = here[: len(here) - (node.level - 1)]
            target = base + (node.module.split(".") if node.module else [])
            if target:
                out.append((node.lineno, target[0]))
            else:  # "from .. import x": x are top-level modules
                out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else [node.module or ""]
            out += [(node.lineno, n.split(".")[1]) for n in names if n.startswith("gazesel.")]
    return out


def _modules() -> list[Path]:
    return sorted(p for p in PACKAGE.rglob("*.py") if p.relative_to(PACKAGE).parts[0] != "__init__.py")


def test_every_top_level_module_has_a_layer():
    tops = {p.relative_to(PACKAGE).parts[0].removesuffix(".py") for p in _modules()}
    assert tops - set(LAYERS) == set(), "a new top-level module: give it a layer here and in docs/architecture.md"


@pytest.mark.parametrize("path", _modules(), ids=lambda p: str(p.relative_to(PACKAGE)))
def test_no_module_imports_a_layer_above_its_own(path):
    own = LAYERS[path.relative_to(PACKAGE).parts[0].removesuffix(".py")]
    upward = [(line, top) for line, top in _imports(path) if top in LAYERS and LAYERS[top] > own]
    assert not upward, f"{path.relative_to(PACKAGE)} imports a higher layer: {upward}"


def _module_name(path: Path) -> str:
    rel = path.relative_to(PACKAGE.parent).with_suffix("")
    parts = list(rel.parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _graph() -> dict[str, set[str]]:
    """Module -> the gazesel modules it imports (every import, lazy ones too)."""
    names = {_module_name(p) for p in PACKAGE.rglob("*.py")}
    graph: dict[str, set[str]] = {}
    for p in PACKAGE.rglob("*.py"):
        mod = _module_name(p)
        pkg = mod if p.name == "__init__.py" else mod.rsplit(".", 1)[0]
        deps: set[str] = set()
        for node in ast.walk(ast.parse(p.read_text())):
            if isinstance(node, ast.ImportFrom):
                if node.level:
                    base = pkg.split(".")
                    base = base[: len(base) - (node.level - 1)]
                    target = ".".join(base + ([node.module] if node.module else []))
                else:
                    target = node.module or ""
                cands = [target] + [f"{target}.{a.name}" for a in node.names]
            elif isinstance(node, ast.Import):
                cands = [a.name for a in node.names]
            else:
                continue
            deps.update(c for c in cands if c in names and c != mod)
        graph[mod] = deps
    return graph


def test_no_import_cycle_between_modules():
    """A cycle of plain modules (a package's ``__init__`` re-exporting its own modules aside)."""
    graph = _graph()
    packages = {m for m in graph if (PACKAGE.parent / m.replace(".", "/") / "__init__.py").exists()}
    state: dict[str, int] = {}
    cycles = []

    def visit(m: str, stack: list[str]) -> None:
        state[m] = 1
        for d in sorted(graph.get(m, ())):
            if d in packages:
                continue
            if state.get(d) == 1:
                cycles.append(stack[stack.index(d):] + [d] if d in stack else [m, d])
            elif d not in state:
                visit(d, stack + [d])
        state[m] = 2

    for m in sorted(graph):
        if m not in state and m not in packages:
            visit(m, [m])
    assert not cycles, cycles


MAX_FUNCTION_LINES = 120


def _functions(path: Path) -> list[tuple[str, int]]:
    """``(qualified name, lines)`` of every function and method in ``path``."""
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            out.append((node.name, (node.end_lineno or node.lineno) - node.lineno + 1))
    return out


def test_no_function_is_longer_than_120_lines():
    """Long functions hide several steps in one; each step belongs in a function of its own."""
    long = [(str(p.relative_to(PACKAGE)), name, n) for p in PACKAGE.rglob("*.py") for name, n in _functions(p)
            if n > MAX_FUNCTION_LINES]
    assert not long, long


def test_the_length_check_can_fail(tmp_path):
    body = "\n".join(f"    x{i} = {i}" for i in range(MAX_FUNCTION_LINES))
    f = tmp_path / "long.py"
    f.write_text(f"def f():\n{body}\n")
    assert _functions(f) == [("f", MAX_FUNCTION_LINES + 1)]


def test_the_command_line_builds_no_robot_loop_by_hand():
    """``gazesel robot`` composes its robot as everyone does (``Method.build_robot_loop``)."""
    calls = [(str(p.relative_to(PACKAGE)), node.lineno) for p in (PACKAGE / "cli").rglob("*.py")
             for node in ast.walk(ast.parse(p.read_text()))
             if isinstance(node, ast.Call)
             and getattr(node.func, "id", getattr(node.func, "attr", None)) == "RobotLoop"]
    assert not calls, calls
