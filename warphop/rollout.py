"""Run a controller in the simulator and record the trajectory (the ``.npz`` format of :mod:`warphop.trajectory`).

:func:`run_rollout` steps the dynamics alone; a model that runs beside them (the electrical plant
of :mod:`warphop.power`, through :class:`warphop.power.rollout.PlantCoupling`) comes in as a
:class:`CoupledModel`, so this module needs no feature package. ``warphop.power.rollout.run_rollout``
is this function with the plant beside the dynamics by default.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
import warp as wp

from warphop.trajectory import Recorder

__all__ = ["CoupledModel", "run_rollout"]


class CoupledModel(Protocol):
    """A model that :func:`run_rollout` steps beside the dynamics, one call per phase of a control
    step, and whose own recordings join the trajectory."""

    def start(self, sim, state, control, steps: int, u0) -> None:
        """Before the first step: ``state`` is the reset state, ``steps`` the rollout's length, ``u0``
        the initial command (scalar or (N,))."""

    def before_step(self, sim, state, control, t: int) -> None:
        """Step ``t``, after the controller wrote ``control`` and before the simulator steps from
        ``state``."""

    def after_step(self, sim, state, t: int) -> None:
        """Step ``t``, after the simulator stepped: ``state`` is the state at ``t + 1``."""

    def arrays(self) -> dict[str, np.ndarray]:
        """The model's recordings, each (steps + 1, N, ...), added to the trajectory's arrays."""


def run_rollout(
    sim,
    controller,
    duration: float,
    init_pos=(0.0, 0.0, 1.0),
    target=(0.0, 0.0, 1.3),
    init_vel=(0.0, 0.0, 0.0),
    init_quat_wxyz=(1.0, 0.0, 0.0, 0.0),
    u0: float = 0.0,
    progress=None,
    plant: CoupledModel | None = None,
) -> dict[str, np.ndarray]:
    """Simulate ``duration`` seconds from one initial condition (broadcast over environments).

    Works with any simulator that has the ``Simulator`` API (fused kernels or the Newton backend).
    ``plant`` is a :class:`CoupledModel` stepped beside the dynamics (e.g.
    ``warphop.power.rollout.PlantCoupling()``, which adds ``power_plant`` [W], ``battery_voltage``
    [V], ``soc`` and ``power_est``), None or False for the dynamics alone. Returns the arrays of
    :mod:`warphop.trajectory`, plus the coupled model's.
    """
    if not np.isfinite(duration) or duration <= 0:
        raise ValueError(f"duration must be a positive number of seconds, got {duration}")
    if plant is True:
        raise TypeError(
            "plant must be a CoupledModel (e.g. warphop.power.rollout.PlantCoupling()) or None; "
            "warphop.power.rollout.run_rollout runs the electrical plant by default"
        )
    coupled = plant or None
    steps = int(round(duration / sim.dt))
    s0, s1 = sim.state(), sim.state()
    sim.reset(s0, pos=init_pos, vel=init_vel, quat_wxyz=init_quat_wxyz, u0=u0)
    control = sim.control()
    controller.set_target(np.broadcast_to(np.asarray(target, np.float32), (sim.num_envs, 3)).copy())
    controller.reset(sim, s0, control)
    tgt = wp.array(np.broadcast_to(np.asarray(target, np.float32), (sim.num_envs, 3)).copy(), dtype=wp.vec3, device=sim.device)
    rec = Recorder(steps, sim.num_envs, sim.dt, device=sim.device)
    rec.record(0, s0, control.u_target, tgt)
    if coupled is not None:
        coupled.start(sim, s0, control, steps, u0)
    for t in range(steps):
        controller.compute(sim, s0, t, control)
        if coupled is not None:
            coupled.before_step(sim, s0, control, t)
        sim.step(s0, s1, control)
        s0, s1 = s1, s0
        rec.record(t + 1, s0, control.u_target, tgt)
        if coupled is not None:
            coupled.after_step(sim, s0, t)
        if progress is not None:
            progress(t + 1, steps)
    out = rec.arrays()
    if coupled is not None:
        out.update(coupled.arrays())
    return out
