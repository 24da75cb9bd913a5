"""Reward and termination kernels of the hopping env (paper §II-F, §II-H, §II-I, Table III, eq. 20-21).

One launch per control step computes every reward term of every environment from the new state.
Weights and thresholds enter through :class:`RewardParams` (built from ``EnvConfig``); each term's
*contribution* (already weighted, and multiplied by dt where eq. 21 does) is written to its own
column so the env can log ``Episode_Reward/<term>`` and the reward-weight tuner can take the
per-term returns.
"""

from __future__ import annotations

import warp as wp

# column of each term in the (num_envs, NUM_TERMS) contribution array; order is the logging order
TERM_NAMES = (
    "survival", "xy_distance", "z_distance", "yaw", "attitude", "ang_vel", "lazy", "xy_error", "goal",
    "lateral_vel", "action_rate", "energy_manifold", "apex_anchor", "power", "air_power", "hover",
    "progress", "termination",
)
NUM_TERMS = wp.constant(len(TERM_NAMES))


@wp.struct
class RewardParams:
    """Weights (signed as they enter eq. 20-21) and scales of the reward terms."""

    dt: float  # control step [s]; eq. 21 multiplies the rate-like terms by it
    g: float  # gravity magnitude [m/s^2] (specific energy)
    # baseline weights, eq. 20 (signs included)
    w_surv: float
    w_dxy: float
    w_dz: float
    w_yaw: float
    w_att: float
    w_omega: float
    w_lazy: float
    w_xy_err: float
    w_goal: float
    w_lat: float
    w_rate: float
    w_progress: float
    w_term: float
    # Table III scales and thresholds
    dxy_scale: float  # 0.5 m
    dz_scale: float  # 0.4 m
    lazy_z: float  # 0.30 m
    goal_radius: float  # 0.35 m
    xy_err_cap: float  # 1 m
    term_z: float  # 0.05 m
    term_tilt: float  # 0.5 (q_x^2 + q_y^2)
    # Energy-Manifold Shaping, eq. 10-14
    w_E: float
    sigma_E: float
    w_A: float
    sigma_z: float
    sigma_v: float
    # Efficiency Shaping, eq. 18
    lambda_P: float
    lambda_air: float
    lambda_hov: float
    z_hov: float
    v_hov: float


@wp.func
def wrap_angle(a: float):
    return wp.atan2(wp.sin(a), wp.cos(a))


