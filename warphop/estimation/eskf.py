"""15-state error-state Kalman filter with buffered delayed-update replay (paper §II-M).

Nominal state per environment: position p and velocity v (world) [m, m/s], orientation q
(w, x, y, z, body -> world), gyro bias b_g [rad/s], accelerometer bias b_a [m/s^2]. Error state
(15): dx = [dp, dv, dtheta, db_g, db_a] with the attitude error local (body frame):
q_true = q ⊗ exp(dtheta). Covariance P has shape (N, 15, 15); everything is float64 numpy,
batched over N environments.

Propagation over one IMU tick h with bias-corrected rate w = w_m - b_g and force f = f_m - b_a::

    a  = R(q ⊗ exp(w h / 2)) f + g            (mid-interval attitude)
    p += v h + a h^2 / 2,   v += a h,   q = q ⊗ exp(w h)
    F  = I + [dp/dv: I h;  dv/dtheta: -R [f]x h;  dv/db_a: -R h;
              dtheta/dtheta: exp(w h)^T - I;  dtheta/db_g: -I h]
    P  = F P F^T + Q,  Q = diag(0, n_a^2 h I, n_g^2 h I, w_g^2 h I, w_a^2 h I)

Motion-capture update with a pose (p_m, q_m): residual y = [p_m - p, log(q^-1 ⊗ q_m)],
H selects (dp, dtheta), S = H P H^T + R, K = P H^T S^-1, Joseph-form covariance, then injection
and the attitude reset P <- G P G^T, G = blockdiag(I, I, I - [dtheta / 2]x, I, I).
A pose whose normalised innovation squared y^T S^-1 y exceeds ``innovation_gate`` is rejected.

Delayed-update replay: every tick stores the prior (after propagation, before updates), the IMU
sample that produced it, and the poses fused at that tick. A pose stamped at tick s that arrives
later is written into slot s; the filter restores the prior of s and re-runs update/propagate
through the stored IMU samples to the present. The result equals a filter that had received the
pose on time (tests/test_estimation.py checks it to float64 round-off).
"""

from __future__ import annotations

import numpy as np

from warphop.estimation.config import EskfConfig
from warphop.estimation.sensors import MocapSample
from warphop.estimation.so3 import quat_exp, quat_log, quat_mul, quat_conj, quat_to_rot, skew

__all__ = ["ErrorStateKF", "STATE_DIM"]

STATE_DIM = 15
_HIDX = np.array([0, 1, 2, 6, 7, 8])  # error-state indices the pose observes (dp, dtheta)


