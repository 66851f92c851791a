"""Optional smoothing of each track's measurements: swappable filters (norfair style).

A track filters two measurement vectors when they are given: its world face pose
``(x, y, yaw)`` (metres, radians) and its gaze offset ``theta`` (radians). A filter factory
builds one filter per track and per vector::

    factory.create_filter(z0, angular) -> filter
    filter.predict(dt)     # one step; dt in seconds, or None for the factory's default step
    filter.update(z)       # fold in a measurement of the same length as z0
    filter.estimate        # the current estimate, angles wrapped to (-pi, pi]

``angular`` marks which components are angles: their innovation ``z - Hx`` is wrapped with
:func:`gazesel.geometry.wrap_angle` before the update, and their estimate is wrapped after
every step, so a yaw crossing +-pi is smoothed through the seam, not the long way round.

:class:`NoFilterFactory` reports the last measurement unchanged: the paper's behaviour.
:class:`KalmanFilterFactory` runs a constant-velocity Kalman filter per component, its
numbers held by a :class:`SmoothingConfig`. The filter needs numpy only. Components are
independent (diagonal measurement and process noise, one position-velocity block per
component), so each is a 2x2 filter; predict is ``x = Fx, P = FPF' + Q`` and update uses
the Joseph form ``P = (I - KH) P (I - KH)' + KRK'``: the equations of
``filterpy.kalman.KalmanFilter``, which ``tests/test_tracking_smoothing.py`` checks it against.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import Final, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from .._validate import Range, as_real_array, check_finite, check_number, check_ranges, ranged
from ..geometry import wrap_angle

__all__ = [
    "PoseFilter",
    "FilterFactory",
    "NoFilter",
    "NoFilterFactory",
    "SmoothingConfig",
    "KalmanFilterFactory",
]


@runtime_checkable
class PoseFilter(Protocol):
    """One track's filter of one measurement vector."""

    def predict(self, dt: float | None) -> None: ...

    def update(self, z: NDArray[np.float64]) -> None: ...

    @property
    def estimate(self) -> NDArray[np.float64]: ...


@runtime_checkable
class FilterFactory(Protocol):
    """Builds a :class:`PoseFilter` from a track's first measurement."""

    def create_filter(self, z0: NDArray[np.float64], angular: Sequence[bool]) -> PoseFilter: ...


def _wrap_where(z: NDArray[np.float64], angular: NDArray[np.bool_]) -> NDArray[np.float64]:
    out = np.array(z, dtype=np.float64, copy=True)
    if angular.any():
        out[angular] = wrap_angle(out[angular])
    return out


class NoFilter:
    """Reports the last measurement (angles wrapped): no smoothing."""

    __slots__ = ("_z", "_angular")

    def __init__(self, z0: NDArray[np.float64], angular: Sequence[bool]) -> None:
        self._angular = np.asarray(angular, dtype=bool)
        self._z = _wrap_where(np.asarray(z0, dtype=np.float64), self._angular)

    def predict(self, dt: float | None) -> None:
        return None

    def update(self, z: NDArray[np.float64]) -> None:
        self._z = _wrap_where(np.asarray(z, dtype=np.float64), self._angular)

    @property
    def estimate(self) -> NDArray[np.float64]:
        return self._z.copy()


class NoFilterFactory:
    """The paper's behaviour: every track reports its last measurement."""

    def create_filter(self, z0: NDArray[np.float64], angular: Sequence[bool]) -> NoFilter:
        return NoFilter(z0, angular)

    def __repr__(self) -> str:
        return "NoFilterFactory()"


def _std(unit: str) -> Range:
    """The range of a standard deviation of :class:`SmoothingConfig` (in ``unit``)."""
    return Range(1e-6, 1e3, unit=unit)


