"""The exact PID controller for rollouts: ``--controller pid`` and ``--controller pid:GAINS.json``.

:class:`PIDController` implements :class:`warphop.controllers.Controller`: one launch of
``kernels/pid.py:pid_step`` per 5 ms control step computes ``u_target`` for every environment on
the device (no host copies in the loop). It declares ``control_dt = 0.005`` so simulators built
for it (``warphop simulate``, ``warphop evaluate``) step at the paper's 200 Hz.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from warphop.controllers import Controller
from warphop.kernels.pid import PIDConsts, PIDDebug, PIDGains, PIDMemory, PIDNoise, pid_noise, pid_reset, pid_step
from warphop.pid.config import GAIN_KEYS, PIDConfig, RelaxConfig, load_gains

__all__ = ["PIDController", "controller_from_spec", "make_consts", "gains_array", "noise_seed", "CONTROL_DT", "PWM_MAX"]

CONTROL_DT = 0.005
"""The paper's PID runs at 200 Hz [s]."""
PWM_MAX = 1000.0
"""Raw PWM full scale [counts] (paper: u = PWM / 1000, clipped to [0, 1000])."""


def mixer_signs(asset) -> tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]]:
    """Per-motor signs of positive roll, pitch and yaw torque from the asset's rotors.

    tau_x = sum y_i F_i, tau_y = -sum x_i F_i, tau_z = -sum spin_i K u_i^2 (paper eq. 8 with the
    asset's geometry), so raising motor i adds roll sign(y_i), pitch -sign(x_i), yaw -spin_i.
    """
    roll = tuple(float(np.sign(r.position[1])) for r in asset.rotors)
    pitch = tuple(float(-np.sign(r.position[0])) for r in asset.rotors)
    yaw = tuple(float(-np.sign(r.spin)) for r in asset.rotors)
    return roll, pitch, yaw


def make_consts(
    asset, dt: float, noise_std: float = 0.01, relax: RelaxConfig | None = None, pwm_max: float = PWM_MAX
) -> PIDConsts:
    """The controller's non-tuned constants; ``relax`` None gives the exact controller."""
    if not np.isfinite(noise_std) or noise_std < 0:
        raise ValueError(f"PID observation noise std must be >= 0, got {noise_std}")
    C = PIDConsts()
    C.dt = float(dt)
    C.g = float(asset.g)
    C.pwm_max = float(pwm_max)
    roll, pitch, yaw = mixer_signs(asset)
    C.mix_roll, C.mix_pitch, C.mix_yaw = wp.vec4(*roll), wp.vec4(*pitch), wp.vec4(*yaw)
    C.noise_std = float(noise_std)
    r = (relax or RelaxConfig(temperature=0.0)).validate()
    C.temperature = float(r.temperature)
    C.scale_z, C.scale_v, C.scale_t = float(r.scale_z), float(r.scale_v), float(r.scale_t)
    return C


def noise_seed(seed: int) -> int:
    """The 31-bit seed of the counter-based noise stream."""
    return int(seed) & 0x7FFFFFFF


def gains_array(configs, num_envs: int, device, requires_grad: bool = False) -> wp.array:
    """(num_envs,) array of :class:`PIDGains`: one config broadcast, or one config per environment."""
    if isinstance(configs, PIDConfig):
        configs = [configs] * num_envs
    if len(configs) != num_envs:
        raise ValueError(f"need 1 or {num_envs} PID configs, got {len(configs)}")
    arr = wp.zeros(num_envs, dtype=PIDGains, device=device, requires_grad=requires_grad)
    host = arr.numpy()
    for k in GAIN_KEYS:
        host[k] = np.asarray([getattr(c, k) for c in configs], np.float32)
    arr.assign(host)
    return arr


class PIDController(Controller):
    """The paper's phase-scheduled cascaded PID (exact switches), vectorised over environments.

    Args:
        config: gains (default: the paper's).
        obs_noise_std: std of the Gaussian noise on every estimated quantity (as the policy's
            observation noise), SI units; 0 for truth.
        seed: noise seed (with the step and environment index it fixes the noise of a rollout).
        name: shown in trajectory metadata.

    After a rollout, ``debug`` (a ``PIDDebug`` array) holds the last step's phase weights, time to
    contact, landing-feedback targets and motor corrections.
    """

    control_dt = CONTROL_DT

    def __init__(self, config: PIDConfig | None = None, obs_noise_std: float = 0.01, seed: int = 0, name: str = "pid"):
        self.config = (config or PIDConfig()).validate()
        self.obs_noise_std = float(obs_noise_std)
        self.seed = int(seed)
        self.name = name
        self._n = None

    def reset(self, sim, state, control) -> None:
        super().reset(sim, state, control)
        n, d = sim.num_envs, sim.device
        self.consts = make_consts(sim.asset, sim.dt, self.obs_noise_std)
        self.gains = gains_array(self.config, n, d)
        self.mem = [wp.zeros(n, dtype=PIDMemory, device=d), wp.zeros(n, dtype=PIDMemory, device=d)]
        self.debug = wp.zeros(n, dtype=PIDDebug, device=d)
        self.noise = wp.zeros((1, n), dtype=PIDNoise, device=d)
        self.pwm = wp.zeros(n, dtype=wp.vec4, device=d)
        tgt = self.target if self.target is not None else np.tile(np.array([0.0, 0.0, 1.2], np.float32), (n, 1))
        tgt = np.broadcast_to(np.asarray(tgt, np.float32), (n, 3))
        self.target_dev = wp.array(np.ascontiguousarray(tgt), dtype=wp.vec3, device=d)
        wp.launch(
            pid_reset,
            dim=n,
            inputs=[self.gains, state.body_p, state.body_v, state.body_w, self.target_dev],
            outputs=[self.mem[0]],
            device=d,
        )
        control.u_target.zero_()

    def compute(self, sim, state, t, control) -> None:
        m_in, m_out = self.mem
        if self.obs_noise_std > 0:
            wp.launch(
                pid_noise, dim=(1, sim.num_envs), inputs=[noise_seed(self.seed), int(t)], outputs=[self.noise], device=sim.device
            )
        wp.launch(
            pid_step,
            dim=sim.num_envs,
            inputs=[
                self.consts,
                self.gains,
                m_in,
                state.body_p,
                state.body_v,
                state.body_q,
                state.body_w,
                self.target_dev,
                self.noise[0],
                state.motor_hist,
                sim.actuation.motor_delay,
            ],
            outputs=[m_out, control.u_target, self.pwm, self.debug],
            device=sim.device,
        )
        self.mem = [m_out, m_in]

    def memory(self) -> np.ndarray:
        """Host copy of the controller memory (structured array, one record per environment)."""
        return self.mem[0].numpy()


def controller_from_spec(rest: str) -> PIDController:
    """``--controller pid`` (paper gains) or ``pid:GAINS.json`` (a gains file, e.g. assets/pid_tuned.json)."""
    rest = rest.strip()
    if not rest:
        return PIDController(PIDConfig(), name="pid")
    return PIDController(load_gains(rest), name=f"pid:{rest}")
