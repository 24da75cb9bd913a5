"""Kernels that copy a step's state into device-side trajectory buffers and build open-loop commands.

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
