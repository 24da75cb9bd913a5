"""The PID stack's own estimator (paper §III-A), vectorised over N environments.

"400-sample bias calibration, 40-Hz low-pass filtering, three position-velocity Kalman filters,
and three Vicon-gyroscope angle filters":

* calibration: the mean of ``calibration_samples`` stationary level IMU samples gives the gyro bias
  and the accelerometer bias (mean minus (0, 0, g)); :func:`warphop.estimation.sensors.calibrate_biases`;
* low-pass: first-order IIR on the bias-corrected gyro and accelerometer, bilinear transform with
  pre-warping so |H(f_c)| = 1/sqrt(2) exactly at f_c = 40 Hz::

      k = tan(pi f_c h),  y_k = b (x_k + x_{k-1}) + a y_{k-1},  b = k / (1 + k),  a = (1 - k) / (1 + k)

* one Kalman filter per world axis on [position, velocity]: predicted with the low-passed
  accelerometer rotated to world minus gravity, corrected by the motion-capture position when a
  capture arrives, compared with the state predicted back to the capture's stamp
  (``p - v age + a age^2 / 2``; no replay buffer: that is the ESKF's);
* one complementary filter per ZYX Euler angle (roll, pitch, yaw): integrate the gyro through the
  Euler-rate kinematics, then pull toward the motion-capture angle with crossover time constant
  tau: angle += (1 - exp(-h / tau)) * wrap(angle_mocap - angle) on each capture.
"""

from __future__ import annotations

import math

import numpy as np

from warphop.estimation.config import PidEstimatorConfig
from warphop.estimation.so3 import euler_from_quat, quat_from_euler, quat_to_rot

__all__ = ["LowPass", "PidEstimator"]


def _wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


class LowPass:
    """First-order low-pass at ``cutoff_hz`` for samples every ``dt`` [s] (bilinear, pre-warped)."""

    def __init__(self, cutoff_hz: float, dt: float, shape):
        if not 0 < cutoff_hz < 0.5 / dt:
            raise ValueError(f"LowPass: cutoff_hz = {cutoff_hz} must lie in (0, Nyquist = {0.5 / dt} Hz)")
        k = math.tan(math.pi * cutoff_hz * dt)
        self.b, self.a = k / (1 + k), (1 - k) / (1 + k)
        self.shape = shape
        self.x_prev = None
        self.y = np.zeros(shape)

    def reset(self, value=None) -> None:
        """Start settled at ``value`` (no start-up transient); None: at zero."""
        v = np.zeros(self.shape) if value is None else np.broadcast_to(value, self.shape).astype(np.float64)
        self.x_prev, self.y = v.copy(), v.copy()

    def __call__(self, x: np.ndarray) -> np.ndarray:
        if self.x_prev is None:
            self.reset(x)
        self.y = self.b * (x + self.x_prev) + self.a * self.y
        self.x_prev = np.array(x, np.float64)
        return self.y


