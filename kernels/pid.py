"""The paper's phase-scheduled cascaded PID (§III-A) as one Warp function, exact or relaxed.

One :func:`pid_update` serves both controllers: with ``temperature == 0`` every switch of the phase
logic is a hard comparison (the exact controller of ``--controller pid``); with ``temperature > 0``
each switch is a logistic gate ``sigmoid(x / (temperature * scale))`` so that a closed-loop rollout
on ``wp.Tape`` has gradients with respect to every gain (docs/pid.md, "Relaxation"). Continuous
but kinked operations (clamps, deadbands, saturations, maxima) stay exact in both: they already
have gradients almost everywhere.

Per environment and control step (200 Hz):

1. estimate: the quantities the PPO policy observes (body-frame velocity, body rates, quaternion,
   body-frame target offset, height) plus N(0, noise_std^2) noise (``pid_noise``, counter-based),
   mapped back to world position and velocity;
2. contact hysteresis on the estimated height (in below ``contact_on_z``, out above
   ``contact_off_z``); a touchdown arms the stance phase (zero commands);
3. in stance a rebound velocity above ``rebound_vz`` starts the pulse: collective ``pulse_u`` for
   the current pulse duration, then the aerial baseline ``aerial_u``; the pulse duration follows
   the last apex's error (a PI law hop to hop, choice, docs/pid.md);
4. in descent the ballistic time to contact ``t_c`` and touchdown point; for
   ``final_ttc < t_c < landing_ttc`` position/velocity feedback on the predicted touchdown point
   sets a target tilt (deadband, speed limit, tilt per speed, tilt limit), level otherwise;
5. attitude: rate setpoints ``att_gain * (target - angle)`` for roll and pitch, zero yaw rate;
   rate PIDs [PWM counts per deg/s] give roll/pitch/yaw corrections, mixed onto the motors with the
   asset's geometry, clipped to ``+-corr_limit`` counts per motor, added to the collective, PWM
   clipped to ``[0, pwm_max]``; ``u_target = PWM / pwm_max``.

All numbers come in through :class:`PIDGains` (per environment, so finite differences and
per-environment gradients need no extra runs) and :class:`PIDConsts`; none are literals here.

:func:`pid_update` has a hand-written adjoint (:func:`adj_pid_update`, ``wp.func_grad``): it
replays the forward once and applies the transposed Jacobian term by term (its cost against the
forward and against Warp's generated adjoint: docs/benchmarks.md, "PID gradient vs forward
rollout"); tests/test_adjoints.py checks it against Warp's own adjoint of the same code.
"""

from __future__ import annotations

import math

import warp as wp

from warphop.kernels.dynamics import delayed_target

RAD2DEG = wp.constant(180.0 / math.pi)
PULSE_MASS_EPS = wp.constant(0.01)  # relaxed pulse-timer regulariser per unit temperature
GATE_CLAMP = wp.constant(60.0)  # |x / T| beyond this the logistic is 0 or 1 to float precision


