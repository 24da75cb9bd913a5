"""The electrical plant beside the dynamics in a recorded rollout (``warphop simulate``, play and
evaluation, the experiments).

:class:`PlantCoupling` is the :class:`warphop.rollout.CoupledModel` of the plant: the plant
(:class:`~warphop.power.plant.PowerPlant`) is driven by the duty at the motor driver (the delayed
target command, ``PowerPlant.pwm_from_sim``), and the shipped history-aware estimator
(:class:`~warphop.power.estimator.BatchedPowerEstimator`) sees the same PWM. :func:`run_rollout` is
:func:`warphop.rollout.run_rollout` with this coupling by default.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from warphop import rollout as _core
from warphop.power.plant import PowerPlant

__all__ = ["PlantCoupling", "run_rollout"]


class PlantCoupling:
    """The plant and the power estimator beside the dynamics; its :meth:`arrays` are, each
    (steps + 1, N): ``power_plant`` [W], ``battery_voltage`` [V], ``soc`` (state of charge, from
    ``soc0``) and ``power_est`` [W] (the estimator's P_hat; row 0 is zero)."""

    def __init__(self, soc0: float = 1.0):
        self.soc0 = float(soc0)

    def start(self, sim, state, control, steps: int, u0) -> None:
        import torch

        from warphop.power.estimator import BatchedPowerEstimator

        n = sim.num_envs
        self._n, self._shape = n, (steps + 1, n)
        self.plant = PowerPlant(sim.asset.path, n, sim.device)
        self._p0, self._p1 = self.plant.state(), self.plant.state()
        self.plant.reset(self._p0, soc=self.soc0)
        self._pwm = wp.zeros(n, dtype=wp.vec4, device=sim.device)
        self._buf = {k: wp.zeros((steps + 1) * n, dtype=float, device=sim.device) for k in ("power", "voltage", "soc")}
        self._record(0)
        self.estimator = BatchedPowerEstimator(None, n, dt=sim.dt, device=str(sim.device))
        self.estimator.reset(u0=float(np.mean(u0)))
        self._est = torch.zeros(steps + 1, n, device=self.estimator.device)

    def _record(self, t: int) -> None:
        for k, buf in self._buf.items():
            wp.copy(buf, getattr(self._p0, k), dest_offset=t * self._n, count=self._n)

    def before_step(self, sim, state, control, t: int) -> None:
        self.plant.pwm_from_sim(sim.actuation, state, control, self._pwm)
        self._est[t + 1] = self.estimator.update(self._pwm)

    def after_step(self, sim, state, t: int) -> None:
        self.plant.step(self._p0, self._p1, self._pwm, sim.dt)
        self._p0, self._p1 = self._p1, self._p0
        self._record(t + 1)

    def arrays(self) -> dict[str, np.ndarray]:
        return {
            "power_plant": self._buf["power"].numpy().reshape(self._shape),
            "battery_voltage": self._buf["voltage"].numpy().reshape(self._shape),
            "soc": self._buf["soc"].numpy().reshape(self._shape),
            "power_est": self._est.cpu().numpy(),
        }


def run_rollout(sim, controller, duration: float, plant: bool = True, soc0: float = 1.0, **kwargs) -> dict[str, np.ndarray]:
    """:func:`warphop.rollout.run_rollout` (``kwargs``: its initial conditions, target, ``u0``,
    ``progress``) with the electrical plant beside the dynamics (``plant``, default) from state of
    charge ``soc0``; ``plant=False`` records the dynamics alone."""
    return _core.run_rollout(sim, controller, duration, plant=PlantCoupling(soc0) if plant else None, **kwargs)
