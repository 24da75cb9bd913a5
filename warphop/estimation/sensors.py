"""Sensor models of the deployment stack: motion capture and IMU, vectorised over N environments.

Both sensors tick on one grid of period ``h = 1 / rate`` (5 ms at the default 200 Hz), ``m``
ticks per simulator step (2 at the 10 ms step). The simulator only exposes its state at step
boundaries, so :func:`interpolate_truth` reconstructs what the sensors see inside a step:

* attitude: the geodesic between the two step-boundary attitudes (constant body rate
  ``omega = log(q0^-1 q1) / dt``, so integrating the gyro reproduces q1 exactly);
* specific force: the step's mean acceleration ``(v1 - v0) / dt - g`` rotated into the body frame
  at each tick's mid-interval attitude (integrating the accelerometer reproduces v1 exactly);
* position for the capture: cubic Hermite between (p0, v0) and (p1, v1).

An IMU sample is therefore the mean over its interval (a box-car anti-alias filter). When the
simulator steps at the tick period (``m = 1``) the reconstruction is exact.

All noise comes from one ``numpy.random.Generator`` in a fixed draw order, so one seed fixes a run.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from warphop.estimation.config import FaultConfig, ImuConfig, MocapConfig
from warphop.estimation.so3 import quat_conj, quat_exp, quat_log, quat_mul, quat_to_rot

__all__ = ["TruthTick", "interpolate_truth", "MocapSample", "MotionCapture", "Imu", "calibrate_biases"]


@dataclasses.dataclass
class TruthTick:
    """Ground truth at the ticks inside one simulator step, shape (m, N, ...)."""

    p: np.ndarray
    """COM position, world [m] (m, N, 3)."""
    q: np.ndarray
    """Orientation (w, x, y, z) (m, N, 4)."""
    omega_b: np.ndarray
    """Mean body rate over each tick's interval [rad/s] (m, N, 3)."""
    f_b: np.ndarray
    """Mean specific force a - g in the body frame over each tick's interval [m/s^2] (m, N, 3)."""


def interpolate_truth(prev: dict, cur: dict, dt: float, m: int, gravity) -> TruthTick:
    """Truth at ticks k = 1..m of the step from ``prev`` to ``cur`` (dicts with ``p v q`` (N, 3|4),
    quaternions w, x, y, z, float64); ``dt`` the step [s], ``gravity`` (3,) [m/s^2]."""
    p0, v0, q0 = prev["p"], prev["v"], prev["q"]
    p1, v1, q1 = cur["p"], cur["v"], cur["q"]
    phi = quat_log(quat_mul(quat_conj(q0), q1))  # body-frame rotation over the step
    omega = phi / dt
    a_w = (v1 - v0) / dt - np.asarray(gravity, np.float64)
    s = np.arange(1, m + 1, dtype=np.float64)[:, None, None] / m
    h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
    p = h00 * p0 + h10 * dt * v0 + h01 * p1 + h11 * dt * v1
    q = quat_mul(q0[None], quat_exp(omega[None] * (s * dt)))
    q_mid = quat_mul(q0[None], quat_exp(omega[None] * ((s - 0.5 / m) * dt)))
    f_b = np.einsum("mnji,nj->mni", quat_to_rot(q_mid), a_w)
    return TruthTick(p=p, q=q, omega_b=np.broadcast_to(omega, (m,) + omega.shape).copy(), f_b=f_b)


@dataclasses.dataclass
class MocapSample:
    """Captures that arrive together: all taken at tick ``stamp`` (environments where ``mask``)."""

    stamp: int
    """Capture tick (its time is stamp * h)."""
    p: np.ndarray
    """Measured position, world [m] (N, 3)."""
    q: np.ndarray
    """Measured orientation (w, x, y, z) (N, 4)."""
    mask: np.ndarray
    """Which environments this sample holds (N,) bool."""