@wp.struct
class PIDGains:
    """Every gain and threshold of the controller (the typed config ``warphop.pid.PIDConfig``)."""

    contact_on_z: float
    """Contact starts when the estimated height drops below this [m] (paper 0.291)."""
    contact_off_z: float
    """Contact ends when the estimated height rises above this [m] (paper 0.295)."""
    stance_u: float
    """Collective in stance before the rebound [u] (paper: zero)."""
    rebound_vz: float
    """Rebound trigger: estimated v_z above this in stance [m/s] (paper: positive, 0)."""
    pulse_u: float
    """Rebound-pulse collective [u] (paper 0.90)."""
    pulse_s: float
    """Rebound-pulse duration at zero apex error [s] (paper 0.15)."""
    aerial_u: float
    """Aerial baseline collective after the pulse [u] (paper 0.15)."""
    apex_kp: float
    """Pulse lengthening per metre of the last apex's shortfall below the commanded apex [s/m]."""
    apex_ki: float
    """Hop-to-hop integral of the apex shortfall added to the pulse [s/m per hop]."""
    pulse_min_s: float
    """Shortest adapted pulse [s]."""
    pulse_max_s: float
    """Longest adapted pulse [s]."""
    touchdown_z: float
    """Height of the body at touchdown used by the ballistic prediction [m] (paper 0.295)."""
    landing_ttc: float
    """Horizontal feedback acts below this time to contact [s] (paper 0.55)."""
    final_ttc: float
    """Final phase (level attitude) below this time to contact [s] (paper 0.06)."""
    tilt_limit_deg: float
    """Limit of the target tilt [deg] (paper 7)."""
    landing_kp: float
    """Touchdown-position error to velocity command [1/s] (paper 1.2)."""
    landing_kv: float
    """Velocity error gain [-] (paper 0.65)."""
    deadband_m: float
    """Radial deadband on the touchdown-position error [m] (paper 0.05)."""
    speed_limit: float
    """Limit of the horizontal velocity command [m/s] (paper 0.6)."""
    tilt_per_speed: float
    """Velocity-to-tilt factor [deg/(m/s)] (paper 5.0)."""
    att_gain: float
    """Outer attitude gain: rate setpoint per angle error [1/s] (paper 5.0)."""
    rate_kp: float
    """Roll/pitch rate P [counts/(deg/s)] (paper 1.8)."""
    rate_ki: float
    """Roll/pitch rate I [counts/deg] (paper 0.5)."""
    rate_kd: float
    """Roll/pitch rate D [counts/(deg/s^2)] (paper 0.05)."""
    yaw_kp: float
    """Yaw rate P [counts/(deg/s)] (paper 3.0)."""
    yaw_ki: float
    """Yaw rate I [counts/deg] (paper 0.5)."""
    yaw_kd: float
    """Yaw rate D [counts/(deg/s^2)] (paper 0.05)."""
    corr_limit: float
    """Per-motor attitude correction limit [PWM counts] (paper 200)."""


@wp.struct
class PIDConsts:
    """What is not tuned: control step, the robot's geometry and the relaxation."""

    dt: float
    """Control step [s] (0.005 at the paper's 200 Hz)."""
    g: float
    """Gravity magnitude [m/s^2] (from the asset)."""
    pwm_max: float
    """Full-scale PWM [counts]; u = PWM / pwm_max (paper 1000)."""
    mix_roll: wp.vec4
    """Per-motor sign of a positive roll torque (sign of the rotor's body y)."""
    mix_pitch: wp.vec4
    """Per-motor sign of a positive pitch torque (minus the sign of the rotor's body x)."""
    mix_yaw: wp.vec4
    """Per-motor sign of a positive yaw torque (minus the rotor's spin)."""
    noise_std: float
    """Std of the Gaussian noise on every estimated quantity (SI units) (0.01, as the policy's)."""
    temperature: float
    """0: exact hard switches; > 0: logistic gates of width temperature * scale."""
    scale_z: float
    """Width of the relaxed height gates at temperature 1 [m]."""
    scale_v: float
    """Width of the relaxed velocity gates at temperature 1 [m/s]."""
    scale_t: float
    """Width of the relaxed time gates at temperature 1 [s]."""


@wp.struct
class PIDMemory:
    """Controller state carried from one control step to the next (per environment)."""

    contact: float
    """Hysteresis contact flag (0/1; a probability in [0, 1] when relaxed)."""
    air: float
    """Mass of the aerial phase (baseline collective, attitude and landing control)."""
    stance: float
    """Mass of the stance phase: touched down, rebound not yet triggered (zero commands)."""
    pulse: float
    """Mass of the rebound-pulse phase."""
    t_pulse: float
    """Time since the rebound trigger of the pulse mass [s] (mass-weighted mean when relaxed)."""
    hopped: float
    """1 once a rebound was triggered (apexes after that are hop apexes, not the initial drop)."""
    pulse_s: float
    """Current (adapted) pulse duration [s]."""
    i_apex: float
    """Integral part of the pulse adaptation [s]."""
    z_max: float
    """Highest estimated height since the last touchdown [m]."""
    i_term: wp.vec3
    """Integral terms of the roll, pitch, yaw rate PIDs [counts]."""
    w_prev: wp.vec3
    """Previous estimated body rates [deg/s] (derivative on measurement)."""


