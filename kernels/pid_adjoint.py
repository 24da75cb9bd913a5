"""Hand-written adjoint of the PID controller's :func:`~warphop.kernels.pid.pid_update` (``wp.func_grad``).

Warp's generated adjoint of the controller is several times its forward inside the taped rollout
(docs/benchmarks.md, "PID gradient vs forward rollout"); :func:`adj_pid_update` replays the forward
once (:func:`~warphop.kernels.pid.pid_trace`, intermediates kept) and applies the transposed
Jacobian term by term. Gradients flow to the gains, the memory and the true state (p, v, q, w); the
target, the noise draws and the constants (``PIDConsts``) get none, and the debug output carries
none. tests/test_adjoints.py checks it against Warp's own adjoint of the same code.

``warphop.kernels.pid`` imports this module, so the adjoint is registered wherever the controller is.
The ``*_vjp`` helpers are vector-Jacobian products of the forward's helpers: each returns the
adjoints of its inputs given the adjoint ``a`` / ``adj`` of its output.
"""

from __future__ import annotations

import warp as wp

from warphop.kernels.pid import GATE_CLAMP, RAD2DEG, PIDConsts, PIDDebug, PIDGains, PIDMemory, PIDNoise, pid_trace, pid_update


@wp.func
def gate_slope(x: float, scale: float, temperature: float):
    """d gate / dx: sigmoid'(x / (T scale)) / (T scale) inside the clamp (Warp's rule: [lo, hi)), else 0."""
    d = float(0.0)
    if temperature > 0.0:
        ts = temperature * scale
        a = x / ts
        if a >= -GATE_CLAMP and a < GATE_CLAMP:
            s = 1.0 / (1.0 + wp.exp(-a))
            d = s * (1.0 - s) / ts
    return d


@wp.func
def clamp_vjp(x: float, lo: float, hi: float, adj: float):
    """(adj_x, adj_lo, adj_hi) of clamp(x, lo, hi) = min(max(lo, x), hi), routed as Warp does."""
    r = wp.vec3(0.0, 0.0, 0.0)
    if wp.max(lo, x) < hi:
        if lo > x:
            r[1] = adj
        else:
            r[0] = adj
    else:
        r[2] = adj
    return r


@wp.func
def quat_rotate_vjp(q: wp.quat, x: wp.vec3, a: wp.vec3, sgn: float):
    """(adj_q, adj_x) of r = (2 w^2 - 1) x + 2 v (v . x) + sgn 2 w (v x x): sgn = 1 for
    ``quat_rotate``, -1 for ``quat_rotate_inv``."""
    v = wp.vec3(q[0], q[1], q[2])
    qw = q[3]
    c = 2.0 * qw * qw - 1.0
    adj_x = a * c + v * (2.0 * wp.dot(v, a)) + wp.cross(a, v) * (sgn * 2.0 * qw)
    adj_v = a * (2.0 * wp.dot(v, x)) + x * (2.0 * wp.dot(v, a)) + wp.cross(x, a) * (sgn * 2.0 * qw)
    adj_w = 4.0 * qw * wp.dot(x, a) + sgn * 2.0 * wp.dot(wp.cross(v, x), a)
    return wp.quat(adj_v[0], adj_v[1], adj_v[2], adj_w), adj_x


@wp.func
def sat_norm2_vjp(v: wp.vec2, limit: float, a: wp.vec2):
    """(adj_v, adj_limit) of :func:`sat_norm2`."""
    n = wp.sqrt(wp.dot(v, v) + 1.0e-12)
    adj_v = a
    adj_l = float(0.0)
    if n > limit:
        k = limit / n
        va = wp.dot(v, a)
        adj_v = a * k - v * (limit * va / (n * n * n))
        adj_l = va / n
    return adj_v, adj_l


@wp.func
def roll_pitch_vjp(q: wp.quat, a: wp.vec2):
    """adj_q of :func:`roll_pitch` for adj (roll, pitch)."""
    x = q[0]
    y = q[1]
    z = q[2]
    w = q[3]
    Y = 2.0 * (w * x + y * z)
    X = 1.0 - 2.0 * (x * x + y * y)
    d = X * X + Y * Y
    aY = X / d * a[0]
    aX = -Y / d * a[0]
    U = 2.0 * (w * y - z * x)
    c = clamp_vjp(U, -1.0, 1.0, a[1])
    aU = float(0.0)
    if c[0] != 0.0:
        aU = c[0] / wp.sqrt(1.0 - wp.clamp(U, -1.0, 1.0) * wp.clamp(U, -1.0, 1.0))
    return wp.quat(
        2.0 * w * aY - 4.0 * x * aX - 2.0 * z * aU,
        2.0 * z * aY - 4.0 * y * aX + 2.0 * w * aU,
        2.0 * y * aY - 2.0 * x * aU,
        2.0 * x * aY + 2.0 * y * aU,
    )


