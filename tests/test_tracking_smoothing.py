"""Smoothing of each track's world face pose and theta: off is the paper, Kalman is optional.

The Kalman filter is checked against ``filterpy.kalman.KalmanFilter`` (a dev dependency, the
reference) set up as one 2d-state filter over all components.
"""

from __future__ import annotations

import dataclasses
import math
import re
import subprocess
import sys
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gazesel.geometry import wrap_angle
from gazesel.tracking import FaceTracker, KalmanFilterFactory, NoFilterFactory, SmoothingConfig

from filterpy_reference import FilterpyReference

NAMES = ["Mary", "Andy"]
BOX = [[0.0, 0.0, 10.0, 10.0]]


def circular_error(a, b):
    return np.abs(wrap_angle(np.asarray(a) - np.asarray(b)))


def test_without_a_filter_the_track_reports_each_measurement_exactly():
    rng = np.random.default_rng(0)
    tr = FaceTracker(NAMES, filter_factory=NoFilterFactory())
    for _ in range(10):
        pose = rng.uniform(-3, 3, 3)
        theta = rng.uniform(-3, 3)
        u = tr.update(BOX, poses=[pose], thetas=[theta])
        np.testing.assert_array_equal(u.track(0).pose, pose)
        assert u.track(0).theta == theta
    u = tr.update([])  # missed: the last measurement stays
    np.testing.assert_array_equal(u.track(0).pose, pose)


def test_kalman_reduces_the_error_of_a_still_face():
    rng = np.random.default_rng(1)
    truth = np.array([1.5, -0.4, 0.3])
    tr = FaceTracker(NAMES, filter_factory=KalmanFilterFactory())
    raw_err, kf_err = [], []
    for _ in range(120):
        z = truth + rng.normal(0.0, [0.15, 0.15, 0.2])
        th = 0.1 + rng.normal(0.0, 0.2)
        u = tr.update(BOX, poses=[z], thetas=[th])
        raw_err.append(np.hypot(*(z[:2] - truth[:2])))
        t = u.track(0)
        assert t.pose is not None and t.theta is not None
        kf_err.append(np.hypot(*(t.pose[:2] - truth[:2])))
    # after convergence, the filtered error is well below the raw one
    assert np.median(kf_err[30:]) < 0.5 * np.median(raw_err[30:])
    final = u.track(0)
    assert final.pose is not None and final.theta is not None
    assert circular_error(final.pose[2], truth[2]) < 0.15
    assert abs(final.theta - 0.1) < 0.15


@pytest.mark.parametrize("centre", [np.pi, -np.pi + 0.05, np.pi - 0.05])
def test_yaw_and_theta_are_smoothed_through_the_pi_seam(centre):
    # Measurements scatter across +-pi; averaging the raw numbers would give about 0,
    # the opposite direction. The wrapped innovation keeps the estimate near the seam.
    rng = np.random.default_rng(2)
    tr = FaceTracker(NAMES, filter_factory=KalmanFilterFactory())
    errs = []
    for _ in range(80):
        yaw = float(wrap_angle(centre + rng.normal(0.0, 0.15)))
        u = tr.update(BOX, poses=[[1.0, 0.0, yaw]], thetas=[yaw])
        t = u.track(0)
        assert t.pose is not None and t.theta is not None
        assert -np.pi < t.pose[2] <= np.pi and -np.pi < t.theta <= np.pi
        errs.append(max(circular_error(t.pose[2], centre), circular_error(t.theta, centre)))
    assert max(errs) < 0.5
    assert np.median(errs[20:]) < 0.1


def test_kalman_follows_a_face_turning_through_pi_with_timestamps():
    tr = FaceTracker(NAMES, filter_factory=KalmanFilterFactory(angle_std=0.05))
    rate = 1.0  # rad/s, crossing +pi after about 1 s
    for i in range(60):
        t = i * 0.05
        yaw = float(wrap_angle(np.pi - 1.0 + rate * t))
        u = tr.update(BOX, poses=[[2.0, 0.5 * t, yaw]], timestamp=100.0 + t)
    truth_yaw = float(wrap_angle(np.pi - 1.0 + rate * 59 * 0.05))
    assert truth_yaw < 0  # it did cross the seam
    pose = u.track(0).pose
    assert pose is not None
    assert circular_error(pose[2], truth_yaw) < 0.05
    assert abs(pose[1] - 0.5 * 59 * 0.05) < 0.05
    # a missed frame predicts along the motion instead of freezing
    before = pose.copy()
    u = tr.update([], timestamp=100.0 + 60 * 0.05)
    pose = u.track(0).pose
    assert pose is not None
    assert pose[1] > before[1]
    assert wrap_angle(pose[2] - before[2]) > 0