@wp.struct
class PIDDebug:
    """Diagnostics of one step (tests, plots); not part of the control law's state."""

    phase: wp.vec3
    """Weights of (stance, pulse, aerial); one of them is 1 for the exact controller."""
    ttc: float
    """Ballistic time to contact [s]."""
    landing: float
    """Weight of the horizontal landing feedback (1 inside its window)."""
    v_cmd: wp.vec2
    """Horizontal velocity command of the landing feedback, world [m/s]."""
    tilt_cmd: wp.vec2
    """Target (roll, pitch) [deg]."""
    corr: wp.vec4
    """Per-motor attitude correction after its limit [counts]."""
    base: float
    """Collective [u]."""


@wp.struct
class PIDNoise:
    """Unit normal draws of one step for the estimate (scaled by ``PIDConsts.noise_std``)."""

    vb: wp.vec3
    """Body-frame velocity."""
    w: wp.vec3
    """Body rates."""
    q: wp.vec4
    """Quaternion components (x, y, z, w), renormalised after."""
    dp: wp.vec3
    """Body-frame target offset."""
    z: float
    """Height."""


@wp.kernel
def pid_noise(seed: int, step0: int, noise: wp.array2d(dtype=PIDNoise)):
    """Draws for steps step0 .. step0 + noise.shape[0] - 1 (rows) of every environment (columns).

    Counter-based: the stream of (step, env) is ``rand_init(seed, step * N + env)``, so a seed
    fixes a rollout however the draws are batched. Drawn outside the rollout's tape so the
    adjoint never replays the generator."""
    k, i = wp.tid()
    rng = wp.rand_init(seed, (step0 + k) * noise.shape[1] + i)
    n = PIDNoise()
    n.vb = wp.vec3(wp.randn(rng), wp.randn(rng), wp.randn(rng))
    n.w = wp.vec3(wp.randn(rng), wp.randn(rng), wp.randn(rng))
    n.q = wp.vec4(wp.randn(rng), wp.randn(rng), wp.randn(rng), wp.randn(rng))
    n.dp = wp.vec3(wp.randn(rng), wp.randn(rng), wp.randn(rng))
    n.z = wp.randn(rng)
    noise[k, i] = n


@wp.func
def gate(x: float, scale: float, temperature: float):
    """Step 1[x > 0] when ``temperature == 0``, else the logistic sigmoid(x / (temperature scale))."""
    if temperature > 0.0:
        a = wp.clamp(x / (temperature * scale), -GATE_CLAMP, GATE_CLAMP)
        return 1.0 / (1.0 + wp.exp(-a))
    return wp.where(x > 0.0, 1.0, 0.0)


@wp.func
def sat_norm2(v: wp.vec2, limit: float):
    """v scaled down to length ``limit`` if longer (continuous)."""
    n = wp.sqrt(wp.dot(v, v) + 1.0e-12)
    return v * (limit / wp.max(n, limit))


@wp.func
def roll_pitch(q: wp.quat):
    """(roll, pitch) [rad] of a Warp quaternion (x, y, z, w), ZYX Euler convention."""
    x = q[0]
    y = q[1]
    z = q[2]
    w = q[3]
    roll = wp.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = wp.asin(wp.clamp(2.0 * (w * y - z * x), -1.0, 1.0))
    return wp.vec2(roll, pitch)


@wp.func
def heading(q: wp.quat):
    """(cos, sin) of the ZYX yaw of a Warp quaternion (no trigonometric calls)."""
    x = q[0]
    y = q[1]
    z = q[2]
    w = q[3]
    f = wp.vec2(1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y + w * z))  # body x axis, world xy
    return f / wp.sqrt(wp.dot(f, f) + 1.0e-12)


