"""The reference of gazesel's Kalman filter: ``filterpy.kalman.KalmanFilter`` (the dev extra).

One filter over all ``d`` components, state ``[z_0..z_{d-1}, v_0..v_{d-1}]``, set up with
filterpy's general matrices: constant velocity, diagonal measurement noise, piecewise-constant
white acceleration, the innovation of angular components wrapped to (-pi, pi] and their
estimate wrapped after every step. Used by ``tests/test_tracking_smoothing.py`` and
``benchmarks/smoothing.py``; filterpy is imported when a reference filter is built.
"""

from __future__ import annotations

import numpy as np

from gazesel.geometry import wrap_angle


class FilterpyReference:
    """The constant-velocity filter over all d components as one filterpy KalmanFilter."""

    def __init__(self, config, z0, angular):
        from filterpy.kalman import KalmanFilter

        d = len(z0)
        self.d, self.angular, self.config = d, np.asarray(angular, bool), config
        kf = KalmanFilter(dim_x=2 * d, dim_z=d)
        kf.x = np.concatenate([self._wrapped(np.asarray(z0, float)), np.zeros(d)]).reshape(-1, 1)
        kf.H = np.hstack([np.eye(d), np.zeros((d, d))])
        meas_std = np.where(self.angular, config.angle_std, config.position_std)
        vel_std = np.where(self.angular, config.initial_angular_speed_std, config.initial_speed_std)
        kf.R = np.diag(meas_std**2)
        kf.P = np.diag(np.concatenate([meas_std**2, vel_std**2]))
        self.accel_var = np.where(self.angular, config.angular_acceleration_std, config.acceleration_std) ** 2
        self.kf = kf

    def _wrapped(self, z):
        z = z.copy()
        z[self.angular] = wrap_angle(z[self.angular])
        return z

    def predict(self, dt):
        step = self.config.dt if dt is None else dt
        d = self.d
        f = np.eye(2 * d)
        f[:d, d:] = np.eye(d) * step
        q = np.zeros((2 * d, 2 * d))
        q[:d, :d] = np.diag(self.accel_var * step**4 / 4.0)
        q[:d, d:] = q[d:, :d] = np.diag(self.accel_var * step**3 / 2.0)
        q[d:, d:] = np.diag(self.accel_var * step**2)
        self.kf.predict(F=f, Q=q)
        self.kf.x[: self.d, 0] = self._wrapped(self.kf.x[: self.d, 0])

    def update(self, z):
        hx = self.kf.x[: self.d, 0].copy()
        innovation = np.asarray(z, float) - hx
        innovation[self.angular] = wrap_angle(innovation[self.angular])
        self.kf.update((hx + innovation).reshape(-1, 1))  # filterpy forms z - Hx itself
        self.kf.x[: self.d, 0] = self._wrapped(self.kf.x[: self.d, 0])

    @property
    def estimate(self):
        return self.kf.x[: self.d, 0].copy()

    @property
    def velocity(self):
        return self.kf.x[self.d :, 0].copy()
