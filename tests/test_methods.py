"""gazesel.methods: one Method of per-layer configs, the two presets, files, the CLI's --method."""

from __future__ import annotations

import dataclasses
import json
import math
import re
import subprocess
import sys

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gazesel.cli import main
from gazesel.fleet.server import SelectionServer, ServerConfig
from gazesel.hw.approach import ApproachConfig, ApproachController
from gazesel.methods import GAZESEL, PAPER, PRESETS, Method, load_method, resolve_method
from gazesel.robot.reporter import ReportingConfig, ScoreReporter
from gazesel.tracking import FaceTracker, KalmanFilterFactory, SmoothingConfig, TrackerConfig
from gazesel.vision.pipeline import PerceptionConfig


def test_gazesel_is_every_configs_defaults():
    assert Method() == GAZESEL and GAZESEL.name == "gazesel"
    assert GAZESEL.perception == PerceptionConfig() and GAZESEL.tracker == TrackerConfig()
    assert GAZESEL.smoothing == SmoothingConfig() and GAZESEL.reporting == ReportingConfig()
    assert GAZESEL.server == ServerConfig() and GAZESEL.approach == ApproachConfig()


def test_library_objects_built_without_a_method_behave_as_gazesel():
    assert FaceTracker(["a"]).config == GAZESEL.tracker
    factory = FaceTracker(["a"]).filter_factory
    assert isinstance(factory, KalmanFilterFactory) and factory.config == GAZESEL.smoothing
    assert ScoreReporter(["a"]).config == GAZESEL.reporting
    assert ApproachController().config == GAZESEL.approach
    s = SelectionServer("f")
    assert (s.order, s.threshold, s.hysteresis) == (GAZESEL.server.order, GAZESEL.server.threshold,
                                                   GAZESEL.server.hysteresis)


def test_paper_preset_holds_the_papers_numbers():
    """Section III: detection and embedding every frame, windows of 5, effective after 5,
    removed after 3, twice the face size, no smoothing, 80 points, solve then reject, stop at
    35 cm within 10 degrees, nothing beyond the paper."""
    p = PAPER
    assert (p.perception.detect_every, p.perception.reverify_every, p.perception.reverify_jump) == (1, 1, None)
    t = p.tracker
    assert (t.window, t.confirm_after, t.remove_after, t.search_scale) == (5, 5, 3, 2.0)
    assert (t.max_size_ratio, t.min_identity_confidence, t.identity_hysteresis, t.ego_motion) == (
        math.inf, 0.0, 0.0, False)
    assert p.smoothing is None
    r = p.reporting
    assert (r.hold_missed, r.max_jump, r.pose_average) == (False, math.inf, 0.0)
    assert (p.server.order, p.server.threshold, p.server.hysteresis) == ("paper", 80.0, 0.0)
    a = p.approach
    assert (a.stop_distance, a.center_tolerance, a.search_tolerance) == (0.35, math.radians(10), math.radians(10))
    assert (a.return_home, a.engage_hold, a.switch_hold, a.engage_margin) == (False, 0.0, None, 0.0)
    assert PRESETS == {"paper": PAPER, "gazesel": GAZESEL}


@pytest.mark.parametrize("method", [PAPER, GAZESEL], ids=lambda m: m.name)
def test_to_dict_is_strict_json_and_round_trips(method):
    text = json.dumps(method.to_dict(), allow_nan=False)  # "inf" is a string: strict JSON
    assert Method.from_dict(json.loads(text)) == method
    assert set(method.to_dict()) == {"name", "perception", "tracker", "smoothing", "reporting", "server", "approach"}


def test_load_method_json_and_toml(tmp_path):
    j = tmp_path / "v.json"
    j.write_text(json.dumps({"name": "paper+hyst", "base": "paper", "server": {"hysteresis": 10}}))
    m = load_method(j)
    assert m == PAPER.replace(name="paper+hyst", server=ServerConfig(order="paper", hysteresis=10.0, decision="score"))
    t = tmp_path / "v.toml"
    t.write_text('name = "slow"\n[tracker]\nwindow = 9\nmax_size_ratio = "inf"\n[smoothing]\nangle_std = 0.1\n'
                 '[approach]\nswitch_hold = "none"\n')
    m = load_method(t)
    assert m.name == "slow" and m.tracker == dataclasses.replace(TrackerConfig(), window=9, max_size_ratio=math.inf)
    assert m.smoothing == SmoothingConfig(angle_std=0.1) and m.approach.switch_hold is None
    assert m.server == GAZESEL.server  # the rest is gazesel's
    off = tmp_path / "off.json"
    off.write_text('{"name": "raw", "smoothing": null}')
    assert load_method(off).smoothing is None
    assert resolve_method(str(j)) == load_method(j) and resolve_method("paper") is PAPER
    saved = PAPER.replace(name="saved").save(tmp_path / "saved.json")
    assert load_method(saved) == PAPER.replace(name="saved")