@wp.struct
class PIDTrace:
    """Everything one control step computes (:func:`pid_trace`): the outputs and the intermediates
    that the hand-written adjoint needs, so the forward is written once."""

    vb: wp.vec3
    dpb: wp.vec3
    z_e: float
    qn: wp.quat
    q_e: wp.quat
    v_e: wp.vec3
    p_e: wp.vec3
    w_deg: wp.vec3
    x_on: float
    x_stay: float
    on: float
    stay: float
    c: float
    f_td: float
    st0: float
    x_rb: float
    g_rb: float
    f_tr: float
    tau: float
    x_end: float
    g_end: float
    f_end: float
    w_air: float
    w_stance: float
    w_pulse: float
    den_p: float
    t_pulse: float
    apex_err: float
    i_span: float
    i_arg: float
    i_apex: float
    pn_arg: float
    pulse_new: float
    pulse_s: float
    hopped: float
    zmx: float
    z_max: float
    base: float
    x_dz: float
    r0: float
    sq: float
    ttc: float
    e: wp.vec2
    en: float
    x_db: float
    mx: float
    e_db: wp.vec2
    v_arg: wp.vec2
    v_cmd: wp.vec2
    a_cmd: wp.vec2
    t_arg: wp.vec2
    tilt_w: wp.vec2
    g1: float
    g2: float
    g3: float
    land: float
    ang: wp.vec2
    hd: wp.vec2
    tx: float
    ty: float
    tilt_cmd: wp.vec2
    err: wp.vec3
    i_raw: wp.vec3
    i_cl: wp.vec3
    i_new: wp.vec3
    mix: wp.vec4
    corr_c: wp.vec4
    corr: wp.vec4
    bb: float
    u: wp.vec4


