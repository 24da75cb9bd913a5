"""The paper's phase-scheduled cascaded PID baseline (§III-A), differentiable rollouts of it, and
gradient-based tuning of its gains (docs/pid.md).

* :mod:`warphop.pid.config` -- :class:`PIDConfig` (every gain and threshold, the paper's values as
  defaults), :class:`RelaxConfig`, gains files (``--controller pid:FILE``), :class:`TuneConfig`.
* :mod:`warphop.pid.controller` -- :class:`PIDController` (the exact controller, 200 Hz, one Warp
  launch per step for all environments) and ``controller_from_spec`` for ``--controller pid``.
* :mod:`warphop.pid.diff` -- closed-loop rollouts of the relaxed controller on ``wp.Tape`` with the
  electrical plant and the tuning loss.
* :mod:`warphop.pid.tune` -- ``warphop pid-tune``: Adam on the gains, evaluation, benchmark.
* :mod:`warphop.pid.cli` -- ``warphop pid-tune`` (generated from :class:`~warphop.pid.config.TuneConfig`).
"""

from warphop.pid.config import PIDConfig, RelaxConfig, load_gains, save_gains

__all__ = ["PIDConfig", "RelaxConfig", "load_gains", "save_gains"]
