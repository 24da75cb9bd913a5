"""A cascaded PID hover controller for the endurance experiment's "PID hovering" condition (Fig. 8).

The paper flies its hover run with the PID stack but gives no hover gains (its PID is the hopping
controller of §III-A), so this is a choice: a textbook cascade at the 100 Hz control rate, written
for this experiment and kept out of warphop.pid.

* altitude: PID on z with an integrator, collective thrust T = m (g + a_z) / cos(tilt); the
  integrator is what makes it "PID-style": as the battery sags and each command yields less thrust
  it raises the commands until they saturate (docs/power.md's hover-endurance calibration does the
  same on the plant alone);
* horizontal: PD on (x, y) to a tilt set point (limited to 0.15 rad);
* attitude: PD on roll and pitch to torques, yaw-rate damping and yaw hold, all scaled by the
  inertia; gains sized for the 0.125 s motor lag plus 30 ms delay (a closed attitude loop near
  5 rad/s);
* mixing: per-motor thrust from the asset's rotor layout (warphop.pid.controller.mixer_signs),
  then the inverse of the paper's thrust map to commands u in [0, 1].

Host numpy over environments (the endurance run has one): a baseline, not a hot path.
"""

from __future__ import annotations

import numpy as np

from warphop.controllers import Controller

__all__ = ["HoverPID"]


def _euler_zyx(q_xyzw: np.ndarray):
    x, y, z, w = q_xyzw.T
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


class HoverPID(Controller):
    """Hover at the commanded (x*, y*, z*) (``set_target``); gains in SI units (accelerations per metre etc.)."""

    name = "pid-hover"

    def __init__(
        self,
        kp_z=4.0,
        kd_z=3.0,
        ki_z=1.5,
        kp_xy=1.0,
        kd_xy=1.6,
        tilt_max=0.15,
        k_att=25.0,
        k_rate=8.0,
        k_yaw=4.0,
        k_yaw_rate=3.0,
        i_lim=3.0,
    ):
        self.kp_z, self.kd_z, self.ki_z = kp_z, kd_z, ki_z
        self.kp_xy, self.kd_xy, self.tilt_max = kp_xy, kd_xy, tilt_max
        self.k_att, self.k_rate, self.k_yaw, self.k_yaw_rate = k_att, k_rate, k_yaw, k_yaw_rate
        self.i_lim = i_lim

    def reset(self, sim, state, control) -> None:
        super().reset(sim, state, control)
        from warphop.pid.controller import mixer_signs

        a = sim.asset
        n = sim.num_envs
        self.m, self.g = a.body_mass + a.leg_mass, a.g
        self.J = np.add(a.body_inertia, a.leg_inertia)
        self.L = float(np.mean([abs(r.position[0]) for r in a.rotors]))
        self.c2, self.c1, self.c0 = (float(v) for v in a.rotors[0].thrust_coeffs)
        self.k_tau = float(a.rotors[0].yaw_coeff)
        roll, pitch, yaw = mixer_signs(a)
        self.s_roll, self.s_pitch, self.s_yaw = np.asarray(roll), np.asarray(pitch), np.asarray(yaw)
        self.integ = np.zeros(n)
        self.dt = sim.dt
        tgt = self.target if self.target is not None else np.tile([0.0, 0.0, 1.0], (n, 1))
        self.tgt = np.broadcast_to(np.asarray(tgt, np.float64), (n, 3)).copy()
        self.u = np.full((n, 4), self._u_of(self.m * self.g / 4))
        control.u_target.assign(self.u.astype(np.float32))

    def _u_of(self, F):
        """Inverse of the thrust map F = c2 u^2 + c1 u + c0 on [0, 1] (the branch with dF/du > 0)."""
        c2, c1, c0 = self.c2, self.c1, self.c0
        F = np.clip(F, c0, c2 + c1 + c0)
        disc = np.maximum(c1 * c1 + 4 * c2 * (F - c0), 0.0)
        return np.clip((-c1 + np.sqrt(disc)) / (2 * c2), 0.0, 1.0)

    def command(self, p, v, q_xyzw, w) -> np.ndarray:
        """Commands u (N, 4) for world position/velocity p, v (N, 3), orientation (x, y, z, w) and body rate w."""
        e = self.tgt - p
        self.integ = np.clip(self.integ + e[:, 2] * self.dt, -self.i_lim, self.i_lim)
        roll, pitch, yaw = _euler_zyx(q_xyzw)
        tilt_cos = np.clip(np.cos(roll) * np.cos(pitch), 0.7, 1.0)
        a_z = self.kp_z * e[:, 2] - self.kd_z * v[:, 2] + self.ki_z * self.integ
        T = self.m * (self.g + a_z) / tilt_cos
        ax = np.clip(self.kp_xy * e[:, 0] - self.kd_xy * v[:, 0], -3.0, 3.0)
        ay = np.clip(self.kp_xy * e[:, 1] - self.kd_xy * v[:, 1], -3.0, 3.0)
        cy, sy = np.cos(yaw), np.sin(yaw)
        pitch_d = np.clip((ax * cy + ay * sy) / self.g, -self.tilt_max, self.tilt_max)
        roll_d = np.clip((ax * sy - ay * cy) / self.g, -self.tilt_max, self.tilt_max)
        tx = self.J[0] * (self.k_att * (roll_d - roll) - self.k_rate * w[:, 0])
        ty = self.J[1] * (self.k_att * (pitch_d - pitch) - self.k_rate * w[:, 1])
        tz = self.J[2] * (-self.k_yaw * yaw - self.k_yaw_rate * w[:, 2])
        F = T[:, None] / 4 + tx[:, None] * self.s_roll / (4 * self.L) + ty[:, None] * self.s_pitch / (4 * self.L)
        u = self._u_of(F)
        # yaw: d tau_z / d u_i = 2 K_tau u_i in the direction s_yaw_i
        du = tz[:, None] * self.s_yaw / (4 * 2 * self.k_tau * np.maximum(u, 0.2))
        self.u = np.clip(u + du, 0.0, 1.0)
        return self.u

    def compute(self, sim, state, t, control) -> None:
        u = self.command(
            state.body_p.numpy().astype(np.float64),
            state.body_v.numpy().astype(np.float64),
            state.body_q.numpy().astype(np.float64),
            state.body_w.numpy().astype(np.float64),
        )
        control.u_target.assign(u.astype(np.float32))