@wp.kernel
def hop_reward(
    P: RewardParams,
    body_p: wp.array(dtype=wp.vec3),
    body_v: wp.array(dtype=wp.vec3),
    body_q: wp.array(dtype=wp.quat),
    body_w: wp.array(dtype=wp.vec3),
    contact: wp.array(dtype=float),
    target: wp.array(dtype=wp.vec3),
    action: wp.array2d(dtype=float),
    action_hist: wp.array2d(dtype=float),
    power_hat: wp.array(dtype=float),
    d_xy_prev: wp.array(dtype=float),
    # outputs
    terms: wp.array2d(dtype=float),
    reward: wp.array(dtype=float),
    terminated: wp.array(dtype=wp.bool),
):
    """Reward R_t (eq. 21) of the transition into the state given, per environment.

    ``action`` is a_t (num_envs, 4) in [-1, 1]; ``action_hist`` (num_envs, 20) still holds
    a_{t-5..t-1} (its last four columns are a_{t-1}); ``power_hat`` the estimated electrical power
    P_hat [W] during the step; ``d_xy_prev`` the horizontal target distance before the step [m],
    overwritten with the new one. Writes each term's contribution to ``terms`` (columns in
    ``TERM_NAMES`` order), their sum to ``reward`` and z < 0.05 m or q_x^2 + q_y^2 > 0.5 to
    ``terminated``.
    """
    i = wp.tid()
    p = body_p[i]
    v = body_v[i]
    q = body_q[i]  # (x, y, z, w)
    w = body_w[i]
    tgt = target[i]
    c = contact[i]
    z = p[2]

    # --- termination (Table III r_term) ---
    tilt = q[0] * q[0] + q[1] * q[1]
    term = 0.0
    if z < P.term_z or tilt > P.term_tilt:
        term = 1.0
    terminated[i] = term > 0.5

    # --- baseline terms (Table III) ---
    dx = p[0] - tgt[0]
    dy = p[1] - tgt[1]
    d_xy = wp.sqrt(dx * dx + dy * dy)
    # yaw of a z-y-x rotation; the commanded yaw is 0 (choice: the paper's target has no heading)
    yaw = wp.atan2(2.0 * (q[3] * q[2] + q[0] * q[1]), 1.0 - 2.0 * (q[1] * q[1] + q[2] * q[2]))
    psi = wrap_angle(yaw)
    r_att = tilt * (1.0 + 5.0 * wp.clamp(1.0 - z, 0.0, 1.0))
    r_lazy = 0.0
    if z < P.lazy_z:
        r_lazy = 1.0
    r_goal = 0.0
    if d_xy < P.goal_radius:
        r_goal = 1.0
    rate = float(0.0)
    for k in range(4):
        da = action[i, k] - action_hist[i, 16 + k]
        rate += da * da
    progress = wp.clamp(d_xy_prev[i] - d_xy, -1.0, 1.0)
    d_xy_prev[i] = d_xy

    # --- Energy-Manifold Shaping (eq. 10-14) ---
    vz = v[2]
    eps = P.g * wp.max(z, 0.0) + 0.5 * vz * vz
    eps_star = P.g * tgt[2]
    r_E = P.w_E * wp.exp(-wp.abs(eps - eps_star) / P.sigma_E)
    r_A = P.w_A * wp.exp(-wp.abs(z - tgt[2]) / P.sigma_z) * wp.exp(-wp.abs(vz) / P.sigma_v)

    # --- Efficiency Shaping (eq. 18) ---
    ph = power_hat[i]
    air = 1.0 - c
    hov = 0.0
    if z > P.z_hov and wp.abs(vz) < P.v_hov:
        hov = 1.0

    dt = P.dt
    terms[i, 0] = dt * P.w_surv * (1.0 - term)
    terms[i, 1] = dt * P.w_dxy * wp.exp(-d_xy / P.dxy_scale)
    terms[i, 2] = dt * P.w_dz * wp.exp(-wp.abs(tgt[2] - z) / P.dz_scale)
    terms[i, 3] = dt * P.w_yaw * psi * psi
    terms[i, 4] = dt * P.w_att * r_att
    terms[i, 5] = dt * P.w_omega * wp.dot(w, w)
    terms[i, 6] = dt * P.w_lazy * r_lazy
    terms[i, 7] = dt * P.w_xy_err * wp.min(d_xy, P.xy_err_cap)
    terms[i, 8] = dt * P.w_goal * r_goal
    terms[i, 9] = dt * P.w_lat * (v[0] * v[0] + v[1] * v[1])
    terms[i, 10] = dt * P.w_rate * rate
    terms[i, 11] = dt * r_E
    terms[i, 12] = dt * r_A
    terms[i, 13] = -dt * P.lambda_P * ph
    terms[i, 14] = -dt * P.lambda_air * air * ph
    terms[i, 15] = -dt * P.lambda_hov * air * hov
    terms[i, 16] = P.w_progress * progress  # eq. 21: outside the dt bracket
    terms[i, 17] = P.w_term * term  # eq. 21: outside the dt bracket
    total = float(0.0)
    for k in range(NUM_TERMS):
        total += terms[i, k]
    reward[i] = total


@wp.kernel
def horizontal_distance(body_p: wp.array(dtype=wp.vec3), target: wp.array(dtype=wp.vec3),
                        out: wp.array(dtype=float)):
    """d_xy = ||p_xy - p*_xy|| [m] per environment (re-primes the progress term after a reset)."""
    i = wp.tid()
    d = body_p[i] - target[i]
    out[i] = wp.sqrt(d[0] * d[0] + d[1] * d[1])
