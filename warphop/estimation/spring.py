"""Spring state and contact from the estimated pose (paper §II-M "geometry-reconstructed spring
state", "contact uses z_t < 0.295 m").

The leg slides along the body -Z axis; its foot contact point sits at ``p + R (0, 0, q_s - f)``
with ``f`` the foot offset (0.295 m below the COM at q_s = 0, the asset's ``foot_offset``). On flat
ground at z = 0 a foot that touches the ground satisfies ``z + R_zz (q_s - f) = 0``, so

    q_s = clip(f - z / R_zz, 0, q_max),   R_zz = 1 - 2 (q_x^2 + q_y^2) = cos(tilt)

(0 when the body is airborne, i.e. z > f R_zz, or tilted past 84 deg, R_zz < 0.1). The rate is the
backward difference of successive reconstructions over the control period (paper), or optionally
the derivative of the same geometry from the estimated velocity and body rate.
"""

from __future__ import annotations

import numpy as np

__all__ = ["compression_from_pose", "SpringEstimator"]


def compression_from_pose(z: np.ndarray, q_wxyz: np.ndarray, foot_offset: float, q_max: float) -> np.ndarray:
    """Leg compression [m] (N,) from COM height z [m] (N,) and orientation (N, 4) (w, x, y, z)."""
    q = np.asarray(q_wxyz, np.float64)
    rzz = 1.0 - 2.0 * (q[:, 1] ** 2 + q[:, 2] ** 2)
    upright = rzz > 0.1
    qs = foot_offset - np.asarray(z, np.float64) / np.where(upright, rzz, 1.0)
    return np.where(upright, np.clip(qs, 0.0, q_max), 0.0)


class SpringEstimator:
    """q_s, its rate and the contact flag, per environment.

    ``contact_height`` [m]: contact if z < contact_height (paper: 0.295 m). ``rate_source``:
    ``"difference"`` (backward difference over the call period) or ``"velocity"`` (derivative of the
    geometry from the estimated v_z and body rate). ``rate_filter_hz``: a first-order low-pass on
    the rate (0 = none).
    """

    def __init__(
        self,
        num_envs: int,
        foot_offset: float,
        q_max: float,
        contact_height: float,
        rate_filter_hz: float = 0.0,
        rate_source: str = "difference",
    ):
        if rate_source not in ("difference", "velocity"):
            raise ValueError(f"SpringEstimator: rate_source must be 'difference' or 'velocity', got {rate_source!r}")
        self.n, self.f, self.q_max, self.zc = num_envs, float(foot_offset), float(q_max), float(contact_height)
        self.rate_filter_hz, self.rate_source = float(rate_filter_hz), rate_source
        self.reset()

    def reset(self) -> None:
        self.prev = None
        self.qd = np.zeros(self.n)

    def update(self, z: np.ndarray, q_wxyz: np.ndarray, dt: float, vz=None, omega_b=None):
        """Returns q_s [m], qd_s [m/s], contact in {0, 1} (each (N,)) for the pose at this step;
        ``dt`` [s] since the previous call; ``vz`` (N,) [m/s] and ``omega_b`` (N, 3) [rad/s] are
        needed by ``rate_source="velocity"``."""
        qs = compression_from_pose(z, q_wxyz, self.f, self.q_max)
        raw = None
        if self.rate_source == "velocity":
            q = np.asarray(q_wxyz, np.float64)
            w, x, y, zq = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
            rzz = 1.0 - 2.0 * (x * x + y * y)
            r20, r21 = 2 * (x * zq - w * y), 2 * (y * zq + w * x)
            drzz = r20 * omega_b[:, 1] - r21 * omega_b[:, 0]  # z-component of R (omega x e3)
            inside = (qs > 0.0) & (qs < self.q_max)
            safe = np.where(rzz > 0.1, rzz, 1.0)
            raw = np.where(inside, -(np.asarray(vz) * safe - np.asarray(z) * drzz) / safe**2, 0.0)
        elif self.prev is not None:
            raw = (qs - self.prev) / dt
        if raw is not None:
            if self.rate_filter_hz > 0:
                a = 1.0 - np.exp(-2 * np.pi * self.rate_filter_hz * dt)
                self.qd = self.qd + a * (raw - self.qd)
            else:
                self.qd = raw
        self.prev = qs
        contact = (np.asarray(z) < self.zc).astype(np.float64)
        return qs, self.qd.copy(), contact
