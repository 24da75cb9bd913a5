"""Closed-loop PID rollouts with the electrical plant and the tuning loss, optionally on ``wp.Tape``.

Per 5 ms control step, four launches over all environments::

    pid_step      (kernels/pid.py)   estimate + phase logic + cascaded PID -> u_target[t], and the
                                     PWM at the driver during the step, u_target[t - d]
    Simulator.step (kernels/dynamics.py) motor chain + 4 physics substeps
    PowerPlant.step (kernels/plant.py) brushed DC motors + LiPo: P_elec = V I
    loss_track    (kernels/pid_loss.py) energy, apexes, landing errors, failure

then ``loss_final``. The observation noise of every step is drawn before the rollout
(``pid_noise``), outside the tape. With ``requires_grad`` every step writes fresh arrays (one simulator state,
controller memory, plant state and loss memory per step), so Warp's adjoint replays the rollout
exactly and the gradient reaches the per-environment gains array. The relaxed controller
(``RelaxConfig.temperature > 0``) makes the phase logic smooth; the plant is Warp code and
differentiable in the duty (docs/pid.md, "Differentiable rollouts").
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import warp as wp

from warphop.kernels.pid import PIDDebug, PIDMemory, PIDNoise, pid_noise, pid_reset, pid_step
from warphop.kernels.pid_loss import LossMemory, LossWeights, loss_final, loss_reset, loss_track
from warphop.pid.config import GAIN_KEYS, PIDConfig, RelaxConfig
from warphop.pid.controller import gains_array, make_consts, noise_seed
from warphop.sim import Control, SimConfig, Simulator
from warphop.task import TERMINATION

__all__ = ["LossConfig", "PIDClosedLoop", "make_pid_simulator"]


@dataclasses.dataclass
class LossConfig:
    """Weights of the tuning loss L = w_E E_hop + w_apex MSE_apex + w_land MSE_land + w_fail fail."""

    w_energy: float = 1.0
    """Per joule of plant electrical energy per hop (``warphop.task.cycle_energy``: energy between
    the first and the last lowest point of stance over the cycles between them)."""
    w_apex: float = 400.0
    """Per m^2 of mean squared apex-height error over the rollout's hops (5 cm RMSE -> 1, a joule's worth)."""
    w_landing: float = 20.0
    """Per m^2 of mean squared landing error (radial distance of each post-lift-off touchdown
    from the xy target; 10 cm -> 0.2)."""
    w_failure: float = 20.0
    """Added per rollout that terminates (z < 0.05 m or q_x^2 + q_y^2 > 0.5, paper Table III) or
    completes no hop cycle; carries no gradient (the tuner drops such rollouts' gradients)."""

    def validate(self) -> "LossConfig":
        for f in dataclasses.fields(self):
            x = getattr(self, f.name)
            if not np.isfinite(x) or x < 0:
                raise ValueError(f"LossConfig.{f.name} must be a finite number >= 0, got {x}")
        return self


def make_pid_simulator(
    num_envs: int, asset=None, device="cpu", requires_grad: bool = False, control_dt: float = 0.005
) -> Simulator:
    """A fused simulator at the PID's 200 Hz (substep 1.25 ms, as at 100 Hz)."""
    return Simulator(num_envs, asset, SimConfig(control_dt=control_dt, requires_grad=requires_grad), device=device)


class PIDClosedLoop:
    """``steps`` control steps of N hoppers under the PID, plant and loss; differentiable if asked.

    Args:
        sim: a :class:`Simulator` (``make_pid_simulator``); ``requires_grad`` needs one built with
            ``SimConfig(requires_grad=True)``.
        steps: control steps per rollout.
        loss: loss weights. relax: relaxation (None: the exact controller).
        obs_noise_std, seed: the controller's observation noise.
        requires_grad: keep one state per step and allow :meth:`backward`.
    """

    def __init__(
        self,
        sim: Simulator,
        steps: int,
        loss: LossConfig | None = None,
        relax: RelaxConfig | None = None,
        obs_noise_std: float = 0.01,
        seed: int = 0,
        requires_grad: bool = False,
    ):
        from warphop.power import PowerPlant

        if steps < 1:
            raise ValueError(f"steps must be >= 1, got {steps}")
        self.sim = sim
        self.steps = int(steps)
        self.requires_grad = bool(requires_grad)
        self.loss_config = (loss or LossConfig()).validate()
        self.obs_noise_std = float(obs_noise_std)
        self.seed = int(seed)
        self.relax = relax
        n, d, rg = sim.num_envs, sim.device, self.requires_grad
        self.n, self.device = n, d
        # the plant at its 1 ms design substep
        self.plant = PowerPlant(sim.asset.path, n, d, substeps=max(1, int(round(sim.dt / 1.0e-3))))
        K = self.steps + 1 if rg else 2  # forward only: double buffers
        # allocated without gradients; a differentiable rollout gives them views into one arena
        self.states = [sim.state(requires_grad=False) for _ in range(K)]
        self.pstates = [self.plant.state(requires_grad=False) for _ in range(K)]
        self.mem = [wp.zeros(n, dtype=PIDMemory, device=d) for _ in range(K)]
        self.lmem = [wp.zeros(n, dtype=LossMemory, device=d) for _ in range(K)]
        U = self.steps if rg else 1
        self.u = wp.zeros((U, n), dtype=wp.vec4, device=d)
        self.pwm = wp.zeros((U, n), dtype=wp.vec4, device=d)
        self.noise = wp.zeros((self.steps, n), dtype=PIDNoise, device=d)
        self.debug = wp.zeros(n, dtype=PIDDebug, device=d)
        self.target = wp.zeros(n, dtype=wp.vec3, device=d)
        self.loss_env = wp.zeros(n, dtype=float, device=d)
        self.terms = wp.zeros(n, dtype=wp.vec4, device=d)
        self.loss = wp.zeros(1, dtype=float, device=d)
        self.arena = None
        if rg:
            arrays = [getattr(st, f) for st in self.states for f in st.FIELDS]
            arrays += [getattr(ps, f) for ps in self.pstates for f in ps.FIELDS]
            arrays += self.mem + self.lmem + [self.u, self.pwm, self.loss_env, self.loss]
            self.arena = GradArena(arrays, d)
        # row views after the gradients exist (a view takes its gradient from its parent then)
        self.u_rows = [self.u[k] for k in range(U)]
        self.pwm_rows = [self.pwm[k] for k in range(U)]
        self.noise_rows = [self.noise[k] for k in range(self.steps)]
        self.controls = [Control(sim.model, u_target=self.u_rows[k]) for k in range(U)]
        self.tape: wp.Tape | None = None
        self._init = None
        self._init_leg = None
        self.set_gains(PIDConfig())
        self.set_temperature(0.0 if relax is None else relax.temperature)
        self._weights()

    # -- configuration ---------------------------------------------------------------------
    def _weights(self) -> None:
        L = self.loss_config
        W = LossWeights()
        W.energy, W.apex, W.landing, W.failure = L.w_energy, L.w_apex, L.w_landing, L.w_failure
        W.z_fail, W.tilt_fail = TERMINATION.z_min, TERMINATION.tilt_max  # the task's r_term (Table III)
        self.W = W

    def set_temperature(self, temperature: float) -> None:
        """0: the exact controller; > 0: relaxed with the scales of ``relax`` (or the defaults)."""
        r = dataclasses.replace(self.relax or RelaxConfig(), temperature=float(temperature))
        self.C = make_consts(self.sim.asset, self.sim.dt, self.obs_noise_std, r)

    def set_seed(self, seed: int) -> None:
        """Seed of the observation noise (the stream is counter-based on step and environment)."""
        self.seed = int(seed)

    def set_gains(self, configs) -> None:
        """One :class:`PIDConfig` for all environments or one per environment."""
        self.gains = gains_array(configs, self.n, self.device, requires_grad=self.requires_grad)

    def set_batch(
        self,
        init_pos,
        target,
        init_vel=(0.0, 0.0, 0.0),
        init_quat_wxyz=(1.0, 0.0, 0.0, 0.0),
        init_omega=(0.0, 0.0, 0.0),
        init_memory: dict | None = None,
        init_leg=None,
    ) -> None:
        """Initial conditions and commanded targets (broadcast over environments).

        ``init_memory`` overrides fields of the controller's initial memory (``PIDMemory`` field ->
        value, broadcast), e.g. to start a segment in the pulse phase; default: the aerial phase.
        Overridden fields carry no gradient to the gains that would have set them.
        ``init_leg`` = (q_s, qd_s) starts the leg compressed (default uncompressed, at rest).
        """
        self._init = dict(pos=init_pos, vel=init_vel, quat_wxyz=init_quat_wxyz, omega=init_omega)
        self._init_leg = init_leg
        self._init_memory = dict(init_memory or {})
        self.target.assign(np.ascontiguousarray(np.broadcast_to(np.asarray(target, np.float32), (self.n, 3))))

    # -- rollout ---------------------------------------------------------------------------
    def _reset(self) -> None:
        """Initial simulator and plant states (host writes, outside the tape)."""
        if self._init is None:
            raise RuntimeError("call set_batch() before forward()")
        self.sim.reset(self.states[0], u0=0.0, **self._init)
        if self._init_leg is not None:
            for arr, x in zip((self.states[0].leg_q, self.states[0].leg_qd), self._init_leg):
                arr.assign(np.ascontiguousarray(np.broadcast_to(np.asarray(x, np.float32), (self.n,))))
        self.plant.reset(self.pstates[0], soc=1.0)
        if self.obs_noise_std > 0:
            wp.launch(
                pid_noise, dim=(self.steps, self.n), inputs=[noise_seed(self.seed), 0], outputs=[self.noise], device=self.device
            )

    def _reset_memory(self) -> None:
        """Initial controller and loss memory (launches: on the tape, so gains that set the initial
        memory get their gradient)."""
        s0, d, n = self.states[0], self.device, self.n
        wp.launch(
            pid_reset, dim=n, inputs=[self.gains, s0.body_p, s0.body_v, s0.body_w, self.target], outputs=[self.mem[0]], device=d
        )
        if self._init_memory:
            host = self.mem[0].numpy()
            for k, v in self._init_memory.items():
                host[k] = np.broadcast_to(np.asarray(v, np.float32), host[k].shape)
            self.mem[0].assign(host)
        wp.launch(loss_reset, dim=n, inputs=[s0.body_p, s0.contact], outputs=[self.lmem[0]], device=d)

    def _launch_steps(self, extra_loss=None) -> None:
        sim, d, n, dt = self.sim, self.device, self.n, self.sim.dt
        self._reset_memory()
        K = len(self.states)
        for t in range(self.steps):
            a, b = (t, t + 1) if self.requires_grad else (t % K, (t + 1) % K)
            k = t if self.requires_grad else 0
            s_in, s_out = self.states[a], self.states[b]
            wp.launch(
                pid_step,
                dim=n,
                inputs=[
                    self.C,
                    self.gains,
                    self.mem[a],
                    s_in.body_p,
                    s_in.body_v,
                    s_in.body_q,
                    s_in.body_w,
                    self.target,
                    self.noise_rows[t],
                    s_in.motor_hist,
                    sim.model.motor_delay,
                ],
                outputs=[self.mem[b], self.u_rows[k], self.pwm_rows[k], self.debug],
                device=d,
            )
            sim.step(s_in, s_out, self.controls[k])
            self.plant.step(self.pstates[a], self.pstates[b], self.pwm_rows[k], dt)
            wp.launch(
                loss_track,
                dim=n,
                inputs=[dt, self.W, self.lmem[a], s_out.body_p, s_out.body_q, s_out.contact, self.pstates[b].power, self.target],
                outputs=[self.lmem[b]],
                device=d,
            )
        last = self.steps if self.requires_grad else self.steps % K
        wp.launch(
            loss_final,
            dim=n,
            inputs=[self.W, self.lmem[last], self.target],
            outputs=[self.loss_env, self.terms, self.loss],
            device=d,
        )
        self._last = last
        if extra_loss is not None:
            extra_loss(self, self.states[last])

    def forward(self, tape: bool | None = None, extra_loss=None) -> float:
        """Run the rollout (on a fresh tape when differentiable); returns the batch-mean loss.

        ``extra_loss(rollout, final_state)`` may launch kernels that add to ``loss_env`` and
        ``loss`` (gradient checks use a functional of the final state).
        """
        tape = self.requires_grad if tape is None else tape
        if tape and not self.requires_grad:
            raise ValueError("this PIDClosedLoop was built without requires_grad")
        self._reset()
        self.loss.zero_()
        if tape:
            self.tape = wp.Tape()
            with self.tape:
                self._launch_steps(extra_loss)
        else:
            self.tape = None
            self._launch_steps(extra_loss)
        return float(self.loss.numpy()[0])

    def backward(self) -> None:
        """Gradient of the batch-mean loss into ``gains.grad`` (per environment).

        Every gradient of the rollout is zeroed first (one memset of the arena: ``wp.Tape.zero``
        only clears gradients handed to the tape, so adjoints would accumulate across calls).
        """
        if self.tape is None:
            raise RuntimeError("call forward(tape=True) before backward()")
        self.arena.zero()
        self.gains.grad.zero_()
        for a in (
            self.sim.model.leg_ke,
            self.sim.model.leg_kd,
            self.sim.model.motor_tau,
            self.sim.model.eff_force,
            self.sim.model.eff_torque,
        ):
            if a.grad is not None:
                a.grad.zero_()
        self.tape.backward(loss=self.loss)

    def gains_grad(self) -> np.ndarray:
        """Per-environment gradient of the batch-mean loss, structured array with fields GAIN_KEYS."""
        return self.gains.grad.numpy()

    def forward_backward(self) -> dict:
        """One gradient with wall times (synchronised)."""
        wp.synchronize_device(self.device)
        t0 = time.perf_counter()
        loss = self.forward(tape=True)
        t1 = time.perf_counter()
        self.backward()
        wp.synchronize_device(self.device)
        t2 = time.perf_counter()
        return {"loss": loss, "forward_s": t1 - t0, "backward_s": t2 - t1}

    # -- results ---------------------------------------------------------------------------
    def results(self) -> dict[str, np.ndarray]:
        """Per-environment results of the last rollout (host arrays, shape (N,)).

        ``loss`` and its terms ``energy_per_hop`` [J] (plant energy between the first and last
        lowest point of stance over the cycles between them; 0 with fewer than two completed
        stances), ``apex_mse``
        [m^2], ``landing_mse`` [m^2], ``failed``; ``apex_mae`` [m], ``landing_mean`` [m] (mean
        radial error over the hops), ``hops``, ``touchdowns``, ``energy`` [J] and ``mean_power`` [W]
        over the whole rollout.
        """
        m = self.lmem[self._last].numpy()
        terms = self.terms.numpy()
        n = np.maximum(m["n_hops"], 1.0)
        dur = self.steps * self.sim.dt
        return {
            "loss": self.loss_env.numpy().astype(np.float64),
            "energy_per_hop": terms[:, 0].astype(np.float64),
            "apex_mse": terms[:, 1].astype(np.float64),
            "landing_mse": terms[:, 2].astype(np.float64),
            "failed": terms[:, 3] > 0.5,
            "apex_mae": np.where(m["n_hops"] > 0, m["apex_abs"] / n, np.nan).astype(np.float64),
            "landing_mean": np.where(m["n_hops"] > 0, m["land_abs"] / n, np.nan).astype(np.float64),
            "hops": m["n_hops"].astype(np.int64),
            "touchdowns": m["n_td"].astype(np.int64),
            "energy": m["energy"].astype(np.float64),
            "mean_power": (m["energy"] / dur).astype(np.float64),
        }


class GradArena:
    """One zero-initialised buffer holding the gradients of many arrays (attached as views), so a
    rollout's thousands of per-step gradients are cleared with one memset."""

    ALIGN = 64

    def __init__(self, arrays, device):
        offsets, total = [], 0
        for a in arrays:
            if not a.is_contiguous:
                raise ValueError("GradArena needs contiguous arrays")
            offsets.append(total)
            nbytes = a.size * wp.types.type_size_in_bytes(a.dtype)
            total += (nbytes + self.ALIGN - 1) // self.ALIGN * self.ALIGN
        self.buffer = wp.zeros(max(total, 1), dtype=wp.uint8, device=device)
        for a, off in zip(arrays, offsets):
            a.grad = wp.array(ptr=self.buffer.ptr + off, dtype=a.dtype, shape=a.shape, device=device)
        self.nbytes = total

    def zero(self) -> None:
        self.buffer.zero_()


def gains_grad_sum(grad: np.ndarray, keys=GAIN_KEYS, mask: np.ndarray | None = None) -> dict[str, float]:
    """Sum a per-environment gains gradient over (masked) environments: the gradient with respect
    to gains shared by the batch."""
    sel = slice(None) if mask is None else np.asarray(mask, bool)
    return {k: float(np.sum(grad[k][sel], dtype=np.float64)) for k in keys}
