"""Drive a selected robot up to the person who selected it (paper III-D, Fig. 10).

The paper's behaviour, with every number configurable in :class:`ApproachConfig`:

* the matched face **in view**: turn to keep it centred within +-10 degrees and drive
  toward it until about 35 cm;
* the face **not in view**: compute alpha (Eq 7, :func:`gazesel.geometry.bearing`) from
  the robot's pose to the person's world position, turn toward it (left when alpha > 0)
  and drive forward while ``|alpha| < 10`` degrees; once the face is seen again, the
  first rule applies;
* **stop** when deselected or on a bump (the bump stop latches until :meth:`reset`).

:class:`ApproachConfig`'s defaults are gazesel's: ``return_home`` after 2 s, ``engage_hold``
8 s, ``switch_hold`` 0 and ``engage_margin`` 0.15 m; :data:`gazesel.methods.PAPER` turns
them off (the paper's behaviour).

With ``return_home`` (not in the paper) a robot whose
selection has been withdrawn for ``return_delay`` seconds after it moved goes back to where
it stood when it was selected (state ``RETURNING``: turn toward that spot, drive there,
turn to the heading it had), instead of stopping where it is, e.g. next to someone who
never looked at it. Until the delay has passed it waits (``WAITING``), so a selection that
drops out for a moment does not send it away. A bump while returning ends the return
there; a new selection interrupts it (the spot is kept). The delay is timed with the
``now`` the caller passes to :meth:`ApproachController.update` (seconds, any monotonic
clock; the controller reads no clock itself).

With ``engage_hold=T`` (not in the paper; 0: off) a robot that
has ARRIVED at the person who selected it stays engaged with that person: a change of its
selection (to nobody, or to another person: pass ``identity=``) is followed only once it has
lasted ``T`` seconds; until then the robot stands still (state ``HOLDING``). A selection
that comes back to the engaged person within ``T`` changes nothing. When the change has
held, the robot follows it as if it had just happened, except that ``return_home``'s
``return_delay`` counts from the moment the selection was withdrawn (so the two waits do
not add up). A bump ends the engagement at once (the robot then does what its current
selection asks, and the bump latches as usual); :meth:`ApproachController.reset` ends it
too. The hold is timed with ``now``, like ``return_delay``. ``switch_hold`` sets a different
hold for a change to another person (``None``: ``engage_hold``; ``0``: a change to another
person is followed at once, only a withdrawal is held): a robot that arrived at the wrong
person is then corrected without delay. A change through nobody to another person counts
from its start, with the hold of whatever the selection is now. ``engage_margin`` (m; 0: at
arrival only) engages a robot already while it approaches, once it is within that distance of its
stopping distance (the braking profile makes the last centimetres slow).

How it avoids oscillation and overshoot (decisions, the paper gives no control law):

* turn rate ``omega = sign(a) * min(max_omega, k_omega |a|, sqrt(2 max_alpha |a|))``: a
  proportional law that never asks for more turn than can be braked to zero at
  ``max_alpha`` before the heading error ``a`` is gone, so it does not swing past;
* forward speed ``v = min(max_v, k_v e, sqrt(2 max_accel e)) * (1 - |a| / tolerance)``
  with ``e = distance - stop_distance``: zero at the +-10 degree edge (so the switch
  between turning and driving is continuous, no chattering) and a braking profile that
  reaches the stopping distance with zero speed, never beyond it;
* arrival latches (``ARRIVED``) within ``arrive_tolerance`` and re-arms only when the
  person moves ``rearm_distance`` further away.

The controller is a pure function of what it is given plus those latches: no clock, no
sleeps, so the simulation can run it at any simulated rate.
"""

from __future__ import annotations

import math
from collections.abc import Hashable
from dataclasses import dataclass
from enum import Enum
from typing import Any

from .._validate import Range, check_point, check_pose, check_ranges, ranged
from ..geometry import bearing, relative_position
from .base import check_speed

__all__ = ["ApproachConfig", "ApproachState", "ApproachCommand", "ApproachController"]

_ANYONE = object()  # the engagement key of a selection given without an identity


class ApproachState(str, Enum):
    """What :meth:`ApproachController.update` is doing this step (the value is a stable string)."""

    IDLE = "idle"  # not selected
    BUMPED = "bumped"  # stopped by a bump; latched until reset()
    NO_TARGET = "no_target"  # selected, but neither the face nor the person's position is known
    TURNING = "turning"  # turning toward the person, |alpha| >= tolerance
    APPROACHING = "approaching"  # driving toward the person
    ARRIVED = "arrived"  # at the stopping distance
    WAITING = "waiting"  # deselected after moving: waiting return_delay before going back (return_home)
    RETURNING = "returning"  # deselected after moving: going back to where it was selected (return_home)
    HOLDING = "holding"  # engaged (arrived); its selection changed less than engage_hold ago (engage_hold)


