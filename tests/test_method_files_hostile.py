"""Hostile method files (issue 28, rows 1-7): one bounded reader per format (JSON, TOML), one
range per configuration field (checked by the constructors, by file loading and by the flags),
values cut in messages; every fault is one line naming the file and the field, exit 2."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gazesel._json import MAX_DEPTH, parse_json, parse_toml
from gazesel._validate import field_range
from gazesel.hw.approach import ApproachConfig
from gazesel.methods import GAZESEL, MAX_METHOD_BYTES, Method, load_method
from gazesel.robot.reporter import ReportingConfig
from gazesel.tracking import FaceTracker, SmoothingConfig, TrackerConfig
from gazesel.vision.pipeline import PerceptionConfig
from gazesel.vision.runtime import MAX_WORKERS, PerceptionRuntime

COMMANDS = ["serve", "robot", "track", "demo"]


def _cli(command: str, method: Path) -> subprocess.CompletedProcess[str]:
    flag = "--methods" if command == "demo" else "--method"
    return subprocess.run([sys.executable, "-m", "gazesel", command, "--print-method", flag, str(method)],
                          capture_output=True, text=True, timeout=120)


def _one_line_exit_2(r: subprocess.CompletedProcess[str], *needles: str) -> str:
    assert r.returncode == 2 and r.stdout == "", (r.returncode, r.stdout[:300], r.stderr[:2000])
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr[:2000]
    for needle in needles:
        assert needle in lines[0], lines[0]
    assert len(lines[0]) < 1000, len(lines[0])
    return lines[0]


def _refused(path: Path, *needles: str) -> str:
    with pytest.raises(ValueError) as exc:
        load_method(path)
    message = str(exc.value)
    assert "\n" not in message and str(path) in message and len(message) < 1000, message[:2000]
    for needle in needles:
        assert needle in message, message
    return message


# ---------------------------------------------------------------------------- row 1


def test_a_400_digit_integer_in_a_toml_float_field_is_one_line_naming_file_field_and_value(tmp_path):
    p = tmp_path / "big.toml"
    p.write_text("[tracker]\nsearch_scale = " + "1" * 400 + "\n")
    _refused(p, "tracker.search_scale", "400 digits")
    for command in COMMANDS:
        _one_line_exit_2(_cli(command, p), str(p), "tracker.search_scale", "400 digits")


def test_a_huge_integer_given_to_a_float_field_from_a_dict_is_refused_naming_it():
    # the reader caps digits; the loader itself also never lets float() overflow
    for part, key in (("tracker", "search_scale"), ("server", "threshold"), ("smoothing", "dt")):
        with pytest.raises(ValueError, match=f"m: {part}.{key}: expected .*, got an integer of about 401 digits"):
            Method.from_dict({part: {key: 10**400}}, "m")


# ---------------------------------------------------------------------------- rows 2 and 3


@pytest.mark.parametrize("levels", [30_000, 100_000])
@pytest.mark.parametrize("make", [
    lambda n: "[tracker]\nx = " + "[" * n + "]" * n + "\n",
    lambda n: "[tracker]\nx = " + "{a = " * (n // 4) + "1" + "}" * (n // 4) + "\n",
    lambda n: "[tracker]\n" + ".".join(["a"] * (n // 10)) + " = 1\n",
    lambda n: "[" + ".".join(["a"] * (n // 10)) + "]\n",
    lambda n: "x = [" + "{a = [" * (n // 8) + "]}" * (n // 8) + "]\n",
], ids=["arrays", "inline-tables", "dotted-keys", "header", "mixed"])
def test_deep_toml_is_refused_at_the_json_bound_in_one_line(tmp_path, make, levels):
    text = make(levels)
    deep = f"^t: tables, arrays or dotted keys nested more than {MAX_DEPTH} levels deep$"
    with pytest.raises(ValueError, match=deep):
        parse_toml(text, "t")  # the reader itself, whatever the size
    p = tmp_path / "deep.toml"
    p.write_text(text)
    if p.stat().st_size <= MAX_METHOD_BYTES:
        _refused(p, f"nested more than {MAX_DEPTH} levels deep")
        if make(10).startswith("[tracker]\nx = ["):
            _one_line_exit_2(_cli("serve", p), str(p), "nested")


def test_toml_and_json_have_the_same_depth_bound():
    for k in (MAX_DEPTH - 1, MAX_DEPTH):  # k arrays inside the root table: k + 1 levels
        toml_ok = json_ok = True
        try:
            parse_toml("a = " + "[" * k + "]" * k + "\n", "t")
        except ValueError:
            toml_ok = False
        try:
            parse_json('{"a": ' + "[" * k + "]" * k + "}", "j")
        except ValueError:
            json_ok = False
        assert toml_ok == json_ok == (k + 1 <= MAX_DEPTH), k
    # dotted keys and table headers count as levels too: a.b.c = 1 is 3 tables deep
    parse_toml(".".join(["a"] * (MAX_DEPTH - 1)) + " = 1\n", "t")
    with pytest.raises(ValueError, match="nested"):
        parse_toml(".".join(["a"] * (MAX_DEPTH + 1)) + " = 1\n", "t")
    parse_toml("[" + ".".join(["a"] * (MAX_DEPTH - 1)) + "]\nx = 1\n", "t")
    with pytest.raises(ValueError, match="nested"):
        parse_toml("[" + ".".join(["a"] * (MAX_DEPTH + 1)) + "]\nx = 1\n", "t")


def test_brackets_and_dots_inside_toml_strings_and_comments_are_not_nesting():
    deep = "[" * 200 + "{" * 200 + "." * 200
    doc = (f'name = "{deep}"\nb = \'{deep}\'\nc = """{deep}\n{deep}\\""" """\nd = \'\'\'{deep}\n\'\'\'\'\'\n'
           f'# {deep}\n"{deep}" = 1\ne = """x""""\n')
    obj = parse_toml(doc, "t")
    assert obj["name"] == deep and obj["c"].endswith('" ') and obj["d"].endswith("''") and obj["e"] == 'x"'