def test_the_filter_factory_is_swappable():
    calls: list[tuple[Any, ...]] = []  # (what, *arguments)

    class Recorder:
        def __init__(self, z0, angular):
            calls.append(("create", tuple(np.round(z0, 6)), tuple(angular)))
            self.z = np.asarray(z0, float)

        def predict(self, dt):
            calls.append(("predict", dt))

        def update(self, z):
            calls.append(("update", tuple(np.round(z, 6))))
            self.z = np.asarray(z, float) * 0 + 7.0

        @property
        def estimate(self):
            return self.z

    class Factory:
        def create_filter(self, z0, angular):
            return Recorder(z0, angular)

    tr = FaceTracker(NAMES, filter_factory=Factory())
    tr.update(BOX, poses=[[1, 2, 3]], thetas=[0.5], timestamp=10.0)
    u = tr.update(BOX, poses=[[1, 2, 3.1]], thetas=[0.6], timestamp=10.25)
    assert calls == [
        ("create", (1, 2, 3), (False, False, True)),
        ("create", (0.5,), (True,)),
        ("predict", 0.25),
        ("predict", 0.25),
        ("update", (1, 2, 3.1)),
        ("update", (0.6,)),
    ]
    pose = u.track(0).pose
    assert pose is not None and pose.tolist() == [7, 7, 7] and u.track(0).theta == 7.0


def test_kalman_factory_rejects_bad_numbers():
    with pytest.raises(TypeError, match=r"dt: expected a number of seconds in \(0, 10\], got '1'"):
        KalmanFilterFactory(dt="1")  # type: ignore[arg-type]  # the wrong type is the point of the test
    with pytest.raises(ValueError, match=r"position_std: expected a number of metres in \[1e-06, 1000\], got 0"):
        KalmanFilterFactory(position_std=0)
    with pytest.raises(ValueError, match=r"angular: expected 3 flags"):
        KalmanFilterFactory().create_filter(np.zeros(3), [True])
    with pytest.raises(TypeError, match=r"position_sd: not a smoothing parameter; expected one of position_std, "):
        KalmanFilterFactory(position_sd=0.1)
    with pytest.raises(TypeError, match=r"config: expected a SmoothingConfig or None, got dict"):
        KalmanFilterFactory({"dt": 0.1})  # type: ignore[arg-type]  # the wrong type is the point of the test
    with pytest.raises(ValueError, match=r"z0: expected finite numbers"):
        KalmanFilterFactory().create_filter(np.array([0.0, np.nan]), [False, False])
    with pytest.raises(ValueError, match=r"z0: expected at least one component"):
        KalmanFilterFactory().create_filter(np.zeros(0), [])
    f = KalmanFilterFactory().create_filter(np.zeros(3), [False, False, True])
    with pytest.raises(ValueError, match=r"z: expected 3 components to match the filter, got 2"):
        f.update(np.zeros(2))
    with pytest.raises(ValueError, match=r"z: expected finite numbers"):
        f.update(np.array([0.0, np.inf, 0.0]))
    with pytest.raises(ValueError, match=r"dt: expected a non-negative finite number of seconds, got -0.1"):
        f.predict(-0.1)
    np.testing.assert_array_equal(f.estimate, np.zeros(3))  # refused input left the filter as it was


# ------------------------------------------------------------------------- SmoothingConfig

FIELDS = [f.name for f in dataclasses.fields(SmoothingConfig)]


def test_smoothing_config_defaults_are_gazesels_numbers_in_si_units():
    c = SmoothingConfig()
    assert dataclasses.asdict(c) == {
        "position_std": 0.10,
        "angle_std": math.radians(3.9),
        "acceleration_std": 2.0,
        "angular_acceleration_std": 0.3,
        "initial_speed_std": 1.0,
        "initial_angular_speed_std": 2.0,
        "dt": 1.0 / 30.0,
    }
    assert KalmanFilterFactory().config == c


UNITS = {
    "position_std": "metres",
    "angle_std": "radians",
    "acceleration_std": "m/s\\^2",
    "angular_acceleration_std": "rad/s\\^2",
    "initial_speed_std": "m/s",
    "initial_angular_speed_std": "rad/s",
    "dt": "seconds",
}


@pytest.mark.parametrize("name", FIELDS)
@pytest.mark.parametrize("bad", [0, -1.5, float("nan"), float("inf"), -float("inf"), 1e300, 10**400])
def test_smoothing_config_refuses_each_bad_number_by_name(name, bad):
    """Each number has one range (issue 28: 1e300 was accepted and the filter then overflowed)."""
    interval = r"\(0, 10\]" if name == "dt" else r"\[1e-06, 1000\]"
    shown = "an integer of about 401 digits" if isinstance(bad, int) and bad > 1 else re.escape(repr(bad))
    message = f"^{name}: expected a number of {UNITS[name]} in {interval}, got {shown}$"
    with pytest.raises(ValueError, match=message):
        SmoothingConfig(**{name: bad})
    with pytest.raises(ValueError, match=message):
        KalmanFilterFactory(**{name: bad})