_METRES = Range(0.0, 100.0, low_open=True, unit="metres")
_TOLERANCE = Range(0.0, math.pi, low_open=True, high_open=True, unit="radians")
_GAIN = Range(0.0, 1000.0, low_open=True)
_HOLD = Range(0.0, 86_400.0, unit="seconds")


@dataclass(frozen=True)
class ApproachConfig:
    """Every number of the behaviour (SI units; angles in radians); the defaults are gazesel's.

    ``stop_distance`` 0.35 m and the two 10 degree tolerances are the paper's values;
    the rest are this implementation's choices. ``return_home`` (bool) makes a deselected
    robot drive back to where it was selected; it is home within ``home_tolerance`` metres
    (and then turns to its old heading within ``center_tolerance``) and it starts back once the
selection has been withdrawn for ``return_delay`` seconds (0: at once). ``engage_hold``
    (s, 0: off) keeps a robot that has arrived at the person who selected it engaged with
    them until a change of its selection has lasted that long (see the module doc);
    ``switch_hold`` (s, ``None``: ``engage_hold``) is that time for a change to another person;
    ``engage_margin`` (m, 0: at arrival only) engages it once it is within that distance of
    its stopping distance.

    Each number has one range, declared on its field and checked here (so also for a method
    file and the command line): distances in (0, 100] m (``arrive_tolerance`` and
    ``engage_margin`` from 0), the tolerances in (0, pi) rad, speeds in (0, 100], gains and
    accelerations in (0, 1000], times in [0, 86400] s.
    """

    stop_distance: float = ranged(0.35, _METRES)
    center_tolerance: float = ranged(math.radians(10.0), _TOLERANCE)
    search_tolerance: float = ranged(math.radians(10.0), _TOLERANCE)
    max_v: float = ranged(0.3, Range(0.0, 100.0, low_open=True, unit="m/s"))
    max_omega: float = ranged(1.5, Range(0.0, 100.0, low_open=True, unit="rad/s"))
    k_v: float = ranged(1.0, _GAIN)
    k_omega: float = ranged(2.0, _GAIN)
    max_accel: float = ranged(0.5, Range(0.0, 1000.0, low_open=True, unit="m/s^2"))
    max_alpha: float = ranged(3.0, Range(0.0, 1000.0, low_open=True, unit="rad/s^2"))
    arrive_tolerance: float = ranged(0.02, Range(0.0, 100.0, unit="metres"))
    rearm_distance: float = ranged(0.15, _METRES)
    return_home: bool = True
    home_tolerance: float = ranged(0.05, _METRES)
    return_delay: float = ranged(2.0, _HOLD)
    engage_hold: float = ranged(8.0, _HOLD)
    switch_hold: float | None = ranged(0.0, Range(0.0, 86_400.0, none=True, unit="seconds"))
    engage_margin: float = ranged(0.15, Range(0.0, 100.0, unit="metres"))

    def __post_init__(self) -> None:
        if not isinstance(self.return_home, bool):
            raise TypeError(f"ApproachConfig.return_home: expected a bool, got {type(self.return_home).__name__}")
        check_ranges(self, "ApproachConfig.")

    @classmethod
    def from_degrees(cls, center_tolerance_deg: float = 10.0, search_tolerance_deg: float = 10.0,
                     **kwargs: Any) -> ApproachConfig:
        """The tolerances in degrees (the unit is in the name), the rest in SI."""
        return cls(center_tolerance=math.radians(center_tolerance_deg),
                   search_tolerance=math.radians(search_tolerance_deg), **kwargs)


@dataclass(frozen=True)
class ApproachCommand:
    """What to send to the robot, and why: ``v`` (m/s), ``omega`` (rad/s), ``state``.

    ``alpha`` (rad) is the heading error used and ``distance`` (m) the distance to the
    person (``None`` without a target); ``source`` is ``"face"``, ``"world"`` or ``None``.
    """

    v: float
    omega: float
    state: ApproachState
    alpha: float | None = None
    distance: float | None = None
    source: str | None = None


