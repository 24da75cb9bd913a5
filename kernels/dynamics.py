"""Hybrid dynamics of the spring-legged quadcopter as Warp kernels.

The model is the two-body system of the USD asset: a free main body (6 DOF) and a leg that slides
along body +Z (1 DOF, compression ``q_s``), with the leg's own mass and inertia. One fused kernel
advances one 100 Hz control step for every environment: the motor chain (delay, first-order lag,
thrust map, wrench map) once, then ``substeps`` statically unrolled physics substeps. Static
unrolling keeps the step differentiable with ``wp.Tape`` (Warp's adjoint of a dynamic loop that
overwrites loop-carried values is wrong).

Equations of motion (docs/dynamics.md derives them). With ``A`` the main body's COM acceleration in
body coordinates, ``alpha`` the body angular acceleration, ``s = leg_com_z + q_s`` the leg COM height
relative to the body COM and ``M = m_b + m_l``, the 7x7 mass matrix decouples exactly into three
2x2 blocks and one scalar because the leg COM lies on the body Z axis and inertias are diagonal:

    z block      [M, m_l; m_l, m_l]            [A_z, qdd_s]
    x / pitch    [M, m_l s; m_l s, J_yy + m_l s^2]   [A_x, alpha_y]
    y / roll     [M, -m_l s; -m_l s, J_xx + m_l s^2] [A_y, alpha_x]
    yaw          J_zz alpha_z

so a substep needs no general linear solve.

Integrator per substep (time step h):
  1. smooth accelerations: gravity, rotor wrench, centripetal/Coriolis/gyroscopic terms (``c``) and
     the spring-damper ``F_s = -k_s q_s - d_s qd_s`` (clamped to the drive's force limit);
  2. velocities ``nu+ = nu + h (nudot_c + nudot_s)``;
  3. "effective" velocities ``nu_e = nu+ - h/2 nudot_c``: positions advance with ``nu_e`` so the
     state-independent part of the motion is integrated exactly (free flight is exact), while the
     stiff spring stays symplectic Euler (stable);
  4. constraints on ``nu_e`` by projected Gauss-Seidel on impulses: the foot-ground contact as a
     speculative, unilateral, zero-restitution constraint ``gap + h v_n >= 0`` (no penetration at
     any touchdown speed), regularised Coulomb friction, and the joint's inelastic end stops; when
     a contact point of the main body (``HopperParams.body_points``, the corners of the asset's
     collision box) reaches the ground, the same constraints on every body point join them;
  5. ``nu+ = nu_e + h/2 nudot_c``, joint speed clamp, then ``p += h v_e``, ``q <- q (x) exp(h w_e / 2)``,
     ``q_s += h qd_e``.

Steps 1-3 are :func:`substep_predict` and step 5 :func:`substep_advance`, both with hand-written
adjoints (``wp.func_grad``); step 4's contact solve is ``foot_contact`` inside
:func:`make_step_kernel`, differentiated by Warp (docs/dynamics.md, "Adjoints"). A control step in
which a body point may reach the ground is redone by ``body_step``, whose step 4 adds the body's
points (``body_contact``; docs/dynamics.md, "Body-ground contact").
"""

from __future__ import annotations

import functools
from typing import Any

import warp as wp

BODY_POINTS_MAX = 8
"""Most ground-contact points of the main body a kernel takes (one collision box, or eight
spheres); the parameter struct carries them by value, so it stays small."""
BodyPoints = wp.types.matrix(shape=(BODY_POINTS_MAX, 4), dtype=float)
"""Rows (x, y, z, radius): the main body's contact points in the body frame [m]."""


@wp.struct
class HopperParams:
    """Physical parameters read from the USD asset plus integrator settings (SI units)."""

    gravity: wp.vec3
    """World gravity [m/s^2]."""
    body_mass: float
    """Main body mass m_b [kg]."""
    leg_mass: float
    """Leg mass m_l [kg]."""
    inertia: wp.vec3
    """Body + leg principal inertia about their own COMs, summed [kg m^2] (same orientation)."""
    inv_body_mass: float
    """1 / m_b [1/kg] (precomputed: divisions dominate a substep's cost)."""
    inv_leg_mass: float
    """1 / m_l [1/kg]."""
    inv_inertia_z: float
    """1 / (J_zz,body + J_zz,leg) [1/(kg m^2)]."""
    leg_com_z: float
    """Leg COM in the leg frame (the body frame at q_s = 0), Z component [m], negative."""
    foot_z: float
    """Foot contact point in the leg frame, Z component [m] (-0.295 for the paper's robot)."""
    q_lower: float
    """Lower compression stop [m]."""
    q_upper: float
    """Upper compression stop [m]."""
    joint_max_force: float
    """Drive force limit [N]."""
    joint_max_vel: float
    """Joint speed limit [m/s]."""
    friction: float
    """Coulomb coefficient mu of the foot-ground pair."""
    contact_threshold: float
    """c_t = 1[q_s > contact_threshold] [m]."""
    rotor_x: wp.vec4
    """Rotor hub x in the body frame [m], motors M1..M4."""
    rotor_y: wp.vec4
    """Rotor hub y in the body frame [m]."""
    thrust_c2: wp.vec4
    """Thrust map quadratic coefficient [N]."""
    thrust_c1: wp.vec4
    """Thrust map linear coefficient [N]."""
    thrust_c0: wp.vec4
    """Thrust map offset [N]."""
    yaw_coeff: wp.vec4
    """spin_i * K_tau [N m]; tau_z = -sum(yaw_coeff_i u_i^2)."""
    dt: float
    """Control interval [s]."""
    baumgarte: float
    """Fraction of an existing penetration removed per substep."""
    friction_reg: float
    """Friction regularisation: the smooth saturation keeps gradients at stick/slip transitions."""
    body_points: BodyPoints
    """The main body's ground-contact points from its collision prims, body frame, rows
    (x, y, z, radius) [m]; the step kernel reads the first ``body_points`` rows (a static count)."""
    body_reach: float
    """max over the contact points of |centre| + radius [m]: no body point is farther from the COM."""
    body_friction: float
    """Coulomb coefficient mu of the body-ground pair."""


# ------------------------------------------------------------------------------------------------
# helpers


@wp.func
def thrust_map(P: HopperParams, u: wp.vec4):
    """Per-rotor thrust F_i(u_i) = c2 u^2 + c1 u + c0 [N] (paper eq. 7)."""
    return wp.vec4(
        (P.thrust_c2[0] * u[0] + P.thrust_c1[0]) * u[0] + P.thrust_c0[0],
        (P.thrust_c2[1] * u[1] + P.thrust_c1[1]) * u[1] + P.thrust_c0[1],
        (P.thrust_c2[2] * u[2] + P.thrust_c1[2]) * u[2] + P.thrust_c0[2],
        (P.thrust_c2[3] * u[3] + P.thrust_c1[3]) * u[3] + P.thrust_c0[3],
    )


@wp.func
def delayed_target(delay: int, u_target: wp.vec4, hist: wp.array2d(dtype=wp.vec4), i: int):
    """u_target,t-d of env i: this step's target when d = 0, else history column d - 1."""
    u = u_target
    if delay > 0:
        u = hist[i, delay - 1]
    return u