class PidEstimator:
    """Position, velocity (world), Euler attitude and body rate for the PID stack.

    Per tick: :meth:`step` with the IMU sample (N, 3) and the captures that arrived (a list of
    :class:`warphop.estimation.sensors.MocapSample`). ``gyro_bias``, ``accel_bias`` (N, 3) come
    from the pre-flight calibration.
    """

    def __init__(self, config: PidEstimatorConfig, num_envs: int, dt: float, gravity, gyro_bias, accel_bias):
        config.validate()
        self.cfg, self.n, self.h = config, num_envs, float(dt)
        self.g = np.asarray(gravity, np.float64).reshape(3)
        self.gyro_bias = np.array(gyro_bias, np.float64)
        self.accel_bias = np.array(accel_bias, np.float64)
        self.lp_gyro = LowPass(config.lowpass_hz, dt, (num_envs, 3))
        self.lp_accel = LowPass(config.lowpass_hz, dt, (num_envs, 3))
        self.blend = 1.0 - math.exp(-self.h / config.angle_time_constant_s)
        h = self.h
        self.F = np.array([[1.0, h], [0.0, 1.0]])
        self.Bu = np.array([0.5 * h * h, h])
        self.Q = config.accel_noise_std**2 * np.outer(self.Bu, self.Bu)
        self.r = config.pos_meas_std**2

    def reset(self, p, euler, v=None) -> None:
        """Start at position (N, 3) [m], Euler angles (N, 3) [rad], velocity (default 0)."""
        n = self.n
        self.x = np.zeros((n, 3, 2))
        self.x[:, :, 0] = p
        if v is not None:
            self.x[:, :, 1] = v
        self.P = np.broadcast_to(np.diag([1e-6, 1e-2]), (n, 3, 2, 2)).copy()
        self.euler = np.array(euler, np.float64).reshape(n, 3)
        self.lp_gyro.x_prev = self.lp_accel.x_prev = None  # the filters settle on their first sample
        self.omega = np.zeros((n, 3))
        self.mocap_p = np.array(p, np.float64).reshape(n, 3)

    def step(self, gyro, accel, valid, samples, tick: int | None = None) -> None:
        """One IMU tick: ``gyro``, ``accel`` (N, 3), ``valid`` (N,) bool or None, the captures that
        arrived (``samples``) and the current ``tick`` (for their age; None: age 0)."""
        w = self.lp_gyro(np.asarray(gyro) - self.gyro_bias)
        f = self.lp_accel(np.asarray(accel) - self.accel_bias)
        if valid is not None and not np.all(valid):  # stalled IMU: hold the last rate
            w = np.where(valid[:, None], w, self.omega)
        self.omega = w
        # angle filters: Euler-rate kinematics (ZYX) driven by the gyro
        r, p = self.euler[:, 0], self.euler[:, 1]
        cp = np.where(np.abs(np.cos(p)) < 1e-3, 1e-3, np.cos(p))
        sr, cr, tp = np.sin(r), np.cos(r), np.tan(p)
        rates = np.stack(
            [w[:, 0] + sr * tp * w[:, 1] + cr * tp * w[:, 2], cr * w[:, 1] - sr * w[:, 2], (sr * w[:, 1] + cr * w[:, 2]) / cp],
            axis=1,
        )
        self.euler = _wrap(self.euler + rates * self.h)
        # position-velocity filters: predict with world acceleration
        R = quat_to_rot(quat_from_euler(self.euler))
        a = np.einsum("nij,nj->ni", R, f) + self.g
        self.x = np.einsum("ij,naj->nai", self.F, self.x) + a[:, :, None] * self.Bu
        self.P = self.F @ self.P @ self.F.T + self.Q
        for smp in samples:
            m = smp.mask
            self.mocap_p = np.where(m[:, None], smp.p, self.mocap_p)
            e = euler_from_quat(smp.q)
            self.euler = np.where(m[:, None], _wrap(self.euler + self.blend * _wrap(e - self.euler)), self.euler)
            S = self.P[:, :, 0, 0] + self.r  # (N, 3)
            K = self.P[:, :, :, 0] / S[:, :, None]  # (N, 3, 2)
            pred = self.x[:, :, 0]
            if self.cfg.compensate_latency and tick is not None:
                age = (tick - smp.stamp) * self.h
                pred = pred - self.x[:, :, 1] * age + 0.5 * a * age * age
            y = smp.p - pred
            xn = self.x + K * y[:, :, None]
            Pn = self.P - K[:, :, :, None] * self.P[:, :, 0, None, :]
            self.x = np.where(m[:, None, None], xn, self.x)
            self.P = np.where(m[:, None, None, None], Pn, self.P)

    @property
    def p(self):
        return self.x[:, :, 0]

    @property
    def v(self):
        return self.x[:, :, 1]

    @property
    def q(self):
        return quat_from_euler(self.euler)