@wp.func
def pid_trace(
    G: PIDGains,
    C: PIDConsts,
    m: PIDMemory,
    p: wp.vec3,
    v: wp.vec3,
    q: wp.quat,
    w: wp.vec3,
    target: wp.vec3,
    nz: PIDNoise,
):
    """One control step of one environment, every intermediate kept (see :func:`pid_update`)."""
    t = PIDTrace()
    T = C.temperature
    dt = C.dt

    # ---- 1. estimate: what the policy observes, plus noise, mapped back to world quantities
    vb = wp.quat_rotate_inv(q, v)
    dpb = wp.quat_rotate_inv(q, target - p)
    z_e = p[2]
    qn = q
    q_e = q
    w_e = w
    if C.noise_std > 0.0:
        sd = C.noise_std
        vb = vb + nz.vb * sd
        w_e = w_e + nz.w * sd
        qn = q + wp.quat(nz.q[0], nz.q[1], nz.q[2], nz.q[3]) * sd
        q_e = wp.normalize(qn)
        dpb = dpb + nz.dp * sd
        z_e = z_e + nz.z * sd
    t.vb = vb
    t.dpb = dpb
    t.z_e = z_e
    t.qn = qn
    t.q_e = q_e
    t.v_e = wp.quat_rotate(q_e, vb)
    t.p_e = target - wp.quat_rotate(q_e, dpb)
    t.w_deg = w_e * RAD2DEG
    v_e = t.v_e

    # ---- 2.-3. the phase machine AIR -> STANCE -> PULSE -> AIR as masses (exactly one is 1 when
    # T = 0): each transition moves a conditional fraction of its source phase, so the relaxed
    # machine is a Markov chain whose masses still sum to one
    t.x_on = G.contact_on_z - z_e
    t.x_stay = G.contact_off_z - z_e
    t.on = gate(t.x_on, C.scale_z, T)
    t.stay = gate(t.x_stay, C.scale_z, T)
    t.c = m.contact * t.stay + (1.0 - m.contact) * t.on
    # touchdown: only the aerial phase enters stance, so contact flicker from height noise during
    # the stance or the pulse's first centimetres changes nothing
    t.f_td = m.air * t.c
    t.st0 = m.stance + t.f_td
    t.x_rb = v_e[2] - G.rebound_vz  # rebound: positive vertical velocity
    t.g_rb = gate(t.x_rb, C.scale_v, T)
    t.f_tr = t.st0 * t.g_rb
    t.tau = m.t_pulse + dt
    t.x_end = t.tau + 0.5 * dt - m.pulse_s  # the pulse ran its duration
    t.g_end = gate(t.x_end, C.scale_t, T)
    t.f_end = m.pulse * t.g_end
    t.w_air = m.air - t.f_td + t.f_end
    t.w_stance = t.st0 - t.f_tr
    t.w_pulse = m.pulse - t.f_end + t.f_tr
    # mean time since the trigger of the pulse mass (the new mass starts at 0); the regulariser
    # (zero for the exact controller) keeps the mean smooth where the relaxed pulse mass is tiny
    t.den_p = t.w_pulse + PULSE_MASS_EPS * T + 1.0e-9
    t.t_pulse = (m.pulse - t.f_end) * t.tau / t.den_p

    # at touchdown the flight's highest point (the start height before the first hop) sets the next
    # pulse: T = pulse_s + k_p e + I, I += k_i e after each hop apex, e = z* - apex
    t.apex_err = target[2] - m.z_max
    t.i_span = G.pulse_max_s - G.pulse_min_s
    t.i_arg = m.i_apex + t.f_td * m.hopped * G.apex_ki * t.apex_err
    t.i_apex = wp.clamp(t.i_arg, -t.i_span, t.i_span)
    t.pn_arg = G.pulse_s + G.apex_kp * t.apex_err + t.i_apex
    t.pulse_new = wp.clamp(t.pn_arg, G.pulse_min_s, G.pulse_max_s)
    t.pulse_s = m.pulse_s + t.f_td * (t.pulse_new - m.pulse_s)
    t.hopped = m.hopped + (1.0 - m.hopped) * t.f_tr
    t.zmx = wp.max(m.z_max, z_e)
    t.z_max = (1.0 - t.f_td) * t.zmx + t.f_td * z_e

    t.base = t.w_stance * G.stance_u + t.w_pulse * G.pulse_u + t.w_air * G.aerial_u

    # ---- 4. ballistic touchdown prediction and landing feedback (descent only)
    t.x_dz = z_e - G.touchdown_z
    dz = wp.max(t.x_dz, 0.0)
    t.r0 = v_e[2] * v_e[2] + 2.0 * C.g * dz
    t.sq = wp.sqrt(wp.max(t.r0, 1.0e-8))
    t.ttc = (v_e[2] + t.sq) / C.g
    p_td = wp.vec2(t.p_e[0] + v_e[0] * t.ttc, t.p_e[1] + v_e[1] * t.ttc)
    t.e = wp.vec2(target[0] - p_td[0], target[1] - p_td[1])
    t.en = wp.sqrt(wp.dot(t.e, t.e) + 1.0e-12)
    t.x_db = t.en - G.deadband_m
    t.mx = wp.max(t.x_db, 0.0)
    t.e_db = t.e * (t.mx / t.en)
    t.v_arg = t.e_db * G.landing_kp
    t.v_cmd = sat_norm2(t.v_arg, G.speed_limit)
    t.a_cmd = (t.v_cmd - wp.vec2(v_e[0], v_e[1])) * G.landing_kv
    t.t_arg = t.a_cmd * G.tilt_per_speed
    t.tilt_w = sat_norm2(t.t_arg, G.tilt_limit_deg)  # world-frame tilt direction [deg]
    t.g1 = gate(-v_e[2], C.scale_v, T)
    t.g2 = gate(G.landing_ttc - t.ttc, C.scale_t, T)
    t.g3 = gate(G.final_ttc - t.ttc, C.scale_t, T)
    t.land = t.w_air * t.g1 * t.g2 * (1.0 - t.g3)
    t.ang = roll_pitch(q_e)
    t.hd = heading(q_e)
    cy = t.hd[0]
    sy = t.hd[1]
    # heading frame: accelerate along +x_h by pitching up (+pitch), along +y_h by rolling negative
    t.tx = cy * t.tilt_w[0] + sy * t.tilt_w[1]
    t.ty = -sy * t.tilt_w[0] + cy * t.tilt_w[1]
    t.tilt_cmd = wp.vec2(-t.ty, t.tx) * t.land  # (roll, pitch) [deg]

    # ---- 5. cascaded attitude control: angle -> rate setpoint -> rate PID [counts]
    sp = wp.vec3(G.att_gain * (t.tilt_cmd[0] - t.ang[0] * RAD2DEG), G.att_gain * (t.tilt_cmd[1] - t.ang[1] * RAD2DEG),
                 0.0)
    t.err = sp - t.w_deg
    kp = wp.vec3(G.rate_kp, G.rate_kp, G.yaw_kp)
    ki = wp.vec3(G.rate_ki, G.rate_ki, G.yaw_ki)
    kd = wp.vec3(G.rate_kd, G.rate_kd, G.yaw_kd)
    cl = G.corr_limit
    t.i_raw = m.i_term + wp.cw_mul(ki, t.err) * dt
    t.i_cl = wp.vec3(wp.clamp(t.i_raw[0], -cl, cl), wp.clamp(t.i_raw[1], -cl, cl), wp.clamp(t.i_raw[2], -cl, cl))
    t.i_new = t.i_cl * (1.0 - t.w_stance)  # the integrators restart every flight
    out = wp.cw_mul(kp, t.err) + t.i_new - wp.cw_mul(kd, t.w_deg - m.w_prev) / dt
    t.mix = C.mix_roll * out[0] + C.mix_pitch * out[1] + C.mix_yaw * out[2]
    t.corr_c = wp.vec4(wp.clamp(t.mix[0], -cl, cl), wp.clamp(t.mix[1], -cl, cl), wp.clamp(t.mix[2], -cl, cl),
                       wp.clamp(t.mix[3], -cl, cl))
    t.corr = t.corr_c * (1.0 - t.w_stance)
    t.bb = t.base * C.pwm_max
    pwm = wp.vec4(wp.clamp(t.bb + t.corr[0], 0.0, C.pwm_max), wp.clamp(t.bb + t.corr[1], 0.0, C.pwm_max),
                  wp.clamp(t.bb + t.corr[2], 0.0, C.pwm_max), wp.clamp(t.bb + t.corr[3], 0.0, C.pwm_max))
    t.u = pwm / C.pwm_max
    return t


