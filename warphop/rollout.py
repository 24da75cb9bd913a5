"""Run a controller in the simulator and record the trajectory (SPEC section 9)."""

from __future__ import annotations

import numpy as np
import warp as wp

from warphop.trajectory import Recorder

__all__ = ["run_rollout"]


def run_rollout(sim, controller, duration: float, init_pos=(0.0, 0.0, 1.0), target=(0.0, 0.0, 1.3),
                init_vel=(0.0, 0.0, 0.0), init_quat_wxyz=(1.0, 0.0, 0.0, 0.0), u0: float = 0.0,
                progress=None) -> dict[str, np.ndarray]:
    """Simulate ``duration`` seconds from one initial condition (broadcast over environments).

    Works with any simulator that has the ``Simulator`` API (fused kernels or the Newton backend).
    Returns the trajectory arrays of :mod:`warphop.trajectory`.
    """
    if not np.isfinite(duration) or duration <= 0:
        raise ValueError(f"duration must be a positive number of seconds, got {duration}")
    steps = int(round(duration / sim.dt))
    s0, s1 = sim.state(), sim.state()
    sim.reset(s0, pos=init_pos, vel=init_vel, quat_wxyz=init_quat_wxyz, u0=u0)
    control = sim.control()
    controller.reset(sim, s0, control)
    tgt = wp.array(np.broadcast_to(np.asarray(target, np.float32), (sim.num_envs, 3)).copy(), dtype=wp.vec3,
                   device=sim.device)
    rec = Recorder(steps, sim.num_envs, sim.dt, device=sim.device)
    rec.record(0, s0, control.u_target, tgt)
    for t in range(steps):
        controller.compute(sim, s0, t, control)
        sim.step(s0, s1, control)
        s0, s1 = s1, s0
        rec.record(t + 1, s0, control.u_target, tgt)
        if progress is not None:
            progress(t + 1, steps)
    return rec.arrays()