@pytest.mark.parametrize("doc, fault", [
    ('[1, 2]', "expected an object"),
    ('{"trackr": {}}', "unknown key(s) ['trackr']"),
    ('{"tracker": {"windw": 5}}', "tracker: unknown field(s) ['windw']"),
    ('{"tracker": {"window": 5.5}}', "tracker.window: expected an integer, got 5.5"),
    ('{"tracker": {"window": true}}', "tracker.window: expected an integer, got True"),
    ('{"tracker": {"window": 0}}', "tracker.window: expected an integer in [1, 10000], got 0"),
    ('{"tracker": {"ego_motion": 1}}', "tracker.ego_motion: expected true or false"),
    ('{"server": {"order": "best"}}', "order: expected one of"),
    ('{"server": {"threshold": "high"}}', "server.threshold: expected a number"),
    ('{"server": null}', "server: expected an object of ServerConfig fields, got null"),
    ('{"base": "mine"}', "base: expected one of ['gazesel', 'paper']"),
    ('{"name": ""}', "name: expected a printable name"),
    ('{"approach": {"stop_distance": -1}}', "stop_distance"),
    ('{"tracker": {"window": 1' + "0" * 60 + '}}', "digits"),
    ('{"tracker": [' * 100 + ']' * 100 + '}', "nested"),
])
def test_bad_method_files_are_refused_naming_file_and_field(tmp_path, doc, fault):
    p = tmp_path / "bad.json"
    p.write_text(doc)
    with pytest.raises(ValueError) as exc:
        load_method(p)
    assert str(p) in str(exc.value) and fault in str(exc.value)


def test_missing_or_unparsable_files(tmp_path):
    with pytest.raises(FileNotFoundError):
        load_method(tmp_path / "nope.json")
    bad = tmp_path / "bad.toml"
    bad.write_text("[tracker\n")
    with pytest.raises(ValueError, match="not a TOML document"):
        load_method(bad)
    with pytest.raises(ValueError, match="expected gazesel or paper or a method file"):
        resolve_method("papr")


@settings(max_examples=40, deadline=None)
@given(window=st.integers(1, 60), remove=st.integers(1, 60), hyst=st.floats(0, 100), thr=st.floats(0, 100),
       order=st.sampled_from(["mask", "paper"]), pos=st.floats(1e-3, 1.0),
       jump=st.one_of(st.just(math.inf), st.floats(0.01, 5)),
       hold=st.one_of(st.none(), st.floats(0, 30)), base=st.sampled_from([PAPER, GAZESEL]))
def test_every_variant_round_trips_through_json(window, remove, hyst, thr, order, pos, jump, hold, base):
    m = base.replace(name="v", tracker=dataclasses.replace(base.tracker, window=window, remove_after=remove),
                     server=ServerConfig(order=order, threshold=thr, hysteresis=hyst),
                     smoothing=SmoothingConfig(position_std=pos),
                     reporting=dataclasses.replace(base.reporting, max_jump=jump),
                     approach=dataclasses.replace(base.approach, switch_hold=hold))
    assert Method.from_dict(json.loads(json.dumps(m.to_dict(), allow_nan=False))) == m


def test_parts_must_be_configs():
    with pytest.raises(TypeError, match="tracker: expected a TrackerConfig"):
        Method("x", tracker={"window": 5})  # type: ignore[arg-type]  # the wrong type is the point of the test
    with pytest.raises(TypeError, match="server: expected a ServerConfig"):
        Method("x", server=None)  # type: ignore[arg-type]  # the wrong type is the point of the test


def test_factories_compose_with_the_methods_parts():
    t = PAPER.build_tracker(["a", "b"])
    assert t.config == PAPER.tracker and type(t.filter_factory).__name__ == "NoFilterFactory"
    s = PAPER.build_server("f")
    assert (s.order, s.hysteresis) == ("paper", 0.0)
    assert PAPER.build_controller().config == PAPER.approach


# ---------------------------------------------------------------------------- command line


def _printed(capsys, *argv):
    assert main(list(argv)) == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 1, out
    return json.loads(out[0])


@pytest.mark.parametrize("command", ["robot", "serve", "track"])
def test_print_method_of_each_command(capsys, tmp_path, command):
    assert _printed(capsys, command, "--print-method") == GAZESEL.to_dict()
    assert _printed(capsys, command, "--print-method", "--method", "paper") == PAPER.to_dict()
    f = tmp_path / "m.json"
    f.write_text(json.dumps({"name": "mine", "base": "paper", "tracker": {"window": 7}}))
    got = _printed(capsys, command, "--print-method", "--method", str(f))
    assert got == load_method(f).to_dict() and got["tracker"]["window"] == 7


