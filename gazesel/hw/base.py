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
  link raises :class:`RobotConnectionError` (also a ``ConnectionError``);
* a driver implements public hooks that the base class's methods call (as python-can's
  ``send`` and its documented hook): :meth:`Robot.open_link`, :meth:`Robot.apply_velocity`,
  :meth:`Robot.close_link` and :meth:`Robot.read_sensors`; the life cycle, the clipping, the
  errors and the command **watchdog** live in :class:`Robot`, once, for every driver.

:mod:`gazesel.hw.drivers` finds drivers by name (``"create"``, ``"ros2"``, ``"sim"``, a
registered one, or ``"module:Class"``); docs/hardware.md shows a driver in a few lines.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from abc import ABC, abstractmethod
from collections.abc import Callable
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

_log = logging.getLogger(__name__)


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
    """A differential-drive robot: connect, drive ``(v, omega)``, stop, read sensors, close.

    A driver subclasses it and implements four public hooks; the base class runs the life
    cycle, the limits, the errors and the watchdog around them::

        class LabBase(Robot):
            def __init__(self, host: str, watchdog_timeout: float | None = 0.5) -> None:
                super().__init__(Limits(max_v=0.4, max_omega=2.0), watchdog_timeout=watchdog_timeout)
                self.host = host
                self.api = None

            def open_link(self) -> None:            # called by connect()
                self.api = lab.connect(self.host)

            def apply_velocity(self, v: float, omega: float) -> None:   # called by drive()
                self.api.set_velocity(v, omega)     # None: it does what it was told

            def close_link(self) -> None:           # called by close(): stop, then release
                if self.api is not None:
                    self.api.set_velocity(0.0, 0.0)
                    self.api.shutdown()
                    self.api = None

            def read_sensors(self) -> SensorState:
                return SensorState(bump_left=self.api.bumper())

    Templates and their hooks:

    ==========================  =========================================================
    template (do not override)  hook (the driver implements it)
    ==========================  =========================================================
    :meth:`connect`             :meth:`open_link` (open the port, start the base)
    :meth:`drive`, :meth:`stop` :meth:`apply_velocity` (send a command inside the limits)
    :meth:`close`               :meth:`close_link` (stop the motors, release the link)
    (none)                      :meth:`read_sensors` (bumps, wheel drops, cliffs, battery)
    ==========================  =========================================================

    :attr:`is_connected` is True between a successful :meth:`connect` and :meth:`close`; a
    driver whose link can break on its own (a serial error) overrides it to say so.

    **Watchdog.** With ``watchdog_timeout`` seconds (default 0.5 s; ``None`` disables it) a
    background thread started by :meth:`connect` checks every ``min(0.05, timeout / 4)`` s
    and, when the last applied command moves the wheels and no command has come for longer
    than the timeout, applies a stop (``apply_velocity(0.0, 0.0)``), counts it in
    :attr:`watchdog_stops` and stops checking until the next moving command. Commands and
    the watchdog's stop are serialised (one lock), so a stop never overtakes a newer command.
    A driver on simulated time passes its own ``clock`` and ``watchdog_thread=False`` and
    calls :meth:`check_watchdog` as its time advances (:class:`~gazesel.hw.twin.SimRobot`).

    **Errors.** A hook raises :class:`RobotConnectionError` (or a subclass) when the link
    breaks; :meth:`drive` then closes the robot (:meth:`close`, so :meth:`close_link` tries
    to stop the motors) and re-raises it, and the watchdog does the same.
    """

    limits: Limits
    """The speed limits :meth:`drive` clips every command to."""
    watchdog_timeout: float | None
    """Seconds without a command after which a moving robot is stopped (``None``: no watchdog)."""
    watchdog_stops: int
    """How many times the watchdog has stopped the motors."""

    def __init__(
        self,
        limits: Limits,
        *,
        watchdog_timeout: float | None = 0.5,
        clock: Callable[[], float] = time.monotonic,
        watchdog_thread: bool = True,
    ) -> None:
        if not isinstance(limits, Limits):
            raise TypeError(f"limits: expected a gazesel.hw.Limits, got {type(limits).__name__}")
        if watchdog_timeout is not None:
            watchdog_timeout = check_number(watchdog_timeout, "watchdog_timeout", unit="seconds")
        if not callable(clock):
            raise TypeError(f"clock: expected a callable returning seconds, got {type(clock).__name__}")
        if not isinstance(watchdog_thread, bool):
            raise TypeError(f"watchdog_thread: expected a bool, got {type(watchdog_thread).__name__}")
        self.limits = limits
        self.watchdog_timeout = watchdog_timeout
        self.watchdog_stops = 0
        self._robot_clock = clock
        self._robot_watchdog_thread = watchdog_thread
        self._robot_lock = threading.RLock()  # commands, the watchdog's stop, connect and close
        self._robot_wake = threading.Event()
        self._robot_watchdog: threading.Thread | None = None
        self._robot_linked = False
        self._robot_moving = False
        self._robot_last_command = 0.0

    # -- life cycle -------------------------------------------------------------
    @property
    def is_connected(self) -> bool:
        """True between a successful :meth:`connect` and :meth:`close`."""
        return self._robot_linked

    def connect(self) -> None:
        """Open the link and make the robot ready to drive; a no-op when connected.

        Calls :meth:`open_link`, then starts the watchdog. An error of :meth:`open_link`
        propagates and the robot stays unconnected.
        """
        with self._robot_lock:
            if self.is_connected:
                return
            self.open_link()
            self._robot_linked = True
            self._robot_last_command = self._robot_clock()
            self._robot_moving = False
        self._start_watchdog()

    def close(self) -> None:
        """Stop the watchdog, then the motors, and release the link; safe to call any number of times.

        Calls :meth:`close_link` (also for a robot that is not connected: the hook is idempotent).
        """
        self._stop_watchdog()
        with self._robot_lock:
            self._robot_moving = False
            self._robot_linked = False
            self.close_link()

    @abstractmethod
    def open_link(self) -> None:
        """Hook of :meth:`connect`: open the link and make the robot ready to drive.

        Called only when :attr:`is_connected` is false, never at construction. Raise
        :class:`RobotConnectionError` (or a ``ConnectionError``) when the robot cannot be reached.
        """

    @abstractmethod
    def close_link(self) -> None:
        """Hook of :meth:`close`: stop the motors, then release the link.

        Called on every :meth:`close`, also when nothing is open (do nothing then), so it
        must be idempotent; best effort: a failing stop should not keep the link from closing.
        """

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
        """Drive at ``v`` m/s and ``omega`` rad/s; returns the command actually applied.

        The request is clipped to :attr:`limits` (:meth:`Limits.clip`) and handed to
        :meth:`apply_velocity`; its answer is the applied part of the returned
        :class:`DriveCommand`. A :class:`RobotConnectionError` of the hook closes the robot
        and propagates.
        """
        rv = check_real(v, "v")
        ro = check_real(omega, "omega")
        self._require_connected()
        cv, co = self.limits.clip(rv, ro)
        try:
            with self._robot_lock:
                self._require_connected()
                av, ao = self._applied(self.apply_velocity(cv, co), cv, co)
                self._robot_last_command = self._robot_clock()
                self._robot_moving = (av, ao) != (0.0, 0.0)
        except RobotConnectionError:
            self.close()
            raise
        return DriveCommand(av, ao, rv, ro)

    def _applied(self, answer: Any, v: float, omega: float) -> tuple[float, float]:
        if answer is None:
            return v, omega
        if isinstance(answer, tuple) and len(answer) == 2:
            av, ao = answer
            if all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in answer):
                return float(av), float(ao)
        raise TypeError(f"{type(self).__name__}.apply_velocity: expected None or a tuple (v, omega) of two "
                        f"finite numbers, got {answer!r}")

    def stop(self) -> DriveCommand:
        """Stop both wheels (``drive(0.0, 0.0)``)."""
        return self.drive(0.0, 0.0)

    @abstractmethod
    def apply_velocity(self, v: float, omega: float) -> tuple[float, float] | None:
        """Hook of :meth:`drive` and the watchdog: send ``(v, omega)`` (m/s, rad/s), already inside the limits.

        Called with the robot connected and the command lock held (never at the same time
        as another command). Return what the robot will do, ``(v, omega)`` after any
        quantisation of the wire protocol, or ``None`` when it does exactly what it was
        sent. Raise :class:`RobotConnectionError` when the link has broken (:meth:`drive`
        then closes the robot; a hook must not call :meth:`close` itself).
        """

    @property
    def moving(self) -> bool:
        """Whether the last command applied (by :meth:`drive` or the watchdog) moves the wheels."""
        return self._robot_moving

    def note_stopped(self) -> None:
        """Record that the wheels stopped without a command (the robot's own safety stop).

        For drivers that learn of such a stop: the watchdog then has nothing to stop.
        """
        self._robot_moving = False

    # -- watchdog ---------------------------------------------------------------
    def check_watchdog(self) -> bool:
        """Stop a robot that moves with no command for more than ``watchdog_timeout`` s; True when it did.

        The watchdog thread calls it every period; a driver without the thread (simulated
        time) calls it itself. Errors of :meth:`apply_velocity` propagate.
        """
        timeout = self.watchdog_timeout
        if timeout is None or not self._robot_moving:
            return False
        with self._robot_lock:
            if not (self._robot_moving and self.is_connected
                    and self._robot_clock() - self._robot_last_command > timeout):
                return False
            self.apply_velocity(0.0, 0.0)
            self._robot_moving = False
            self.watchdog_stops += 1
            return True

    def _start_watchdog(self) -> None:
        if self.watchdog_timeout is None or not self._robot_watchdog_thread:
            return
        self._stop_watchdog()
        self._robot_wake.clear()
        thread = threading.Thread(target=self._watch, name=f"gazesel-watchdog-{type(self).__name__}", daemon=True)
        self._robot_watchdog = thread
        thread.start()

    def _stop_watchdog(self) -> None:
        self._robot_wake.set()
        thread = self._robot_watchdog
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout=5.0)
        self._robot_watchdog = None

    def _watch(self) -> None:
        timeout = self.watchdog_timeout
        assert timeout is not None
        wake = self._robot_wake
        period = min(0.05, timeout / 4.0)
        while not wake.wait(self._watch_wait(timeout, period)):
            if not self.is_connected:
                return
            try:
                self.check_watchdog()
            except RobotConnectionError as exc:
                _log.warning("%s: the watchdog's stop failed (%s); closing", type(self).__name__, exc)
                self.close()
                return
            except Exception as exc:
                _log.warning("%s: the watchdog's stop failed (%s); the watchdog ends", type(self).__name__, exc)
                return

    def _watch_wait(self, timeout: float, period: float) -> float:
        """Seconds until the watchdog looks again: a moving robot's deadline (a millisecond after
        its last command's ``timeout`` runs out, so the stop comes on time, not up to a period
        late), at most ``period``."""
        if not self._robot_moving:
            return period
        due = self._robot_last_command + timeout - self._robot_clock() + 1e-3
        return min(period, max(1e-3, due))

    # -- sensors ----------------------------------------------------------------
    @abstractmethod
    def read_sensors(self) -> SensorState:
        """The current bump, wheel-drop, cliff and battery state (a field the robot does not
        report keeps its default); raises :class:`NotConnectedError` when not connected."""
