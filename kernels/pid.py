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

:func:`pid_update` has a hand-written adjoint (``adj_pid_update`` in
:mod:`warphop.kernels.pid_adjoint`, ``wp.func_grad``, registered when this module is imported): it
replays the forward once and applies the transposed Jacobian term by term (its cost against the
forward and against Warp's generated adjoint: docs/benchmarks.md, "PID gradient vs forward
rollout"); tests/test_adjoints.py checks it against Warp's own adjoint of the same code. The
tuning loss's kernels are in :mod:`warphop.kernels.pid_loss`.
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
    sp = wp.vec3(G.att_gain * (t.tilt_cmd[0] - t.ang[0] * RAD2DEG), G.att_gain * (t.tilt_cmd[1] - t.ang[1] * RAD2DEG), 0.0)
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
    t.corr_c = wp.vec4(
        wp.clamp(t.mix[0], -cl, cl), wp.clamp(t.mix[1], -cl, cl), wp.clamp(t.mix[2], -cl, cl), wp.clamp(t.mix[3], -cl, cl)
    )
    t.corr = t.corr_c * (1.0 - t.w_stance)
    t.bb = t.base * C.pwm_max
    pwm = wp.vec4(
        wp.clamp(t.bb + t.corr[0], 0.0, C.pwm_max),
        wp.clamp(t.bb + t.corr[1], 0.0, C.pwm_max),
        wp.clamp(t.bb + t.corr[2], 0.0, C.pwm_max),
        wp.clamp(t.bb + t.corr[3], 0.0, C.pwm_max),
    )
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


# pid_update's hand-written adjoint lives in pid_adjoint.py; importing it here registers it
# (``wp.func_grad``) wherever the controller is imported, so no tape through pid_step falls back
# to Warp's generated adjoint.
from warphop.kernels import pid_adjoint  # noqa: E402,F401