@wp.func
def motor_chain(
    dt: float,
    tau_m: float,
    delay: int,
    u_target: wp.vec4,
    u_prev: wp.vec4,
    hist: wp.array2d(dtype=wp.vec4),
    out_hist: wp.array2d(dtype=wp.vec4),
    i: int,
):
    """Delay d steps, then first-order lag (paper eq. 6); shifts env i's target history.

    Returns the realized command u_t = alpha u_target,t-d + (1 - alpha) u_t-1, alpha = dt/(tau_m+dt).
    Column j of the history holds u_target of step t-1-j.
    """
    H = hist.shape[1]
    u_del = delayed_target(delay, u_target, hist, i)
    for j in range(H - 1):
        out_hist[i, H - 1 - j] = hist[i, H - 2 - j]
    out_hist[i, 0] = u_target
    alpha_m = dt / (tau_m + dt)
    return alpha_m * u_del + (1.0 - alpha_m) * u_prev


@wp.func
def rotor_wrench(P: HopperParams, u: wp.vec4, rotors_on: float, eta_f: float, eta_t: wp.vec3):
    """Rotor thrusts F_i [N] and the body-frame wrench (F_z [N], tau [N m]) of paper eq. 8, with the
    effectiveness factors F_z / eta_F and tau_j / eta_tau,j. ``rotors_on = 0`` removes even the
    thrust map's offset."""
    Fr = thrust_map(P, u) * rotors_on
    u2 = wp.cw_mul(u, u)
    Fz = (Fr[0] + Fr[1] + Fr[2] + Fr[3]) / eta_f
    tau = wp.vec3(
        wp.dot(P.rotor_y, Fr) / eta_t[0],
        -wp.dot(P.rotor_x, Fr) / eta_t[1],
        -wp.dot(P.yaw_coeff, u2) * rotors_on / eta_t[2],
    )
    return Fr, Fz, tau


@wp.struct
class MassBlocks:
    """The decoupled 7x7 mass matrix at one compression (see module docstring)."""

    M: float
    """Total mass m_b + m_l [kg]."""
    mls: float
    """m_l s: leg mass times leg COM height relative to the body COM [kg m]."""
    a22: float
    """J_yy + m_l s^2 [kg m^2] (x / pitch block)."""
    b22: float
    """J_xx + m_l s^2 [kg m^2] (y / roll block)."""
    inv1: float
    """1 / det of the x / pitch block."""
    inv2: float
    """1 / det of the y / roll block."""


@wp.func
def mass_blocks(P: HopperParams, s: float):
    """Mass-matrix blocks for leg COM height ``s`` relative to the body COM [m]."""
    b = MassBlocks()
    b.M = P.body_mass + P.leg_mass
    b.mls = P.leg_mass * s
    b.a22 = P.inertia[1] + b.mls * s
    b.b22 = P.inertia[0] + b.mls * s
    b.inv1 = 1.0 / (b.M * b.a22 - b.mls * b.mls)
    b.inv2 = 1.0 / (b.M * b.b22 - b.mls * b.mls)
    return b


@wp.func
def solve_accel(P: HopperParams, b: MassBlocks, F: wp.vec3, F_leg: float, T: wp.vec3):
    """Solve M(q_s) nudot = f for the generalized acceleration (or impulse response).

    Args:
        F: force on the whole system in body coordinates [N].
        F_leg: generalized force on the leg coordinate (force on the leg along body +Z) [N].
        T: torque about the body COM in body coordinates [N m].

    Returns:
        (A, alpha, qdd): body COM acceleration in body coordinates [m/s^2], body angular
        acceleration [rad/s^2], leg compression acceleration [m/s^2].
    """
    A = wp.vec3(
        (b.a22 * F[0] - b.mls * T[1]) * b.inv1,
        (b.b22 * F[1] + b.mls * T[0]) * b.inv2,
        (F[2] - F_leg) * P.inv_body_mass,
    )
    alpha = wp.vec3(
        (b.M * T[0] + b.mls * F[1]) * b.inv2,
        (b.M * T[1] - b.mls * F[0]) * b.inv1,
        T[2] * P.inv_inertia_z,
    )
    qdd = (b.M * F_leg - P.leg_mass * F[2]) * P.inv_body_mass * P.inv_leg_mass
    return A, alpha, qdd


@wp.func
def foot_response(b: MassBlocks, h_f: float, inv_ml: float):
    """Diagonal of the foot point's inverse effective mass in body coordinates [1/kg].

    ``h_f`` is the foot point's height relative to the body COM [m]. The matrix is diagonal
    because of the decoupled mass matrix: a foot impulse along body Z moves only the leg (the
    joint is free), one along body X couples to pitch, one along Y to roll.
    """
    hh = b.M * h_f * h_f - 2.0 * b.mls * h_f
    return wp.vec3((b.a22 + hh) * b.inv1, (b.b22 + hh) * b.inv2, inv_ml)


@wp.func
def foot_world_response(b: MassBlocks, R: wp.mat33, bz: wp.vec3, h_f: float, inv_ml: float):
    """The foot point's inverse effective mass in world coordinates [1/kg], a 3x3 matrix:
    ``W = R diag(foot_response) R^T`` (``R`` body to world), the foot-foot Delassus block of the
    contact solve.

    ``bz`` is ``R``'s third column (the body Z axis in world), which the callers use as well. It
    comes in as an argument so its gradient sums with theirs in the caller; re-reading it from
    ``R`` here would add the same terms to R's gradient in another order (a last-bit change)."""
    Wd = foot_response(b, h_f, inv_ml)
    RW = wp.matrix_from_cols(
        wp.vec3(R[0, 0], R[1, 0], R[2, 0]) * Wd[0],
        wp.vec3(R[0, 1], R[1, 1], R[2, 1]) * Wd[1],
        bz * Wd[2],
    )
    return RW * wp.transpose(R)


@wp.func
def saturate2(p: wp.vec2, limit: float, reg: float):
    """Smooth Coulomb cap: ~p for |p| << limit, |result| -> limit for |p| >> limit.

    ``p / sqrt(1 + (|p|/limit)^2)`` is differentiable everywhere (including limit -> 0), unlike a
    hard projection onto the friction disc; ``reg`` keeps the square root away from zero.
    """
    L = wp.max(limit, 0.0)
    n2 = wp.dot(p, p)
    return p * (L / wp.sqrt(L * L + n2 + reg * reg))


# ------------------------------------------------------------------------------------------------
# one substep in three pieces: the smooth prediction and the position update carry hand-written
# adjoints (``wp.func_grad``); the constraint solve between them is differentiated by Warp. Warp's
# generated adjoint of the fused step cost 5.3x its forward; these adjoints replay each piece's
# forward once and apply its transposed Jacobian directly (docs/dynamics.md, "Adjoints").


@wp.struct
class PredictTrace:
    """Outputs and intermediates of integrator steps 1-3 (:func:`predict_trace`), so the forward
    and its hand-written adjoint share one implementation."""

    R: wp.mat33
    s: float
    b: MassBlocks
    Jw: wp.vec3
    F: wp.vec3
    T: wp.vec3
    gk: wp.vec3
    Ac: wp.vec3
    alc: wp.vec3
    qddc: float
    x_s: float
    Fs: float
    Ac_w: wp.vec3
    v_e: wp.vec3
    w_e: wp.vec3
    qsd_e: float


