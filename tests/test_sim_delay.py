"""The simulated camera's delay to a named face (issue 29, step 3): gazesel.sim.delay and its use
in SensorModel, SensorPerception and gazesel.sim.run."""

from __future__ import annotations

import math
import statistics
from typing import Any

import numpy as np
import pytest

from gazesel.methods import GAZESEL, PAPER, Method
from gazesel.sim import (
    DELAY_PRESETS,
    GAZESEL_DELAY,
    NO_DELAY,
    PAPER_DELAY,
    PAPER_NOISE,
    NamingDelay,
    SensorModel,
    SensorPerception,
    delay_for,
    get_delay,
    paper_scenarios,
    run,
)
from gazesel.sim.delay import MEASURED, _fmt_table, table_from_json
from gazesel.sim.streams import trial_seed

FPS = 30.0  # the camera clock the delay was measured on
CLEAN = PAPER_NOISE.with_(p_miss=0.0, false_positive_rate=0.0, vote_accuracy=1.0, vote_unknown=0.0,
                          identity_drift=0.0)
"""No misses, no false positives, every vote right: what is left is the delay and the tracker."""
ROBOT = np.array([0.0, 0.0, 0.0])
FACE_AT = np.array([[1.5, 0.0, math.pi]])  # 1.5 m ahead, looking at the camera
AWAY = np.array([[-1.5, 0.0, 0.0]])  # behind the camera


def _median(values: list[float]) -> float:
    return float(statistics.median(values))


# ---------------------------------------------------------------------------- the distribution


@pytest.mark.parametrize(("kwargs", "field"), [
    ({"found_s": (), "first_embedding_s": ()}, "found_s"),
    ({"found_s": (0.1,), "first_embedding_s": ()}, "first_embedding_s"),
    ({"found_s": (0.1, -0.2), "first_embedding_s": (0.0, 0.0)}, r"found_s\[1\]"),
    ({"found_s": (0.1,), "first_embedding_s": (math.nan,)}, r"first_embedding_s\[0\]"),
    ({"found_s": (math.inf,), "first_embedding_s": (0.0,)}, r"found_s\[0\]"),
    ({"found_s": (0.1, 0.2), "first_embedding_s": (0.0,)}, "first_embedding_s"),
    ({"found_s": ("0.1",), "first_embedding_s": (0.0,)}, r"found_s\[0\]"),
    ({"found_s": 0.1, "first_embedding_s": (0.0,)}, "found_s"),
    ({"found_s": (True,), "first_embedding_s": (0.0,)}, r"found_s\[0\]"),
])
def test_bad_samples_are_a_value_error_naming_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        NamingDelay("bad", **kwargs)


def test_bad_name_and_frame_rate():
    with pytest.raises(ValueError, match="name"):
        NamingDelay("", (0.0,), (0.0,))
    with pytest.raises(ValueError, match="fps"):
        NamingDelay.from_frames("x", (1,), (1,), fps=0.0)
    with pytest.raises(ValueError, match=r"found\[0\]"):
        NamingDelay.from_frames("x", (-1,), (1,), fps=30.0)


def test_the_presets_are_the_measured_table_in_seconds():
    for key, d in (("gazesel", GAZESEL_DELAY), ("paper", PAPER_DELAY)):
        m = MEASURED[key]
        assert d.name == key and len(d.found_s) == len(m["found"]) >= 20
        assert d.found_s == pytest.approx([f / m["fps"] for f in m["found"]])
        assert d.first_embedding_s == pytest.approx([f / m["fps"] for f in m["first_embedding"]])
        assert not d.is_zero
    assert NO_DELAY.is_zero and DELAY_PRESETS == {"none": NO_DELAY, "gazesel": GAZESEL_DELAY, "paper": PAPER_DELAY}
    # a sample is a frozen value
    with pytest.raises(AttributeError):
        GAZESEL_DELAY.found_s = (0.0,)  # type: ignore[misc]


