"""The robot interface every driver implements, its errors and its plain values.

After python-can's ``BusABC`` and lerobot's robots:

* construction never touches hardware; :meth:`Robot.connect` does, and is idempotent;
* :meth:`Robot.close` stops the motors first, is idempotent and never raises for an
  already closed robot; every robot is a context manager (``with`` connects and closes);
* :meth:`Robot.drive` takes ``v`` (m/s, forward positive) and ``omega`` (rad/s,
  counter-clockwise positive, REP-103) and returns the :class:`DriveCommand` actually
  applied after clipping to the robot's :class:`Limits`; clipping is reported, never
  silent;
* using a robot that is not connected raises :class:`NotConnectedError`, a subclass of
  the built-in ``ConnectionError`` (as python-can's errors subclass built-ins); a broken
  link raises :class:`RobotConnectionError` (also a ``ConnectionError``).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any, Self

from .._validate import check_number, check_real

__all__ = [
    "RobotError",
    "NotConnectedError",
    "RobotConnectionError",
    "Limits",
    "DriveCommand",
    "SensorState",
    "Robot",
]


class RobotError(Exception):
    """Base class of the errors raised by :mod:`gazesel.hw` robots."""


class NotConnectedError(RobotError, ConnectionError):
    """The robot was used before :meth:`Robot.connect` or after :meth:`Robot.close`."""


class RobotConnectionError(RobotError, ConnectionError):
    """The link to the robot failed (serial error, time-out, protocol error).

    The driver has tried to stop the motors and has closed itself before raising.
    """


def check_speed(value: Any, name: str) -> float:
    """A finite real number as ``float``: :func:`gazesel._validate.check_real` (kept for the
    approach controller until it calls ``check_real`` itself)."""
    return check_real(value, name)


@dataclass(frozen=True)
class Limits:
    """Speed limits of a differential-drive robot.

    ``max_v`` (m/s) bounds the forward speed, ``max_omega`` (rad/s) the turn rate and
    ``max_wheel_speed`` (m/s) each wheel; ``wheel_base`` (m) is the distance between the
    wheels, which couples the three (a wheel runs at ``v -+ omega * wheel_base / 2``).
    ``max_accel`` (m/s^2) and ``max_alpha`` (rad/s^2) bound accelerations where a
    driver models them (:class:`~gazesel.hw.twin.SimRobot`); ``inf`` means unbounded.
    """

    max_v: float
    max_omega: float
    max_wheel_speed: float = math.inf
    wheel_base: float = 0.0
    max_accel: float = math.inf
    max_alpha: float = math.inf

    def __post_init__(self) -> None:
        for name in ("max_v", "max_omega", "max_wheel_speed", "max_accel", "max_alpha"):
            object.__setattr__(self, name, check_number(getattr(self, name), f"Limits.{name}", allow_inf=True))
        wb = check_number(self.wheel_base, "Limits.wheel_base", allow_zero=True, unit="metres")
        object.__setattr__(self, "wheel_base", wb)
        if math.isfinite(self.max_wheel_speed) and wb == 0.0:
            raise ValueError("Limits.wheel_base: a wheel speed limit needs the wheel base (> 0 m)")

    def clip(self, v: float, omega: float) -> tuple[float, float]:
        """Clip ``(v, omega)`` to the limits, keeping the curvature ``omega / v``.

        The command is scaled down as a whole (both components by one factor), so the
        robot still drives the same arc, only slower. This is what a person approaching
        behaviour needs: a clipped turn toward someone remains a turn toward them.
        """
        scale = 1.0
        if abs(v) > self.max_v:
            scale = min(scale, self.max_v / abs(v))
        if abs(omega) > self.max_omega:
            scale = min(scale, self.max_omega / abs(omega))
        if math.isfinite(self.max_wheel_speed):
            wheel = abs(v) + abs(omega) * self.wheel_base / 2.0
            if wheel > self.max_wheel_speed:
                scale = min(scale, self.max_wheel_speed / wheel)
        if scale >= 1.0:
            return v, omega
        # scaled; the clamps only absorb the last-bit rounding of the product
        cv = math.copysign(min(abs(v * scale), self.max_v), v)
        co = math.copysign(min(abs(omega * scale), self.max_omega), omega)
        if math.isfinite(self.max_wheel_speed):
            while abs(cv) + abs(co) * self.wheel_base / 2.0 > self.max_wheel_speed:
                cv, co = math.nextafter(cv, 0.0), math.nextafter(co, 0.0)
        return cv, co


@dataclass(frozen=True)
class DriveCommand:
    """The command a robot applied: ``v`` (m/s), ``omega`` (rad/s).

    ``requested_v`` and ``requested_omega`` are what the caller asked for; ``clipped``
    says whether the two differ (limits, or the quantisation of a wire protocol).
    """

    v: float
    omega: float
    requested_v: float
    requested_omega: float

    @property
    def clipped(self) -> bool:
        """True when the limits changed the request (``v``/``omega`` differ from ``requested_*``)."""
        return not (
            math.isclose(self.v, self.requested_v, rel_tol=1e-9, abs_tol=1e-12)
            and math.isclose(self.omega, self.requested_omega, rel_tol=1e-9, abs_tol=1e-12)
        )

    @property
    def is_stop(self) -> bool:
        """True for a zero command (both ``v`` and ``omega`` are 0)."""
        return self.v == 0.0 and self.omega == 0.0


@dataclass(frozen=True)
class SensorState:
    """The safety-relevant sensors of a robot (iRobot Open Interface packets 7, 9-12, 21-26).

    Booleans are True when the event is active (bumper pressed, wheel dropped, cliff
    seen). Battery values are SI: ``voltage`` (V), ``current`` (A, negative while
    discharging), ``temperature`` (degrees Celsius, as the spec sends it), ``charge`` and
    ``capacity`` (Ah). A field is ``None`` when the robot does not report it.
    """

    bump_left: bool = False
    bump_right: bool = False
    wheel_drop_left: bool = False
    wheel_drop_right: bool = False
    wheel_drop_caster: bool | None = None
    cliff_left: bool = False
    cliff_front_left: bool = False
    cliff_front_right: bool = False
    cliff_right: bool = False
    charging_state: int | None = None
    voltage: float | None = None
    current: float | None = None
    temperature: float | None = None
    charge: float | None = None
    capacity: float | None = None
    oi_mode: int | None = None

    @property
    def bumped(self) -> bool:
        """Either bumper is pressed."""
        return self.bump_left or self.bump_right

    @property
    def wheel_dropped(self) -> bool:
        """Any wheel (left, right or the caster, when reported) has dropped."""
        return self.wheel_drop_left or self.wheel_drop_right or bool(self.wheel_drop_caster)

    @property
    def cliff(self) -> bool:
        """Any of the four cliff sensors sees a drop."""
        return self.cliff_left or self.cliff_front_left or self.cliff_front_right or self.cliff_right

    @property
    def safe_to_drive(self) -> bool:
        """No bump, no wheel drop and no cliff."""
        return not (self.bumped or self.wheel_dropped or self.cliff)

    @property
    def battery_fraction(self) -> float | None:
        """``charge / capacity`` in ``[0, 1]``, or ``None`` when unknown."""
        if self.charge is None or not self.capacity:
            return None
        return max(0.0, min(1.0, self.charge / self.capacity))


class Robot(ABC):
    """A differential-drive robot: connect, drive ``(v, omega)``, stop, read sensors, close."""

    limits: Limits

    def __init__(self, limits: Limits) -> None:
        if not isinstance(limits, Limits):
            raise TypeError(f"limits: expected a gazesel.hw.Limits, got {type(limits).__name__}")
        self.limits = limits

    # -- life cycle -------------------------------------------------------------
    @property
    @abstractmethod
    def is_connected(self) -> bool:
        """True between :meth:`connect` and :meth:`close`."""

    @abstractmethod
    def connect(self) -> None:
        """Open the link and make the robot ready to drive; a no-op when connected."""

    @abstractmethod
    def close(self) -> None:
        """Stop the motors and release the link; safe to call any number of times."""

    def __enter__(self) -> Self:
        self.connect()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def _require_connected(self) -> None:
        if not self.is_connected:
            raise NotConnectedError(f"{type(self).__name__}: not connected; call connect() first")

    # -- motion -----------------------------------------------------------------
    def drive(self, v: float, omega: float) -> DriveCommand:
        """Drive at ``v`` m/s and ``omega`` rad/s; returns the command actually applied."""
        rv = check_real(v, "v")
        ro = check_real(omega, "omega")
        self._require_connected()
        cv, co = self.limits.clip(rv, ro)
        av, ao = self._apply(cv, co)
        return DriveCommand(av, ao, rv, ro)

    def stop(self) -> DriveCommand:
        """Stop both wheels."""
        return self.drive(0.0, 0.0)

    @abstractmethod
    def _apply(self, v: float, omega: float) -> tuple[float, float]:
        """Send a command already inside the limits; return what the robot will do."""

    @abstractmethod
    def read_sensors(self) -> SensorState:
        """The current bump, wheel-drop, cliff and battery state."""
