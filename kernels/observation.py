"""The paper's 37-d observation (§II-D), built in one kernel from any state source.

The env passes simulator truth; the deployment stack (§II-M, docs/deployment.md) passes its estimates. Both call
:func:`compose_observation` with the same layout, so a policy sees one definition of o_t.
"""

from __future__ import annotations

import warp as wp

OBS_DIM = 37
HISTORY = 5


@wp.kernel
def compose_observation(
    body_p: wp.array(dtype=wp.vec3),
    body_v: wp.array(dtype=wp.vec3),
    body_q: wp.array(dtype=wp.quat),
    body_w: wp.array(dtype=wp.vec3),
    leg_q: wp.array(dtype=float),
    leg_qd: wp.array(dtype=float),
    contact: wp.array(dtype=float),
    target: wp.array(dtype=wp.vec3),
    action_hist: wp.array2d(dtype=float),
    noise_std: float,
    seed: int,
    obs: wp.array2d(dtype=float),
):
    """o_t = [v_B, w_B, q (w,x,y,z), R^T (p* - p), z, c, q_s, qd_s, a_{t-5..t-1}] + N(0, noise_std^2).

    Inputs: ``body_p`` COM position, world [m]; ``body_v`` COM velocity, world [m/s]; ``body_q``
    orientation (Warp's x, y, z, w); ``body_w`` angular velocity, body frame [rad/s]; ``leg_q``,
    ``leg_qd`` spring compression [m] and rate [m/s]; ``contact`` c_t in {0, 1}; ``target`` p* [m];
    ``action_hist`` actor actions, shape (num_envs, 20), oldest first. Output ``obs`` shape
    (num_envs, 37). The noise is counter-based (``seed`` changes every step), so a seed fixes it.
    """
    i = wp.tid()
    q = body_q[i]
    vb = wp.quat_rotate_inv(q, body_v[i])
    wb = body_w[i]
    dp = wp.quat_rotate_inv(q, target[i] - body_p[i])
    for k in range(3):
        obs[i, k] = vb[k]
        obs[i, 3 + k] = wb[k]
        obs[i, 10 + k] = dp[k]
    obs[i, 6] = q[3]
    obs[i, 7] = q[0]
    obs[i, 8] = q[1]
    obs[i, 9] = q[2]
    obs[i, 13] = body_p[i][2]
    obs[i, 14] = contact[i]
    obs[i, 15] = leg_q[i]
    obs[i, 16] = leg_qd[i]
    for k in range(20):
        obs[i, 17 + k] = action_hist[i, k]
    if noise_std > 0.0:
        rng = wp.rand_init(seed, i)
        for k in range(37):
            obs[i, k] = obs[i, k] + noise_std * wp.randn(rng)