def test_the_table_is_made_from_the_benchmark_json():
    """``benchmarks/sim_delay.py --table OUT`` turns ``time_to_name.py --json`` into the table: found,
    found -> first embedding; faces never found or embedded are left out; what it prints is the
    module's Python."""
    face = {"identity": "a", "found": 7.0, "first_embedding": 12.0, "identity_at": 14.0, "confirmed": 11.0,
            "named": 14.0}
    lost = {**face, "found": None, "first_embedding": None, "confirmed": None, "named": None}
    doc = {"fps": 30.0, "configs": [
        {"load": "idle", "faces": 3, "px": 90, "method": "workers", "per_face": [face, lost]},
        {"load": "idle", "faces": 3, "px": 90, "method": "paper", "per_face": [face]},
        {"load": "busy", "faces": 3, "px": 90, "method": "paper", "per_face": [lost]},
    ]}
    t = table_from_json(doc)
    assert t["gazesel"]["found"] == (7.0,) and t["gazesel"]["first_embedding"] == (5.0,)
    assert t["gazesel"]["confirmed"] == (11.0, math.inf) and "1 never found" in t["gazesel"]["source"]
    assert t["paper"]["named"] == (14.0,)
    scope: dict[str, Any] = {"math": math, "Any": Any}
    exec(_fmt_table(t), scope)  # noqa: S102 - the printed table is Python for gazesel/sim/delay.py
    assert scope["MEASURED"] == t


def test_draws_are_paired_faces_of_the_table():
    d = NamingDelay("two", (0.1, 0.5), (0.2, 0.0))
    rng = np.random.default_rng(3)
    draws = {d.draw(rng) for _ in range(200)}
    assert draws == {(0.1, 0.2), (0.5, 0.0)}


def test_the_delay_belongs_to_the_method_s_perception():
    assert delay_for(GAZESEL) is GAZESEL_DELAY and delay_for(PAPER) is PAPER_DELAY
    # the paper's perception with another server is still the paper's pipeline
    assert delay_for(Method.from_dict({"name": "p", "base": "paper", "server": {"hysteresis": 10.0}})) is PAPER_DELAY
    # a user's method on gazesel's base, or any changed perception, gets the default method's
    assert delay_for(Method.from_dict({"name": "mine", "server": {"level": 0.8}})) is GAZESEL_DELAY
    assert delay_for(PAPER.replace(name="p2", perception={"detect_every": 3})) is GAZESEL_DELAY
    assert get_delay(None, PAPER) is PAPER_DELAY and get_delay("method", GAZESEL) is GAZESEL_DELAY
    assert get_delay("none") is NO_DELAY and get_delay(PAPER_DELAY) is PAPER_DELAY
    with pytest.raises(ValueError, match="delay"):
        get_delay("slow")
    with pytest.raises(ValueError, match="delay"):
        get_delay(None)
    with pytest.raises(TypeError, match="method"):
        delay_for("paper")


# ---------------------------------------------------------------------------- the sensor


def _sensor(delay: Any = NO_DELAY, seed: int = 0, noise=CLEAN, **kw) -> SensorModel:
    return SensorModel(noise, 1, 1, fov=math.radians(60.0), detection_range=3.0, seed=seed, delay=delay, **kw)


def test_zero_delay_reports_a_visible_face_with_its_vote_at_once():
    """The old behaviour, named explicitly: the first frame has the face and its vote, and the
    observations are the ones of a sensor built without a delay."""
    s = _sensor(NO_DELAY)
    o = s.observe(0, ROBOT, FACE_AT, 0.0)
    assert len(o) == 1 and o.votes.tolist() == [0] and o.observed is None
    a, b = _sensor(NO_DELAY, noise=PAPER_NOISE), SensorModel(PAPER_NOISE, 1, 1, fov=math.radians(60.0),
                                                            detection_range=3.0, seed=0)
    for k in range(50):
        oa, ob = a.observe(0, ROBOT, FACE_AT, k / 10), b.observe(0, ROBOT, FACE_AT, k / 10)
        for f in ("boxes", "dx", "dy", "theta", "votes", "truth"):
            assert np.array_equal(getattr(oa, f), getattr(ob, f)), (k, f)
        assert oa.observed is None and ob.observed is None


def test_a_face_is_missing_until_found_then_has_no_observation_until_its_first_embedding():
    d = NamingDelay("fixed", (0.2,), (0.3,))
    s = _sensor(d)
    seen = []
    for k in range(12):
        o = s.observe(0, ROBOT, FACE_AT, k / 10)
        assert o.observed is not None and o.observed.shape == (len(o),)
        seen.append("-" if len(o) == 0 else ("v" if bool(o.observed[0]) else "o"))
        if len(o):
            assert o.votes[0] == (0 if o.observed[0] else -1)
            assert o.confidences(1).tolist() == [[1.0 if o.observed[0] else 0.0]]
    assert "".join(seen) == "--ooovvvvvvv"  # found at 0.2 s, first embedding 0.3 s later


