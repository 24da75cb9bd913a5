"""The 37-d observation layout of the paper's §II-D, shared by the env, the policy files and the
deployment stack.

``OBS_LAYOUT`` (the task's, ``warphop.task``) names each slice; :func:`observe` fills an (N, 37) array from any state source
(simulator truth in the env, estimates in ``--estimated`` runs) with one kernel launch.
"""

from __future__ import annotations

import warp as wp

from warphop.kernels.observation import HISTORY, OBS_DIM, compose_observation
from warphop.task import OBS_LAYOUT

__all__ = ["OBS_DIM", "HISTORY", "OBS_LAYOUT", "observe", "privileged_layout"]

# the layout is the task's (warphop.task.OBS_LAYOUT, paper §II-D): name -> (start, stop, meaning)


def privileged_layout(history_len: int) -> dict[str, tuple[int, int, str]]:
    """Layout of the critic-only ``"privileged"`` observation group of :class:`~warphop.env.HopperEnv`:
    name -> (start, stop, meaning). Noise-free state, actuator state and the episode's randomised
    actuation; ``history_len`` is the simulator's command-history length (its largest delay).
    The actor and the exported policies never see it."""
    parts = [
        ("target_rel_w", 3, "p - p* in the world frame, noise-free [m]"),
        ("lin_vel_w", 3, "COM velocity, world frame [m/s]"),
        ("quat_xyzw", 4, "orientation (x, y, z, w)"),
        ("ang_vel_b", 3, "body angular velocity [rad/s]"),
        ("spring", 2, "compression q_s [m] and its rate [m/s]"),
        ("contact", 1, "c_t = 1[q_s > 0.002 m]"),
        ("energy_error", 1, "g max(z, 0) + v_z^2 / 2 - g z* [m^2/s^2] (eq. 10-11)"),
        ("target_z", 1, "commanded apex z* [m]"),
        ("motor_u", 4, "realized motor commands u_t in [0, 1]"),
        ("pending", 4 * history_len, "past targets u_target[t-1-j], j = 0..H-1, not yet or just applied"),
        ("rotor_thrust", 4, "rotor thrusts of the last step [N]"),
        ("motor_tau", 1, "motor time constant tau_m of the episode [s]"),
        ("motor_delay", 1, "command delay d of the episode [control steps]"),
        ("eta_force", 1, "thrust effectiveness eta_F"),
        ("eta_torque", 3, "torque effectiveness eta_tau,x/y/z"),
        ("power_hat", 1, "estimated electrical power P_hat of the last step [W]"),
    ]
    out, k = {}, 0
    for name, n, meaning in parts:
        out[name] = (k, k + n, meaning)
        k += n
    return out


def observe(
    body_p, body_v, body_q, body_w, leg_q, leg_qd, contact, target, action_hist, out, noise_std: float = 0.0, seed: int = 0
) -> wp.array:
    """Fill ``out`` (N, 37) float32; see :func:`warphop.kernels.observation.compose_observation`.

    ``action_hist`` is a (N, 20) float32 Warp array (or a torch tensor viewed with
    ``wp.from_torch``). Returns ``out``.
    """
    wp.launch(
        compose_observation,
        dim=out.shape[0],
        inputs=[body_p, body_v, body_q, body_w, leg_q, leg_qd, contact, target, action_hist, float(noise_std), int(seed)],
        outputs=[out],
        device=out.device,
    )
    return out
