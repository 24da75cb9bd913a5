"""Reward and termination kernels of the hopping env (paper §II-F, §II-H, §II-I, Table III, eq. 20-21).

One launch per control step computes every reward term of every environment from the new state.
Which terms, in which order, with which numbers is the task's (``warphop.task``): the kernel is
built for a task's term list by :func:`make_hop_reward`, from one ``@wp.func`` per term
(:data:`TERM_FUNCS`, each returning the term's *contribution*: already weighted, and multiplied
by dt where eq. 21 does), so a task without a term compiles without it. Weights and thresholds
enter through :class:`RewardParams` (``warphop.task.Task.reward_params``); each contribution is
written to its own column so the env can log ``Episode_Reward/<term>`` and the reward-weight
tuner can take the per-term returns.
"""

from __future__ import annotations

import warp as wp

from warphop.task import TERM_NAMES

# column of each term in the (num_envs, NUM_TERMS) contribution array of the paper's task
NUM_TERMS = wp.constant(len(TERM_NAMES))


@wp.struct
class RewardParams:
    """Weights (signed as they enter eq. 20-21) and scales of the reward terms (``warphop.task.PARAMS``)."""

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


@wp.struct
class RewardInputs:
    """What the terms read, per environment: the new state and the quantities several terms share."""

    p: wp.vec3
    v: wp.vec3
    w: wp.vec3
    tgt: wp.vec3
    z: float
    vz: float
    tilt: float  # q_x^2 + q_y^2
    term: float  # 1 if terminated
    d_xy: float
    psi: float  # wrapped yaw
    r_att: float
    r_lazy: float
    r_goal: float
    rate: float  # |a_t - a_t-1|^2
    progress: float
    r_E: float  # w_E exp(-|eps - eps*| / sigma_E)
    r_A: float
    ph: float  # P_hat [W]
    air: float  # 1 - c_t
    hov: float


@wp.func
def wrap_angle(a: float):
    return wp.atan2(wp.sin(a), wp.cos(a))


@wp.func
def _survival(P: RewardParams, x: RewardInputs):
    return P.dt * P.w_surv * (1.0 - x.term)


@wp.func
def _xy_distance(P: RewardParams, x: RewardInputs):
    return P.dt * P.w_dxy * wp.exp(-x.d_xy / P.dxy_scale)


@wp.func
def _z_distance(P: RewardParams, x: RewardInputs):
    return P.dt * P.w_dz * wp.exp(-wp.abs(x.tgt[2] - x.z) / P.dz_scale)


@wp.func
def _yaw(P: RewardParams, x: RewardInputs):
    return P.dt * P.w_yaw * x.psi * x.psi


@wp.func
def _attitude(P: RewardParams, x: RewardInputs):
    return P.dt * P.w_att * x.r_att


@wp.func
def _ang_vel(P: RewardParams, x: RewardInputs):
    return P.dt * P.w_omega * wp.dot(x.w, x.w)


@wp.func
def _lazy(P: RewardParams, x: RewardInputs):
    return P.dt * P.w_lazy * x.r_lazy


@wp.func
def _xy_error(P: RewardParams, x: RewardInputs):
    return P.dt * P.w_xy_err * wp.min(x.d_xy, P.xy_err_cap)


@wp.func
def _goal(P: RewardParams, x: RewardInputs):
    return P.dt * P.w_goal * x.r_goal


@wp.func
def _lateral_vel(P: RewardParams, x: RewardInputs):
    return P.dt * P.w_lat * (x.v[0] * x.v[0] + x.v[1] * x.v[1])


@wp.func
def _action_rate(P: RewardParams, x: RewardInputs):
    return P.dt * P.w_rate * x.rate


@wp.func
def _energy_manifold(P: RewardParams, x: RewardInputs):
    return P.dt * x.r_E


@wp.func
def _apex_anchor(P: RewardParams, x: RewardInputs):
    return P.dt * x.r_A


@wp.func
def _power(P: RewardParams, x: RewardInputs):
    return -P.dt * P.lambda_P * x.ph


@wp.func
def _air_power(P: RewardParams, x: RewardInputs):
    return -P.dt * P.lambda_air * x.air * x.ph


@wp.func
def _hover(P: RewardParams, x: RewardInputs):
    return -P.dt * P.lambda_hov * x.air * x.hov


@wp.func
def _progress(P: RewardParams, x: RewardInputs):
    return P.w_progress * x.progress  # eq. 21: outside the dt bracket


@wp.func
def _termination(P: RewardParams, x: RewardInputs):
    return P.w_term * x.term  # eq. 21: outside the dt bracket


TERM_FUNCS = {
    "survival": _survival,
    "xy_distance": _xy_distance,
    "z_distance": _z_distance,
    "yaw": _yaw,
    "attitude": _attitude,
    "ang_vel": _ang_vel,
    "lazy": _lazy,
    "xy_error": _xy_error,
    "goal": _goal,
    "lateral_vel": _lateral_vel,
    "action_rate": _action_rate,
    "energy_manifold": _energy_manifold,
    "apex_anchor": _apex_anchor,
    "power": _power,
    "air_power": _air_power,
    "hover": _hover,
    "progress": _progress,
    "termination": _termination,
}
"""The Warp formula of each term of ``warphop.task.TERMS`` (its contribution to R_t)."""