@wp.func
def heading_vjp(q: wp.quat, a: wp.vec2):
    """adj_q of :func:`heading` for adj (cos, sin)."""
    x = q[0]
    y = q[1]
    z = q[2]
    w = q[3]
    f = wp.vec2(1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y + w * z))
    n = wp.sqrt(wp.dot(f, f) + 1.0e-12)
    af = a / n - f * (wp.dot(f, a) / (n * n * n))
    return wp.quat(2.0 * y * af[1], -4.0 * y * af[0] + 2.0 * x * af[1], -4.0 * z * af[0] + 2.0 * w * af[1], 2.0 * z * af[1])


@wp.func_grad(pid_update)
def adj_pid_update(
    G: PIDGains,
    C: PIDConsts,
    m: PIDMemory,
    p: wp.vec3,
    v: wp.vec3,
    q: wp.quat,
    w: wp.vec3,
    target: wp.vec3,
    nz: PIDNoise,
    adj_u: wp.vec4,
    adj_m: PIDMemory,
    adj_dbg: PIDDebug,
):
    T = C.temperature
    dt = C.dt
    t = pid_trace(G, C, m, p, v, q, w, target, nz)  # the forward, intermediates kept
    vb = t.vb
    dpb = t.dpb
    z_e = t.z_e
    qn = t.qn
    q_e = t.q_e
    v_e = t.v_e
    w_deg = t.w_deg
    c_old = m.contact
    x_on = t.x_on
    x_stay = t.x_stay
    on = t.on
    stay = t.stay
    c = t.c
    f_td = t.f_td
    st0 = t.st0
    x_rb = t.x_rb
    g_rb = t.g_rb
    f_tr = t.f_tr
    tau = t.tau
    x_end = t.x_end
    g_end = t.g_end
    f_end = t.f_end
    w_air = t.w_air
    w_stance = t.w_stance
    w_pulse = t.w_pulse
    den_p = t.den_p
    t_pulse = t.t_pulse
    apex_err = t.apex_err
    i_span = t.i_span
    i_arg = t.i_arg
    pn_arg = t.pn_arg
    pulse_new = t.pulse_new
    zmx = t.zmx
    x_dz = t.x_dz
    r0 = t.r0
    sq = t.sq
    ttc = t.ttc
    e = t.e
    en = t.en
    x_db = t.x_db
    mx = t.mx
    e_db = t.e_db
    v_arg = t.v_arg
    v_cmd = t.v_cmd
    v_exy = wp.vec2(v_e[0], v_e[1])
    a_cmd = t.a_cmd
    t_arg = t.t_arg
    tilt_w = t.tilt_w
    g1 = t.g1
    g2 = t.g2
    g3 = t.g3
    land = t.land
    ang = t.ang
    cy = t.hd[0]
    sy = t.hd[1]
    tx = t.tx
    ty = t.ty
    tilt_cmd = t.tilt_cmd
    err = t.err
    kp = wp.vec3(G.rate_kp, G.rate_kp, G.yaw_kp)
    ki = wp.vec3(G.rate_ki, G.rate_ki, G.yaw_ki)
    kd = wp.vec3(G.rate_kd, G.rate_kd, G.yaw_kd)
    cl = G.corr_limit
    i_raw = t.i_raw
    i_cl = t.i_cl
    mix = t.mix
    corr_c = t.corr_c
    bb = t.bb
    corr = t.corr

    # ---- reverse. a_* are adjoints of the forward's intermediates.
    a_pwm = adj_u / C.pwm_max
    a_bb = float(0.0)
    a_corr = wp.vec4(0.0)
    for j in range(wp.static(4)):
        r = clamp_vjp(bb + corr[j], 0.0, C.pwm_max, a_pwm[j])
        a_bb = a_bb + r[0]
        a_corr[j] = r[0]
    a_base = a_bb * C.pwm_max
    a_ws = -wp.dot(a_corr, corr_c)
    a_corr_c = a_corr * (1.0 - w_stance)
    a_cl = float(0.0)
    a_mix = wp.vec4(0.0)
    for j in range(wp.static(4)):
        r = clamp_vjp(mix[j], -cl, cl, a_corr_c[j])
        a_mix[j] = r[0]
        a_cl = a_cl - r[1] + r[2]
    a_out = wp.vec3(wp.dot(C.mix_roll, a_mix), wp.dot(C.mix_pitch, a_mix), wp.dot(C.mix_yaw, a_mix))
    # out = kp err + i_new - kd (w_deg - w_prev) / dt
    a_kp = wp.cw_mul(a_out, err)
    a_err = wp.cw_mul(a_out, kp)
    a_kd = -wp.cw_mul(a_out, w_deg - m.w_prev) / dt
    a_wdeg = -wp.cw_mul(a_out, kd) / dt + adj_m.w_prev
    a_wprev = wp.cw_mul(a_out, kd) / dt
    a_inew = a_out + adj_m.i_term
    a_ws = a_ws - wp.dot(a_inew, i_cl)
    a_icl = a_inew * (1.0 - w_stance)
    a_iraw = wp.vec3(0.0)
    for j in range(wp.static(3)):
        r = clamp_vjp(i_raw[j], -cl, cl, a_icl[j])
        a_iraw[j] = r[0]
        a_cl = a_cl - r[1] + r[2]
    a_ki = wp.cw_mul(a_iraw, err) * dt
    a_err = a_err + wp.cw_mul(a_iraw, ki) * dt
    a_wdeg = a_wdeg - a_err
    # sp = att_gain (tilt_cmd - ang RAD2DEG)
    a_tc = wp.vec2(a_err[0], a_err[1]) * G.att_gain
    a_ang = -wp.vec2(a_err[0], a_err[1]) * (G.att_gain * RAD2DEG)
    a_att = a_err[0] * (tilt_cmd[0] - ang[0] * RAD2DEG) + a_err[1] * (tilt_cmd[1] - ang[1] * RAD2DEG)
    # tilt_cmd = (-ty, tx) land, heading frame
    a_tx = a_tc[1] * land
    a_ty = -a_tc[0] * land
    a_land = a_tc[1] * tx - a_tc[0] * ty
    a_hd = wp.vec2(a_tx * tilt_w[0] + a_ty * tilt_w[1], a_tx * tilt_w[1] - a_ty * tilt_w[0])
    a_tw = wp.vec2(a_tx * cy - a_ty * sy, a_tx * sy + a_ty * cy)
    a_qe = roll_pitch_vjp(q_e, a_ang) + heading_vjp(q_e, a_hd)
    # land = w_air g1 g2 (1 - g3)
    a_wair = a_land * g1 * g2 * (1.0 - g3)
    a_g1 = a_land * w_air * g2 * (1.0 - g3)
    a_g2 = a_land * w_air * g1 * (1.0 - g3)
    a_g3 = -a_land * w_air * g1 * g2
    a_ve = wp.vec3(0.0, 0.0, -a_g1 * gate_slope(-v_e[2], C.scale_v, T))
    d2 = a_g2 * gate_slope(G.landing_ttc - ttc, C.scale_t, T)
    d3 = a_g3 * gate_slope(G.final_ttc - ttc, C.scale_t, T)
    a_ttc = -d2 - d3
    # tilt_w = sat(a_cmd tps, tilt_limit), a_cmd = (v_cmd - v_exy) kv, v_cmd = sat(e_db kp, speed_limit)
    a_targ, a_tlim = sat_norm2_vjp(t_arg, G.tilt_limit_deg, a_tw)
    a_tps = wp.dot(a_targ, a_cmd)
    a_acmd = a_targ * G.tilt_per_speed
    a_kv = wp.dot(a_acmd, v_cmd - v_exy)
    a_vcmd = a_acmd * G.landing_kv
    a_ve = a_ve - wp.vec3(a_vcmd[0], a_vcmd[1], 0.0)
    a_varg, a_slim = sat_norm2_vjp(v_arg, G.speed_limit, a_vcmd)
    a_lkp = wp.dot(a_varg, e_db)
    a_edb = a_varg * G.landing_kp
    # e_db = e max(en - deadband, 0) / en, en = |e|
    k_db = mx / en
    ea = wp.dot(e, a_edb)
    a_mx = ea / en
    a_en = -ea * mx / (en * en)
    a_dbm = float(0.0)
    if x_db > 0.0:
        a_en = a_en + a_mx
        a_dbm = -a_mx
    a_e = a_edb * k_db + e * (a_en / en)
    # e = target - p_td, p_td = p_e + v_e ttc
    a_ptd = -a_e
    a_pe = wp.vec3(a_ptd[0], a_ptd[1], 0.0)
    a_ve = a_ve + wp.vec3(a_ptd[0] * ttc, a_ptd[1] * ttc, 0.0)
    a_ttc = a_ttc + a_ptd[0] * v_e[0] + a_ptd[1] * v_e[1]
    # ttc = (v_z + sqrt(max(v_z^2 + 2 g dz, 1e-8))) / g
    a_sq = a_ttc / C.g
    a_vz = a_ttc / C.g
    a_r0 = float(0.0)
    if r0 > 1.0e-8:
        a_r0 = 0.5 * (1.0 / sq) * a_sq
    a_vz = a_vz + a_r0 * 2.0 * v_e[2]
    a_ze = float(0.0)
    a_tdz = float(0.0)
    if x_dz > 0.0:
        a_ze = a_r0 * 2.0 * C.g
        a_tdz = -a_ze
    a_ve = a_ve + wp.vec3(0.0, 0.0, a_vz)

    # phase machine outputs and base
    a_wair = a_wair + adj_m.air + a_base * G.aerial_u
    a_ws = a_ws + adj_m.stance + a_base * G.stance_u
    a_wp = adj_m.pulse + a_base * G.pulse_u
    # z_max = (1 - f_td) max(z_max, z_e) + f_td z_e
    a_ftd = adj_m.z_max * (z_e - zmx)
    a_zmx = adj_m.z_max * (1.0 - f_td)
    a_ze = a_ze + adj_m.z_max * f_td
    a_mzmax = float(0.0)
    if m.z_max > z_e:
        a_mzmax = a_zmx
    else:
        a_ze = a_ze + a_zmx
    # hopped = hopped + (1 - hopped) f_tr
    a_mhop = adj_m.hopped * (1.0 - f_tr)
    a_ftr = adj_m.hopped * (1.0 - m.hopped)
    # pulse_s = pulse_s + f_td (pulse_new - pulse_s)
    a_mps = adj_m.pulse_s * (1.0 - f_td)
    a_ftd = a_ftd + adj_m.pulse_s * (pulse_new - m.pulse_s)
    r = clamp_vjp(pn_arg, G.pulse_min_s, G.pulse_max_s, adj_m.pulse_s * f_td)
    a_pmin = r[1]
    a_pmax = r[2]
    a_gps = r[0]
    a_akp = r[0] * apex_err
    a_aerr = r[0] * G.apex_kp
    a_iapex = r[0] + adj_m.i_apex
    r = clamp_vjp(i_arg, -i_span, i_span, a_iapex)
    a_ispan = r[2] - r[1]
    a_pmax = a_pmax + a_ispan
    a_pmin = a_pmin - a_ispan
    a_miapex = r[0]
    a_ftd = a_ftd + r[0] * m.hopped * G.apex_ki * apex_err
    a_mhop = a_mhop + r[0] * f_td * G.apex_ki * apex_err
    a_aki = r[0] * f_td * m.hopped * apex_err
    a_aerr = a_aerr + r[0] * f_td * m.hopped * G.apex_ki
    a_mzmax = a_mzmax - a_aerr
    # t_pulse = (pulse - f_end) tau / (w_pulse + eps)
    a_num = adj_m.t_pulse / den_p
    a_wp = a_wp - adj_m.t_pulse * t_pulse / den_p
    a_mpulse = a_num * tau
    a_fend = -a_num * tau
    a_tau = a_num * (m.pulse - f_end)
    # masses
    a_mair = a_wair
    a_ftd = a_ftd - a_wair
    a_fend = a_fend + a_wair - a_wp
    a_st0 = a_ws
    a_ftr = a_ftr - a_ws + a_wp
    a_mpulse = a_mpulse + a_wp + a_fend * g_end
    d_end = a_fend * m.pulse * gate_slope(x_end, C.scale_t, T)
    a_tau = a_tau + d_end
    a_mps = a_mps - d_end
    a_st0 = a_st0 + a_ftr * g_rb
    d_rb = a_ftr * st0 * gate_slope(x_rb, C.scale_v, T)
    a_ve = a_ve + wp.vec3(0.0, 0.0, d_rb)
    a_mstance = a_st0
    a_ftd = a_ftd + a_st0
    a_mair = a_mair + a_ftd * c
    a_c = a_ftd * m.air + adj_m.contact
    a_mcontact = a_c * (stay - on)
    d_stay = a_c * c_old * gate_slope(x_stay, C.scale_z, T)
    d_on = a_c * (1.0 - c_old) * gate_slope(x_on, C.scale_z, T)
    a_ze = a_ze - d_stay - d_on

    # estimate: v_e = R(q_e) vb, p_e = target - R(q_e) dpb, w_deg = w_e RAD2DEG
    aq1, a_vb = quat_rotate_vjp(q_e, vb, a_ve, 1.0)
    aq2, a_dpb = quat_rotate_vjp(q_e, dpb, -a_pe, 1.0)
    a_qe = a_qe + aq1 + aq2
    a_we = a_wdeg * RAD2DEG
    a_q = a_qe
    if C.noise_std > 0.0:
        ln = wp.length(qn)
        a_q = wp.quat(0.0, 0.0, 0.0, 0.0)
        if ln > 0.0:
            inv_l = 1.0 / ln
            a_q = a_qe * inv_l - qn * (inv_l * inv_l * inv_l * wp.dot(qn, a_qe))
    aq3, a_v = quat_rotate_vjp(q, v, a_vb, -1.0)
    aq4, a_rel = quat_rotate_vjp(q, target - p, a_dpb, -1.0)
    a_q = a_q + aq3 + aq4

    wp.adjoint[p] += wp.vec3(-a_rel[0], -a_rel[1], a_ze - a_rel[2])
    wp.adjoint[v] += a_v
    wp.adjoint[q] += a_q
    wp.adjoint[w] += a_we

    wp.adjoint[m.contact] += a_mcontact
    wp.adjoint[m.air] += a_mair
    wp.adjoint[m.stance] += a_mstance
    wp.adjoint[m.pulse] += a_mpulse
    wp.adjoint[m.t_pulse] += a_tau
    wp.adjoint[m.hopped] += a_mhop
    wp.adjoint[m.pulse_s] += a_mps
    wp.adjoint[m.i_apex] += a_miapex
    wp.adjoint[m.z_max] += a_mzmax
    wp.adjoint[m.i_term] += a_iraw
    wp.adjoint[m.w_prev] += a_wprev

    wp.adjoint[G.contact_on_z] += d_on
    wp.adjoint[G.contact_off_z] += d_stay
    wp.adjoint[G.stance_u] += a_base * w_stance
    wp.adjoint[G.rebound_vz] += -d_rb
    wp.adjoint[G.pulse_u] += a_base * w_pulse
    wp.adjoint[G.pulse_s] += a_gps
    wp.adjoint[G.aerial_u] += a_base * w_air
    wp.adjoint[G.apex_kp] += a_akp
    wp.adjoint[G.apex_ki] += a_aki
    wp.adjoint[G.pulse_min_s] += a_pmin
    wp.adjoint[G.pulse_max_s] += a_pmax
    wp.adjoint[G.touchdown_z] += a_tdz
    wp.adjoint[G.landing_ttc] += d2
    wp.adjoint[G.final_ttc] += d3
    wp.adjoint[G.tilt_limit_deg] += a_tlim
    wp.adjoint[G.landing_kp] += a_lkp
    wp.adjoint[G.landing_kv] += a_kv
    wp.adjoint[G.deadband_m] += a_dbm
    wp.adjoint[G.speed_limit] += a_slim
    wp.adjoint[G.tilt_per_speed] += a_tps
    wp.adjoint[G.att_gain] += a_att
    wp.adjoint[G.rate_kp] += a_kp[0] + a_kp[1]
    wp.adjoint[G.rate_ki] += a_ki[0] + a_ki[1]
    wp.adjoint[G.rate_kd] += a_kd[0] + a_kd[1]
    wp.adjoint[G.yaw_kp] += a_kp[2]
    wp.adjoint[G.yaw_ki] += a_ki[2]
    wp.adjoint[G.yaw_kd] += a_kd[2]
    wp.adjoint[G.corr_limit] += a_cl