def test_demo_print_method(capsys, tmp_path):
    assert _printed(capsys, "demo", "--print-method") == GAZESEL.to_dict()
    assert _printed(capsys, "demo", "--print-method", "--methods", "paper") == PAPER.to_dict()
    f = tmp_path / "m.toml"
    f.write_text('name = "mine"\n[server]\nhysteresis = 0.0\n')
    assert _printed(capsys, "demo", "--print-method", "--methods", f"paper,{f}") == load_method(f).to_dict()


def test_print_method_shows_the_flags_applied(capsys):
    got = _printed(capsys, "robot", "--print-method", "--method", "paper", "--stop-distance", "0.5",
                   "--detect-every", "4")
    assert got["approach"]["stop_distance"] == 0.5 and got["perception"]["detect_every"] == 4
    assert got["tracker"] == PAPER.to_dict()["tracker"]
    got = _printed(capsys, "serve", "--print-method", "--hysteresis", "3")
    assert got["server"]["hysteresis"] == 3.0 and got["server"]["order"] == "mask"
    got = _printed(capsys, "track", "--print-method", "--workers", "0", "--follow", "detect")
    assert got["perception"]["follow"] == "detect"
    assert "workers" not in got["perception"]  # how it runs (PerceptionRuntime) is not part of the method
    got = _printed(capsys, "robot", "--print-method", "--workers", "3", "--follow", "detect")
    assert got["perception"]["follow"] == "detect" and "workers" not in got["perception"]
    got = _printed(capsys, "robot", "--print-method", "--method", "paper")
    assert got["perception"]["follow"] == "detect"


