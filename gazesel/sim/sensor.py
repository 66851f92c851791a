"""The simulated camera: what gazesel's vision layer would report, with calibrated noise.

Only the camera is simulated; everything downstream (tracking, scoring, fleet, approach)
is gazesel's real code. Per robot and frame, :meth:`SensorModel.observe` returns an
:class:`Observation`: for each detected face a box in pixels, the face's position
``(dx, dy)`` in the robot frame (m), its gaze offset ``theta`` (rad, as in Fig. 7) and the
identity classifier's vote; plus false positives, and missing faces that were missed.

Noise model (a :class:`NoiseModel` holds every number; :data:`PAPER_NOISE` and :data:`MEASURED_NOISE`
are the presets):

* **Position.** The face-location error lies along the camera ray (depth, the larger part
  for a monocular camera: ``depth_ratio`` times the lateral one) and across it. Each
  component is the sum of a slowly drifting **bias** (an AR(1) process per robot and
  person with time constant ``correlation_time``, holding ``correlated_fraction`` of the
  variance) and **white** noise (the rest). Both scale with distance (pixel errors become
  metres in proportion to depth); the mean Euclidean error at ``reference_distance`` is
  ``location_error`` (the paper: 17.68 cm, IV-B).
* **Head direction.** The head's yaw in the camera frame gets a bias + white error in the
  same way, with mean absolute error ``angle_error`` (the paper: 12 degrees). The reported
  ``theta`` is recomputed from the noisy yaw and the noisy position (Eq 3 inverted), as a
  pose estimator does, so the world face yaw error is exactly the head-yaw error.
* **Detection.** A face in the field of view and range is detected with probability
  ``1 - p_miss`` while it is turned at most ``frontal_angle`` from the camera, falling
  linearly to 0 at ``max_face_angle`` (profile faces are not found). False positives
  appear at ``false_positive_rate`` per frame and live about 1.5 frames.
* **Identity.** The classifier names the right person with a probability whose log-odds
  drift (an AR(1) of standard deviation ``identity_drift`` around ``logit(vote_accuracy)``),
  says "unknown" with ``vote_unknown``, and otherwise names the person's fixed look-alike
  (share ``lookalike``) or another identity at random. ``vote_accuracy`` is calibrated so
  that the real :class:`~gazesel.tracking.FaceTracker` matches all three faces of the
  paper's IV-D set-up correctly in ``identity_success`` of the frames (the paper: 83%), see
  :func:`identity_frame_success`.
* **Delay.** A face that comes into view is not reported at once: per sighting the sensor
  draws, from its :class:`~gazesel.sim.delay.NamingDelay` (measured on a live camera), the
  time until the face is first reported (until then it is missed) and the time from then
  until its first identity observation (until then its detection carries no observation:
  ``Observation.observed`` false). See :mod:`gazesel.sim.delay` for the rule and the presets;
  the default :data:`~gazesel.sim.delay.NO_DELAY` reports every face with a vote at once, and
  :func:`gazesel.sim.run` gives each run its method's delay.

Averaging white noise over frames would make the simulation too easy; the AR(1) biases
are what a real head-pose estimator does (a person's face shape, lighting and pose give a
consistent error for seconds).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._validate import check_count, check_fraction, check_int, check_number, check_pose, check_real
from ..geometry import wrap_angle
from .delay import NO_DELAY, NamingDelay, get_delay
from .streams import as_seed_sequence, child

__all__ = [
    "NoiseModel",
    "PAPER_NOISE",
    "MEASURED_NOISE",
    "NOISE_PRESETS",
    "get_noise",
    "Observation",
    "SensorModel",
    "mean_radial_error",
    "identity_frame_success",
    "calibrate_vote_accuracy",
]

_SQRT_HALF_PI = math.sqrt(math.pi / 2.0)


def mean_radial_error(sigma_a: float, sigma_b: float) -> float:
    """``E[sqrt(a^2 X^2 + b^2 Y^2)]`` for independent standard normal ``X, Y``.

    ``sqrt(2/pi) * a * E(1 - b^2/a^2)`` with ``a >= b`` and ``E`` the complete elliptic
    integral of the second kind; ``a = b`` gives the Rayleigh mean ``a sqrt(pi/2)``.
    """
    from scipy.special import ellipe

    a, b = max(sigma_a, sigma_b), min(sigma_a, sigma_b)
    if a == 0.0:
        return 0.0
    return float(math.sqrt(2.0 / math.pi) * a * ellipe(1.0 - (b / a) ** 2))


@dataclass(frozen=True)
class NoiseModel:
    """Every number of the sensor model (SI units, angles in radians). See the module doc."""

    name: str
    location_error: float
    angle_error: float
    identity_success: float
    vote_accuracy: float
    source: str = ""
    reference_distance: float = 1.5
    depth_ratio: float = 2.0
    correlated_fraction: float = 0.5
    correlation_time: float = 2.0
    p_miss: float = 0.02
    frontal_angle: float = math.radians(60.0)
    max_face_angle: float = math.radians(90.0)
    false_positive_rate: float = 0.05
    vote_unknown: float = 0.05
    lookalike: float = 0.7
    identity_drift: float = 1.0
    pixel_jitter: float = 2.0

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise TypeError(f"name: expected a non-empty string, got {self.name!r}")
        for n in ("location_error", "angle_error", "reference_distance", "depth_ratio", "correlation_time",
                  "frontal_angle", "max_face_angle"):
            zero_ok = n in ("location_error", "angle_error")
            object.__setattr__(self, n, check_number(getattr(self, n), n, allow_zero=zero_ok))
        for n in ("false_positive_rate", "identity_drift", "pixel_jitter"):
            object.__setattr__(self, n, check_number(getattr(self, n), n, allow_zero=True))
        for n in ("identity_success", "vote_accuracy", "correlated_fraction", "vote_unknown", "lookalike"):
            object.__setattr__(self, n, check_fraction(getattr(self, n), n))
        object.__setattr__(self, "p_miss", check_fraction(self.p_miss, "p_miss", open_top=True))
        if self.max_face_angle < self.frontal_angle or self.max_face_angle > math.pi:
            raise ValueError(
                f"max_face_angle: expected a value in [frontal_angle, pi] = [{self.frontal_angle:.3f}, {math.pi:.3f}], "
                f"got {self.max_face_angle!r}"
            )

    # Per-axis standard deviations at the reference distance.
    @property
    def sigma_lateral(self) -> float:
        """Lateral position standard deviation (m) at ``reference_distance``."""
        unit = mean_radial_error(self.depth_ratio, 1.0)
        return self.location_error / unit if unit else 0.0

    @property
    def sigma_depth(self) -> float:
        """Depth (along the ray) standard deviation (m) at ``reference_distance``."""
        return self.depth_ratio * self.sigma_lateral

    @property
    def sigma_angle(self) -> float:
        """Head-yaw error standard deviation (rad): ``angle_error * sqrt(pi / 2)``."""
        return self.angle_error * _SQRT_HALF_PI

    def with_(self, **changes: Any) -> NoiseModel:
        """A copy with some fields replaced (validated again)."""
        return replace(self, **changes)


PAPER_NOISE = NoiseModel(
    name="paper",
    location_error=0.1768,
    angle_error=math.radians(12.0),
    identity_success=0.83,
    vote_accuracy=0.78,
    source="paper IV-B (17.68 cm, 12 deg) and IV-D / Table VIII (83% of frames with all three identities right)",
)
"""The paper's measured accuracy (section IV-B, Table VIII). ``vote_accuracy`` was
calibrated with :func:`calibrate_vote_accuracy` (seed 0) to give 83% frame success; with the
per-robot, per-component streams of :class:`SensorModel`, :func:`identity_frame_success`
gives 83.7 % over seeds 0-7 (standard error 0.5 %; seed 0 alone 81.3 %)."""

MEASURED_NOISE = NoiseModel(
    name="measured",
    location_error=0.10,
    angle_error=math.radians(3.9),
    identity_success=0.92,
    vote_accuracy=0.99,
    vote_unknown=0.02,
    max_face_angle=math.radians(75.0),
    source=(
        "docs/accuracy.md: head-pose yaw MAE 3.9 deg over all detected AFLW2000 faces (2.1 deg within "
        "60 deg of frontal); identity rank-1 100% and no wrong name at 45 px, some 'unknown' at 30 px "
        "(vote 0.99, unknown 0.02); HOG misses most faces beyond 60 deg of yaw (max_face_angle 75 deg). "
        "PLACEHOLDER: the face location error is not measured yet; 10 cm stands in for it"
    ),
)
"""gazesel's own accuracy from ``docs/accuracy.md`` (see ``source``). Here the per-frame
identity vote is the measured number and ``identity_success`` (92% of frames with all three
identities right through the tracker) follows from it with :func:`identity_frame_success`;
the location error is still a documented placeholder."""

NOISE_PRESETS = {"paper": PAPER_NOISE, "measured": MEASURED_NOISE}
"""The noise presets by name (what :func:`get_noise` accepts)."""


def get_noise(noise: str | NoiseModel) -> NoiseModel:
    """A preset by name (``"paper"``, ``"measured"``) or a :class:`NoiseModel` as is."""
    if isinstance(noise, NoiseModel):
        return noise
    if isinstance(noise, str) and noise in NOISE_PRESETS:
        return NOISE_PRESETS[noise]
    raise ValueError(f"noise: expected one of {sorted(NOISE_PRESETS)} or a NoiseModel, got {noise!r}"[:200])


@dataclass(frozen=True, eq=False)
class Observation:
    """One camera frame's detections (struct of arrays, ``n`` detections).

    ``boxes`` ``(n, 4)`` xyxy pixels; ``dx``, ``dy`` ``(n,)`` metres in the robot frame;
    ``theta`` ``(n,)`` radians (Fig. 7); ``votes`` ``(n,)`` identity indices, ``-1`` unknown.
    ``truth`` ``(n,)`` is the index of the person each detection really is (``-1`` for a
    false positive): for evaluation only, the pipeline must not read it.
    ``observed`` ``(n,)`` bool marks the detections that carry an identity observation this
    frame (``None``: all do); a detection without one (a face found whose first embedding has
    not come yet, :mod:`gazesel.sim.delay`) has vote ``-1`` but is *no observation*, not an
    "unknown" vote: pass ``observed`` to the tracker (``FaceTracker.update(observed=...)``).
    """

    boxes: NDArray[np.float64]
    dx: NDArray[np.float64]
    dy: NDArray[np.float64]
    theta: NDArray[np.float64]
    votes: NDArray[np.int64]
    truth: NDArray[np.int64]
    observed: NDArray[np.bool_] | None = None

    def __len__(self) -> int:
        return int(self.boxes.shape[0])

    def confidences(self, n_identities: int) -> NDArray[np.float64]:
        """The votes as one-hot confidence rows ``(n, K)`` (unknown or not observed: a zero row)."""
        out = np.zeros((len(self), n_identities))
        ok = self.votes >= 0
        if self.observed is not None:
            ok &= self.observed
        has = np.flatnonzero(ok)
        out[has, self.votes[has]] = 1.0
        return out


class _AR1:
    """Independent stationary AR(1) processes of unit variance, shape ``shape``."""

    def __init__(self, rng: np.random.Generator, shape: tuple[int, ...], tau: float) -> None:
        self.tau = tau
        self.x = rng.standard_normal(shape)

    def step(self, rng: np.random.Generator, dt: float) -> NDArray[np.float64]:
        """Advance by ``dt`` seconds; returns a copy of the new state."""
        phi = math.exp(-dt / self.tau) if dt > 0 else 1.0
        self.x = phi * self.x + math.sqrt(max(0.0, 1.0 - phi * phi)) * rng.standard_normal(self.x.shape)
        return self.x.copy()


class _Streams:
    """One robot's random streams, one per noise component (see :class:`SensorModel`)."""

    COMPONENTS = ("bias", "detection", "white", "identity", "false_positives", "delay")

    def __init__(self, root: np.random.SeedSequence, robot: int) -> None:
        self.bias, self.detection, self.white, self.identity, self.false_positives, self.delay = (
            np.random.Generator(np.random.PCG64(child(root, robot, c))) for c in range(len(self.COMPONENTS))
        )