@wp.func
def predict_trace(
    P: HopperParams,
    ke: float,
    kd: float,
    Fz: float,
    tau_rotor: wp.vec3,
    h: float,
    q: wp.quat,
    w: wp.vec3,
    v: wp.vec3,
    qs: float,
    qsd: float,
):
    """Integrator steps 1-3 with their intermediates (see :func:`substep_predict`)."""
    t = PredictTrace()
    ml = P.leg_mass
    inv_mb = P.inv_body_mass
    w_stop = (P.body_mass + ml) * inv_mb * P.inv_leg_mass  # inverse mass of the joint coordinate
    R = wp.quat_to_matrix(q)
    s = P.leg_com_z + qs
    mls = ml * s
    # mass-matrix blocks at this compression
    b = mass_blocks(P, s)
    M = b.M
    # smooth generalized forces (body frame). Gravity is world -Z: g_B = g_z * (row 3 of R).
    gB = wp.vec3(R[2, 0], R[2, 1], R[2, 2]) * P.gravity[2]
    # leg COM velocity-product acceleration: w x (w x r) + 2 qd_s (w x e3), r = s e3
    kin = wp.vec3(
        s * w[0] * w[2] + 2.0 * qsd * w[1],
        s * w[1] * w[2] - 2.0 * qsd * w[0],
        -s * (w[0] * w[0] + w[1] * w[1]),
    )
    Jw = wp.cw_mul(P.inertia, w)
    Fc = gB * M - kin * ml + wp.vec3(0.0, 0.0, Fz)
    Fc_leg = ml * (gB[2] - kin[2])
    gk = gB - kin
    Tc = tau_rotor - wp.cross(w, Jw) + wp.vec3(-mls * gk[1], mls * gk[0], 0.0)
    Ac, alc, qddc = solve_accel(P, b, Fc, Fc_leg, Tc)
    x_s = -ke * qs - kd * qsd
    Fs = wp.clamp(x_s, -P.joint_max_force, P.joint_max_force)
    # effective velocities for the position update (spring: symplectic Euler)
    Ac_w = R * Ac
    bz = wp.vec3(R[0, 2], R[1, 2], R[2, 2])  # body Z axis in world
    t.R = R
    t.s = s
    t.b = b
    t.Jw = Jw
    t.F = Fc
    t.T = Tc
    t.gk = gk
    t.Ac = Ac
    t.alc = alc
    t.qddc = qddc
    t.x_s = x_s
    t.Fs = Fs
    t.Ac_w = Ac_w
    t.v_e = v + Ac_w * (0.5 * h) - bz * (Fs * inv_mb * h)
    t.w_e = w + alc * (0.5 * h)
    t.qsd_e = qsd + (0.5 * qddc + Fs * w_stop) * h
    return t


@wp.func
def substep_predict(
    P: HopperParams,
    ke: float,
    kd: float,
    Fz: float,
    tau_rotor: wp.vec3,
    h: float,
    q: wp.quat,
    w: wp.vec3,
    v: wp.vec3,
    qs: float,
    qsd: float,
):
    """Integrator steps 1-3 of the module docstring: smooth accelerations and effective velocities.

    Returns (R, Ac_w, alc, qddc, v_e, w_e, qsd_e): the body rotation, the smooth body COM
    acceleration in world [m/s^2], angular acceleration in body [rad/s^2] and leg acceleration
    [m/s^2], and the effective velocities (world, body, joint) before the constraints.
    """
    t = predict_trace(P, ke, kd, Fz, tau_rotor, h, q, w, v, qs, qsd)
    return t.R, t.Ac_w, t.alc, t.qddc, t.v_e, t.w_e, t.qsd_e


@wp.func
def quat_to_matrix_vjp(q: wp.quat, G: wp.mat33):
    """d/dq of sum(G * R(q)) for Warp's R(q) = (2 w^2 - 1) I + 2 v v^T + 2 w [v]x (any |q|)."""
    v = wp.vec3(q[0], q[1], q[2])
    qw = q[3]
    g_skew = wp.vec3(G[2, 1] - G[1, 2], G[0, 2] - G[2, 0], G[1, 0] - G[0, 1])
    gv = 2.0 * ((G + wp.transpose(G)) * v) + 2.0 * qw * g_skew
    gw = 4.0 * qw * (G[0, 0] + G[1, 1] + G[2, 2]) + 2.0 * wp.dot(v, g_skew)
    return wp.quat(gv[0], gv[1], gv[2], gw)


@wp.func_grad(substep_predict)
def adj_substep_predict(
    P: HopperParams,
    ke: float,
    kd: float,
    Fz: float,
    tau_rotor: wp.vec3,
    h: float,
    q: wp.quat,
    w: wp.vec3,
    v: wp.vec3,
    qs: float,
    qsd: float,
    adj_R: wp.mat33,
    adj_Ac_w: wp.vec3,
    adj_alc: wp.vec3,
    adj_qddc: float,
    adj_v_e: wp.vec3,
    adj_w_e: wp.vec3,
    adj_qsd_e: float,
):
    t = predict_trace(P, ke, kd, Fz, tau_rotor, h, q, w, v, qs, qsd)  # the forward, intermediates kept
    ml = P.leg_mass
    inv_mb = P.inv_body_mass
    w_stop = (P.body_mass + ml) * inv_mb * P.inv_leg_mass
    R = t.R
    s = t.s
    mls = ml * s
    b = t.b
    M = b.M
    g_mag = P.gravity[2]
    Jw = t.Jw
    F = t.F
    T = t.T
    gk = t.gk
    Ac = t.Ac
    x_s = t.x_s
    Fs = t.Fs
    bz = wp.vec3(R[0, 2], R[1, 2], R[2, 2])

    # effective velocities
    a_qddc = adj_qddc + adj_qsd_e * 0.5 * h
    a_Fs = adj_qsd_e * w_stop * h - wp.dot(adj_v_e, bz) * (inv_mb * h)
    a_alc = adj_alc + adj_w_e * (0.5 * h)
    a_Acw = adj_Ac_w + adj_v_e * (0.5 * h)
    a_bz = adj_v_e * (-Fs * inv_mb * h)
    # Ac_w = R Ac and bz = column 3 of R
    G = adj_R + wp.outer(a_Acw, Ac)
    G[0, 2] = G[0, 2] + a_bz[0]
    G[1, 2] = G[1, 2] + a_bz[1]
    G[2, 2] = G[2, 2] + a_bz[2]
    a_Ac = wp.transpose(R) * a_Acw
    # spring-damper force (clamped to the drive limit: Warp's clamp passes the gradient on [lo, hi))
    a_x = float(0.0)
    if x_s >= -P.joint_max_force and x_s < P.joint_max_force:
        a_x = a_Fs
    a_qs = -a_x * ke
    a_qsd = adj_qsd_e - a_x * kd
    # solve_accel (see its formulas)
    n0 = b.a22 * F[0] - b.mls * T[1]
    n1 = b.b22 * F[1] + b.mls * T[0]
    n2 = M * T[0] + b.mls * F[1]
    n3 = M * T[1] - b.mls * F[0]
    inv_mbml = P.inv_body_mass * P.inv_leg_mass
    a_F = wp.vec3(
        a_Ac[0] * b.a22 * b.inv1 - a_alc[1] * b.mls * b.inv1,
        a_Ac[1] * b.b22 * b.inv2 + a_alc[0] * b.mls * b.inv2,
        a_Ac[2] * P.inv_body_mass - a_qddc * ml * inv_mbml,
    )
    a_Fleg = -a_Ac[2] * P.inv_body_mass + a_qddc * M * inv_mbml
    a_T = wp.vec3(
        a_Ac[1] * b.mls * b.inv2 + a_alc[0] * M * b.inv2,
        -a_Ac[0] * b.mls * b.inv1 + a_alc[1] * M * b.inv1,
        a_alc[2] * P.inv_inertia_z,
    )
    a_a22 = a_Ac[0] * F[0] * b.inv1
    a_b22 = a_Ac[1] * F[1] * b.inv2
    a_mls = (-a_Ac[0] * T[1] - a_alc[1] * F[0]) * b.inv1 + (a_Ac[1] * T[0] + a_alc[0] * F[1]) * b.inv2
    a_inv1 = a_Ac[0] * n0 + a_alc[1] * n3
    a_inv2 = a_Ac[1] * n1 + a_alc[0] * n2
    # mass blocks: inv = 1 / (M a - mls^2), a22 = J_yy + mls s, b22 = J_xx + mls s, mls = m_l s
    a_d1 = -a_inv1 * b.inv1 * b.inv1
    a_d2 = -a_inv2 * b.inv2 * b.inv2
    a_a22 = a_a22 + a_d1 * M
    a_b22 = a_b22 + a_d2 * M
    a_mls = a_mls - 2.0 * b.mls * (a_d1 + a_d2)
    a_mls = a_mls + (a_a22 + a_b22) * s
    a_s = (a_a22 + a_b22) * b.mls
    # torque: tau - w x (J w) + (-mls gk_y, mls gk_x, 0)
    a_tau = a_T
    a_c = -a_T
    a_w = wp.cross(Jw, a_c) + wp.cw_mul(P.inertia, wp.cross(a_c, w))
    a_mls2 = -a_T[0] * gk[1] + a_T[1] * gk[0]  # the kernel's own m_l s (same value as the block's)
    a_gk = wp.vec3(a_T[1] * mls, -a_T[0] * mls, 0.0)
    # forces: F = gB M - kin m_l + Fz e3, F_leg = m_l (gB_z - kin_z), gk = gB - kin
    a_gB = a_F * M + a_gk
    a_gB = wp.vec3(a_gB[0], a_gB[1], a_gB[2] + a_Fleg * ml)
    a_kin = -a_F * ml - a_gk
    a_kin = wp.vec3(a_kin[0], a_kin[1], a_kin[2] - a_Fleg * ml)
    a_Fz = a_F[2]
    # leg COM velocity-product terms
    a_s = a_s + a_kin[0] * w[0] * w[2] + a_kin[1] * w[1] * w[2] - a_kin[2] * (w[0] * w[0] + w[1] * w[1])
    a_qsd = a_qsd + 2.0 * (a_kin[0] * w[1] - a_kin[1] * w[0])
    a_w = a_w + wp.vec3(
        a_kin[0] * s * w[2] - 2.0 * qsd * a_kin[1] - 2.0 * s * w[0] * a_kin[2],
        2.0 * qsd * a_kin[0] + a_kin[1] * s * w[2] - 2.0 * s * w[1] * a_kin[2],
        a_kin[0] * s * w[0] + a_kin[1] * s * w[1],
    )
    # gravity: row 3 of R
    G[2, 0] = G[2, 0] + a_gB[0] * g_mag
    G[2, 1] = G[2, 1] + a_gB[1] * g_mag
    G[2, 2] = G[2, 2] + a_gB[2] * g_mag
    a_s = a_s + (a_mls + a_mls2) * ml
    a_qs = a_qs + a_s

    wp.adjoint[ke] += -a_x * qs
    wp.adjoint[kd] += -a_x * qsd
    wp.adjoint[Fz] += a_Fz
    wp.adjoint[tau_rotor] += a_tau
    wp.adjoint[q] += quat_to_matrix_vjp(q, G)
    wp.adjoint[w] += adj_w_e + a_w
    wp.adjoint[v] += adj_v_e
    wp.adjoint[qs] += a_qs
    wp.adjoint[qsd] += a_qsd