def test_the_delay_only_hides_what_the_sensor_measured():
    """Same seed: the delayed sensor's reported detections are the instant one's, bit for bit
    (the delay has its own stream and hides nothing else)."""
    a, b = _sensor(NO_DELAY, noise=PAPER_NOISE, seed=5), _sensor(GAZESEL_DELAY, noise=PAPER_NOISE, seed=5)
    for k in range(60):
        oa, ob = a.observe(0, ROBOT, FACE_AT, k / 10), b.observe(0, ROBOT, FACE_AT, k / 10)
        keep = np.isin(oa.truth, ob.truth) | (oa.truth < 0)
        assert np.array_equal(oa.boxes[keep], ob.boxes) and np.array_equal(oa.dx[keep], ob.dx)
        assert ob.observed is not None
        assert np.array_equal(np.where(ob.observed, oa.votes[keep], -1), ob.votes)


def test_a_new_sighting_only_after_the_track_would_have_been_dropped():
    """Out of view for fewer than ``forget_after`` frames: the same sighting (the track survives
    on a real robot); for ``forget_after`` frames or more: a new one, with a new delay."""
    d = NamingDelay("fixed", (0.3,), (0.0,))
    for gap, again in ((2, False), (3, True), (5, True)):
        s = _sensor(d, forget_after=3)
        seen = []
        for k in range(8 + gap + 6):
            away = 8 <= k < 8 + gap
            seen.append(len(s.observe(0, ROBOT, AWAY if away else FACE_AT, k / 10)))
        back = seen[8 + gap:]
        assert seen[:8] == [0, 0, 0, 1, 1, 1, 1, 1]
        assert back[:3] == ([0, 0, 0] if again else [1, 1, 1]), (gap, seen)
        assert back[3:] == [1, 1, 1]


def test_draws_are_reproducible_per_seed_and_per_robot():
    sc = paper_scenarios()["a"]
    faces = sc.people_poses(sc.robots, 0.0)

    def shown(seed: int, n_robots: int) -> list[tuple[int, ...]]:
        s = SensorModel(CLEAN, n_robots, 3, fov=sc.fov, detection_range=sc.detection_range,
                        seed=trial_seed(sc, seed), delay=GAZESEL_DELAY)
        out = []
        for k in range(15):
            o = s.observe(0, np.asarray(sc.robots[0]), faces, k / 10)
            out.append(tuple(o.truth.tolist()) + tuple(np.asarray(o.observed, dtype=int).tolist()))
        return out

    assert shown(1, 3) == shown(1, 3)
    assert shown(1, 3) == shown(1, 4)  # another robot does not shift robot 0's draws
    assert any(shown(1, 3) != shown(s, 3) for s in range(2, 6))


def test_the_sensor_checks_its_delay_arguments():
    with pytest.raises(TypeError, match="delay"):
        _sensor(0.5)
    with pytest.raises(ValueError, match="delay"):
        _sensor("slow")
    with pytest.raises(ValueError, match="forget_after"):
        _sensor(GAZESEL_DELAY, forget_after=0)
    assert _sensor("paper").delay is PAPER_DELAY


# ---------------------------------------------------------------------------- through the tracker


def _times(method: Method, delay: NamingDelay, seed: int, frames: int = 90) -> dict[str, float]:
    """Frames (of a 30 fps camera) from the person's appearance to the first output with their
    track (found), to its first identity observation, to confirmed and to named, through the
    real tracker (SensorPerception); one person appears at frame 0 and stays."""
    s = SensorModel(CLEAN, 1, 1, fov=math.radians(60.0), detection_range=3.0, seed=seed, delay=delay,
                    forget_after=method.tracker.remove_after)
    p = SensorPerception(s, ["alice"], method)
    out = dict.fromkeys(("found", "first_obs", "confirmed", "named"), math.inf)
    for k in range(frames):
        f = p.process(s.observe(0, ROBOT, FACE_AT, k / FPS), timestamp=k / FPS)
        for x in f.faces:
            tr = f.update.track(x.track)
            for key, ok in (("found", True), ("first_obs", tr.observations > 0), ("confirmed", x.confirmed),
                            ("named", x.confirmed and x.identity == "alice")):
                if ok and math.isinf(out[key]):
                    out[key] = k
    return out