@pytest.mark.parametrize("name", FIELDS)
@pytest.mark.parametrize("bad", [True, np.bool_(False), "0.1", None, 1j, [0.1]])
def test_smoothing_config_refuses_each_non_number_by_name(name, bad):
    with pytest.raises(TypeError, match=f"^{name}: expected a number of {UNITS[name]} in "):
        SmoothingConfig(**{name: bad})


def test_smoothing_config_stores_plain_floats_and_round_trips_through_the_factory():
    # numpy scalars, stored as plain floats, are the point of the test
    # numpy scalars are accepted and stored as floats:
    c = SmoothingConfig(position_std=1, dt=np.float32(0.5), angle_std=np.int64(2))  # type: ignore[arg-type]  # ditto
    assert all(type(getattr(c, n)) is float for n in FIELDS)
    assert (c.position_std, c.dt, c.angle_std) == (1.0, 0.5, 2.0)
    assert SmoothingConfig(**dataclasses.asdict(c)) == c
    f = c.factory()
    assert isinstance(f, KalmanFilterFactory) and f.config is c
    assert f == KalmanFilterFactory(c) and hash(f) == hash(KalmanFilterFactory(c))
    assert f != KalmanFilterFactory()
    g = KalmanFilterFactory(c, dt=0.25)
    assert g.config == dataclasses.replace(c, dt=0.25) and c.dt == 0.5
    assert KalmanFilterFactory(angle_std=0.05).config == SmoothingConfig(angle_std=0.05)
    with pytest.raises(dataclasses.FrozenInstanceError):
        c.dt = 1.0  # type: ignore[misc]  # assigning to a frozen config is what is tested
    assert "SmoothingConfig(position_std=1.0" in repr(f)


def test_the_default_step_is_the_configs_dt():
    f = KalmanFilterFactory(dt=0.5).create_filter(np.array([0.0]), [False])
    f.predict(0.5)
    f.update(np.array([1.0]))  # the first predict correlated position and speed
    v = float(f.velocity[0])
    assert v > 0
    before = float(f.estimate[0])
    f.predict(None)
    assert float(f.estimate[0]) == pytest.approx(before + 0.5 * v, rel=1e-15)


