"""A simulated differential-drive robot with the same interface as the real one.

:class:`SimRobot` integrates unicycle kinematics

    x' = v cos(yaw),  y' = v sin(yaw),  yaw' = omega

integrated exactly (arc by arc) for piecewise-constant velocities, with speed limits
(:class:`~gazesel.hw.base.Limits`, clipped at :meth:`drive` as on the real robot) and
acceleration limits (the actual ``(v, omega)`` ramps toward the command
at most ``max_accel`` m/s^2 and ``max_alpha`` rad/s^2). Time is simulated: nothing moves
until :meth:`SimRobot.step` advances the robot's own clock by ``dt`` seconds; there is no
wall-clock sleep anywhere, so runs are deterministic and as fast as the CPU allows.

It has the base class's watchdog (:class:`~gazesel.hw.base.Robot`), on simulated time:
the robot's clock is its own :attr:`SimRobot.time`, no thread runs, and each integration
substep of :meth:`SimRobot.step` calls :meth:`~gazesel.hw.base.Robot.check_watchdog`, so
when no command arrives for ``watchdog_timeout`` seconds the command falls to zero. Circular obstacles (people,
other robots) make the bumper fire and block motion into them.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from .._validate import check_number, check_pose, check_real
from ..geometry import Pose2D, wrap_angle
from .base import Limits, Robot, SensorState

__all__ = ["SimRobot", "CREATE_LIKE_LIMITS"]

CREATE_LIKE_LIMITS = Limits(
    max_v=0.5, max_omega=0.5 / 0.129, max_wheel_speed=0.5, wheel_base=0.258, max_accel=1.0, max_alpha=6.0
)
"""An original Create's speed limits (500 mm/s a wheel, 258 mm wheel base) with moderate
acceleration limits (the OI spec gives none; these are assumptions of the simulation)."""


def _approach(current: float, target: float, step: float) -> float:
    if target > current:
        return min(target, current + step)
    return max(target, current - step)


class SimRobot(Robot):
    """A simulated robot: same ``connect/drive/stop/read_sensors/close`` as a Create.

    ``pose`` is the start pose ``(x, y, yaw)`` (m, m, rad) or a :class:`Pose2D`.
    ``radius`` (m) is the body radius used for bumps (a Create is about 0.17 m).
    ``max_substep`` (s) bounds the integration step inside :meth:`step`.
    """

    def __init__(
        self,
        pose: Any = (0.0, 0.0, 0.0),
        limits: Limits = CREATE_LIKE_LIMITS,
        *,
        name: str = "sim",
        watchdog_timeout: float | None = 0.5,
        radius: float = 0.17,
        obstacles: Iterable[Sequence[float]] = (),
        max_substep: float = 0.01,
    ) -> None:
        super().__init__(limits, watchdog_timeout=watchdog_timeout, clock=self._sim_clock, watchdog_thread=False)
        p = check_pose(pose, "pose")
        if p.shape != (3,):
            raise ValueError(f"pose: expected one pose (x, y, yaw), got shape {p.shape}")
        self.radius = check_number(radius, "radius", allow_zero=True, unit="metres")
        self.max_substep = check_number(max_substep, "max_substep", unit="seconds")
        self.name = name
        self._pose = p.copy()
        self._v = 0.0
        self._omega = 0.0
        self._cmd = (0.0, 0.0)
        self._time = 0.0
        self._bump_left = False
        self._bump_right = False
        self.forced_sensors: dict[str, bool] = {}
        """Sensor flags a test forces on (e.g. ``{"wheel_drop_left": True}``)."""
        self.obstacles: list[tuple[float, float, float]] = []
        for ob in obstacles:
            self.add_obstacle(*ob)

    def _sim_clock(self) -> float:
        return self._time

    # -- life cycle -------------------------------------------------------------------
    def open_link(self) -> None:
        """Nothing to open: a simulated robot is ready at once (:meth:`connect` calls it)."""

    def close_link(self) -> None:
        """Stop at once (command and motion); :meth:`close` calls it and then disconnects."""
        self._cmd = (0.0, 0.0)
        self._v = self._omega = 0.0

    # -- state ----------------------------------------------------------------------------
    @property
    def time(self) -> float:
        """Simulated seconds since construction."""
        return self._time

    @property
    def pose(self) -> Pose2D:
        """The robot's true world pose now: ``x``, ``y`` (m), ``yaw`` (rad, REP-103)."""
        return Pose2D(float(self._pose[0]), float(self._pose[1]), float(self._pose[2]))

    def pose_array(self) -> np.ndarray:
        """:attr:`pose` as a new ``(3,)`` array ``(x, y, yaw)`` (m, m, rad)."""
        return self._pose.copy()

    def set_pose(self, pose: Any) -> None:
        """Teleport the robot to ``pose`` ``(x, y, yaw)`` (m, m, rad); its speed is kept."""
        p = check_pose(pose, "pose")
        if p.shape != (3,):
            raise ValueError(f"pose: expected one pose (x, y, yaw), got shape {p.shape}")
        self._pose = p.copy()

    @property
    def velocity(self) -> tuple[float, float]:
        """The actual ``(v, omega)`` (after the acceleration limits)."""
        return self._v, self._omega

    @property
    def command(self) -> tuple[float, float]:
        """The last applied command ``(v, omega)`` (after the speed limits)."""
        return self._cmd

    def add_obstacle(self, x: float, y: float, radius: float) -> None:
        """A circular obstacle (m); touching it presses the bumper and blocks motion."""
        ob = (check_real(x, "x"), check_real(y, "y"), check_number(radius, "radius", allow_zero=True, unit="metres"))
        self.obstacles.append(ob)

    # -- motion ---------------------------------------------------------------------------
    def apply_velocity(self, v: float, omega: float) -> tuple[float, float]:
        """Take ``(v, omega)`` as the command that :meth:`step` ramps the motion toward."""
        self._cmd = (v, omega)
        return v, omega

    _CONTACT_TOL = 1e-4  # m: a body this close to an obstacle presses the bumper

    def _penetrates(self, pose: np.ndarray) -> bool:
        return any(math.hypot(ox - pose[0], oy - pose[1]) < self.radius + orad for ox, oy, orad in self.obstacles)

    def _contact(self, pose: np.ndarray) -> tuple[bool, bool]:
        """Bumper state at *pose*: (left, right) for obstacles touching the front half."""
        left = right = False
        for ox, oy, orad in self.obstacles:
            dx, dy = ox - pose[0], oy - pose[1]
            if math.hypot(dx, dy) <= self.radius + orad + self._CONTACT_TOL:
                rel = math.atan2(dy, dx) - pose[2]
                rel = float(wrap_angle(rel))
                if abs(rel) <= math.pi / 2:
                    if rel >= -1e-9:
                        left = True
                    if rel <= 1e-9:
                        right = True
        return left, right

    def step(self, dt: float) -> Pose2D:
        """Advance simulated time by ``dt`` seconds; returns the new pose."""
        dt = check_number(dt, "dt", allow_zero=True, unit="seconds")
        n = max(1, int(math.ceil(dt / self.max_substep - 1e-9)))
        h = dt / n
        lim = self.limits
        for _ in range(n):
            self.check_watchdog()
            tv, to = self._cmd if self.is_connected else (0.0, 0.0)
            self._v = _approach(self._v, tv, lim.max_accel * h)
            self._omega = _approach(self._omega, to, lim.max_alpha * h)
            x, y, yaw = self._pose
            half = self._omega * h / 2.0
            mid = yaw + half  # the chord of an arc points along the mean heading
            chord = self._v * h * (math.sin(half) / half if abs(half) > 1e-12 else 1.0)  # exact arc length
            new = np.array([x + chord * math.cos(mid), y + chord * math.sin(mid),
                            wrap_angle(yaw + self._omega * h)])
            if self.obstacles and self._penetrates(new) and not self._penetrates(self._pose):
                # stop at the contact: the largest fraction of the step that stays outside
                lo, hi = 0.0, 1.0
                for _ in range(30):
                    mid_f = (lo + hi) / 2.0
                    trial = self._pose + (new - self._pose) * mid_f
                    lo, hi = (mid_f, hi) if not self._penetrates(trial) else (lo, mid_f)
                new[:2] = self._pose[:2] + (new[:2] - self._pose[:2]) * lo
                self._v = 0.0
            self._bump_left, self._bump_right = self._contact(new)
            self._pose = new
            self._time += h
        return self.pose

    def step_to(self, t: float) -> Pose2D:
        """Advance simulated time to ``t`` seconds (no-op if already there).

        For a front end that runs the simulation against a wall clock: it calls
        ``step_to(time.monotonic() - t0)`` in its loop; the robot itself never reads a clock.
        """
        t = check_real(t, "t")
        if t > self._time:
            self.step(t - self._time)
            self._time = t  # exactly, without the substeps' rounding
        return self.pose

    def read_sensors(self) -> SensorState:
        self._require_connected()
        kw: dict[str, Any] = {"bump_left": self._bump_left, "bump_right": self._bump_right}
        kw.update(self.forced_sensors)
        return SensorState(**kw)

    def __repr__(self) -> str:
        p = self.pose
        return f"SimRobot({self.name!r}, pose=({p.x:.3f}, {p.y:.3f}, {p.yaw:.3f}), t={self._time:.3f} s)"
