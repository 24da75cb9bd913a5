"""The 37-d observation layout of the paper's §II-D, shared by the env, the policy files and the
deployment stack.

``OBS_LAYOUT`` names each slice; :func:`observe` fills an (N, 37) array from any state source
(simulator truth in the env, estimates in ``--estimated`` runs) with one kernel launch.
"""

from __future__ import annotations

import warp as wp

from warphop.kernels.observation import HISTORY, OBS_DIM, compose_observation

__all__ = ["OBS_DIM", "HISTORY", "OBS_LAYOUT", "observe"]

OBS_LAYOUT: dict[str, tuple[int, int, str]] = {
    "lin_vel_b": (0, 3, "body-frame COM velocity R^T v [m/s]"),
    "ang_vel_b": (3, 6, "body-frame angular velocity [rad/s]"),
    "quat_wxyz": (6, 10, "orientation, scalar first (w, x, y, z)"),
    "target_rel_b": (10, 13, "body-frame target-relative position R^T (p* - p) [m]"),
    "z": (13, 14, "COM height [m]"),
    "contact": (14, 15, "c_t = 1[q_s > 0.002 m] (truth) or 1[z < 0.295 m] (deployment)"),
    "q_s": (15, 16, "spring compression [m]"),
    "qd_s": (16, 17, "spring compression rate [m/s]"),
    "action_hist": (17, 37, "actor actions a_{t-5}, ..., a_{t-1} (4 each, oldest first) in [-1, 1]"),
}
"""name -> (start, stop, meaning); the slices tile 0..37."""


def observe(body_p, body_v, body_q, body_w, leg_q, leg_qd, contact, target, action_hist, out,
            noise_std: float = 0.0, seed: int = 0) -> wp.array:
    """Fill ``out`` (N, 37) float32; see :func:`warphop.kernels.observation.compose_observation`.

    ``action_hist`` is a (N, 20) float32 Warp array (or a torch tensor viewed with
    ``wp.from_torch``). Returns ``out``.
    """
    wp.launch(compose_observation, dim=out.shape[0],
              inputs=[body_p, body_v, body_q, body_w, leg_q, leg_qd, contact, target, action_hist,
                      float(noise_std), int(seed)],
              outputs=[out], device=out.device)
    return out