@wp.func
def substep_advance(
    P: HopperParams,
    h: float,
    p: wp.vec3,
    q: wp.quat,
    qs: float,
    R: wp.mat33,
    Ac_w: wp.vec3,
    alc: wp.vec3,
    qddc: float,
    v_e: wp.vec3,
    w_e: wp.vec3,
    qsd_e: float,
    Ls: float,
):
    """Integrator step 5: new velocities, joint speed limit, positions. ``Ls`` is the stop impulse
    of this substep (> 0 lower, < 0 upper stop). Returns (p, v, q, w, q_s, qd_s)."""
    bz = wp.vec3(R[0, 2], R[1, 2], R[2, 2])
    v = v_e + Ac_w * (0.5 * h)
    w = w_e + alc * (0.5 * h)
    kick = 0.5 * qddc * h
    # A stop that acted this substep also holds the half kick, so the stored joint rate
    # stays consistent with it (else a leg resting on its stop under thrust would report
    # qd_s = -h F_z / (2 m_b)): cancel the kick with a stop impulse and its body reaction.
    if (Ls > 0.0 and kick < 0.0) or (Ls < 0.0 and kick > 0.0):
        m_stop = 1.0 / ((P.body_mass + P.leg_mass) * P.inv_body_mass * P.inv_leg_mass)
        v = v + bz * (kick * m_stop * P.inv_body_mass)
        kick = 0.0
    qsd = wp.clamp(qsd_e + kick, -P.joint_max_vel, P.joint_max_vel)
    p_new = p + v_e * h
    dq4 = q * wp.quat(w_e[0], w_e[1], w_e[2], 0.0)
    q_new = wp.normalize(q + dq4 * (0.5 * h))
    # the stops are hard: remove the float rounding of q_s + h (q_stop - q_s) / h
    qs_new = wp.clamp(qs + qsd_e * h, P.q_lower, P.q_upper)
    return p_new, v, q_new, w, qs_new, qsd


@wp.func_grad(substep_advance)
def adj_substep_advance(
    P: HopperParams,
    h: float,
    p: wp.vec3,
    q: wp.quat,
    qs: float,
    R: wp.mat33,
    Ac_w: wp.vec3,
    alc: wp.vec3,
    qddc: float,
    v_e: wp.vec3,
    w_e: wp.vec3,
    qsd_e: float,
    Ls: float,
    adj_p_new: wp.vec3,
    adj_v: wp.vec3,
    adj_q_new: wp.quat,
    adj_w: wp.vec3,
    adj_qs_new: float,
    adj_qsd: float,
):
    bz = wp.vec3(R[0, 2], R[1, 2], R[2, 2])
    kick = 0.5 * qddc * h
    a_kick = float(0.0)
    a_R = wp.mat33(0.0)
    stopped = (Ls > 0.0 and kick < 0.0) or (Ls < 0.0 and kick > 0.0)
    k_cancel = float(0.0)
    if stopped:
        m_stop = 1.0 / ((P.body_mass + P.leg_mass) * P.inv_body_mass * P.inv_leg_mass)
        k_cancel = m_stop * P.inv_body_mass
        a_bz = adj_v * (kick * k_cancel)
        a_R[0, 2] = a_bz[0]
        a_R[1, 2] = a_bz[1]
        a_R[2, 2] = a_bz[2]
        a_kick = wp.dot(adj_v, bz) * k_cancel
        kick = 0.0
    # joint speed clamp (Warp's clamp passes the gradient on [lo, hi))
    x = qsd_e + kick
    a_x = float(0.0)
    if x >= -P.joint_max_vel and x < P.joint_max_vel:
        a_x = adj_qsd
    if not stopped:
        a_kick = a_x
    # leg position clamp
    y = qs + qsd_e * h
    a_y = float(0.0)
    if y >= P.q_lower and y < P.q_upper:
        a_y = adj_qs_new
    # q_new = normalize(qn), qn = q + (q * (w_e, 0)) h / 2
    dq4 = q * wp.quat(w_e[0], w_e[1], w_e[2], 0.0)
    qn = q + dq4 * (0.5 * h)
    a_qn = wp.quat(0.0, 0.0, 0.0, 0.0)
    ln = wp.length(qn)
    if ln > 0.0:  # Warp's normalize: kEps = 0
        inv_l = 1.0 / ln
        a_qn = adj_q_new * inv_l - qn * (inv_l * inv_l * inv_l * wp.dot(qn, adj_q_new))
    av = wp.vec3(a_qn[0], a_qn[1], a_qn[2])
    qv = wp.vec3(q[0], q[1], q[2])
    hh = 0.5 * h
    # (q * (w, 0)).xyz = q_w w + q_v x w, .w = -q_v . w
    a_qv = av + (wp.cross(w_e, av) - w_e * a_qn[3]) * hh
    a_qw = a_qn[3] + wp.dot(w_e, av) * hh
    a_we = (av * q[3] + wp.cross(av, qv) - qv * a_qn[3]) * hh

    wp.adjoint[p] += adj_p_new
    wp.adjoint[q] += wp.quat(a_qv[0], a_qv[1], a_qv[2], a_qw)
    wp.adjoint[qs] += a_y
    wp.adjoint[R] += a_R
    wp.adjoint[Ac_w] += adj_v * hh
    wp.adjoint[alc] += adj_w * hh
    wp.adjoint[qddc] += a_kick * hh
    wp.adjoint[v_e] += adj_v + adj_p_new * h
    wp.adjoint[w_e] += adj_w + a_we
    wp.adjoint[qsd_e] += a_x + a_y * h