class ErrorStateKF:
    """Vectorised ESKF over ``num_envs`` environments on a tick grid of period ``dt`` [s].

    Usage per tick k: :meth:`propagate` with the IMU sample covering (k - 1, k], then
    :meth:`fuse` with the poses that arrived at k. ``accel_range`` [m/s^2] (the IMU's full scale)
    lets the filter inflate the noise of saturated samples; None disables that.
    """

    def __init__(self, config: EskfConfig, num_envs: int, dt: float, gravity, accel_range: float | None = None):
        config.validate()
        if not dt > 0:
            raise ValueError(f"ErrorStateKF: dt must be > 0, got {dt}")
        self.cfg, self.n, self.h = config, int(num_envs), float(dt)
        self.g = np.asarray(gravity, np.float64).reshape(3)
        self.accel_range = accel_range
        self.B = max(int(np.ceil(config.buffer_s / dt)) + 1, 2)
        n, B = self.n, self.B
        self.buf_x = np.zeros((B, n, 16))
        self.buf_P = np.zeros((B, n, 15, 15))
        self.buf_u = np.zeros((B, n, 6))
        self.buf_sat = np.zeros((B, n), bool)
        self.buf_z = np.zeros((B, n, 7))
        self.buf_m = np.zeros((B, n), bool)
        self.buf_tick = np.full(B, -1, np.int64)
        h = self.h
        c = config
        self.Qd = np.zeros(15)
        self.Qd[3:6] = c.accel_noise_density**2 * h
        self.Qd[6:9] = c.gyro_noise_density**2 * h
        self.Qd[9:12] = c.gyro_bias_walk**2 * h
        self.Qd[12:15] = c.accel_bias_walk**2 * h
        self.R = np.diag([c.mocap_pos_std**2] * 3 + [c.mocap_att_std**2] * 3)
        self._diag = np.arange(15)
        F0 = np.eye(15)
        F0[0:3, 3:6] = np.eye(3) * h
        F0[6:9, 9:12] = -np.eye(3) * h
        self._F0 = np.broadcast_to(F0, (n, 15, 15)).copy()
        self.tick = None

    # -- state access ---------------------------------------------------------------------
    @staticmethod
    def _split(x):
        return x[..., 0:3], x[..., 3:6], x[..., 6:10], x[..., 10:13], x[..., 13:16]

    @property
    def p(self):
        return self.x[:, 0:3]

    @property
    def v(self):
        return self.x[:, 3:6]

    @property
    def q(self):
        return self.x[:, 6:10]

    @property
    def gyro_bias(self):
        return self.x[:, 10:13]

    @property
    def accel_bias(self):
        return self.x[:, 13:16]

    def initialize(self, tick: int, p, q, v=None, gyro_bias=None, accel_bias=None) -> None:
        """Start at ``tick`` from pose (N, 3), (N, 4) (w, x, y, z), optional velocity and biases."""
        n = self.n
        z3 = np.zeros((n, 3))
        x = np.concatenate(
            [
                np.broadcast_to(p, (n, 3)),
                z3 if v is None else np.broadcast_to(v, (n, 3)),
                np.broadcast_to(q, (n, 4)),
                z3 if gyro_bias is None else np.broadcast_to(gyro_bias, (n, 3)),
                z3 if accel_bias is None else np.broadcast_to(accel_bias, (n, 3)),
            ],
            axis=1,
        )
        c = self.cfg
        sd = np.array(
            [c.init_pos_std] * 3
            + [c.init_vel_std] * 3
            + [c.init_att_std] * 3
            + [c.init_gyro_bias_std] * 3
            + [c.init_accel_bias_std] * 3
        )
        self.x = x.astype(np.float64).copy()
        self.P = np.broadcast_to(np.diag(sd**2), (n, 15, 15)).copy()
        self.tick = int(tick)
        self.buf_tick[:] = -1
        self.buf_m[:] = False
        self.last_gyro = np.zeros((n, 3))
        self._store_prior(self.tick, self.x, self.P, np.zeros((n, 6)), np.zeros(n, bool))
        self.newest_stamp = np.full(n, -(10**9), np.int64)
        self.last_nis = np.zeros(n)

    # -- propagation ----------------------------------------------------------------------
    def _propagate(self, x, P, u, sat):
        h = self.h
        p, v, q, bg, ba = self._split(x)
        w = u[:, 0:3] - bg
        f = u[:, 3:6] - ba
        R = quat_to_rot(q)
        half = quat_exp(0.5 * h * w)
        R_half = quat_to_rot(half)
        a = np.einsum("nij,nj->ni", R @ R_half, f) + self.g  # mid-interval attitude
        dq = quat_mul(half, half)  # exp(w h): both halves share the axis
        qn = quat_mul(q, dq)
        qn /= np.linalg.norm(qn, axis=1, keepdims=True)
        xn = np.concatenate([p + v * h + 0.5 * h * h * a, v + a * h, qn, bg, ba], axis=1)
        F = self._F0.copy()  # identity with the constant I h blocks
        F[:, 3:6, 6:9] = -(R @ skew(f)) * h
        F[:, 3:6, 12:15] = -R * h
        R_half_T = np.swapaxes(R_half, 1, 2)
        F[:, 6:9, 6:9] = R_half_T @ R_half_T  # exp(w h)^T
        Pn = F @ P @ np.swapaxes(F, 1, 2)
        Pn[:, self._diag, self._diag] += self.Qd
        if self.accel_range is not None and self.cfg.saturated_accel_std > 0 and sat.any():
            extra = (self.cfg.saturated_accel_std * h) ** 2
            for k in range(3, 6):
                Pn[sat, k, k] += extra
        return xn, 0.5 * (Pn + np.swapaxes(Pn, 1, 2))

    def _slot(self, tick: int) -> int:
        return tick % self.B

    def _store_prior(self, tick, x, P, u, sat):
        s = self._slot(tick)
        if self.buf_tick[s] != tick:  # a new tick reuses the slot: forget its old poses
            self.buf_m[s] = False
        self.buf_tick[s] = tick
        self.buf_x[s], self.buf_P[s], self.buf_u[s], self.buf_sat[s] = x, P, u, sat

    def propagate(self, tick: int, gyro, accel, valid=None) -> None:
        """Advance to ``tick`` (= previous tick + 1) with the IMU sample covering the interval.

        ``gyro`` [rad/s], ``accel`` [m/s^2] (N, 3); ``valid`` (N,) bool: where False (IMU stall)
        the last valid sample is held (dead reckoning), as the firmware would.
        """
        if tick != self.tick + 1:
            raise ValueError(f"ErrorStateKF.propagate: expected tick {self.tick + 1}, got {tick}")
        u = np.concatenate([gyro, accel], axis=1).astype(np.float64)
        if valid is not None and not np.all(valid):
            prev = self.buf_u[self._slot(self.tick)]
            u = np.where(np.asarray(valid)[:, None], u, prev)
        sat = np.zeros(self.n, bool)
        if self.accel_range is not None:
            sat = np.any(np.abs(u[:, 3:6]) >= self.accel_range * (1 - 1e-9), axis=1)
        self.x, self.P = self._propagate(self.x, self.P, u, sat)
        self.tick = tick
        self._store_prior(tick, self.x, self.P, u, sat)
        self.last_gyro = u[:, 0:3]

    # -- update ---------------------------------------------------------------------------
    def _update(self, x, P, z, mask):
        """Pose update where ``mask``; returns x, P, accepted (N,), rejected (N,), nis (N,)."""
        p, v, q, bg, ba = self._split(x)
        y = np.concatenate([z[:, 0:3] - p, quat_log(quat_mul(quat_conj(q), z[:, 3:7]))], axis=1)
        PHt = P[:, :, _HIDX]  # (N, 15, 6)
        S = PHt[:, _HIDX, :] + self.R
        Sinv_HP = np.linalg.solve(S, np.swapaxes(PHt, 1, 2))  # S^-1 H P  (N, 6, 15)
        K = np.swapaxes(Sinv_HP, 1, 2)  # P H^T S^-1 (S, P symmetric)
        nis = np.einsum("ni,ni->n", y, np.linalg.solve(S, y[..., None])[..., 0])
        ok = np.isfinite(nis)
        rejected = mask & ~(ok & (nis <= self.cfg.innovation_gate))
        accept = mask & ~rejected
        dx = np.einsum("nij,nj->ni", K, y)
        IKH = np.broadcast_to(np.eye(15), P.shape).copy()
        IKH[:, :, _HIDX] -= K
        Pn = IKH @ P @ np.swapaxes(IKH, 1, 2) + K @ self.R @ np.swapaxes(K, 1, 2)
        dth = dx[:, 6:9]
        qn = quat_mul(q, quat_exp(dth))
        qn /= np.linalg.norm(qn, axis=1, keepdims=True)
        xn = np.concatenate([p + dx[:, 0:3], v + dx[:, 3:6], qn, bg + dx[:, 9:12], ba + dx[:, 12:15]], axis=1)
        G = np.broadcast_to(np.eye(15), P.shape).copy()
        G[:, 6:9, 6:9] -= skew(0.5 * dth)
        Pn = G @ Pn @ np.swapaxes(G, 1, 2)
        Pn = 0.5 * (Pn + np.swapaxes(Pn, 1, 2))
        xo = np.where(accept[:, None], xn, x)
        Po = np.where(accept[:, None, None], Pn, P)
        return xo, Po, accept, rejected, np.where(mask, nis, 0.0)

    def fuse(self, samples: list[MocapSample]):
        """Fuse the poses that arrived at the current tick, replaying from the oldest stamp.

        Returns ``accepted``, ``rejected`` (N,) bool (of the poses in ``samples``; rejected ones
        failed the innovation gate) and ``stale`` (N,) bool (stamped before the replay window or
        before initialisation: dropped).
        """
        n = self.n
        accepted, rejected, stale = np.zeros(n, bool), np.zeros(n, bool), np.zeros(n, bool)
        if not samples:
            return accepted, rejected, stale
        new = {}
        k0 = None
        for smp in samples:
            if smp.stamp > self.tick:
                raise ValueError(f"ErrorStateKF.fuse: pose stamped at tick {smp.stamp} is in the future " f"(now {self.tick})")
            s = self._slot(smp.stamp)
            if smp.stamp < self.tick - self.B + 1 or self.buf_tick[s] != smp.stamp:
                stale |= smp.mask
                continue
            z = np.concatenate([smp.p, smp.q], axis=1)
            self.buf_z[s] = np.where(smp.mask[:, None], z, self.buf_z[s])
            self.buf_m[s] |= smp.mask
            new.setdefault(smp.stamp, np.zeros(n, bool))
            new[smp.stamp] |= smp.mask
            k0 = smp.stamp if k0 is None else min(k0, smp.stamp)
        if k0 is None:
            return accepted, rejected, stale
        s = self._slot(k0)
        x, P = self.buf_x[s].copy(), self.buf_P[s].copy()
        for k in range(k0, self.tick + 1):
            s = self._slot(k)
            if k > k0:
                x, P = self._propagate(x, P, self.buf_u[s], self.buf_sat[s])
                self.buf_x[s], self.buf_P[s] = x, P
            if self.buf_m[s].any():
                x, P, acc, rej, nis = self._update(x, P, self.buf_z[s], self.buf_m[s])
                if k in new:
                    m = new[k]
                    accepted |= acc & m
                    rejected |= rej & m
                    self.last_nis = np.where(m, nis, self.last_nis)
                    self.newest_stamp = np.where(acc & m, np.maximum(self.newest_stamp, k), self.newest_stamp)
        self.x, self.P = x, P
        return accepted, rejected, stale

    # -- outputs --------------------------------------------------------------------------
    def body_rate(self) -> np.ndarray:
        """Bias-corrected gyro of the latest tick [rad/s] (N, 3): the filter's body-rate estimate."""
        return self.last_gyro - self.gyro_bias

    def finite(self) -> np.ndarray:
        """(N,) bool: nominal state and covariance diagonal finite."""
        d = np.diagonal(self.P, axis1=1, axis2=2)
        return np.all(np.isfinite(self.x), axis=1) & np.all(np.isfinite(d), axis=1) & np.all(d >= 0, axis=1)