class MotionCapture:
    """Vicon-like pose source: noise, independent dropouts, latency (+ jitter), fault windows.

    ``capture(tick, t, p, q)`` takes a frame; ``arrivals(tick)`` returns what reaches the
    filter at ``tick`` as a list of :class:`MocapSample` (one per distinct capture stamp).
    """

    def __init__(self, config: MocapConfig, num_envs: int, rng: np.random.Generator, faults: FaultConfig | None = None):
        config.validate()
        self.cfg, self.n, self.rng = config, num_envs, rng
        self.faults = faults or FaultConfig()
        self.fault_mask = self.faults.mask(num_envs)
        self.h = 1.0 / config.rate_hz
        self.latency_ticks = int(round(config.latency_s * config.rate_hz))
        self.jitter_ticks = int(round(config.latency_jitter_s * config.rate_hz))
        self.queue: dict[int, list[MocapSample]] = {}

    @property
    def max_delay_ticks(self) -> int:
        return self.latency_ticks + self.jitter_ticks

    def capture(self, tick: int, t: float, p_true: np.ndarray, q_true: np.ndarray) -> None:
        c, n = self.cfg, self.n
        p = p_true + c.pos_noise_std * self.rng.standard_normal((n, 3))
        q = quat_mul(q_true, quat_exp(c.att_noise_std * self.rng.standard_normal((n, 3))))
        ok = self.rng.random(n) >= c.dropout_prob
        delay = self.latency_ticks + (self.rng.integers(0, self.jitter_ticks + 1, n) if self.jitter_ticks else 0)
        if self.faults.window("mocap_outage", t):
            ok &= ~self.fault_mask
        if self.faults.window("mocap_outlier", t):
            p[self.fault_mask, 0] += self.faults.mocap_outlier_offset_m
        for d in np.unique(delay):
            m = ok & (delay == d)
            if m.any():
                self.queue.setdefault(tick + int(d), []).append(MocapSample(tick, p, q, m))

    def arrivals(self, tick: int) -> list[MocapSample]:
        return self.queue.pop(tick, [])


class Imu:
    """MPU6050-like IMU in the body frame: white noise, turn-on bias, bias random walk, saturation,
    stall faults. Biases are drawn at construction (one draw per run and environment)."""

    def __init__(self, config: ImuConfig, num_envs: int, rng: np.random.Generator, faults: FaultConfig | None = None):
        config.validate()
        self.cfg, self.n, self.rng = config, num_envs, rng
        self.faults = faults or FaultConfig()
        self.fault_mask = self.faults.mask(num_envs)
        self.h = 1.0 / config.rate_hz
        self.gyro_bias = config.gyro_bias_std * rng.standard_normal((num_envs, 3))
        self.accel_bias = config.accel_bias_std * rng.standard_normal((num_envs, 3))
        self.gyro_sigma = config.gyro_noise_density * math.sqrt(config.rate_hz)
        self.accel_sigma = config.accel_noise_density * math.sqrt(config.rate_hz)

    def _read(self, omega_b: np.ndarray, f_b: np.ndarray):
        c, n, sh = self.cfg, self.n, math.sqrt(self.h)
        self.gyro_bias += c.gyro_bias_walk * sh * self.rng.standard_normal((n, 3))
        self.accel_bias += c.accel_bias_walk * sh * self.rng.standard_normal((n, 3))
        gyro = omega_b + self.gyro_bias + self.gyro_sigma * self.rng.standard_normal((n, 3))
        accel = f_b + self.accel_bias + self.accel_sigma * self.rng.standard_normal((n, 3))
        return np.clip(gyro, -c.gyro_range, c.gyro_range), np.clip(accel, -c.accel_range, c.accel_range)

    def sample(self, t: float, omega_b: np.ndarray, f_b: np.ndarray):
        """One sample at time ``t`` [s] from the true mean rate and specific force (N, 3).

        Returns ``gyro`` [rad/s], ``accel`` [m/s^2] (N, 3) and ``valid`` (N,) bool (False during an
        injected stall: the firmware sees no new sample and must not use these values).
        """
        gyro, accel = self._read(omega_b, f_b)
        valid = np.ones(self.n, bool)
        if self.faults.window("imu_stall", t):
            valid &= ~self.fault_mask
        return gyro, accel, valid

    def saturated(self, accel: np.ndarray) -> np.ndarray:
        """(N,) bool: any accelerometer axis at its full-scale rail."""
        return np.any(np.abs(accel) >= self.cfg.accel_range * (1 - 1e-9), axis=-1)

    def stationary(self, gravity, samples: int | None = None):
        """Readings of a level vehicle at rest (the pre-flight calibration on the ground).

        Returns gyro, accel of shape (samples, N, 3); the biases drift as in flight.
        """
        k = self.cfg.calibration_samples if samples is None else int(samples)
        f = -np.asarray(gravity, np.float64) * np.ones((self.n, 3))
        out = [self._read(np.zeros((self.n, 3)), f) for _ in range(k)]
        return np.stack([g for g, _ in out]), np.stack([a for _, a in out])


def calibrate_biases(gyro: np.ndarray, accel: np.ndarray, gravity) -> tuple[np.ndarray, np.ndarray]:
    """Bias calibration of paper §III-A from stationary, level samples (S, N, 3).

    Gyro bias = mean reading; accelerometer bias = mean reading minus the level specific force
    (0, 0, g). Returns (gyro_bias, accel_bias), each (N, 3).
    """
    g_b = -np.asarray(gravity, np.float64)
    return gyro.mean(axis=0), accel.mean(axis=0) - g_b