@dataclasses.dataclass(frozen=True)
class SmoothingConfig:
    """The numbers of the constant-velocity track filter (SI units, angles in radians).

    Every field is a finite number in its range (below), stored as ``float``; the defaults
    are gazesel's, fixed numbers that never depend on a simulation's true noise. Each standard
    deviation lies in [1e-6, 1000] of its unit (its square, a variance, stays a normal float,
    so the filter's arithmetic never overflows or divides by zero) and ``dt`` in (0, 10] s.

    * ``position_std`` — measurement noise of a linear component (m): gazesel's measured
      face location accuracy (docs/accuracy.md).
    * ``angle_std`` — measurement noise of an angular component (rad): gazesel's measured
      head-pose yaw accuracy, 3.9 degrees (docs/accuracy.md).
    * ``acceleration_std`` — process noise of a linear component (m/s^2): walking people.
    * ``angular_acceleration_std`` — process noise of an angular component (rad/s^2): a gaze
      held on one robot for seconds.
    * ``initial_speed_std`` — prior on a new track's linear speed (m/s).
    * ``initial_angular_speed_std`` — prior on a new track's angular speed (rad/s).
    * ``dt`` — the step (s) used when the tracker is updated without timestamps: one frame
      of a 30 fps camera.
    """

    position_std: float = ranged(0.10, _std("metres"))
    angle_std: float = ranged(math.radians(3.9), _std("radians"))
    acceleration_std: float = ranged(2.0, _std("m/s^2"))
    angular_acceleration_std: float = ranged(0.3, _std("rad/s^2"))
    initial_speed_std: float = ranged(1.0, _std("m/s"))
    initial_angular_speed_std: float = ranged(2.0, _std("rad/s"))
    dt: float = ranged(1.0 / 30.0, Range(0.0, 10.0, low_open=True, unit="seconds"))

    def __post_init__(self) -> None:
        check_ranges(self)

    def factory(self) -> KalmanFilterFactory:
        """The :class:`KalmanFilterFactory` that builds filters with these numbers."""
        return KalmanFilterFactory(self)


_FIELDS = tuple(f.name for f in dataclasses.fields(SmoothingConfig))

DEFAULT_SMOOTHING: Final = SmoothingConfig()
"""gazesel's numbers, one shared instance: the default of every ``smoothing=`` argument (frozen, so sharing is safe)."""


class _KalmanFilter:
    """A constant-velocity filter over ``d`` independent components, each a 2x2 filter.

    Component ``i`` has the state ``(x_i, v_i)`` and the covariance ``[[a, b], [c, e]]``
    (kept whole, as a general-matrix filter keeps it). The arithmetic is on Python floats:
    for the one to three components of a track this is faster than numpy's per-call cost.

    Finite input gives a finite estimate: a component whose step overflows (e.g. a jump from
    -1e308 to 1e308, or a velocity carried over a huge ``dt``) starts afresh, at the
    measurement (update) or where it stood (predict), at rest, with its initial covariance.
    """

    __slots__ = ("_d", "_angular", "_dt", "_x", "_v", "_p", "_r", "_q", "_v0")

    def __init__(self, config: SmoothingConfig, z0: NDArray[np.float64], angular: NDArray[np.bool_]) -> None:
        d = z0.shape[0]
        self._d = d
        self._angular = [i for i in range(d) if angular[i]]
        self._dt = config.dt
        meas_var = [(config.angle_std if a else config.position_std) ** 2 for a in angular.tolist()]
        vel_var = [(config.initial_angular_speed_std if a else config.initial_speed_std) ** 2 for a in angular.tolist()]
        self._r = meas_var
        self._q = [(config.angular_acceleration_std if a else config.acceleration_std) ** 2 for a in angular.tolist()]
        self._x = _wrap_where(z0, angular).tolist()
        self._v = [0.0] * d
        self._p = [[meas_var[i], 0.0, 0.0, vel_var[i]] for i in range(d)]
        self._v0 = vel_var

    def predict(self, dt: float | None) -> None:
        step = self._dt if dt is None else check_number(dt, "dt", allow_zero=True, unit="seconds")
        # x = F x, P = F P F' + Q with F = [[1, dt], [0, 1]] and piecewise-constant white
        # acceleration: Q = q [[dt^4/4, dt^3/2], [dt^3/2, dt^2]].
        q2 = step * step  # products, not powers: a huge step gives inf (restarted below), not OverflowError
        q4, q3 = q2 * q2 / 4.0, q2 * step / 2.0
        x, v, p = self._x, self._v, self._p
        for i in range(self._d):
            a, b, c, e = p[i]
            q = self._q[i]
            fp0, fp1 = a + step * c, b + step * e
            x0 = x[i]
            x[i] = x0 + step * v[i]
            p[i] = [fp0 + fp1 * step + q * q4, fp1 + q * q3, c + e * step + q * q3, e + q * q2]
            if not math.isfinite(x[i] + sum(p[i])):
                self._restart(i, x0)
        self._wrap_state()

    def update(self, z: NDArray[np.float64]) -> None:
        zs = np.asarray(z, dtype=np.float64).reshape(-1).tolist()
        if len(zs) != self._d:
            raise ValueError(f"z: expected {self._d} components to match the filter, got {len(zs)}")
        if not all(map(math.isfinite, zs)):
            raise ValueError(f"z: expected finite numbers, got {zs!r}")
        x, v, p = self._x, self._v, self._p
        y = [zs[i] - x[i] for i in range(self._d)]
        self._wrap(y)
        for i in range(self._d):
            a, b, c, e = p[i]
            r = self._r[i]
            si = 1.0 / (a + r)
            k0, k1 = a * si, c * si
            x[i] = x[i] + k0 * y[i]
            v[i] = v[i] + k1 * y[i]
            # Joseph form: (I - KH) P (I - KH)' + K R K', with I - KH = [[1 - k0, 0], [-k1, 1]].
            m = 1.0 - k0
            ma, mb = m * a, m * b
            n0, n1 = c - k1 * a, e - k1 * b
            kr0, kr1 = k0 * r, k1 * r
            p[i] = [ma * m + kr0 * k0, ma * -k1 + mb + kr0 * k1, n0 * m + kr1 * k0, n0 * -k1 + n1 + kr1 * k1]
            if not math.isfinite(x[i] + v[i] + sum(p[i])):
                self._restart(i, zs[i])
        self._wrap_state()

    def _restart(self, i: int, at: float) -> None:
        """Component ``i`` starts afresh at ``at`` (finite), at rest, with its initial covariance."""
        self._x[i] = at
        self._v[i] = 0.0
        self._p[i] = [self._r[i], 0.0, 0.0, self._v0[i]]

    def _wrap(self, values: list[float]) -> None:
        """Wrap the angular entries of *values* in place (those inside (-pi, pi] are kept as is)."""
        out = [i for i in self._angular if not (-math.pi < values[i] <= math.pi)]
        if out:
            wrapped = wrap_angle(np.array([values[i] for i in out])).tolist()
            for i, w in zip(out, wrapped, strict=True):
                values[i] = w

    def _wrap_state(self) -> None:
        self._wrap(self._x)

    @property
    def estimate(self) -> NDArray[np.float64]:
        return np.array(self._x, dtype=np.float64)

    @property
    def velocity(self) -> NDArray[np.float64]:
        """The velocity estimate (units per second), one entry per component."""
        return np.array(self._v, dtype=np.float64)