class ApproachController:
    """The approach behaviour of a selected robot; one instance per robot."""

    def __init__(self, config: ApproachConfig | None = None) -> None:
        cfg = ApproachConfig() if config is None else config
        if not isinstance(cfg, ApproachConfig):
            raise TypeError(f"config: expected an ApproachConfig, got {type(cfg).__name__}")
        self.config = cfg
        self._bumped = False
        self._arrived_at: float | None = None
        self._home: tuple[float, float, float] | None = None  # where the robot stood when selected
        self._returning = False
        self._deselected_at: float | None = None
        self._engaged: Any = None  # with engage_hold: the selection it arrived under (_ANYONE: no identity given)
        self._changed_at: float | None = None  # when the selection last stopped being the engaged one

    def reset(self) -> None:
        """Clear the bump and arrival latches and the engagement (e.g. on a new selection)."""
        self._bumped = False
        self._arrived_at = None
        self._engaged = None
        self._changed_at = None

    @property
    def engaged(self) -> Any:
        """With ``engage_hold``: the identity the robot is engaged with (it arrived at them),
        ``True`` when it was selected without an ``identity``, or ``None`` (not engaged)."""
        return None if self._engaged is None else (True if self._engaged is _ANYONE else self._engaged)

    @property
    def home(self) -> tuple[float, float, float] | None:
        """With ``return_home``: the pose ``(x, y, yaw)`` the robot goes back to when deselected."""
        return self._home

    @property
    def state_latched(self) -> str | None:
        """The latch that holds the robot still: ``"bumped"`` (until :meth:`reset` or a
        deselection), ``"arrived"`` (until the person moves ``rearm_distance`` away), or ``None``."""
        if self._bumped:
            return "bumped"
        if self._arrived_at is not None:
            return "arrived"
        return None

    def update(
        self,
        robot_pose: Any = None,
        *,
        face: Any = None,
        person: Any = None,
        selected: bool = True,
        identity: Hashable | None = None,
        bumped: bool = False,
        now: float | None = None,
    ) -> ApproachCommand:
        """One control step.

        ``face`` is the matched face's position ``(dx, dy)`` in the robot frame (m, x
        forward, y left), or ``None`` when it is not in view. ``person`` is the person's
        world position ``(x, y)`` (or a pose whose yaw is ignored) and ``robot_pose`` the
        robot's world pose ``(x, y, yaw)``; both are needed when the face is not in view.
        ``identity`` names the person who selected the robot (optional; with
        ``engage_hold`` it tells a change of person from the same selection; only with
        ``selected``). ``now`` (s, monotonic) times ``return_delay`` and ``engage_hold``;
        it is required while deselected with ``return_home`` and a delay, and while an
        engaged robot's selection differs from the one it arrived under.
        """
        cfg = self.config
        if identity is not None and not selected:
            raise ValueError(f"identity: given ({identity!r}) with selected=False"[:200])
        key = (_ANYONE if identity is None else identity) if selected else None
        if bumped:
            self._engaged = self._changed_at = None  # a bump ends the engagement
        elif self._engaged is not None:
            if key == self._engaged:
                self._changed_at = None
            else:
                if now is None:
                    raise ValueError("now: needed (seconds) with engage_hold while the selection "
                                     "differs from the engaged one")
                t = check_speed(now, "now")
                if self._changed_at is None or t < self._changed_at:
                    self._changed_at = t
                hold = cfg.engage_hold if key is None or cfg.switch_hold is None else cfg.switch_hold
                if t - self._changed_at < hold - 1e-9:  # (a sum of frame times may fall short)
                    return ApproachCommand(0.0, 0.0, ApproachState.HOLDING)  # engaged: wait for the change to last
                changed_at = self._changed_at
                self._engaged = self._changed_at = None  # the change held: follow it
                self._arrived_at = None  # the arrival was at the person it leaves
                if not selected:
                    self._deselected_at = changed_at  # return_delay counts from the withdrawal
        cmd = self._step(robot_pose, face, person, bool(selected), bool(bumped), now)
        if (cfg.engage_hold > 0.0 or (cfg.switch_hold or 0.0) > 0.0) and (
                cmd.state is ApproachState.ARRIVED
                or (cfg.engage_margin > 0.0 and cmd.state in (ApproachState.APPROACHING, ApproachState.TURNING)
                    and cmd.distance is not None and cmd.distance - cfg.stop_distance <= cfg.engage_margin)):
            self._engaged = key
        return cmd

    def _step(self, robot_pose: Any, face: Any, person: Any, selected: bool, bumped: bool,
              now: float | None) -> ApproachCommand:
        cfg = self.config
        if bumped:
            self._bumped = True
        if cfg.return_home and robot_pose is not None:
            here = check_pose(robot_pose, "robot_pose")
            if here.shape != (3,):
                raise ValueError(f"robot_pose: expected one pose (x, y, yaw), got shape {here.shape}")
            if not selected:
                if bumped:
                    self._returning = False  # a bump ends the way back where it happened
                if not self._returning:
                    self._home = (float(here[0]), float(here[1]), float(here[2]))  # at rest: home follows
                    self.reset()
                    return ApproachCommand(0.0, 0.0, ApproachState.IDLE)
                self.reset()
                if cfg.return_delay > 0.0:
                    if now is None:
                        raise ValueError("now: needed (seconds) with return_home and a return_delay while deselected")
                    t = check_speed(now, "now")
                    if self._deselected_at is None or t < self._deselected_at:
                        self._deselected_at = t
                    if t - self._deselected_at < cfg.return_delay:
                        return ApproachCommand(0.0, 0.0, ApproachState.WAITING)  # a dropout, perhaps: wait
                return self._go_home(here)
            self._deselected_at = None
            if self._home is None:
                self._home = (float(here[0]), float(here[1]), float(here[2]))
            self._returning = True  # from now on a deselection sends it back (if it moved)
        if not selected:
            self.reset()
            return ApproachCommand(0.0, 0.0, ApproachState.IDLE)
        if self._bumped:
            return ApproachCommand(0.0, 0.0, ApproachState.BUMPED)

        if face is not None:
            f = check_point(face, "face")
            if f.shape != (2,):
                raise ValueError(f"face: expected one position (dx, dy), got shape {f.shape}")
            dx, dy = float(f[0]), float(f[1])
            if dx == 0.0 and dy == 0.0:
                raise ValueError("face: a face at the robot origin (0, 0) has no direction")
            alpha = math.atan2(dy, dx)
            distance = math.hypot(dx, dy)
            tol = cfg.center_tolerance
            source = "face"
        elif person is not None:
            if robot_pose is None:
                raise ValueError("robot_pose: needed with person= when the face is not in view")
            r = check_pose(robot_pose, "robot_pose")
            q = check_point(person, "person")
            if r.shape != (3,) or q.shape != (2,):
                raise ValueError("robot_pose, person: expected one pose (3,) and one point (2,), "
                                 f"got {r.shape}, {q.shape}")
            ex, ey = relative_position(r, q)
            distance = math.hypot(float(ex), float(ey))
            if distance == 0.0:
                return self._arrive(0.0, 0.0, "world")
            alpha = float(bearing(r, q))  # Eq 7
            tol = cfg.search_tolerance
            source = "world"
        else:
            return ApproachCommand(0.0, 0.0, ApproachState.NO_TARGET)

        omega = self._turn(alpha)
        excess = distance - cfg.stop_distance
        if self._arrived_at is not None:
            if distance > self._arrived_at + cfg.rearm_distance:
                self._arrived_at = None
            else:
                return self._arrive(alpha, distance, source)
        if excess <= cfg.arrive_tolerance:
            self._arrived_at = distance
            return self._arrive(alpha, distance, source)

        heading = max(0.0, 1.0 - abs(alpha) / tol)
        v = min(cfg.max_v, cfg.k_v * excess, math.sqrt(2.0 * cfg.max_accel * excess)) * heading
        state = ApproachState.APPROACHING if v > 0.0 else ApproachState.TURNING
        return ApproachCommand(v, omega, state, alpha, distance, source)

    def _go_home(self, here: Any) -> ApproachCommand:
        """One step back to :attr:`home`: turn toward it, drive there, turn to its heading."""
        cfg = self.config
        assert self._home is not None  # set whenever a selection starts (see _step)
        hx, hy, hyaw = self._home
        ex, ey = relative_position(here, (hx, hy))
        distance = math.hypot(float(ex), float(ey))
        if distance <= cfg.home_tolerance:
            err = math.remainder(hyaw - float(here[2]), 2.0 * math.pi)
            if abs(err) <= cfg.center_tolerance:
                self._returning = False
                self._home = (float(here[0]), float(here[1]), float(here[2]))
                return ApproachCommand(0.0, 0.0, ApproachState.IDLE)
            return ApproachCommand(0.0, self._turn(err), ApproachState.RETURNING, err, distance, "home")
        alpha = float(bearing(here, (hx, hy)))
        heading = max(0.0, 1.0 - abs(alpha) / cfg.search_tolerance)
        v = min(cfg.max_v, cfg.k_v * distance, math.sqrt(2.0 * cfg.max_accel * distance)) * heading
        return ApproachCommand(v, self._turn(alpha), ApproachState.RETURNING, alpha, distance, "home")

    def _turn(self, alpha: float) -> float:
        cfg = self.config
        mag = min(cfg.max_omega, cfg.k_omega * abs(alpha), math.sqrt(2.0 * cfg.max_alpha * abs(alpha)))
        return math.copysign(mag, alpha) if alpha != 0.0 else 0.0

    def _arrive(self, alpha: float, distance: float, source: str) -> ApproachCommand:
        # At the person: no more driving; keep facing them only if they drift out of the band.
        tol = self.config.center_tolerance
        omega = self._turn(alpha) if abs(alpha) > tol else 0.0
        return ApproachCommand(0.0, omega, ApproachState.ARRIVED, alpha, distance, source)
