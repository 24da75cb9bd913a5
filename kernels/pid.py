"""The paper's phase-scheduled cascaded PID (§III-A) as one Warp function, exact or relaxed.

One :func:`pid_update` serves both controllers: with ``temperature == 0`` every switch of the phase
logic is a hard comparison (the exact controller of ``--controller pid``); with ``temperature > 0``
each switch is a logistic gate ``sigmoid(x / (temperature * scale))`` so that a closed-loop rollout
on ``wp.Tape`` has gradients with respect to every gain (docs/pid.md, "Relaxation"). Continuous
but kinked operations (clamps, deadbands, saturations, maxima) stay exact in both: they already
have gradients almost everywhere.

Per environment and control step (200 Hz):

1. estimate: the quantities the PPO policy observes (body-frame velocity, body rates, quaternion,
   body-frame target offset, height) plus N(0, noise_std^2) noise from a counter-based generator,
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
"""

from __future__ import annotations

import math

import warp as wp

RAD2DEG = wp.constant(180.0 / math.pi)
DEG2RAD = wp.constant(math.pi / 180.0)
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
    seed: int
    """Noise seed; the stream is counter-based on (step, env), so a seed fixes a rollout."""
    temperature: float
    """0: exact hard switches; > 0: logistic gates of width temperature * scale."""
    scale_z: float
    """Height scale of the relaxed height gates [m]."""
    scale_v: float
    """Velocity scale of the relaxed velocity gates [m/s]."""
    scale_t: float
    """Time scale of the relaxed timer gates [s]."""


@wp.struct
class PIDMemory:
    """Controller state carried from one control step to the next (per environment)."""

    contact: float
    """Hysteresis contact flag (0/1; in [0, 1] when relaxed)."""
    stance: float
    """Armed stance phase: touched down, rebound not yet triggered."""
    t_pulse: float
    """Time since the last rebound trigger [s] (large before the first)."""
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


@wp.func
def gate(x: float, scale: float, temperature: float):
    """Step 1[x > 0] when ``temperature == 0``, else the logistic of x / (temperature * scale)."""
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
def euler_zyx(q: wp.quat):
    """(roll, pitch, yaw) [rad] of a Warp quaternion (x, y, z, w), ZYX convention."""
    x = q[0]
    y = q[1]
    z = q[2]
    w = q[3]
    roll = wp.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = wp.asin(wp.clamp(2.0 * (w * y - z * x), -1.0, 1.0))
    yaw = wp.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return wp.vec3(roll, pitch, yaw)