@wp.func
def reward_inputs(
    P: RewardParams,
    p: wp.vec3,
    v: wp.vec3,
    q: wp.quat,
    w: wp.vec3,
    c: float,
    tgt: wp.vec3,
    rate: float,
    ph: float,
    d_prev: float,
):
    """The shared quantities of the terms for the new state (``q`` as x, y, z, w)."""
    x = RewardInputs()
    z = p[2]
    x.p = p
    x.v = v
    x.w = w
    x.tgt = tgt
    x.z = z
    # --- termination (Table III r_term) ---
    tilt = q[0] * q[0] + q[1] * q[1]
    term = 0.0
    if z < P.term_z or tilt > P.term_tilt:
        term = 1.0
    x.tilt = tilt
    x.term = term
    # --- baseline terms (Table III) ---
    dx = p[0] - tgt[0]
    dy = p[1] - tgt[1]
    d_xy = wp.sqrt(dx * dx + dy * dy)
    x.d_xy = d_xy
    # yaw of a z-y-x rotation; the commanded yaw is 0 (choice: the paper's target has no heading)
    yaw = wp.atan2(2.0 * (q[3] * q[2] + q[0] * q[1]), 1.0 - 2.0 * (q[1] * q[1] + q[2] * q[2]))
    x.psi = wrap_angle(yaw)
    x.r_att = tilt * (1.0 + 5.0 * wp.clamp(1.0 - z, 0.0, 1.0))
    r_lazy = 0.0
    if z < P.lazy_z:
        r_lazy = 1.0
    x.r_lazy = r_lazy
    r_goal = 0.0
    if d_xy < P.goal_radius:
        r_goal = 1.0
    x.r_goal = r_goal
    x.rate = rate
    x.progress = wp.clamp(d_prev - d_xy, -1.0, 1.0)
    # --- Energy-Manifold Shaping (eq. 10-14) ---
    vz = v[2]
    x.vz = vz
    eps = P.g * wp.max(z, 0.0) + 0.5 * vz * vz
    eps_star = P.g * tgt[2]
    x.r_E = P.w_E * wp.exp(-wp.abs(eps - eps_star) / P.sigma_E)
    x.r_A = P.w_A * wp.exp(-wp.abs(z - tgt[2]) / P.sigma_z) * wp.exp(-wp.abs(vz) / P.sigma_v)
    # --- Efficiency Shaping (eq. 18) ---
    x.ph = ph
    x.air = 1.0 - c
    hov = 0.0
    if z > P.z_hov and wp.abs(vz) < P.v_hov:
        hov = 1.0
    x.hov = hov
    return x


_kernels: dict = {}


def make_hop_reward(terms: tuple[str, ...] = TERM_NAMES):
    """The reward kernel of a task's term list (``warphop.task.Task.terms``, in ``TERMS`` order);
    cached per list. Its signature::

        hop_reward(P, body_p, body_v, body_q, body_w, contact, target, action, action_hist,
                   power_hat, d_xy_prev, terms, reward, terminated)

    Reward R_t (eq. 21) of the transition into the state given, per environment. ``action`` is
    a_t (num_envs, 4) in [-1, 1]; ``action_hist`` (num_envs, 20) still holds a_{t-5..t-1} (its
    last four columns are a_{t-1}); ``power_hat`` the estimated electrical power P_hat [W] during
    the step; ``d_xy_prev`` the horizontal target distance before the step [m], overwritten with
    the new one. Writes each term's contribution to ``terms`` (one column per term of the list),
    their sum to ``reward`` and z < term_z or q_x^2 + q_y^2 > term_tilt to ``terminated``.
    """
    key = tuple(terms)
    k = _kernels.get(key)
    if k is not None:
        return k
    missing = [t for t in key if t not in TERM_FUNCS]
    if missing:
        raise KeyError(f"reward terms without a Warp formula in kernels/env.py TERM_FUNCS: {missing}")
    funcs = [TERM_FUNCS[t] for t in key]
    n_terms = len(funcs)

    @wp.kernel(module="unique", module_options={"max_unroll": 64})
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
        i = wp.tid()
        rate = float(0.0)
        for j in range(4):
            da = action[i, j] - action_hist[i, 16 + j]
            rate += da * da
        x = reward_inputs(P, body_p[i], body_v[i], body_q[i], body_w[i], contact[i], target[i], rate, power_hat[i], d_xy_prev[i])
        terminated[i] = x.term > 0.5
        d_xy_prev[i] = x.d_xy
        for j in range(wp.static(n_terms)):
            terms[i, j] = wp.static(funcs[j])(P, x)
        total = float(0.0)
        for j in range(wp.static(n_terms)):
            total += terms[i, j]
        reward[i] = total

    _kernels[key] = hop_reward
    return hop_reward


hop_reward = make_hop_reward()
"""The paper's task's reward kernel (every term of ``warphop.task.TERMS``)."""


@wp.kernel
def horizontal_distance(body_p: wp.array(dtype=wp.vec3), target: wp.array(dtype=wp.vec3), out: wp.array(dtype=float)):
    """d_xy = ||p_xy - p*_xy|| [m] per environment (re-primes the progress term after a reset)."""
    i = wp.tid()
    d = body_p[i] - target[i]
    out[i] = wp.sqrt(d[0] * d[0] + d[1] * d[1])