class KalmanFilterFactory:
    """Constant-velocity Kalman filters, one per track and measurement vector.

    Built from a :class:`SmoothingConfig` (default: gazesel's numbers), with keyword
    overrides of its fields: ``KalmanFilterFactory(angle_std=0.05)`` or
    ``KalmanFilterFactory(config, dt=0.1)``; :attr:`config` gives the numbers back.
    """

    __slots__ = ("_config",)

    def __init__(self, config: SmoothingConfig | None = None, /, **numbers: float) -> None:
        if config is None:
            config = DEFAULT_SMOOTHING
        elif not isinstance(config, SmoothingConfig):
            raise TypeError(f"config: expected a SmoothingConfig or None, got {type(config).__name__}")
        unknown = sorted(set(numbers) - set(_FIELDS))
        if unknown:
            raise TypeError(f"{unknown[0]}: not a smoothing parameter; expected one of {', '.join(_FIELDS)}")
        self._config = dataclasses.replace(config, **numbers) if numbers else config

    @property
    def config(self) -> SmoothingConfig:
        """The numbers of the filters this factory builds."""
        return self._config

    def create_filter(self, z0: NDArray[np.float64], angular: Sequence[bool]) -> _KalmanFilter:
        z = check_finite(as_real_array(z0, "z0"), "z0").reshape(-1)
        if z.shape[0] == 0:
            raise ValueError("z0: expected at least one component, got none")
        a = np.asarray(angular, dtype=bool).reshape(-1)
        if a.shape != z.shape:
            raise ValueError(f"angular: expected {z.shape[0]} flags to match z0, got {a.shape[0]}")
        return _KalmanFilter(self._config, z, a)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, KalmanFilterFactory):
            return NotImplemented
        return self._config == other._config

    def __hash__(self) -> int:
        return hash(self._config)

    def __repr__(self) -> str:
        return f"KalmanFilterFactory({self._config!r})"
