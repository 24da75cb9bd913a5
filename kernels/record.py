"""Kernels that copy a step's state into device-side recording buffers and build open-loop commands.

Recording on the device keeps host-device copies out of the stepping loop: the buffers come to
the host once, when the trajectory is saved.
"""

from __future__ import annotations

import warp as wp


@wp.kernel
def record_step(
    t: int,
    body_p: wp.array(dtype=wp.vec3),
    body_v: wp.array(dtype=wp.vec3),
    body_q: wp.array(dtype=wp.quat),
    body_w: wp.array(dtype=wp.vec3),
    leg_q: wp.array(dtype=float),
    leg_qd: wp.array(dtype=float),
    contact: wp.array(dtype=float),
    foot_p: wp.array(dtype=wp.vec3),
    motor_u: wp.array(dtype=wp.vec4),
    rotor_thrust: wp.array(dtype=wp.vec4),
    u_target: wp.array(dtype=wp.vec4),
    target: wp.array(dtype=wp.vec3),
    contact_vz: wp.array(dtype=float),
    # buffers, shape (T, N)
    rec_p: wp.array2d(dtype=wp.vec3),
    rec_v: wp.array2d(dtype=wp.vec3),
    rec_q: wp.array2d(dtype=wp.vec4),
    rec_w: wp.array2d(dtype=wp.vec3),
    rec_qs: wp.array2d(dtype=float),
    rec_qsd: wp.array2d(dtype=float),
    rec_contact: wp.array2d(dtype=float),
    rec_foot: wp.array2d(dtype=wp.vec3),
    rec_u: wp.array2d(dtype=wp.vec4),
    rec_thrust: wp.array2d(dtype=wp.vec4),
    rec_u_target: wp.array2d(dtype=wp.vec4),
    rec_target: wp.array2d(dtype=wp.vec3),
    rec_vz_contact: wp.array2d(dtype=float),
):
    i = wp.tid()
    q = body_q[i]
    rec_p[t, i] = body_p[i]
    rec_v[t, i] = body_v[i]
    rec_q[t, i] = wp.vec4(q[3], q[0], q[1], q[2])  # files store (w, x, y, z)
    rec_w[t, i] = body_w[i]
    rec_qs[t, i] = leg_q[i]
    rec_qsd[t, i] = leg_qd[i]
    rec_contact[t, i] = contact[i]
    rec_foot[t, i] = foot_p[i]
    rec_u[t, i] = motor_u[i]
    rec_thrust[t, i] = rotor_thrust[i]
    rec_u_target[t, i] = u_target[i]
    rec_target[t, i] = target[i]
    rec_vz_contact[t, i] = contact_vz[i]


@wp.kernel
def pulse_command(
    t: int,
    phase: wp.array(dtype=wp.int32),
    period: int,
    width: int,
    u_high: float,
    u_low: float,
    u_target: wp.array(dtype=wp.vec4),
):
    """Open-loop thrust pulses: ``u_high`` for ``width`` of every ``period`` steps, else ``u_low``."""
    i = wp.tid()
    k = (t + phase[i]) % period
    u = wp.where(k < width, u_high, u_low)
    u_target[i] = wp.vec4(u, u, u, u)


@wp.kernel
def record_hop(
    t: int,
    body_p: wp.array(dtype=wp.vec3),
    body_v: wp.array(dtype=wp.vec3),
    motor_u: wp.array(dtype=wp.vec4),
    rotor_thrust: wp.array(dtype=wp.vec4),
    contact: wp.array(dtype=float),
    power: wp.array(dtype=float),
    rotor_speed: wp.array(dtype=wp.vec4),
    z: wp.array2d(dtype=float),
    vz: wp.array2d(dtype=float),
    u_real: wp.array2d(dtype=float),
    fz: wp.array2d(dtype=float),
    c: wp.array2d(dtype=float),
    p_elec: wp.array2d(dtype=float),
    w: wp.array2d(dtype=float),
):
    """Row t of a hop's recording (:class:`warphop.tuning.min_energy.OpenLoopRollout`; inputs of
    length N, outputs (T + 1, N)): COM z [m], v_z [m/s], the realized command (mean of 4), the
    thrust sum F_z [N], c_t, plant power [W], the plant's rotor speed (mean of 4) [rad/s]."""
    i = wp.tid()
    one = wp.vec4(0.25, 0.25, 0.25, 0.25)
    z[t, i] = body_p[i][2]
    vz[t, i] = body_v[i][2]
    u_real[t, i] = wp.dot(motor_u[i], one)
    fz[t, i] = 4.0 * wp.dot(rotor_thrust[i], one)
    c[t, i] = contact[i]
    p_elec[t, i] = power[i]
    w[t, i] = wp.dot(rotor_speed[i], one)