class SensorModel:
    """The simulated cameras of ``n_robots`` robots watching ``n_people`` people.

    ``fov`` (rad) and ``detection_range`` (m) are the cameras'; ``image_size`` (pixels,
    width x height) and the pinhole focal length follow from ``fov``; ``face_width`` (m)
    sets box sizes. State (noise processes, false positives) lives in the instance.

    ``seed`` makes the noise reproducible: an integer, a :class:`numpy.random.SeedSequence`
    (what :func:`gazesel.sim.run` passes: :func:`~gazesel.sim.streams.trial_seed`), a
    ``Generator`` (128 bits are drawn from it) or ``None`` (fresh entropy). Every robot ``i``
    draws from its own streams, one per component (``child(root, i, c)``: the drifting
    biases, detection, white noise, identity votes, false positives), so robot ``i``'s
    noise does not depend on how many robots there are, and a false positive (a random
    number of draws) shifts no other component. :attr:`seed_sequence` is the root.

    ``delay`` (a :class:`~gazesel.sim.delay.NamingDelay` or a preset name, ``"none"``,
    ``"gazesel"``, ``"paper"``; default :data:`~gazesel.sim.delay.NO_DELAY`, instant) is drawn
    per sighting from the robot's own ``delay`` stream (component 5): a sighting starts at a
    person's first detection after ``forget_after`` (frames of that robot; the tracker's
    ``remove_after``, default the :class:`~gazesel.tracking.TrackerConfig` default) or more
    consecutive frames without one. The delay only hides detections or their identity
    observations: every other draw is the same with and without it.
    """

    def __init__(
        self,
        noise: str | NoiseModel,
        n_robots: int,
        n_people: int,
        *,
        fov: float,
        detection_range: float,
        seed: int | np.random.SeedSequence | np.random.Generator | None = 0,
        image_size: tuple[int, int] = (640, 480),
        face_width: float = 0.16,
        delay: str | NamingDelay = NO_DELAY,
        forget_after: int | None = None,
    ) -> None:
        from ..tracking import TrackerConfig

        self.noise = get_noise(noise)
        if not isinstance(delay, (str, NamingDelay)):
            raise TypeError(f"delay: expected a NamingDelay or a preset name, got {type(delay).__name__}")
        self.delay = get_delay(delay)
        self.forget_after = check_int(TrackerConfig().remove_after if forget_after is None else forget_after,
                                      "forget_after", 1, 1_000_000)
        self.n_robots, self.n_people = check_count(n_robots, "n_robots"), check_count(n_people, "n_people")
        self.fov = check_number(fov, "fov")
        if self.fov >= math.pi:
            raise ValueError(f"fov: a pinhole camera needs a field of view below pi radians, got {fov!r}")
        self.detection_range = check_number(detection_range, "detection_range")
        if not isinstance(image_size, (tuple, list)) or len(image_size) != 2:
            raise TypeError(f"image_size: expected (width, height) in pixels, got {image_size!r}"[:160])
        self.width = check_count(image_size[0], "image_size[0]")
        self.height = check_count(image_size[1], "image_size[1]")
        self.focal = (self.width / 2.0) / math.tan(self.fov / 2.0)
        self.face_width = check_number(face_width, "face_width")
        self.seed_sequence = as_seed_sequence(seed)
        nz = self.noise
        self._sd = (nz.sigma_depth, nz.sigma_lateral, nz.sigma_angle)
        n_p = self.n_people
        self._streams = [_Streams(self.seed_sequence, i) for i in range(self.n_robots)]
        self._pos_bias = [_AR1(st.bias, (n_p, 2), nz.correlation_time) for st in self._streams]
        self._yaw_bias = [_AR1(st.bias, (n_p,), nz.correlation_time) for st in self._streams]
        self._id_drift = [_AR1(st.bias, (n_p,), nz.correlation_time) for st in self._streams]
        # each person's look-alike, per camera: the identity the classifier confuses them with
        if n_p > 1:
            self._lookalike = np.stack([(np.arange(n_p) + st.identity.integers(1, n_p, size=n_p)) % n_p
                                        for st in self._streams])
        else:
            self._lookalike = np.full((self.n_robots, n_p), -1)
        self._last_t = np.full(self.n_robots, np.nan)
        # per robot and person: consecutive frames undetected, the sighting's start and its delays (s)
        self._gap = np.full((self.n_robots, n_p), self.forget_after, dtype=np.int64)
        self._sighted = np.zeros((self.n_robots, n_p))
        self._found = np.zeros((self.n_robots, n_p))
        self._embedded = np.zeros((self.n_robots, n_p))
        self._fps: list[list[list[float]]] = [[] for _ in range(self.n_robots)]  # [u, w, dy/dx, theta, frames left]

    # ------------------------------------------------------------------ one frame
    def observe(self, robot: int, robot_pose: Any, faces: Any, t: float) -> Observation:
        """The detections of robot ``robot`` (index) at pose ``robot_pose`` at time ``t`` (s).

        ``faces`` is ``(P, 3)``: every person's true face pose ``(x, y, gaze direction)``.
        """
        robot = check_int(robot, "robot", 0, self.n_robots - 1)
        pose = check_pose(robot_pose, "robot_pose")
        if pose.shape != (3,):
            raise ValueError(f"robot_pose: expected one pose (x, y, yaw), got shape {pose.shape}")
        f = check_pose(faces, "faces")
        if f.shape != (self.n_people, 3):
            raise ValueError(f"faces: expected shape ({self.n_people}, 3) = one (x, y, yaw) per person, got {f.shape}")
        nz, st = self.noise, self._streams[robot]
        last = self._last_t[robot]
        t = check_real(t, "t", unit="seconds")
        dt = 0.0 if math.isnan(last) else t - float(last)
        if dt < 0:
            raise ValueError(f"t: expected a time after the previous frame's {last!r} s for robot {robot}, got {t!r}")
        self._last_t[robot] = t

        rho = nz.correlated_fraction
        pos_b = self._pos_bias[robot].step(st.bias, dt)  # (P, 2), unit variance
        yaw_b = self._yaw_bias[robot].step(st.bias, dt)  # (P,)
        id_b = self._id_drift[robot].step(st.bias, dt)  # (P,)

        ex, ey = f[:, 0] - pose[0], f[:, 1] - pose[1]
        c, s = math.cos(pose[2]), math.sin(pose[2])
        tx, ty = ex * c + ey * s, -ex * s + ey * c  # the inverse of Eqs 1-2
        dist = np.hypot(tx, ty)
        brg = np.arctan2(ty, tx)
        head = wrap_angle(f[:, 2] - pose[2])  # head yaw in the robot/camera frame
        facing = np.abs(wrap_angle(head - (brg + math.pi)))  # 0 when the face looks at the camera
        in_view = (dist > 1e-6) & (dist <= self.detection_range) & (np.abs(brg) <= self.fov / 2.0) & (tx > 0)
        span = nz.max_face_angle - nz.frontal_angle
        if span > 0:
            frontal = np.clip((nz.max_face_angle - facing) / span, 0.0, 1.0)
        else:
            frontal = (facing <= nz.frontal_angle).astype(float)
        p_det = (1.0 - nz.p_miss) * frontal
        detected = in_view & (st.detection.random(self.n_people) < p_det)
        observed = None
        if not self.delay.is_zero:
            detected, observed = self._delayed(robot, detected, t)
        # the draws below happen for every person each frame so that the stream of random
        # numbers does not depend on who was detected
        white = st.white.standard_normal((self.n_people, 3))
        jitter = st.white.standard_normal((self.n_people, 2)) * nz.pixel_jitter
        u_id = st.identity.random((self.n_people, 3))

        sd_depth, sd_lat, sd_ang = self._sd
        scale = dist / nz.reference_distance
        e_depth = sd_depth * scale * (math.sqrt(rho) * pos_b[:, 0] + math.sqrt(1 - rho) * white[:, 0])
        e_lat = sd_lat * scale * (math.sqrt(rho) * pos_b[:, 1] + math.sqrt(1 - rho) * white[:, 1])
        mx = tx + e_depth * np.cos(brg) - e_lat * np.sin(brg)
        my = ty + e_depth * np.sin(brg) + e_lat * np.cos(brg)
        head_m = head + sd_ang * (math.sqrt(rho) * yaw_b + math.sqrt(1 - rho) * white[:, 2])
        theta_m = wrap_angle(head_m - np.arctan2(my, mx) - math.pi)

        # identity votes
        logit = math.log(max(nz.vote_accuracy, 1e-9) / max(1.0 - nz.vote_accuracy, 1e-9)) + nz.identity_drift * id_b
        p_ok = 1.0 / (1.0 + np.exp(-logit))
        votes = np.arange(self.n_people, dtype=np.int64)
        wrong = ~(u_id[:, 0] < p_ok)
        if self.n_people > 1:
            other = (votes + st.identity.integers(1, self.n_people, size=self.n_people)) % self.n_people
            alike = self._lookalike[robot]
            votes = np.where(wrong, np.where(u_id[:, 1] < nz.lookalike, alike, other), votes)
        else:
            votes = np.where(wrong, -1, votes)
        votes = np.where(u_id[:, 2] < nz.vote_unknown, -1, votes).astype(np.int64)

        idx = np.flatnonzero(detected)
        u = self.width / 2.0 - self.focal * ty[idx] / tx[idx] + jitter[idx, 0]
        v = self.height / 2.0 + jitter[idx, 1]
        w = self.focal * self.face_width / tx[idx]
        boxes = [np.column_stack([u - w / 2, v - w / 2, u + w / 2, v + w / 2])]
        dxs, dys, ths = [mx[idx]], [my[idx]], [theta_m[idx]]
        vs, truth = [votes[idx]], [idx.astype(np.int64)]
        obs_mask = None if observed is None else [observed[idx]]
        if obs_mask is not None:
            vs = [np.where(obs_mask[0], vs[0], -1).astype(np.int64)]

        fp = self._false_positives(robot)
        if fp:
            arr = np.array(fp)
            fu, fw, ratio, fth = arr[:, 0], arr[:, 1], arr[:, 2], arr[:, 3]
            fx = self.focal * self.face_width / fw
            v0 = self.height / 2
            boxes.append(np.column_stack([fu - fw / 2, v0 - fw / 2, fu + fw / 2, v0 + fw / 2]))
            dxs.append(fx)
            dys.append(fx * ratio)
            ths.append(fth)
            fv = st.false_positives.integers(-1, self.n_people, size=len(fp))
            vs.append(fv.astype(np.int64))
            truth.append(np.full(len(fp), -1, dtype=np.int64))
            if obs_mask is not None:  # a false positive is embedded like any face the search returns
                obs_mask.append(np.ones(len(fp), dtype=bool))
        return Observation(
            boxes=np.concatenate(boxes).reshape(-1, 4),
            dx=np.concatenate(dxs),
            dy=np.concatenate(dys),
            theta=np.concatenate(ths),
            votes=np.concatenate(vs),
            truth=np.concatenate(truth),
            observed=None if obs_mask is None else np.concatenate(obs_mask),
        )

    def _delayed(self, robot: int, detected: NDArray[np.bool_], t: float
                 ) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
        """The delay (module doc, :mod:`gazesel.sim.delay`): which detected people are reported
        this frame, and which of those carry an identity observation."""
        gap, start = self._gap[robot], self._sighted[robot]
        found, embedded = self._found[robot], self._embedded[robot]
        rng = self._streams[robot].delay
        for j in np.flatnonzero(detected & (gap >= self.forget_after)).tolist():  # new sightings
            start[j] = t
            found[j], embedded[j] = self.delay.draw(rng)
        gap[:] = np.where(detected, 0, np.minimum(gap + 1, self.forget_after))
        since = t - start + 1e-9  # (frame times are sums of 1 / fps)
        shown = detected & (since >= found)
        return shown, shown & (since >= found + embedded)

    def rotate_boxes(self, boxes: Any, dyaw: float) -> NDArray[np.float64]:
        """Where faces boxed in ``boxes`` ``(n, 4)`` appear after the camera turns by ``dyaw`` rad:
        :func:`gazesel.tracking.egomotion.turn_boxes` with this model's pinhole camera
        (``u = width / 2 - focal * tan(bearing)``), as a robot's perception applies it."""
        from ..tracking.egomotion import turn_boxes

        return turn_boxes(boxes, dyaw, focal=self.focal, centre=self.width / 2.0)

    def _false_positives(self, robot: int) -> list[list[float]]:
        nz, rng = self.noise, self._streams[robot].false_positives
        alive = []
        for fp in self._fps[robot]:
            fp[4] -= 1
            if fp[4] > 0:
                fp[0] += rng.normal(0.0, 2.0)
                alive.append(fp)
        for _ in range(int(rng.poisson(nz.false_positive_rate))):
            w = float(rng.uniform(20.0, 80.0))
            u = float(rng.uniform(w / 2, self.width - w / 2))
            ratio = (self.width / 2.0 - u) / self.focal
            life = float(rng.geometric(1.0 / 1.5))
            alive.append([u, w, ratio, float(rng.uniform(-math.pi, math.pi)), life])
        self._fps[robot] = alive
        return [fp[:4] for fp in alive]