def _tracker_part(method: Method, first_obs: float, frames: int = 90) -> tuple[float, float]:
    """The tracker's own part, run on the tracker directly: frames from a face's first detection to
    its confirmation and to its name, when its identity observations start ``first_obs`` frames
    after it (every vote right)."""
    tracker = method.build_tracker(["alice"])
    box = np.array([[300.0, 200.0, 340.0, 240.0]])
    conf = named = math.inf
    for k in range(frames):
        upd = tracker.update(box, votes=np.array([0]), observed=np.array([k >= first_obs]))
        t = upd.tracks[0]
        if t.confirmed and math.isinf(conf):
            conf = k
        if t.confirmed and t.identity == "alice" and math.isinf(named):
            named = k
    return conf, named


def test_with_zero_delay_the_tracker_alone_sets_the_times():
    for m in (GAZESEL, PAPER):
        t = _times(m, NO_DELAY, 0)
        assert t["found"] == 0 and t["first_obs"] == 0
        assert (t["confirmed"], t["named"]) == _tracker_part(m, 0)
        assert t["confirmed"] <= m.tracker.confirm_after - 1


@pytest.mark.parametrize("method", [GAZESEL, PAPER], ids=["gazesel", "paper"])
def test_the_simulated_times_follow_the_measured_distribution(method):
    """Over many seeds at the camera's 30 fps: found and first identity observation are measured
    faces' and have the measured medians (within a frame) and means, and the tracker's own part follows
    as on a real robot: confirmed and named are found plus what the tracker takes for a face
    whose observations start that much later. (The live camera's confirmed and named also hold
    the real pipeline's output rate and the pace of its embeddings, which the simulated camera,
    one vote per frame, does not have: docs/experiments/sim-delay.md.)"""
    d = delay_for(method)
    m = MEASURED[d.name]
    runs = [_times(method, d, seed) for seed in range(300)]
    found = [r["found"] for r in runs]
    first = [r["first_obs"] for r in runs]
    measured_first = [a + b for a, b in zip(m["found"], m["first_embedding"], strict=True)]
    # every simulated face is one measured face (on the same 30 fps clock the frames agree exactly)
    assert {(r["found"], r["first_obs"]) for r in runs} <= set(zip(m["found"], measured_first, strict=True))
    for sim, real in ((found, list(m["found"])), (first, measured_first)):
        assert abs(_median(sim) - _median(real)) <= 1
        # the mean of 300 draws from the table: within 4 standard errors of the table's
        assert abs(statistics.fmean(sim) - statistics.fmean(real)) <= 4 * statistics.pstdev(real) / len(sim) ** 0.5
    part = {e: _tracker_part(method, e) for e in {r["first_obs"] - r["found"] for r in runs}}
    for r in runs:
        conf, named = part[r["first_obs"] - r["found"]]
        assert (r["confirmed"], r["named"]) == (r["found"] + conf, r["found"] + named), r


def _q(values: list[float], q: float) -> float:
    v = sorted(values)
    return v[min(len(v) - 1, max(0, math.ceil(q * len(v)) - 1))]


def test_no_observation_leaves_the_identity_window_empty():
    """Between found and the first embedding the track is there but holds no observation (an
    'unknown' vote would fill its window and delay the name)."""
    d = NamingDelay("fixed", (0.0,), (0.5,))
    s = SensorModel(CLEAN, 1, 1, fov=math.radians(60.0), detection_range=3.0, seed=0, delay=d)
    p = SensorPerception(s, ["alice"], GAZESEL)
    for k in range(5):
        f = p.process(s.observe(0, ROBOT, FACE_AT, k / 10))
        assert len(f.faces) == 1 and f.update.tracks[0].observations == 0
    f = p.process(s.observe(0, ROBOT, FACE_AT, 0.5))
    assert f.update.tracks[0].observations == 1


# ---------------------------------------------------------------------------- a run


def test_a_run_uses_its_method_s_delay_and_none_is_the_old_sensor():
    sc = paper_scenarios()["a"]
    g, p = run(sc, seed=3, record=False), run(sc, seed=3, method="paper", record=False)
    assert g.delay == "gazesel" and p.delay == "paper" and g.to_dict()["delay"] == "gazesel"
    g0, p0 = run(sc, seed=3, delay="none", record=False), run(sc, seed=3, method="paper", delay="none", record=False)
    assert g0.delay == "none" and p0.delay == "none"
    # the paper's method selects at once without the delay; the delay comes first with it
    assert p0.time_to_first_correct is not None and p.time_to_first_correct is not None
    assert p.time_to_first_correct > p0.time_to_first_correct
    assert run(sc, seed=3, record=False).to_dict() == g.to_dict()  # reproducible per seed
    with pytest.raises(ValueError, match="delay"):
        run(sc, seed=3, delay="slow", record=False)