@wp.func
def pid_update(
    G: PIDGains,
    C: PIDConsts,
    m: PIDMemory,
    p: wp.vec3,
    v: wp.vec3,
    q: wp.quat,
    w: wp.vec3,
    target: wp.vec3,
    nz: PIDNoise,
):
    """One control step of one environment: returns (u_target vec4, new memory, debug)."""
    t = pid_trace(G, C, m, p, v, q, w, target, nz)
    m_out = PIDMemory()
    m_out.contact = t.c
    m_out.air = t.w_air
    m_out.stance = t.w_stance
    m_out.pulse = t.w_pulse
    m_out.t_pulse = t.t_pulse
    m_out.hopped = t.hopped
    m_out.pulse_s = t.pulse_s
    m_out.i_apex = t.i_apex
    m_out.z_max = t.z_max
    m_out.i_term = t.i_new
    m_out.w_prev = t.w_deg

    dbg = PIDDebug()
    dbg.phase = wp.vec3(t.w_stance, t.w_pulse, t.w_air)
    dbg.ttc = t.ttc
    dbg.landing = t.land
    dbg.v_cmd = t.v_cmd
    dbg.tilt_cmd = t.tilt_cmd
    dbg.corr = t.corr
    dbg.base = t.base
    return t.u, m_out, dbg


# ------------------------------------------------------------------------------------------------
# Hand-written adjoint of pid_update (``wp.func_grad``). Warp's generated adjoint of the controller
# is several times its forward inside the taped rollout (docs/benchmarks.md); this one replays the
# forward once and applies the transposed Jacobian term by term (tests/test_adjoints.py checks it against Warp's own adjoint
# of the same code). Gradients flow to the gains, the memory and the true state (p, v, q, w); the
# target, the noise draws and the constants (PIDConsts) get none, and the debug output carries none.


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
    return wp.quat(2.0 * y * af[1], -4.0 * y * af[0] + 2.0 * x * af[1], -4.0 * z * af[0] + 2.0 * w * af[1],
                   2.0 * z * af[1])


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


@wp.kernel
def pid_step(
    C: PIDConsts,
    gains: wp.array(dtype=PIDGains),
    mem_in: wp.array(dtype=PIDMemory),
    body_p: wp.array(dtype=wp.vec3),
    body_v: wp.array(dtype=wp.vec3),
    body_q: wp.array(dtype=wp.quat),
    body_w: wp.array(dtype=wp.vec3),
    target: wp.array(dtype=wp.vec3),
    noise: wp.array(dtype=PIDNoise),
    motor_hist: wp.array2d(dtype=wp.vec4),
    motor_delay: wp.array(dtype=wp.int32),
    mem_out: wp.array(dtype=PIDMemory),
    u_target: wp.array(dtype=wp.vec4),
    pwm: wp.array(dtype=wp.vec4),
    debug: wp.array(dtype=PIDDebug),
):
    """One control step for every environment (``mem_in`` and ``mem_out`` distinct: double buffering
    keeps it differentiable). ``noise`` holds this step's draws (:func:`pid_noise`; ignored when
    ``C.noise_std == 0``). Also writes ``pwm``, the duty at the motor driver during the coming
    simulator step (u_target[t - d] from the simulator's history, as ``delayed_command``), for
    the electrical plant."""
    i = wp.tid()
    u, m, d = pid_update(gains[i], C, mem_in[i], body_p[i], body_v[i], body_q[i], body_w[i], target[i], noise[i])
    mem_out[i] = m
    u_target[i] = u
    pwm[i] = delayed_target(motor_delay[i], u, motor_hist, i)
    debug[i] = d


