"""Kernels that couple the hopper's motor chain and state to a Newton model (one Newton world per
environment, bodies ``bodies_per_env i`` (main body) and ``bodies_per_env i + 1`` (leg)).

The host side is :class:`warphop.newton_backend.NewtonSimulator`. Newton 1.8's conventions:
``body_q`` is the body origin's transform with an (x, y, z, w) quaternion; ``body_qd`` is
(COM linear velocity, angular velocity), both world frame [m/s, rad/s]; ``body_f`` is
(force [N], torque [N m]), both world frame, referenced to the body COM.
"""

from __future__ import annotations

import warp as wp

from warphop.kernels.dynamics import HopperParams, motor_chain, rotor_wrench


@wp.kernel
def motor_chain_wrench(
    P: HopperParams,
    u_target: wp.array(dtype=wp.vec4),
    rotors_on: float,
    motor_tau: wp.array(dtype=float),
    motor_delay: wp.array(dtype=wp.int32),
    eff_force: wp.array(dtype=float),
    eff_torque: wp.array(dtype=wp.vec3),
    motor_u: wp.array(dtype=wp.vec4),
    motor_hist: wp.array2d(dtype=wp.vec4),
    # outputs
    out_u: wp.array(dtype=wp.vec4),
    out_hist: wp.array2d(dtype=wp.vec4),
    out_thrust: wp.array(dtype=wp.vec4),
    wrench_body: wp.array(dtype=wp.spatial_vector),
):
    """One thread per environment (arrays of length N; ``motor_hist`` / ``out_hist`` (N, H), the
    delay line): delay + first-order lag of the duty commands [0, 1], the rotor thrusts [N] and the
    body-frame wrench (force [N], torque [N m]), with the fused kernel's own functions, so both
    backends share the actuation."""
    i = wp.tid()
    u = motor_chain(P.dt, motor_tau[i], motor_delay[i], u_target[i], motor_u[i], motor_hist, out_hist, i)
    out_u[i] = u
    F, Fz, tau = rotor_wrench(P, u, rotors_on, eff_force[i], eff_torque[i])
    out_thrust[i] = F
    wrench_body[i] = wp.spatial_vector(wp.vec3(0.0, 0.0, Fz), tau)


@wp.kernel
def apply_rotor_wrench(
    wrench_body: wp.array(dtype=wp.spatial_vector),
    body_q: wp.array(dtype=wp.transform),
    bodies_per_env: int,
    body_f: wp.array(dtype=wp.spatial_vector),
):
    """The body-frame rotor wrench (N,), rotated to world at the current orientation, into Newton's
    ``body_f`` (N bodies_per_env,) of the main body (world, about the COM); the leg gets none."""
    i = wp.tid()
    b = i * bodies_per_env
    r = wp.transform_get_rotation(body_q[b])
    wb = wrench_body[i]
    body_f[b] = wp.spatial_vector(wp.quat_rotate(r, wp.spatial_top(wb)), wp.quat_rotate(r, wp.spatial_bottom(wb)))
    for k in range(1, bodies_per_env):
        body_f[b + k] = wp.spatial_vector()


@wp.kernel
def read_state(
    body_q: wp.array(dtype=wp.transform),
    body_qd: wp.array(dtype=wp.spatial_vector),
    body_com: wp.array(dtype=wp.vec3),
    bodies_per_env: int,
    foot_z: float,
    foot_center: wp.vec3,
    foot_radius: float,
    contact_threshold: float,
    # outputs
    out_p: wp.array(dtype=wp.vec3),
    out_v: wp.array(dtype=wp.vec3),
    out_q: wp.array(dtype=wp.quat),
    out_w: wp.array(dtype=wp.vec3),
    out_leg_q: wp.array(dtype=float),
    out_leg_qd: wp.array(dtype=float),
    out_foot: wp.array(dtype=wp.vec3),
    out_contact: wp.array(dtype=float),
    out_ground: wp.array(dtype=float),
):
    """Newton body states -> warphop's State fields, one thread per environment (outputs of length
    N, the meanings and units of :data:`warphop.sim.STATE_FIELDS`, as the fused kernel writes them).
    ``foot_z`` is the foot point's height in the leg frame [m], ``foot_center`` / ``foot_radius``
    the foot sphere [m]."""
    i = wp.tid()
    b = i * bodies_per_env
    l = b + 1
    Xb = body_q[b]
    Xl = body_q[l]
    qb = wp.transform_get_rotation(Xb)
    pb0 = wp.transform_get_translation(Xb)  # body origin (= COM for the hopper)
    pb = wp.transform_point(Xb, body_com[b])
    vb = wp.spatial_top(body_qd[b])  # COM velocity, world
    wb = wp.spatial_bottom(body_qd[b])  # angular velocity, world
    pl0 = wp.transform_get_translation(Xl)  # leg origin
    pl = wp.transform_point(Xl, body_com[l])
    vl = wp.spatial_top(body_qd[l])
    wl = wp.spatial_bottom(body_qd[l])
    ez = wp.quat_rotate(qb, wp.vec3(0.0, 0.0, 1.0))
    # joint frames sit at both origins (the loader enforces it): q_s = e_z . (p_leg0 - p_body0)
    rel = pl0 - pb0
    qs = wp.dot(ez, rel)
    vb0 = vb + wp.cross(wb, pb0 - pb)
    vl0 = vl + wp.cross(wl, pl0 - pl)
    qsd = wp.dot(ez, vl0 - vb0) + wp.dot(wp.cross(wb, ez), rel)
    out_p[i] = pb
    out_v[i] = vb
    out_q[i] = qb
    out_w[i] = wp.quat_rotate_inv(qb, wb)
    out_leg_q[i] = qs
    out_leg_qd[i] = qsd
    out_foot[i] = pb0 + ez * (foot_z + qs)
    out_contact[i] = wp.where(qs > contact_threshold, 1.0, 0.0)
    c = wp.transform_point(Xl, foot_center)
    out_ground[i] = wp.where(c[2] - foot_radius < 0.0, 1.0, 0.0)


@wp.kernel
def reset_free_joints(
    pos: wp.array(dtype=wp.vec3),
    vel: wp.array(dtype=wp.vec3),
    quat: wp.array(dtype=wp.quat),
    omega_body: wp.array(dtype=wp.vec3),
    coords_per_env: int,
    dofs_per_env: int,
    joint_q: wp.array(dtype=float),
    joint_qd: wp.array(dtype=float),
):
    """Initial conditions (N,) into Newton's joint coordinates: the FREE joint's q = (origin position
    [m], quat xyzw), qd = (COM velocity [m/s], angular velocity [rad/s]), world; ``omega_body`` is in
    the body frame. The leg joint starts at zero (``coords_per_env`` / ``dofs_per_env`` per env)."""
    i = wp.tid()
    c = i * coords_per_env
    d = i * dofs_per_env
    p = pos[i]
    q = quat[i]
    v = vel[i]
    w = wp.quat_rotate(q, omega_body[i])
    for k in range(3):
        joint_q[c + k] = p[k]
        joint_qd[d + k] = v[k]
        joint_qd[d + 3 + k] = w[k]
    joint_q[c + 3] = q[0]
    joint_q[c + 4] = q[1]
    joint_q[c + 5] = q[2]
    joint_q[c + 6] = q[3]
    for k in range(7, coords_per_env):
        joint_q[c + k] = 0.0
    for k in range(6, dofs_per_env):
        joint_qd[d + k] = 0.0
