"""Electrical plant, power bench and the history-aware power estimator (paper Sec. II-G, Fig. 10).

* :mod:`warphop.power.plant` -- the plant (brushed DC motors + 1S LiPo) on Warp, read from the
  asset's ``/Hopper/Power`` prim: :class:`PowerPlant` for the simulator, :func:`run_pwm_series`
  for time series.
* :mod:`warphop.power.bench` -- the paper's 36-transition bench protocol and the CSV log schema.
* :mod:`warphop.power.features` -- the 49-d input of paper eq. 16.
* :mod:`warphop.power.estimator` -- the MLP, its training and the batched in-env evaluator.
* :mod:`warphop.power.baselines`, :mod:`warphop.power.validate`, :mod:`warphop.power.proxy`.
* :mod:`warphop.power.rollout` -- :class:`~warphop.power.rollout.PlantCoupling`, the plant and the estimator
  beside the dynamics in :func:`warphop.rollout.run_rollout`; ``run_rollout`` with them by default.
* :mod:`warphop.power.cli` -- ``add_power_subcommands(subparsers)`` for ``warphop power ...``.

See docs/power.md.
"""

__all__ = ["PlantSpec", "PlantState", "PowerPlant", "load_plant_spec", "run_pwm_series"]


def __getattr__(name):  # the plant (and Warp) load on first use: `warphop power --help` needs neither
    if name in __all__:
        from warphop.power import plant

        return getattr(plant, name)
    raise AttributeError(f"module 'warphop.power' has no attribute {name!r}")