@wp.kernel
def pid_reset(
    gains: wp.array(dtype=PIDGains),
    body_p: wp.array(dtype=wp.vec3),
    body_v: wp.array(dtype=wp.vec3),
    body_w: wp.array(dtype=wp.vec3),
    target: wp.array(dtype=wp.vec3),
    mem: wp.array(dtype=PIDMemory),
):
    """Memory at the start of a rollout: the aerial phase; the start height counts as the last apex
    (a drop from rest is a hop's descent)."""
    i = wp.tid()
    G = gains[i]
    m = PIDMemory()
    m.contact = 0.0
    m.air = 1.0
    m.stance = 0.0
    m.pulse = 0.0
    m.t_pulse = 0.0
    m.hopped = 0.0
    m.pulse_s = wp.clamp(G.pulse_s, G.pulse_min_s, G.pulse_max_s)
    m.i_apex = 0.0
    m.z_max = body_p[i][2]
    m.i_term = wp.vec3(0.0, 0.0, 0.0)
    m.w_prev = body_w[i] * RAD2DEG
    mem[i] = m


# ------------------------------------------------------------------------------------------------
# the tuning loss (warphop.pid.diff): per-step event tracking on the simulator's truth, then a
# per-environment loss. Events (touchdown, lift-off) use the simulator's contact indicator c_t
# (hard, like the metrics); the quantities they pick up (apex height, touchdown position, energy)
# are differentiable functions of the state.


@wp.struct
class LossMemory:
    """Per-environment accumulators of one rollout."""

    energy: float
    """Plant electrical energy so far [J]."""
    c_prev: float
    """Contact indicator of the previous step."""
    hopped: float
    """1 after the first lift-off (later flights are hops)."""
    z_max: float
    """Highest COM height of the current flight [m]."""
    apex_sq: float
    """Sum over hop apexes of (apex - z*)^2 [m^2]."""
    apex_abs: float
    """Sum over hop apexes of |apex - z*| [m]."""
    land_sq: float
    """Sum over post-lift-off touchdowns of the squared xy distance to the target [m^2]."""
    land_abs: float
    """Sum of the radial landing errors [m]."""
    n_hops: float
    """Counted hops (touchdowns after a lift-off)."""
    n_td: float
    """Touchdowns, the first landing of the start included."""
    e_first: float
    """Energy at the first touchdown [J]."""
    e_last: float
    """Energy at the last touchdown [J]."""
    failed: float
    """1 once the termination r_term of paper Table III holds (z < z_fail or q_x^2 + q_y^2 > tilt_fail)."""


@wp.struct
class LossWeights:
    """Weights and thresholds of the tuning loss (``warphop.pid.tune.TuneConfig``)."""

    energy: float
    """Per joule of plant energy per hop."""
    apex: float
    """Per m^2 of mean squared apex error."""
    landing: float
    """Per m^2 of mean squared landing error."""
    failure: float
    """Added when a rollout fails (terminates or completes no hop)."""
    z_fail: float
    """Termination height [m] (paper Table III, r_term: 0.05)."""
    tilt_fail: float
    """Termination tilt q_x^2 + q_y^2 (paper Table III, r_term: 0.5)."""


@wp.kernel
def loss_reset(body_p: wp.array(dtype=wp.vec3), contact: wp.array(dtype=float), mem: wp.array(dtype=LossMemory)):
    i = wp.tid()
    m = LossMemory()
    m.c_prev = contact[i]
    m.z_max = body_p[i][2]
    mem[i] = m