def test_the_quadratic_dotted_key_file_is_refused_at_once_in_bounded_memory(tmp_path):
    """20,000 dotted-key segments in 40 KB: tomllib took 23 s and 2.3 GB; now a scan refuses
    it before parsing (here under a memory limit, in a child)."""
    p = tmp_path / "dots.toml"
    p.write_text(".".join(["a"] * 20_000) + " = 1\n")
    assert p.stat().st_size < 41_000
    t0 = time.perf_counter()
    assert _in_child(p) == "refused"
    assert time.perf_counter() - t0 < 5.0
    _refused(p, "nested")
    _one_line_exit_2(_cli("track", p), str(p), "nested")


def test_a_method_file_over_the_size_bound_is_refused_unread(tmp_path):
    p = tmp_path / "big.toml"
    p.write_text("x = 1\n" * (MAX_METHOD_BYTES // 6 + 1))
    _refused(p, f"larger than {MAX_METHOD_BYTES} bytes")


# ---------------------------------------------------------------------------- row 4


@pytest.mark.parametrize("base", ["[]", "{}", "1", "null"])
def test_a_base_that_is_not_a_name_is_one_line_naming_base_in_every_command(tmp_path, base):
    p = tmp_path / "b.json"
    p.write_text(f'{{"base": {base}}}')
    _refused(p, "base: expected one of ['gazesel', 'paper']")
    commands = COMMANDS if base in ("[]", "{}") else ["track"]
    for command in commands:
        _one_line_exit_2(_cli(command, p), str(p), "base")
    t = tmp_path / "b.toml"
    t.write_text("base = []\n" if base == "[]" else "[base]\n")
    if base in ("[]", "{}"):
        _refused(t, "base: expected one of")


# ---------------------------------------------------------------------------- row 5


@pytest.mark.parametrize("part, key, value", [
    ("tracker", "window", 2**63),
    ("tracker", "search_scale", 1e308),
    ("tracker", "identity_hysteresis", 1e308),
    *[("smoothing", f.name, 1e308) for f in dataclasses.fields(SmoothingConfig)],
    ("perception", "refit_check_scale", 1e308),
    ("perception", "roi_face_px", 1e308),
    ("reporting", "pose_average", 1e308),
    ("approach", "max_v", 1e308),
])
def test_values_that_used_to_crash_the_run_are_refused_at_load(tmp_path, part, key, value):
    p = tmp_path / "m.toml"
    p.write_text(f"[{part}]\n{key} = {value!r}\n")
    _refused(p, f"{part}.{key}: expected ")
    if key in ("window", "position_std", "dt", "refit_check_scale"):
        _one_line_exit_2(_cli("track", p), str(p), f"{part}.{key}")


def test_each_range_is_checked_by_the_constructor_too():
    with pytest.raises(ValueError, match=r"position_std: expected a number of metres in \[1e-06, 1000\], got 1e\+300"):
        SmoothingConfig(position_std=1e300)
    with pytest.raises(ValueError, match="window"):
        TrackerConfig(window=2**63)
    with pytest.raises(ValueError, match="refit_check_scale"):
        PerceptionConfig(refit_check_scale=1e308)
    with pytest.raises(ValueError, match="jump_frames"):
        ReportingConfig(jump_frames=2**63)
    with pytest.raises(ValueError, match="ApproachConfig.engage_hold"):
        ApproachConfig(engage_hold=1e308)


def test_a_tracker_at_the_top_of_every_smoothing_range_keeps_finite_poses():
    """The ranges are chosen so a run at their ends completes with finite numbers."""
    top = SmoothingConfig(**{f.name: field_range(SmoothingConfig, f.name).high
                             for f in dataclasses.fields(SmoothingConfig)})
    low = SmoothingConfig(**{f.name: max(field_range(SmoothingConfig, f.name).low, 1e-6)
                             for f in dataclasses.fields(SmoothingConfig)})
    for config in (top, low):
        tracker = FaceTracker(["a"], TrackerConfig(window=10_000, confirm_after=1), smoothing=config)
        box = np.array([[10.0, 10.0, 50.0, 50.0]])
        for k in range(30):
            u = tracker.update(box, poses=[[1e3 * (k % 3), -1e3, 3.0]], thetas=[0.5 * (k % 2)])
            for t in u.tracks:
                assert t.pose is not None and np.isfinite(t.pose).all() and t.theta is not None
                assert math.isfinite(t.theta)


# ---------------------------------------------------------------------------- row 6


def test_workers_has_one_bound_for_the_runtime_and_the_flag_and_no_place_in_a_method_file(tmp_path):
    assert field_range(PerceptionRuntime, "workers").high == MAX_WORKERS == 16
    PerceptionRuntime(workers=MAX_WORKERS)
    with pytest.raises(ValueError, match=r"workers: expected an integer in \[0, 16\], got 1000"):
        PerceptionRuntime(workers=1000)
    with pytest.raises(ValueError, match=r"file_wait: expected"):
        PerceptionRuntime(file_wait=1e308)
    p = tmp_path / "w.json"
    p.write_text('{"perception": {"workers": 2}}')  # how a perception runs is not part of a method
    _refused(p, "perception.workers: not a perception field: workers, worker_start, worker_nice, file_wait are "
                "process details of gazesel.vision.PerceptionRuntime")
    for command in ("track", "robot"):
        _one_line_exit_2(_cli(command, p), str(p), "perception.workers: not a perception field")
        r = subprocess.run([sys.executable, "-m", "gazesel", command, "--print-method", "--workers", "1000"],
                           capture_output=True, text=True, timeout=120)
        _one_line_exit_2(r, "--workers: expected an integer in [0, 16], got 1000")


# ---------------------------------------------------------------------------- row 7


@pytest.mark.parametrize("doc", [
    {"perception": {"identity_mode": "x" * 60_000}},
    {"perception": {"follow": "x" * 60_000}},
    {"server": {"order": "x" * 60_000}},
    {"tracker": {"window": "x" * 60_000}},
    {"tracker": {"window": ["x"] * 10_000}},
    {"base": "x" * 60_000},
    {"name": "x" * 60_000},
    {"x" * 60_000: 1},
    {"tracker": {"x" * 60_000: 1}},
])
def test_long_values_are_cut_in_the_error_line(tmp_path, doc):
    p = tmp_path / "long.json"
    p.write_text(json.dumps(doc))
    assert p.stat().st_size <= MAX_METHOD_BYTES
    message = _refused(p)
    assert "x" * 100 not in message, message
    t = tmp_path / "long.toml"
    t.write_text(f"[perception]\nidentity_mode = \"{'y' * 60_000}\"\n")
    assert "y" * 100 not in _refused(t, "perception.identity_mode")


def test_a_900_kb_string_value_is_one_short_line(tmp_path):
    p = tmp_path / "huge.json"
    p.write_text(json.dumps({"perception": {"identity_mode": "x" * 900_000}}))
    r = _cli("track", p)
    assert "x" * 100 not in _one_line_exit_2(r, str(p))


# ---------------------------------------------------------------------------- also


def test_a_json_error_says_at_once():
    for text in ('"abc', '"a\x01"'):
        with pytest.raises(ValueError) as exc:
            parse_json(text, "src")
        assert "at at" not in str(exc.value) and "at line 1 column" in str(exc.value), str(exc.value)


def test_fields_are_typed_from_the_type_hints(tmp_path):
    m = Method.from_dict({"perception": {"roi_face_px": "none", "reverify_jump": None, "detect_every": 3},
                          "approach": {"switch_hold": "none"}, "reporting": {"max_jump": "inf"}})
    assert m.perception.roi_face_px is None and m.perception.reverify_jump is None
    assert m.approach.switch_hold is None and m.reporting.max_jump == math.inf
    for doc, fault in (({"perception": {"reverify_disputed": 1}}, "reverify_disputed: expected true or false, got 1"),
                       ({"perception": {"identity_mode": 1}}, "perception.identity_mode: expected a string, got 1"),
                       ({"perception": {"roi_scale": "1.5"}}, "perception.roi_scale: expected a number"),
                       ({"perception": {"detect_every": 2.0}}, "perception.detect_every: expected an integer, got 2.0"),
                       ({"tracker": {"window": None}}, "tracker.window: expected an integer, got null"),
                       ({"smoothing": 0}, "smoothing: expected an object")):
        with pytest.raises(ValueError) as exc:
            Method.from_dict(doc, "m")
        assert fault in str(exc.value), str(exc.value)


# ---------------------------------------------------------------------------- fuzz

_KEYS = [f"{part}.{f.name}" for part in ("perception", "tracker", "smoothing", "reporting", "server", "approach")
         for f in dataclasses.fields(getattr(GAZESEL, part))]
_FRAGMENTS = ["[", "]", "{", "}", "[[", "]]", ".", ",", "=", " = ", "\n", "#", '"', "'", '"""', "'''", "\\",
              "a", "tracker", "perception", "smoothing", "window", "base", "name", "paper", "gazesel", "none",
              "inf", "true", "1", "1" * 45, "0x" + "f" * 50, "1e308", "-1", "0.5", "1_000", ":", " ", "null"]


def _documents() -> st.SearchStrategy[tuple[str, str]]:
    fragments = st.lists(st.one_of(st.sampled_from(_FRAGMENTS), st.sampled_from(_KEYS), st.text(max_size=4)),
                         max_size=60).map("".join)
    repeated = st.tuples(st.sampled_from(_FRAGMENTS + _KEYS), st.integers(0, 30_000)).map(lambda t: t[0] * t[1])
    value = st.one_of(st.integers(-10**50, 10**50), st.floats(), st.text(max_size=5), st.booleans(), st.none(),
                      st.sampled_from(["inf", "none", "paper"]))
    structured = st.fixed_dictionaries({}, optional={
        "base": value, "name": value,
        **{part: st.one_of(value, st.dictionaries(st.sampled_from([k.split(".")[1] for k in _KEYS]), value,
                                                  max_size=4))
           for part in ("perception", "tracker", "smoothing", "reporting", "server", "approach")}})
    toml_text = st.one_of(fragments, repeated, st.tuples(fragments, repeated, fragments).map("".join))
    json_text = st.one_of(fragments, repeated, structured.map(lambda d: json.dumps(d)))
    return st.one_of(st.tuples(st.just(".toml"), toml_text), st.tuples(st.just(".json"), json_text))


def _vm_size() -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmSize:"):
            return int(line.split()[1]) * 1024
    return 0


def _in_child(path: Path, seconds: float = 20.0) -> str:
    """``load_method(path)`` in a forked child with 1 GiB more address space than this process
    and ``seconds`` of CPU: ``"method"``, ``"refused"`` (ValueError, FileNotFoundError) or a
    description of anything else (another exception, a crash, a time-out)."""
    limit = _vm_size() + (1 << 30)
    read, write = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: report one word and leave without running pytest's cleanup
        os.close(read)
        outcome = "?"
        try:
            resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
            resource.setrlimit(resource.RLIMIT_CPU, (int(seconds), int(seconds) + 1))
            outcome = "method" if isinstance(load_method(path), Method) else "not a Method"
        except (ValueError, FileNotFoundError) as exc:
            outcome = "refused" if "\n" not in str(exc) and len(str(exc)) < 1000 else f"long message {str(exc)[:200]}"
        except BaseException as exc:  # noqa: BLE001  # any other outcome is the failure being looked for
            outcome = f"{type(exc).__name__}: {str(exc)[:200]}"
        os.write(write, outcome.encode())
        os._exit(0)
    os.close(write)
    deadline = time.monotonic() + seconds + 5
    while time.monotonic() < deadline:
        done, status = os.waitpid(pid, os.WNOHANG)
        if done:
            break
        time.sleep(0.002)
    else:
        os.kill(pid, 9)
        os.waitpid(pid, 0)
        os.close(read)
        return "timed out"
    with os.fdopen(read, "rb") as fh:
        got = fh.read().decode()
    return got or f"died (status {status})"


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(doc=_documents())
def test_fuzz_method_files_are_a_method_or_one_clean_line(tmp_path_factory, doc):
    suffix, text = doc
    p = tmp_path_factory.mktemp("fuzz") / f"m{suffix}"
    p.write_text(text, encoding="utf-8", errors="replace")
    t0 = time.perf_counter()
    outcome = _in_child(p)
    assert outcome in ("method", "refused"), (outcome, text[:300])
    assert time.perf_counter() - t0 < 10.0, text[:300]