@wp.func
def noise3(rng: wp.uint32, std: float):
    return wp.vec3(wp.randn(rng), wp.randn(rng), wp.randn(rng)) * std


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
    rng: wp.uint32,
):
    """One control step of one environment: returns (u_target vec4, new memory, debug)."""
    T = C.temperature
    dt = C.dt

    # ---- 1. estimate: what the policy observes, plus noise, mapped back to world quantities
    vb = wp.quat_rotate_inv(q, v)
    dpb = wp.quat_rotate_inv(q, target - p)
    z_e = p[2]
    q_e = q
    w_e = w
    if C.noise_std > 0.0:
        vb = vb + noise3(rng, C.noise_std)
        w_e = w_e + noise3(rng, C.noise_std)
        q_e = wp.normalize(q + wp.quat(wp.randn(rng), wp.randn(rng), wp.randn(rng), wp.randn(rng)) * C.noise_std)
        dpb = dpb + noise3(rng, C.noise_std)
        z_e = z_e + C.noise_std * wp.randn(rng)
    v_e = wp.quat_rotate(q_e, vb)
    p_e = target - wp.quat_rotate(q_e, dpb)
    w_deg = w_e * RAD2DEG

    # ---- 2. contact hysteresis and stance arming
    c_old = m.contact
    on = gate(G.contact_on_z - z_e, C.scale_z, T)
    stay = gate(G.contact_off_z - z_e, C.scale_z, T)
    c = c_old * stay + (1.0 - c_old) * on
    # touchdown: this step enters contact from the aerial phase only (a phase machine: contact
    # flicker from height noise in stance or during the pulse's first centimetres changes nothing)
    pulsing = gate(m.pulse_s - m.t_pulse - 1.5 * dt, C.scale_t, T)
    td = (1.0 - c_old) * on * (1.0 - pulsing) * (1.0 - m.stance)
    st = m.stance + (1.0 - m.stance) * td

    # ---- 3. rebound trigger, pulse timer, hop-to-hop pulse adaptation
    trig = st * gate(v_e[2] - G.rebound_vz, C.scale_v, T)
    st = st - trig
    t_pulse = (m.t_pulse + dt) * (1.0 - trig)
    # at touchdown the flight's highest point (the start height before the first hop) sets the next
    # pulse: T = pulse_s + k_p e + I, I += k_i e after each hop apex, e = z* - apex
    apex_err = target[2] - m.z_max
    i_span = G.pulse_max_s - G.pulse_min_s
    i_apex = wp.clamp(m.i_apex + td * m.hopped * G.apex_ki * apex_err, -i_span, i_span)
    pulse_new = wp.clamp(G.pulse_s + G.apex_kp * apex_err + i_apex, G.pulse_min_s, G.pulse_max_s)
    pulse_s = m.pulse_s + td * (pulse_new - m.pulse_s)
    hopped = m.hopped + (1.0 - m.hopped) * trig
    z_max = (1.0 - td) * wp.max(m.z_max, z_e) + td * z_e

    w_stance = st
    w_pulse = (1.0 - st) * gate(pulse_s - t_pulse - 0.5 * dt, C.scale_t, T)
    w_air = 1.0 - w_stance - w_pulse
    base = w_stance * G.stance_u + w_pulse * G.pulse_u + w_air * G.aerial_u

    # ---- 4. ballistic touchdown prediction and landing feedback (descent only)
    dz = wp.max(z_e - G.touchdown_z, 0.0)
    ttc = (v_e[2] + wp.sqrt(wp.max(v_e[2] * v_e[2] + 2.0 * C.g * dz, 1.0e-8))) / C.g
    p_td = wp.vec2(p_e[0] + v_e[0] * ttc, p_e[1] + v_e[1] * ttc)
    e = wp.vec2(target[0] - p_td[0], target[1] - p_td[1])
    en = wp.sqrt(wp.dot(e, e) + 1.0e-12)
    e_db = e * (wp.max(en - G.deadband_m, 0.0) / en)
    v_cmd = sat_norm2(e_db * G.landing_kp, G.speed_limit)
    a_cmd = (v_cmd - wp.vec2(v_e[0], v_e[1])) * G.landing_kv
    tilt_w = sat_norm2(a_cmd * G.tilt_per_speed, G.tilt_limit_deg)  # world-frame tilt direction [deg]
    land = (1.0 - w_stance) * gate(-v_e[2], C.scale_v, T) * gate(G.landing_ttc - ttc, C.scale_t, T) * (
        1.0 - gate(G.final_ttc - ttc, C.scale_t, T))
    ang = euler_zyx(q_e)
    cy = wp.cos(ang[2])
    sy = wp.sin(ang[2])
    # heading frame: accelerate along +x_h by pitching up (+pitch), along +y_h by rolling negative
    tx = cy * tilt_w[0] + sy * tilt_w[1]
    ty = -sy * tilt_w[0] + cy * tilt_w[1]
    tilt_cmd = wp.vec2(-ty, tx) * land  # (roll, pitch) [deg]

    # ---- 5. cascaded attitude control: angle -> rate setpoint -> rate PID [counts]
    sp = wp.vec3(G.att_gain * (tilt_cmd[0] - ang[0] * RAD2DEG), G.att_gain * (tilt_cmd[1] - ang[1] * RAD2DEG), 0.0)
    err = sp - w_deg
    kp = wp.vec3(G.rate_kp, G.rate_kp, G.yaw_kp)
    ki = wp.vec3(G.rate_ki, G.rate_ki, G.yaw_ki)
    kd = wp.vec3(G.rate_kd, G.rate_kd, G.yaw_kd)
    lim = wp.vec3(G.corr_limit, G.corr_limit, G.corr_limit)
    i_new = m.i_term + wp.cw_mul(ki, err) * dt
    i_new = wp.vec3(wp.clamp(i_new[0], -lim[0], lim[0]), wp.clamp(i_new[1], -lim[1], lim[1]),
                    wp.clamp(i_new[2], -lim[2], lim[2]))
    i_new = i_new * (1.0 - w_stance)  # the integrators restart every flight
    out = wp.cw_mul(kp, err) + i_new - wp.cw_mul(kd, w_deg - m.w_prev) / dt
    mix = C.mix_roll * out[0] + C.mix_pitch * out[1] + C.mix_yaw * out[2]
    corr = wp.vec4(wp.clamp(mix[0], -G.corr_limit, G.corr_limit), wp.clamp(mix[1], -G.corr_limit, G.corr_limit),
                   wp.clamp(mix[2], -G.corr_limit, G.corr_limit), wp.clamp(mix[3], -G.corr_limit, G.corr_limit))
    corr = corr * (1.0 - w_stance)
    b = base * C.pwm_max
    pwm = wp.vec4(wp.clamp(b + corr[0], 0.0, C.pwm_max), wp.clamp(b + corr[1], 0.0, C.pwm_max),
                  wp.clamp(b + corr[2], 0.0, C.pwm_max), wp.clamp(b + corr[3], 0.0, C.pwm_max))
    u = pwm / C.pwm_max

    m_out = PIDMemory()
    m_out.contact = c
    m_out.stance = st
    m_out.t_pulse = t_pulse
    m_out.hopped = hopped
    m_out.pulse_s = pulse_s
    m_out.i_apex = i_apex
    m_out.z_max = z_max
    m_out.i_term = i_new
    m_out.w_prev = w_deg

    dbg = PIDDebug()
    dbg.phase = wp.vec3(w_stance, w_pulse, w_air)
    dbg.ttc = ttc
    dbg.landing = land
    dbg.v_cmd = v_cmd
    dbg.tilt_cmd = tilt_cmd
    dbg.corr = corr
    dbg.base = base
    return u, m_out, dbg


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
    step: int,
    mem_out: wp.array(dtype=PIDMemory),
    u_target: wp.array(dtype=wp.vec4),
    debug: wp.array(dtype=PIDDebug),
):
    """One control step for every environment (``mem_in`` and ``mem_out`` distinct: double buffering
    keeps it differentiable). ``step`` indexes the noise stream."""
    i = wp.tid()
    rng = wp.rand_init(C.seed, step * body_p.shape[0] + i)
    u, m, d = pid_update(gains[i], C, mem_in[i], body_p[i], body_v[i], body_q[i], body_w[i], target[i], rng)
    mem_out[i] = m
    u_target[i] = u
    debug[i] = d


@wp.kernel
def pid_reset(
    gains: wp.array(dtype=PIDGains),
    body_p: wp.array(dtype=wp.vec3),
    body_w: wp.array(dtype=wp.vec3),
    target: wp.array(dtype=wp.vec3),
    t_idle: float,
    mem: wp.array(dtype=PIDMemory),
):
    """Memory at the start of a rollout: airborne, no pulse for ``t_idle`` seconds; the start height
    counts as the last apex (a drop from rest is a hop's descent)."""
    i = wp.tid()
    G = gains[i]
    m = PIDMemory()
    m.contact = 0.0
    m.stance = 0.0
    m.t_pulse = t_idle
    m.hopped = 0.0
    m.pulse_s = wp.clamp(G.pulse_s, G.pulse_min_s, G.pulse_max_s)
    m.i_apex = 0.0
    m.z_max = body_p[i][2]
    m.i_term = wp.vec3(0.0, 0.0, 0.0)
    m.w_prev = body_w[i] * RAD2DEG
    mem[i] = m