def test_the_filter_runs_without_filterpy():
    # filterpy is the tests' reference, not a dependency of the library: block its import.
    code = (
        "import sys; sys.modules['filterpy'] = None; sys.modules['filterpy.kalman'] = None\n"
        "import numpy as np\n"
        "from gazesel.tracking import FaceTracker, KalmanFilterFactory\n"
        "tr = FaceTracker(['a'], filter_factory=KalmanFilterFactory())\n"
        "for i in range(5):\n"
        "    u = tr.update([[0, 0, 10, 10]], poses=[[1.0, 2.0, 3.1]], thetas=[0.2])\n"
        "assert np.allclose(u.track(0).pose, [1.0, 2.0, 3.1])\n"
        "assert 'filterpy' not in sys.modules or sys.modules['filterpy'] is None\n"
        "print('ok')\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"


# ------------------------------------------------------------------ reference: filterpy

def _near_seam():
    # angles a hair either side of +-pi, exactly +-pi, and any angle (also beyond one turn)
    hair = st.floats(-1e-9, 1e-9, allow_nan=False)
    return st.one_of(
        st.builds(lambda e: math.pi + e, hair),
        st.builds(lambda e: -math.pi + e, hair),
        st.sampled_from([math.pi, -math.pi, 0.0]),
        st.floats(-3 * math.pi, 3 * math.pi, allow_nan=False),
        st.builds(lambda s, e: s * (math.pi - e), st.sampled_from([-1.0, 1.0]), st.floats(0.0, 0.3)),
    )


@st.composite
def sequences(draw, low=0.01, high=10.0):
    d = draw(st.integers(1, 4))
    angular = draw(st.lists(st.booleans(), min_size=d, max_size=d))
    numbers = st.floats(low, high, allow_nan=False, allow_infinity=False)
    config = SmoothingConfig(**{n: draw(numbers) for n in FIELDS if n != "dt"}, dt=draw(st.floats(1e-3, 1.0)))

    def measurement():
        return [draw(_near_seam()) if a else draw(st.floats(-50.0, 50.0)) for a in angular]

    z0 = measurement()
    steps = []
    for _ in range(draw(st.integers(1, 40))):
        dt = draw(st.one_of(st.none(), st.floats(1e-3, 2.0)))
        steps.append((dt, measurement() if draw(st.floats(0, 1)) < 0.85 else None))  # None: a missed frame
    return config, z0, angular, steps


AGREEMENT = 1e-11
"""Largest difference allowed from filterpy, relative to the largest magnitude the quantity
(estimate, or velocity) has had so far in the sequence: both filters round differently
(filterpy's BLAS products may fuse multiply and add), and the Joseph form's ``I - KH``
amplifies rounding when a measurement is much more precise than the prediction."""


class Agreement:
    """Checks one filter against the reference at every step of a sequence."""

    def __init__(self, ours, ref, angular):
        self.ours, self.ref, self.angular = ours, ref, np.asarray(angular, bool)
        self.estimate_scale = self.velocity_scale = 1.0
        self.check()

    def saw(self, z):
        self.estimate_scale = max(self.estimate_scale, 1.0 + float(np.max(np.abs(z))))

    def check(self):
        ours, ref, angular = self.ours, self.ref, self.angular
        self.saw(ref.estimate)
        self.velocity_scale = max(self.velocity_scale, 1.0 + float(np.max(np.abs(ref.velocity))))
        diff = ours.estimate - ref.estimate
        diff[angular] = wrap_angle(diff[angular])  # +pi and -pi are one angle
        assert np.max(np.abs(diff)) <= AGREEMENT * self.estimate_scale, (ours.estimate, ref.estimate)
        dv = np.max(np.abs(ours.velocity - ref.velocity))
        assert dv <= AGREEMENT * self.velocity_scale, (ours.velocity, ref.velocity)
        assert np.all(ours.estimate[angular] > -np.pi) and np.all(ours.estimate[angular] <= np.pi)


@settings(max_examples=300, deadline=None)
@given(sequences())
def test_kalman_filter_agrees_with_filterpy(seq):
    pytest.importorskip("filterpy.kalman", reason="filterpy (the dev extra) is the reference of this test")
    config, z0, angular, steps = seq
    ours = config.factory().create_filter(np.array(z0), angular)
    agreement = Agreement(ours, FilterpyReference(config, z0, angular), angular)
    for dt, z in steps:
        ours.predict(dt)
        agreement.ref.predict(dt)
        agreement.check()
        if z is not None:
            agreement.saw(z)
            ours.update(np.array(z))
            agreement.ref.update(z)
            agreement.check()


def test_the_agreement_check_catches_a_wrong_filter():
    # the check is not vacuous: a filter whose measurement noise is 1 % off is caught
    pytest.importorskip("filterpy.kalman", reason="filterpy (the dev extra) is the reference of this test")
    config = SmoothingConfig()
    z0 = [1.0, 2.0, 3.0]
    wrong = dataclasses.replace(config, position_std=config.position_std * 1.01)
    ours = wrong.factory().create_filter(np.array(z0), [False, False, True])
    agreement = Agreement(ours, FilterpyReference(config, z0, [False, False, True]), [False, False, True])
    ours.predict(None)
    agreement.ref.predict(None)
    with pytest.raises(AssertionError):
        ours.update(np.array([1.5, 2.5, -3.0]))
        agreement.ref.update([1.5, 2.5, -3.0])
        agreement.check()


finite = st.floats(allow_nan=False, allow_infinity=False)


@settings(max_examples=200, deadline=None)
@given(poses=st.lists(st.tuples(finite, finite, finite), min_size=1, max_size=8),
       thetas=st.lists(finite, min_size=8, max_size=8),
       gaps=st.lists(st.floats(min_value=1e-6, max_value=1e300), min_size=8, max_size=8))
def test_finite_input_never_gives_a_non_finite_pose(poses, thetas, gaps):
    """Whatever finite measurements and time steps come (jumps from -1.7e308 to 1.7e308, steps
    of 1e300 s), every track's smoothed pose and theta stay finite."""
    tr = FaceTracker(NAMES, smoothing=SmoothingConfig())
    t = 0.0
    for pose, theta, gap in zip(poses, thetas, gaps, strict=False):
        t = max(t + gap, math.nextafter(t, math.inf))  # strictly increasing, as the tracker requires
        u = tr.update(BOX, poses=[pose], thetas=[theta], timestamp=t)
        for track in u:
            assert track.pose is not None and np.all(np.isfinite(track.pose)), (track.pose, pose)
            assert track.theta is not None and math.isfinite(track.theta), (track.theta, theta)


def test_a_jump_past_the_float_range_restarts_the_filter_at_the_measurement():
    tr = FaceTracker(NAMES, smoothing=SmoothingConfig())
    tr.update(BOX, poses=[(-1.7e308, 0.0, 0.0)], thetas=[0.0], timestamp=0.0)
    u = tr.update(BOX, poses=[(1.7e308, 1.0, 0.5)], thetas=[0.1], timestamp=0.1)
    pose = u.track(0).pose
    assert pose is not None and pose[0] == 1.7e308  # the overflowing component starts afresh where measured
    assert np.all(np.isfinite(pose))