@wp.func
def foot_target(P: HopperParams, R: wp.mat33, p: wp.vec3, qs: float, v_e: wp.vec3, w_e: wp.vec3, qd: float, inv_h: float):
    """The foot's world velocity before the constraints and the speculative normal target: the
    foot reaches the ground within this substep when vf_z < target_n. Returns (vf, target_n)."""
    bz = wp.vec3(R[0, 2], R[1, 2], R[2, 2])  # body Z axis in world
    h_f = P.foot_z + qs
    pf = p + bz * h_f
    gap = pf[2]
    target_n = -wp.max(gap, 0.0) * inv_h - P.baumgarte * wp.min(gap, 0.0) * inv_h
    wxr = wp.vec3(w_e[1] * h_f, -w_e[0] * h_f, qd)  # w_e x (h_f e3) + qd_e e3
    return v_e + R * wxr, target_n


@wp.func
def foot_reaches_ground(P: HopperParams, R: wp.mat33, p: wp.vec3, qs: float, v_e: wp.vec3, w_e: wp.vec3, qd: float, inv_h: float):
    """Whether this substep needs the contact solve (a branch condition: no gradient)."""
    vf, target_n = foot_target(P, R, p, qs, v_e, w_e, qd, inv_h)
    return vf[2] < target_n


@wp.func_grad(foot_reaches_ground)
def adj_foot_reaches_ground(
    P: HopperParams, R: wp.mat33, p: wp.vec3, qs: float, v_e: wp.vec3, w_e: wp.vec3, qd: float, inv_h: float, adj_ret: bool
):
    # a boolean has no gradient; without this Warp would run the adjoint of the foot velocity in
    # every substep for nothing
    pass


@wp.func
def stops_airborne(P: HopperParams, R: wp.mat33, qs: float, qd: float, v_e: wp.vec3, inv_h: float):
    """Airborne: only a joint stop can act, and one at a time, so one exact projection. Returns
    (qd_e, v_e, Ls) after the stop impulse Ls [N s] (> 0: lower stop) and its reaction on the body."""
    inv_mb = P.inv_body_mass
    w_stop = (P.body_mass + P.leg_mass) * inv_mb * P.inv_leg_mass
    m_stop = 1.0 / w_stop
    bz = wp.vec3(R[0, 2], R[1, 2], R[2, 2])
    Ls = wp.max(((P.q_lower - qs) * inv_h - qd) * m_stop, 0.0) - wp.max((qd - (P.q_upper - qs) * inv_h) * m_stop, 0.0)
    return qd + w_stop * Ls, v_e - bz * (Ls * inv_mb), Ls


@wp.func_grad(stops_airborne)
def adj_stops_airborne(
    P: HopperParams,
    R: wp.mat33,
    qs: float,
    qd: float,
    v_e: wp.vec3,
    inv_h: float,
    adj_qd_new: float,
    adj_v_e_new: wp.vec3,
    adj_Ls: float,
):
    inv_mb = P.inv_body_mass
    w_stop = (P.body_mass + P.leg_mass) * inv_mb * P.inv_leg_mass
    m_stop = 1.0 / w_stop
    bz = wp.vec3(R[0, 2], R[1, 2], R[2, 2])
    x_lo = ((P.q_lower - qs) * inv_h - qd) * m_stop
    x_hi = (qd - (P.q_upper - qs) * inv_h) * m_stop
    Ls = wp.max(x_lo, 0.0) - wp.max(x_hi, 0.0)
    a_Ls = adj_Ls + adj_qd_new * w_stop - wp.dot(adj_v_e_new, bz) * inv_mb
    a_bz = adj_v_e_new * (-Ls * inv_mb)
    a_qs = float(0.0)
    a_qd = adj_qd_new
    if x_lo > 0.0:
        a_qs = a_qs - a_Ls * m_stop * inv_h
        a_qd = a_qd - a_Ls * m_stop
    if x_hi > 0.0:
        a_qs = a_qs - a_Ls * m_stop * inv_h
        a_qd = a_qd - a_Ls * m_stop
    a_R = wp.mat33(0.0)
    a_R[0, 2] = a_bz[0]
    a_R[1, 2] = a_bz[1]
    a_R[2, 2] = a_bz[2]
    wp.adjoint[R] += a_R
    wp.adjoint[qs] += a_qs
    wp.adjoint[qd] += a_qd
    wp.adjoint[v_e] += adj_v_e_new


# ------------------------------------------------------------------------------------------------
# body-ground contact: the main body's collision points (docs/dynamics.md, "Body-ground contact")


@wp.func
def speculative_target(P: HopperParams, gap: float, inv_h: float):
    """Bound on the normal velocity of a contact point ``gap`` above the ground [m/s]: it may reach
    the ground within the substep but not pass it, and a penetration (gap < 0) is removed at the
    rate ``baumgarte`` per substep (the foot's rule, :func:`foot_target`)."""
    return -wp.max(gap, 0.0) * inv_h - P.baumgarte * wp.min(gap, 0.0) * inv_h


@wp.func
def point_response(P: HopperParams, b: MassBlocks, d: wp.vec3):
    """Inverse effective mass [1/kg] of a point of the main body at ``d`` from its COM (body
    coordinates): column j is the point's velocity change per unit impulse along body axis j applied
    there, with the leg coordinate free (the impulse acts on the body, not on the leg)."""
    ex = wp.vec3(1.0, 0.0, 0.0)
    ey = wp.vec3(0.0, 1.0, 0.0)
    ez = wp.vec3(0.0, 0.0, 1.0)
    A0, al0, _q0 = solve_accel(P, b, ex, 0.0, wp.cross(d, ex))
    A1, al1, _q1 = solve_accel(P, b, ey, 0.0, wp.cross(d, ey))
    A2, al2, _q2 = solve_accel(P, b, ez, 0.0, wp.cross(d, ez))
    return wp.matrix_from_cols(A0 + wp.cross(al0, d), A1 + wp.cross(al1, d), A2 + wp.cross(al2, d))


vec6 = wp.types.vector(length=6, dtype=float)


@wp.func
def body_may_reach_ground(P: HopperParams, p: wp.vec3, v_e: wp.vec3, w_e: wp.vec3, h: float):
    """A bound (a dozen flops): no body point lies farther than ``body_reach`` from the COM nor
    moves down faster than ``v_z + |w|_1 body_reach``, so unless this is true no body point reaches
    the ground within the substep. A branch condition, no gradient."""
    w1 = wp.abs(w_e[0]) + wp.abs(w_e[1]) + wp.abs(w_e[2])
    return p[2] - P.body_reach + h * (v_e[2] - w1 * P.body_reach) < 0.0