@wp.kernel
def loss_track(
    dt: float,
    W: LossWeights,
    mem_in: wp.array(dtype=LossMemory),
    body_p: wp.array(dtype=wp.vec3),
    body_q: wp.array(dtype=wp.quat),
    contact: wp.array(dtype=float),
    power: wp.array(dtype=float),
    target: wp.array(dtype=wp.vec3),
    mem_out: wp.array(dtype=LossMemory),
):
    """Accumulate one step: energy, apexes and landing errors at touchdowns after a lift-off."""
    i = wp.tid()
    m = mem_in[i]
    p = body_p[i]
    q = body_q[i]
    c = contact[i]
    tgt = target[i]
    energy = m.energy + power[i] * dt
    air = 1.0 - c
    lift = m.c_prev * air  # lift-off this step
    td = (1.0 - m.c_prev) * c  # touchdown this step
    count = td * m.hopped
    err = m.z_max - tgt[2]
    dxy = wp.vec2(p[0] - tgt[0], p[1] - tgt[1])
    d2 = wp.dot(dxy, dxy)
    o = LossMemory()
    o.energy = energy
    o.apex_sq = m.apex_sq + count * err * err
    o.apex_abs = m.apex_abs + count * wp.abs(err)
    o.land_sq = m.land_sq + count * d2
    o.land_abs = m.land_abs + count * wp.sqrt(d2 + 1.0e-12)
    o.e_first = wp.where(td > 0.0 and m.n_td == 0.0, energy, m.e_first)
    o.e_last = wp.where(td > 0.0, energy, m.e_last)
    o.n_td = m.n_td + td
    o.n_hops = m.n_hops + count
    o.hopped = wp.max(m.hopped, lift)
    # the apex of the current flight: restart at lift-off, then the running maximum
    o.z_max = wp.where(lift > 0.0, p[2], wp.where(air > 0.0, wp.max(m.z_max, p[2]), m.z_max))
    tilt = q[0] * q[0] + q[1] * q[1]
    o.failed = wp.where(p[2] < W.z_fail or tilt > W.tilt_fail, 1.0, m.failed)
    o.c_prev = c
    mem_out[i] = o


@wp.kernel
def loss_final(
    W: LossWeights,
    mem: wp.array(dtype=LossMemory),
    target: wp.array(dtype=wp.vec3),
    loss_env: wp.array(dtype=float),
    terms: wp.array(dtype=wp.vec4),
    loss: wp.array(dtype=float),
):
    """Per-environment loss and its terms (energy per hop [J], apex MSE [m^2], landing MSE [m^2],
    failed); ``loss`` gets the batch mean.

    Energy per hop: the plant energy between the first and the last touchdown over the cycles
    between them (whole hop cycles only: energy spent after the last touchdown, whose share of a
    cycle depends on where the rollout happens to end, is not counted). A rollout with fewer than
    two touchdowns or no hop apex fails.
    """
    i = wp.tid()
    m = mem[i]
    n = wp.max(m.n_hops, 1.0)
    cycles = m.n_td - 1.0
    e_hop = wp.where(cycles > 0.0, (m.e_last - m.e_first) / wp.max(cycles, 1.0), 0.0)
    apex = m.apex_sq / n
    land = m.land_sq / n
    fail = wp.where(m.failed > 0.0 or m.n_hops == 0.0 or cycles <= 0.0, 1.0, 0.0)
    L = W.energy * e_hop + W.apex * apex + W.landing * land + W.failure * fail
    loss_env[i] = L
    terms[i] = wp.vec4(e_hop, apex, land, fail)
    wp.atomic_add(loss, 0, L / float(mem.shape[0]))


@wp.kernel
def terminal_loss(body_p: wp.array(dtype=wp.vec3), body_v: wp.array(dtype=wp.vec3), c_p: wp.vec3, c_v: wp.vec3,
                  loss_env: wp.array(dtype=float), loss: wp.array(dtype=float)):
    """Adds c_p . p + c_v . v of the final state to each environment's loss (and the batch mean):
    a pose functional for gradient checks over segments without hops."""
    i = wp.tid()
    x = wp.dot(c_p, body_p[i]) + wp.dot(c_v, body_v[i])
    loss_env[i] = loss_env[i] + x
    wp.atomic_add(loss, 0, x / float(body_p.shape[0]))