# ---------------------------------------------------------------------------- calibration


def identity_frame_success(
    noise: str | NoiseModel,
    *,
    seconds: float = 120.0,
    fps: float = 1.0 / 0.151,
    rounds: int = 3,
    seed: int = 0,
) -> float:
    """The paper's identity-matching test (IV-D, Table VIII) run on the simulated camera.

    One robot sees three people (the layout of :func:`~gazesel.sim.paper_scenarios`
    scenario a, seen by the middle robot) who keep turning their heads within +-40
    degrees of the camera; the real :class:`~gazesel.tracking.FaceTracker` with the paper's
    settings (:data:`gazesel.methods.PAPER`'s tracker, no smoothing) tracks them at the
    paper's frame rate (151 ms a frame, Table VI). A frame
    counts as a success when every person has a confirmed track on their detection this
    frame holding their identity. Returns the fraction over ``rounds`` rounds of ``seconds``.
    The camera has no delay (:data:`~gazesel.sim.delay.NO_DELAY`): this is the steady state
    the votes are calibrated on (a delay would cost each round its first second or so).
    """
    from ..methods import PAPER as PAPER_METHOD
    from ..tracking import FaceTracker
    from .world import PEOPLE_NAMES, PEOPLE_X, ROBOT_Y

    nz = get_noise(noise)
    rng = np.random.default_rng(seed)
    robot = np.array([0.0, 0.0, 0.0])
    people = np.array([[PEOPLE_X, y] for y in ROBOT_Y])
    to_cam = np.arctan2(-people[:, 1], -people[:, 0])
    n_frames = int(round(seconds * fps))
    ok = total = 0
    for _ in range(rounds):
        sensor = SensorModel(nz, 1, 3, fov=math.radians(60.0), detection_range=2.0, seed=rng, delay=NO_DELAY)
        tracker = FaceTracker(list(PEOPLE_NAMES), PAPER_METHOD.tracker, smoothing=None)
        phase = rng.uniform(0, 2 * math.pi, size=3)
        freq = rng.uniform(0.05, 0.2, size=3)
        for k in range(n_frames):
            t = k / fps
            gaze = to_cam + math.radians(40.0) * np.sin(2 * math.pi * freq * t + phase)
            obs = sensor.observe(0, robot, np.column_stack([people, gaze]), t)
            upd = tracker.update(obs.boxes, votes=obs.votes, observed=obs.observed)
            good = 0
            for tr in upd.tracks:
                if tr.detection is None or not tr.confirmed:
                    continue
                j = int(obs.truth[tr.detection])
                if j >= 0 and tr.identity_index == j:
                    good += 1
            ok += int(good == 3)
            total += 1
    return ok / total


def calibrate_vote_accuracy(noise: str | NoiseModel, target: float | None = None, *, seed: int = 0,
                            iterations: int = 12, **kwargs: Any) -> float:
    """The ``vote_accuracy`` at which :func:`identity_frame_success` equals ``target``.

    ``target`` defaults to the model's ``identity_success``. Bisection on [0.05, 0.99] with
    common random numbers (the same ``seed`` every evaluation).
    """
    nz = get_noise(noise)
    goal = nz.identity_success if target is None else check_fraction(target, "target")
    lo, hi = 0.05, 0.99
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        if identity_frame_success(nz.with_(vote_accuracy=mid), seed=seed, **kwargs) < goal:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)