@wp.func_grad(body_may_reach_ground)
def adj_body_may_reach_ground(P: HopperParams, p: wp.vec3, v_e: wp.vec3, w_e: wp.vec3, h: float, adj_ret: bool):
    pass


@wp.func
def body_point_offset(nB: wp.vec3, c4: wp.vec4):
    """Offset of a body point's ground contact from the body COM, body coordinates [m]: the
    sphere's lowest point, centre - radius nB (``nB`` = world +Z in body coordinates)."""
    return wp.vec3(c4[0], c4[1], c4[2]) - nB * c4[3]


@wp.func
def body_point_delassus(P: HopperParams, b: MassBlocks, R: wp.mat33, nB: wp.vec3, c4: wp.vec4, p_z: float, inv_h: float):
    """One body point's world Delassus entries (W_xx, W_xy, W_yy, W_xz, W_yz, W_zz) [1/kg],
    W = R point_response R^T, and its speculative normal target [m/s]."""
    W = R * point_response(P, b, body_point_offset(nB, c4)) * wp.transpose(R)
    gap = p_z + wp.dot(nB, wp.vec3(c4[0], c4[1], c4[2])) - c4[3]
    return vec6(W[0, 0], W[0, 1], W[1, 1], W[0, 2], W[1, 2], W[2, 2]), speculative_target(P, gap, inv_h)


@wp.func
def body_point_impulse(
    P: HopperParams, b: MassBlocks, R: wp.mat33, nB: wp.vec3, c4: wp.vec4, imp: wp.vec3, v: wp.vec3, w: wp.vec3, qd: float
):
    """Apply the world impulse ``imp`` [N s] at a body point's contact to the generalized
    velocities (v world, w body, joint rate qd; the leg coordinate is free). Returns (v, w, qd)."""
    PB = wp.transpose(R) * imp
    dA, dal, dq = solve_accel(P, b, PB, 0.0, wp.cross(body_point_offset(nB, c4), PB))
    return v + R * dA, w + dal, qd + dq


@wp.func
def body_point_pgs(
    P: HopperParams,
    b: MassBlocks,
    R: wp.mat33,
    nB: wp.vec3,
    c4: wp.vec4,
    Wr: vec6,
    target: float,
    lam: wp.vec3,
    v: wp.vec3,
    w: wp.vec3,
    qd: float,
):
    """One Gauss-Seidel projection of a body point: the normal impulse (world +Z, speculative,
    unilateral), then the sticking friction impulse (world X, Y) smoothly capped at
    mu lambda_n (:func:`saturate2`), both applied at once.

    ``lam`` is the point's accumulated (normal, friction x, friction y) impulse [N s]. Returns
    (its increment, v, w, qd)."""
    d = body_point_offset(nB, c4)
    vk = v + R * wp.cross(w, d)
    dn = wp.max(lam[0] + (target - vk[2]) / Wr[5], 0.0) - lam[0]
    ln = lam[0] + dn
    vk = vk + wp.vec3(Wr[3], Wr[4], Wr[5]) * dn
    inv_det = -1.0 / (Wr[0] * Wr[2] - Wr[1] * Wr[1])
    stick = wp.vec2(Wr[2] * vk[0] - Wr[1] * vk[1], Wr[0] * vk[1] - Wr[1] * vk[0]) * inv_det
    lt = wp.vec2(lam[1], lam[2])
    dlt = saturate2(lt + stick, P.body_friction * ln, P.friction_reg) - lt
    v_new, w_new, qd_new = body_point_impulse(P, b, R, nB, c4, wp.vec3(dlt[0], dlt[1], dn), v, w, qd)
    return wp.vec3(dn, dlt[0], dlt[1]), v_new, w_new, qd_new


# ------------------------------------------------------------------------------------------------
# the fused control step