@pytest.mark.parametrize("command", ["robot", "track"])
def test_bad_perception_flags_are_one_line_exit_2(command):
    for args, fault in ((["--workers", "17"], "--workers: expected an integer in [0, 16], got 17"),
                        (["--workers", "-1"], "--workers: expected"),
                        (["--detect-every", "0"], "--detect-every: expected an integer in [1, 1000000], got 0")):
        r = subprocess.run([sys.executable, "-m", "gazesel", command, "--print-method", *args],
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == 2 and r.stdout == "", r.stderr
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and fault in lines[0] and "Traceback" not in r.stderr, r.stderr


@pytest.mark.parametrize("command", ["robot", "serve", "track", "demo"])
def test_a_bad_method_is_one_line_exit_2(tmp_path, command):
    flag = "--methods" if command == "demo" else "--method"
    bad = tmp_path / "bad.json"
    bad.write_text('{"tracker": {"window": -1}}')
    for value, fault in (("papr", "expected gazesel or paper or a method file"), (str(bad), "window")):
        r = subprocess.run([sys.executable, "-m", "gazesel", command, "--print-method", flag, value],
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == 2 and r.stdout == ""
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and fault in lines[0] and "Traceback" not in r.stderr, r.stderr


# ---------------------------------------------------------------------------- replace, names, ttl


def test_replace_with_a_dict_changes_those_fields_alone():
    m = PAPER.replace(server={"threshold": 70})
    assert m.server.threshold == 70.0
    assert (m.server.order, m.server.hysteresis, m.server.decision) == ("paper", 0.0, "score")  # the paper's
    assert m.name == "paper" and m.tracker == PAPER.tracker
    whole = PAPER.replace(server=ServerConfig(threshold=70))  # a whole config is used as given
    assert whole.server == ServerConfig(threshold=70) and whole.server.order == "mask"


# one field of every part of Method, a value unlike both presets'
_ONE_FIELD = {"perception": ("detect_every", 7), "tracker": ("window", 9), "smoothing": ("angle_std", 0.2),
              "reporting": ("pose_average", 0.5), "server": ("threshold", 70.0), "approach": ("stop_distance", 0.6)}


@pytest.mark.parametrize("base", ["paper", "gazesel"])
@pytest.mark.parametrize("part", list(_ONE_FIELD))
def test_the_dict_and_file_routes_give_equal_methods(tmp_path, base, part):
    key, value = _ONE_FIELD[part]
    preset = PRESETS[base]
    f = tmp_path / "v.json"
    f.write_text(json.dumps({"name": "v", "base": base, part: {key: value}}))
    by_dict = preset.replace(name="v", **{part: {key: value}})
    assert load_method(f) == by_dict
    got, was = getattr(by_dict, part), getattr(preset, part)
    assert getattr(got, key) == value
    if was is not None:  # every other field is the base's
        assert dataclasses.replace(got, **{key: getattr(was, key)}) == was
    else:  # the paper has no smoothing: a dict starts from SmoothingConfig(), as a file does
        assert got == SmoothingConfig(**{key: value})


def test_replace_with_a_bad_dict_names_part_and_field():
    with pytest.raises(ValueError, match=r"server\.threshold: expected a number"):
        PAPER.replace(server={"threshold": "high"})
    with pytest.raises(ValueError, match=r"server\.threshold: expected score points in \[0, 100\], got 170"):
        PAPER.replace(server={"threshold": 170})
    with pytest.raises(ValueError, match=r"tracker: unknown field\(s\) \['windw'\]"):
        GAZESEL.replace(tracker={"windw": 3})


def test_a_file_without_a_name_is_named_after_the_file(tmp_path):
    f = tmp_path / "slow-tracker.toml"
    f.write_text('base = "paper"\n[tracker]\nwindow = 9\n')
    m = load_method(f)
    assert m.name == "slow-tracker" and m.tracker.window == 9 and m.server == PAPER.server
    g = tmp_path / "only-base.json"
    g.write_text('{"base": "paper"}')
    assert load_method(g).name == "only-base" and load_method(g).tracker == PAPER.tracker
    named = tmp_path / "file.json"
    named.write_text('{"name": "mine", "base": "paper"}')
    assert load_method(named).name == "mine"  # a name of its own wins
    long = tmp_path / ("x" * 100 + ".json")
    long.write_text("{}")
    assert load_method(long).name == "x" * 64
    # from a dict, no file: a variant is "custom", never its base's name
    assert Method.from_dict({"base": "paper", "tracker": {"window": 9}}).name == "custom"
    assert Method.from_dict({"base": "paper"}) == PAPER


def test_ttl_and_max_age_are_server_config_fields(tmp_path):
    f = tmp_path / "slow.toml"
    f.write_text('[server]\nttl = 3.0\nmax_age = "inf"\n')
    m = load_method(f)
    assert (m.server.ttl, m.server.max_age) == (3.0, math.inf)
    s = m.build_server("f")
    assert (s.ttl, s.max_age, s.config) == (3.0, math.inf, m.server)
    d = GAZESEL.build_server("f")
    assert (d.ttl, d.max_age) == (1.0, 1.0) and GAZESEL.server.max_age is None  # None: max_age = ttl
    s = SelectionServer("f", ServerConfig(ttl=2.5))
    assert (s.ttl, s.max_age) == (2.5, 2.5)
    s = SelectionServer("f", ServerConfig(ttl=2.5), max_age=0.5)  # an argument replaces the config's field
    assert (s.ttl, s.max_age, s.config.max_age, s.config.ttl) == (2.5, 0.5, 0.5, 2.5)
    assert Method.from_dict(json.loads(json.dumps(m.to_dict()))) == m
    for bad, error, fault in (({"ttl": 0}, ValueError, "ttl: expected a positive number of seconds (inf allowed)"),
                              ({"max_age": -1.0}, ValueError, "max_age: expected a positive number"),
                              ({"ttl": True}, TypeError, "ttl: expected a number")):
        with pytest.raises(error, match=re.escape(fault)):
            ServerConfig(**bad)
        with pytest.raises(error, match=re.escape(fault)):
            SelectionServer("f", **bad)
    with pytest.raises(ValueError, match=re.escape("server.ttl: expected a positive number")):
        Method.from_dict({"server": {"ttl": -1}}, "m")


def test_build_server_and_a_server_built_by_hand_agree():
    by_method, by_hand = GAZESEL.build_server("f", epoch=1), SelectionServer("f", epoch=1)
    assert by_method.settings() == by_hand.settings() and by_hand.liveliness is True


boolean_count = int  # a type alias whose name holds "bool": the loader reads the type, not the text


@dataclasses.dataclass(frozen=True)
class _Typed:
    n: boolean_count = 1
    flag: bool = False


def test_fields_are_typed_from_the_resolved_annotations_not_their_text():
    from gazesel.methods import _config

    assert _config(_Typed, _Typed(), {"n": 3, "flag": True}, "x") == _Typed(3, True)
    with pytest.raises(ValueError, match="x.n: expected an integer, got True"):
        _config(_Typed, _Typed(), {"n": True}, "x")


def test_replace_says_where_a_process_detail_went():
    with pytest.raises(ValueError, match=r"^perception.workers: not a perception field: .*PerceptionRuntime"):
        GAZESEL.replace(perception={"workers": 0})
    assert GAZESEL.replace(perception={"detect_every": 3}).perception.detect_every == 3
