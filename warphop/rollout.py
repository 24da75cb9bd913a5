"""Run a controller in the simulator and record the trajectory (the ``.npz`` format of :mod:`warphop.trajectory`)."""

from __future__ import annotations

import numpy as np
import warp as wp

from warphop.trajectory import Recorder

__all__ = ["run_rollout"]


def run_rollout(sim, controller, duration: float, init_pos=(0.0, 0.0, 1.0), target=(0.0, 0.0, 1.3),
                init_vel=(0.0, 0.0, 0.0), init_quat_wxyz=(1.0, 0.0, 0.0, 0.0), u0: float = 0.0,
                progress=None, plant: bool = True, soc0: float = 1.0) -> dict[str, np.ndarray]:
    """Simulate ``duration`` seconds from one initial condition (broadcast over environments).

    Works with any simulator that has the ``Simulator`` API (fused kernels or the Newton backend).
    With ``plant`` (default) the electrical plant (warphop.power) runs beside the dynamics, driven
    by the delayed target command, and the trajectory gets ``power_plant`` [W],
    ``battery_voltage`` [V], ``soc`` and ``power_est`` (the shipped history-aware estimator on the
    same PWM) [T, N]. Returns the arrays of :mod:`warphop.trajectory`.
    """
    if not np.isfinite(duration) or duration <= 0:
        raise ValueError(f"duration must be a positive number of seconds, got {duration}")
    steps = int(round(duration / sim.dt))
    s0, s1 = sim.state(), sim.state()
    sim.reset(s0, pos=init_pos, vel=init_vel, quat_wxyz=init_quat_wxyz, u0=u0)
    control = sim.control()
    controller.set_target(np.broadcast_to(np.asarray(target, np.float32), (sim.num_envs, 3)).copy())
    controller.reset(sim, s0, control)
    tgt = wp.array(np.broadcast_to(np.asarray(target, np.float32), (sim.num_envs, 3)).copy(), dtype=wp.vec3,
                   device=sim.device)
    rec = Recorder(steps, sim.num_envs, sim.dt, device=sim.device)
    rec.record(0, s0, control.u_target, tgt)
    pl = None
    if plant:
        from warphop.power import PowerPlant

        pl = PowerPlant(sim.asset.path, sim.num_envs, sim.device)
        p0, p1 = pl.state(), pl.state()
        pl.reset(p0, soc=soc0)
        pwm = wp.zeros(sim.num_envs, dtype=wp.vec4, device=sim.device)
        n = sim.num_envs
        pbuf = {k: wp.zeros((steps + 1) * n, dtype=float, device=sim.device) for k in ("power", "voltage", "soc")}

        def rec_plant(t, ps):
            for k in pbuf:
                wp.copy(pbuf[k], getattr(ps, k), dest_offset=t * n, count=n)
        rec_plant(0, p0)
        # the shipped history-aware estimator sees the same PWM the plant does (batched, on device)
        from warphop.power.estimator import BatchedPowerEstimator
        import torch

        est = BatchedPowerEstimator(None, n, dt=sim.dt, device=str(sim.device))
        est.reset(u0=float(np.mean(u0)))
        est_buf = torch.zeros(steps + 1, n, device=est.device)
    for t in range(steps):
        controller.compute(sim, s0, t, control)
        if pl is not None:
            pl.pwm_from_sim(sim.actuation, s0, control, pwm)
            est_buf[t + 1] = est.update(pwm)
        sim.step(s0, s1, control)
        s0, s1 = s1, s0
        rec.record(t + 1, s0, control.u_target, tgt)
        if pl is not None:
            pl.step(p0, p1, pwm, sim.dt)
            p0, p1 = p1, p0
            rec_plant(t + 1, p0)
        if progress is not None:
            progress(t + 1, steps)
    out = rec.arrays()
    if pl is not None:
        shape = (steps + 1, sim.num_envs)
        out["power_plant"] = pbuf["power"].numpy().reshape(shape)
        out["battery_voltage"] = pbuf["voltage"].numpy().reshape(shape)
        out["soc"] = pbuf["soc"].numpy().reshape(shape)
        out["power_est"] = est_buf.cpu().numpy()
    return out
