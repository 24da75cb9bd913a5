"""Differentiable rollouts: K control steps on ``wp.Tape`` with one state per step.

Every step writes a fresh :class:`State` (no buffer is overwritten), so Warp's adjoint replays the
rollout exactly. Gradients flow to the command sequence ``u_seq`` (shape (K, N) of vec4), to the
initial state and to the model's per-environment arrays (``leg_ke``, ``leg_kd``, ``motor_tau``,
``eff_force``, ``eff_torque``).

Contact events (docs/dynamics.md): the contact impulse is a continuous, piecewise-smooth function
of the state (speculative contact: the impulse grows from zero as the foot's predicted position
crosses the ground), so the discrete rollout map is continuous and its gradient exists almost
everywhere. Within one contact mode the gradient matches finite differences; across a change of
the active set (touchdown or lift-off moving to another substep) it is the one-sided derivative of
the discrete map, which omits the event-time sensitivity of the continuous-time system.
"""

from __future__ import annotations

import time

import numpy as np
import warp as wp

from warphop.kernels.diff_loss import loss_height, loss_position
from warphop.sim import Control, Simulator

__all__ = ["DiffRollout", "loss_height", "loss_position"]


class DiffRollout:
    """K taped control steps of a :class:`Simulator` built with ``SimConfig(requires_grad=True)``."""

    def __init__(self, sim: Simulator, steps: int, rotors_on: bool = True):
        if not sim.config.requires_grad:
            raise ValueError("DiffRollout needs a Simulator built with SimConfig(requires_grad=True)")
        self.sim = sim
        self.steps = int(steps)
        n = sim.num_envs
        self.states = [sim.state(requires_grad=True) for _ in range(self.steps + 1)]
        self.u_seq = wp.zeros((self.steps, n), dtype=wp.vec4, device=sim.device, requires_grad=True)
        self.controls = [Control(sim.model, u_target=self.u_seq[t]) for t in range(self.steps)]
        for c in self.controls:
            c.rotors_on = rotors_on
        self.loss = wp.zeros(1, dtype=float, device=sim.device, requires_grad=True)
        self.tape: wp.Tape | None = None

    def reset(self, **kwargs) -> None:
        """Initial state (``Simulator.reset`` arguments)."""
        self.sim.reset(self.states[0], **kwargs)

    def set_commands(self, u: np.ndarray) -> None:
        """Command sequence, shape (K, N, 4), values in [0, 1]."""
        self.u_seq.assign(np.asarray(u, np.float32).reshape(self.steps, self.sim.num_envs, 4))

    def forward(self, loss_fn=None) -> float:
        """Run the rollout on a fresh tape; ``loss_fn(rollout)`` launches loss kernels into ``self.loss``."""
        self.loss.zero_()
        self.tape = wp.Tape()
        with self.tape:
            for t in range(self.steps):
                self.sim.step(self.states[t], self.states[t + 1], self.controls[t])
            if loss_fn is None:
                wp.launch(
                    loss_height,
                    dim=self.sim.num_envs,
                    inputs=[self.states[-1].body_p, 1.0],
                    outputs=[self.loss],
                    device=self.sim.device,
                )
            else:
                loss_fn(self)
        return float(self.loss.numpy()[0])

    def backward(self) -> None:
        if self.tape is None:
            raise RuntimeError("call forward() before backward()")
        self.zero_grad()
        self.tape.backward(loss=self.loss)

    def zero_grad(self) -> None:
        if self.tape is not None:
            self.tape.zero()
        m = self.sim.model
        # wp.Tape.zero() clears the gradients of arrays the tape recorded as kernel inputs, not of
        # every per-step State array, so a second backward() would add onto the first without this
        arrays = [m.leg_ke, m.leg_kd, m.motor_tau, m.eff_force, m.eff_torque, self.u_seq]
        arrays += [getattr(s, f) for s in self.states for f in s.FIELDS]
        arrays += [c.u_target for c in self.controls]
        for a in arrays:
            if a.grad is not None:
                a.grad.zero_()

    def forward_backward(self, loss_fn=None) -> dict:
        """Forward and backward pass with wall times; returns loss and timings."""
        wp.synchronize_device(self.sim.device)
        t0 = time.perf_counter()
        loss = self.forward(loss_fn)
        wp.synchronize_device(self.sim.device)
        t1 = time.perf_counter()
        self.backward()
        wp.synchronize_device(self.sim.device)
        t2 = time.perf_counter()
        return {"loss": loss, "forward_s": t1 - t0, "backward_s": t2 - t1}

    def trajectory(self, key: str = "body_p") -> np.ndarray:
        """One state array over the rollout, shape (K + 1, N, ...)."""
        return np.stack([getattr(s, key).numpy() for s in self.states])