@functools.lru_cache(maxsize=None)
def make_step_kernel(substeps: int, pgs_iterations: int, body_points: int = 0):
    """Build the fused control-step kernel for a static substep and PGS iteration count.

    ``body_points`` is the number of the main body's ground-contact points the kernel checks
    (rows of ``HopperParams.body_points``); 0 builds the foot-only kernel, in which nothing of the
    body contact is compiled.

    One Warp module per (substeps, pgs_iterations, body_points); module names derive from the
    function's qualified name and the static values, so they do not depend on Python's hash seed.
    """
    S = int(substeps)
    K = int(pgs_iterations)
    NB = int(body_points)
    if not 0 <= NB <= BODY_POINTS_MAX:
        raise ValueError(f"body_points must lie in [0, {BODY_POINTS_MAX}], got {NB}")
    NL = max(NB, 1)
    BodyDel = wp.types.matrix(shape=(NL, 6), dtype=float)  # per point: W_xx, W_xy, W_yy, W_xz, W_yz, W_zz
    BodyVec = wp.types.vector(length=NL, dtype=float)  # one value per point
    # row selectors: "row k += x" as a sum of outer products (a component write would have no adjoint)
    ONE_HOT = [BodyVec(*[1.0 if j == k else 0.0 for j in range(NL)]) for k in range(NL)]

    @wp.func(module="unique")
    def foot_contact(
        P: HopperParams,
        R: wp.mat33,
        p: wp.vec3,
        qs: float,
        inv_h: float,
        qd_in: float,
        v_e_in: wp.vec3,
        w_e_in: wp.vec3,
    ):
        """K projected Gauss-Seidel sweeps over the foot contact (normal, regularised Coulomb friction)
        and the joint's end stops, then one generalized-impulse application. Delassus blocks:
        foot-foot W = R diag(Wd) R^T, foot-joint bz / m_l, joint-joint w_stop.

        Returns (v_e, w_e, qd_e, lam_n, Ls): effective velocities after the impulses, the normal
        impulse [N s] and the net stop impulse [N s] (> 0: lower stop)."""
        inv_ml = P.inv_leg_mass
        w_stop = (P.body_mass + P.leg_mass) * P.inv_body_mass * inv_ml
        m_stop = 1.0 / w_stop
        b = mass_blocks(P, P.leg_com_z + qs)
        bz = wp.vec3(R[0, 2], R[1, 2], R[2, 2])
        cf = bz * inv_ml
        h_f = P.foot_z + qs
        vf, target_n = foot_target(P, R, p, qs, v_e_in, w_e_in, qd_in, inv_h)
        qd = qd_in
        W = foot_world_response(b, R, bz, h_f, inv_ml)
        inv_detW = -1.0 / (W[0, 0] * W[1, 1] - W[0, 1] * W[0, 1])
        m_n = 1.0 / W[2, 2]
        lam_n = float(0.0)
        lam_t = wp.vec2(0.0, 0.0)
        lam_lo = float(0.0)
        lam_hi = float(0.0)
        for _it in range(wp.static(K)):
            # foot normal (world +Z): unilateral, speculative
            dl = wp.max(lam_n + (target_n - vf[2]) * m_n, 0.0) - lam_n
            lam_n = lam_n + dl
            vf = vf + wp.vec3(W[0, 2], W[1, 2], W[2, 2]) * dl
            qd = qd + cf[2] * dl
            # friction (world X, Y): stick impulse, smoothly capped at mu * lam_n
            stick = wp.vec2(W[1, 1] * vf[0] - W[0, 1] * vf[1], W[0, 0] * vf[1] - W[0, 1] * vf[0]) * inv_detW
            lt_new = saturate2(lam_t + stick, P.friction * lam_n, P.friction_reg)
            dlt = lt_new - lam_t
            lam_t = lt_new
            vf = vf + wp.vec3(W[0, 0], W[1, 0], W[2, 0]) * dlt[0] + wp.vec3(W[0, 1], W[1, 1], W[2, 1]) * dlt[1]
            qd = qd + cf[0] * dlt[0] + cf[1] * dlt[1]
            # joint end stops, inelastic: q_s + h qd stays in [q_lower, q_upper]
            dlo = wp.max(lam_lo + ((P.q_lower - qs) * inv_h - qd) * m_stop, 0.0) - lam_lo
            lam_lo = lam_lo + dlo
            dhi = wp.max(lam_hi + (qd - (P.q_upper - qs) * inv_h) * m_stop, 0.0) - lam_hi
            lam_hi = lam_hi + dhi
            dls = dlo - dhi
            vf = vf + cf * dls
            qd = qd + w_stop * dls
        Ls = lam_lo - lam_hi
        # apply the accumulated impulses to the generalized velocities (the joint rate
        # already holds their effect: qd)
        PB = wp.transpose(R) * wp.vec3(lam_t[0], lam_t[1], lam_n)
        TB = wp.vec3(-h_f * PB[1], h_f * PB[0], 0.0)
        dA, dal, _dq = solve_accel(P, b, PB, PB[2] + Ls, TB)
        return v_e_in + R * dA, w_e_in + dal, qd, lam_n, Ls

    @wp.func(module="unique")
    def body_reaches_ground(P: HopperParams, R: wp.mat33, p: wp.vec3, v_e: wp.vec3, w_e: wp.vec3, h: float, inv_h: float):
        """Whether a contact point of the main body reaches the ground within this substep (its
        velocity falls below :func:`speculative_target`); a branch condition, no gradient."""
        hit = False
        nB = wp.vec3(R[2, 0], R[2, 1], R[2, 2])  # world +Z in body coordinates
        for k in range(wp.static(NB)):
            c4 = P.body_points[k]
            c = wp.vec3(c4[0], c4[1], c4[2])
            gap = p[2] + wp.dot(nB, c) - c4[3]
            # vertical velocity of the point: v_z + e_z . R (w x c) = v_z + w . (c x nB)
            if v_e[2] + wp.dot(w_e, wp.cross(c, nB)) < speculative_target(P, gap, inv_h):
                hit = True
        return hit

    @wp.func_grad(body_reaches_ground)
    def adj_body_reaches_ground(
        P: HopperParams, R: wp.mat33, p: wp.vec3, v_e: wp.vec3, w_e: wp.vec3, h: float, inv_h: float, adj_ret: bool
    ):
        pass

    @wp.func(module="unique")
    def body_contact(
        P: HopperParams,
        R: wp.mat33,
        p: wp.vec3,
        qs: float,
        inv_h: float,
        qd_in: float,
        v_e_in: wp.vec3,
        w_e_in: wp.vec3,
        lam_warm: Any,  # a vector of NB floats (a closure type: not resolvable as an annotation)
    ):
        """Step 4 when the main body reaches the ground: K projected Gauss-Seidel sweeps over the
        foot contact, the joint's end stops and every body contact point (speculative normal,
        regularised Coulomb friction with ``body_friction``, zero restitution), each impulse
        applied to the generalized velocities at once (:func:`solve_accel`), so every coupling
        between them is exact. Delassus blocks: the foot's as in ``foot_contact``, a body point's
        ``R point_response R^T``.

        ``lam_warm`` (the body points' normal impulses [N s] of the previous substep, zero after a
        substep without body contact) warm-starts the normal impulses: applied first, refined by
        the sweeps (this cuts the creep of a resting body eightfold; friction starts from zero).

        Returns (v_e, w_e, qd_e, lam_n, Ls, lam_bn): as ``foot_contact`` (lam_n is the foot's normal
        impulse), and the body points' normal impulses for the next substep's warm start."""
        inv_mb = P.inv_body_mass
        inv_ml = P.inv_leg_mass
        w_stop = (P.body_mass + P.leg_mass) * inv_mb * inv_ml
        m_stop = 1.0 / w_stop
        b = mass_blocks(P, P.leg_com_z + qs)
        bz = wp.vec3(R[0, 2], R[1, 2], R[2, 2])  # body Z axis in world
        nB = wp.vec3(R[2, 0], R[2, 1], R[2, 2])  # world +Z in body coordinates
        h_f = P.foot_z + qs
        _vf, target_n = foot_target(P, R, p, qs, v_e_in, w_e_in, qd_in, inv_h)
        W = foot_world_response(b, R, bz, h_f, inv_ml)
        inv_detW = -1.0 / (W[0, 0] * W[1, 1] - W[0, 1] * W[0, 1])
        m_n = 1.0 / W[2, 2]
        v = v_e_in
        w = w_e_in
        qd = qd_in
        # the body points' Delassus entries and targets, once per substep, and the warm start
        Wb = BodyDel()
        tgt = BodyVec()
        for k in range(wp.static(NB)):
            Wk, tk = body_point_delassus(P, b, R, nB, P.body_points[k], p[2], inv_h)
            Wb = Wb + wp.outer(wp.static(ONE_HOT[k]), Wk)
            tgt = tgt + wp.static(ONE_HOT[k]) * tk
            v, w, qd = body_point_impulse(P, b, R, nB, P.body_points[k], wp.vec3(0.0, 0.0, lam_warm[k]), v, w, qd)
        lam_n = float(0.0)
        lam_t = wp.vec2(0.0, 0.0)
        lam_lo = float(0.0)
        lam_hi = float(0.0)
        lam_b = wp.outer(lam_warm, wp.vec3(1.0, 0.0, 0.0))
        for _it in range(wp.static(K)):
            # foot: normal (world +Z, speculative) and friction (world X, Y), as in foot_contact
            vf = v + R * wp.vec3(w[1] * h_f, -w[0] * h_f, qd)
            dl = wp.max(lam_n + (target_n - vf[2]) * m_n, 0.0) - lam_n
            lam_n = lam_n + dl
            vf = vf + wp.vec3(W[0, 2], W[1, 2], W[2, 2]) * dl
            stick = wp.vec2(W[1, 1] * vf[0] - W[0, 1] * vf[1], W[0, 0] * vf[1] - W[0, 1] * vf[0]) * inv_detW
            lt_new = saturate2(lam_t + stick, P.friction * lam_n, P.friction_reg)
            dlt = lt_new - lam_t
            lam_t = lt_new
            PB = wp.transpose(R) * wp.vec3(dlt[0], dlt[1], dl)
            dA, dal, dq = solve_accel(P, b, PB, PB[2], wp.vec3(-h_f * PB[1], h_f * PB[0], 0.0))
            v = v + R * dA
            w = w + dal
            qd = qd + dq
            # joint end stops, inelastic; a stop impulse moves the leg against the body
            dlo = wp.max(lam_lo + ((P.q_lower - qs) * inv_h - qd) * m_stop, 0.0) - lam_lo
            lam_lo = lam_lo + dlo
            dhi = wp.max(lam_hi + (qd - (P.q_upper - qs) * inv_h) * m_stop, 0.0) - lam_hi
            lam_hi = lam_hi + dhi
            dls = dlo - dhi
            v = v - bz * (dls * inv_mb)
            qd = qd + w_stop * dls
            # the body's contact points (one function call each keeps the generated code small)
            for k in range(wp.static(NB)):
                dlam, v, w, qd = body_point_pgs(P, b, R, nB, P.body_points[k], Wb[k], tgt[k], lam_b[k], v, w, qd)
                lam_b = lam_b + wp.outer(wp.static(ONE_HOT[k]), dlam)
        lam_bn = BodyVec()
        for k in range(wp.static(NB)):
            lam_bn = lam_bn + wp.static(ONE_HOT[k]) * lam_b[k][0]
        return v, w, qd, lam_n, lam_lo - lam_hi, lam_bn

    @wp.func(module="unique")
    def body_step(
        P: HopperParams,
        ke: float,
        kd: float,
        Fz: float,
        tau_rotor: wp.vec3,
        h: float,
        inv_h: float,
        p_in: wp.vec3,
        v_in: wp.vec3,
        q_in: wp.quat,
        w_in: wp.vec3,
        qs_in: float,
        qsd_in: float,
    ):
        """The control step's substeps with body-ground contact (the step kernel's loop, step 4
        extended): while no body point reaches the ground, the same operations as the foot-only
        loop, so the same numbers bit for bit. The step kernel calls it only when the bound on
        the lowest body point came near the ground in some substep (one call site per step: a call
        inside the unrolled substep loop would slow every substep, taken or not).

        Returns (p, v, q, w, qs, qsd, lam_n, vz_contact) as the step kernel's loop leaves them."""
        p = p_in
        v = v_in
        q = q_in
        w = w_in
        qs = qs_in
        qsd = qsd_in
        lam_n = float(0.0)
        vz_contact = float(wp.nan)
        lam_w = BodyVec()  # the body points' normal impulses of the previous substep (warm start)
        for _sub in range(wp.static(S)):
            R, Ac_w, alc, qddc, v_e, w_e, qd = substep_predict(P, ke, kd, Fz, tau_rotor, h, q, w, v, qs, qsd)
            lam_n = float(0.0)
            Ls = float(0.0)
            body_hit = False
            if body_may_reach_ground(P, p, v_e, w_e, h):
                body_hit = body_reaches_ground(P, R, p, v_e, w_e, h, inv_h)
            if body_hit:
                v_e, w_e, qd, lam_n, Ls, lam_w = body_contact(P, R, p, qs, inv_h, qd, v_e, w_e, lam_w)
            elif foot_reaches_ground(P, R, p, qs, v_e, w_e, qd, inv_h):
                v_e, w_e, qd, lam_n, Ls = foot_contact(P, R, p, qs, inv_h, qd, v_e, w_e)
                lam_w = BodyVec()
            else:
                qd, v_e, Ls = stops_airborne(P, R, qs, qd, v_e, inv_h)
                lam_w = BodyVec()
            p, v, q, w, qs, qsd = substep_advance(P, h, p, q, qs, R, Ac_w, alc, qddc, v_e, w_e, qd, Ls)
            vz_contact = wp.where(lam_n > 0.0 and wp.isnan(vz_contact), v[2], vz_contact)
        return p, v, q, w, qs, qsd, lam_n, vz_contact

    # -O3 (Warp's CPU default is -O2): faster airborne substeps in a one-off -O2/-O3 comparison
    @wp.kernel(module="unique", module_options={"optimization_level": 3})
    def step_kernel(
        P: HopperParams,
        # model (per environment)
        leg_ke: wp.array(dtype=float),
        leg_kd: wp.array(dtype=float),
        motor_tau: wp.array(dtype=float),
        motor_delay: wp.array(dtype=wp.int32),
        eff_force: wp.array(dtype=float),
        eff_torque: wp.array(dtype=wp.vec3),
        # state in
        body_p: wp.array(dtype=wp.vec3),
        body_v: wp.array(dtype=wp.vec3),
        body_q: wp.array(dtype=wp.quat),
        body_w: wp.array(dtype=wp.vec3),
        leg_q: wp.array(dtype=float),
        leg_qd: wp.array(dtype=float),
        motor_u: wp.array(dtype=wp.vec4),
        motor_hist: wp.array2d(dtype=wp.vec4),
        # control
        u_target: wp.array(dtype=wp.vec4),
        rotors_on: float,
        # state out
        out_p: wp.array(dtype=wp.vec3),
        out_v: wp.array(dtype=wp.vec3),
        out_q: wp.array(dtype=wp.quat),
        out_w: wp.array(dtype=wp.vec3),
        out_leg_q: wp.array(dtype=float),
        out_leg_qd: wp.array(dtype=float),
        out_u: wp.array(dtype=wp.vec4),
        out_hist: wp.array2d(dtype=wp.vec4),
        out_thrust: wp.array(dtype=wp.vec4),
        out_foot: wp.array(dtype=wp.vec3),
        out_contact: wp.array(dtype=float),
        out_ground: wp.array(dtype=float),
        out_contact_vz: wp.array(dtype=float),
    ):
        i = wp.tid()

        # ---- motor chain (paper eq. 6) and rotor wrench (eq. 8), body frame, held over the step
        u = motor_chain(P.dt, motor_tau[i], motor_delay[i], u_target[i], motor_u[i], motor_hist, out_hist, i)
        out_u[i] = u
        Fr, Fz, tau_rotor = rotor_wrench(P, u, rotors_on, eff_force[i], eff_torque[i])
        out_thrust[i] = Fr

        ke = leg_ke[i]
        kd = leg_kd[i]
        h = P.dt / float(S)
        inv_h = 1.0 / h

        p = body_p[i]
        v = body_v[i]
        q = body_q[i]
        w = body_w[i]
        qs = leg_q[i]
        qsd = leg_qd[i]
        lam_n = float(0.0)
        vz_contact = float(wp.nan)  # COM v_z at the end of the first substep with foot contact
        near_ground = False  # the bound on the lowest body point came near the ground

        for _sub in range(wp.static(S)):
            # 1.-3. smooth accelerations and effective velocities (hand-written adjoint)
            R, Ac_w, alc, qddc, v_e, w_e, qd = substep_predict(P, ke, kd, Fz, tau_rotor, h, q, w, v, qs, qsd)

            # 4. constraints: PGS in constraint space (foot velocity, world; joint rate), then
            #    one generalized-impulse application (foot_contact); airborne only the stops
            lam_n = float(0.0)
            Ls = float(0.0)
            if wp.static(NB > 0):
                # a body point may reach the ground this substep: body_step redoes the control step
                if body_may_reach_ground(P, p, v_e, w_e, h):
                    near_ground = True
            if foot_reaches_ground(P, R, p, qs, v_e, w_e, qd, inv_h):
                v_e, w_e, qd, lam_n, Ls = foot_contact(P, R, p, qs, inv_h, qd, v_e, w_e)
            else:
                qd, v_e, Ls = stops_airborne(P, R, qs, qd, v_e, inv_h)

            # 5. new velocities, joint speed limit, positions (hand-written adjoint)
            p, v, q, w, qs, qsd = substep_advance(P, h, p, q, qs, R, Ac_w, alc, qddc, v_e, w_e, qd, Ls)
            vz_contact = wp.where(lam_n > 0.0 and wp.isnan(vz_contact), v[2], vz_contact)

        if wp.static(NB > 0):
            # Until a body point reaches the ground both loops take the same steps, so the bound
            # fires in body_step's loop exactly where it fired here: a step with body contact always
            # sets near_ground. Without body contact body_step returns this loop's numbers.
            if near_ground:
                p, v, q, w, qs, qsd, lam_n, vz_contact = body_step(
                    P, ke, kd, Fz, tau_rotor, h, inv_h, body_p[i], body_v[i], body_q[i], body_w[i], leg_q[i], leg_qd[i]
                )

        out_p[i] = p
        out_v[i] = v
        out_q[i] = q
        out_w[i] = w
        out_leg_q[i] = qs
        out_leg_qd[i] = qsd
        out_foot[i] = p + wp.quat_rotate(q, wp.vec3(0.0, 0.0, P.foot_z + qs))
        out_contact[i] = wp.where(qs > P.contact_threshold, 1.0, 0.0)
        out_ground[i] = wp.where(lam_n > 0.0, 1.0, 0.0)
        out_contact_vz[i] = vz_contact  # a record for reading touchdowns (no loss uses it)

    return step_kernel
