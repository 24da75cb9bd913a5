"""The actuation distribution of paper §II-C, read from the USD asset.

One frozen :class:`ActuationDistribution` holds the per-episode actuation randomisation and its
nominal (play-protocol) values:

* command delay d [control steps of the asset's ``warphop:controlDt``]: ``warphop:motorDelayRange``
  (uniform integers, inclusive) and ``warphop:motorDelaySteps`` (nominal);
* motor time constant tau_m [s]: ``warphop:motorTimeConstantRange`` (uniform) and
  ``warphop:motorTimeConstant`` (nominal);
* thrust effectiveness eta_F: ``warphop:thrustEffectivenessRange`` (uniform, nominal 1);
* torque effectiveness eta_tau,x/y/z: ``warphop:torqueEffectivenessRange`` (uniform per axis,
  independent, nominal 1).

Training (:class:`warphop.env.HopperEnv`), play and evaluation (:mod:`warphop.rl.evaluate`), the
reward tuner and the APG trainer (:class:`warphop.tuning.closed_loop.ClosedLoop`), the Power Proxy k
(:mod:`warphop.power.proxy`) and the viewer (:mod:`warphop.viewer.live`) all take their numbers
from ``asset.actuation``; editing the asset changes all of them. ``EnvConfig`` may override single
fields explicitly (:meth:`ActuationDistribution.replace`).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

__all__ = ["ActuationDistribution", "ActuationDraw"]


def _decimal32(x: float) -> float:
    """A USD ``float`` read as the decimal written in the file (0.10, not 0.10000000149): the
    shortest decimal that round-trips through float32, when ``x`` is a float32 value."""
    x = float(x)
    f = np.float32(x)
    if not math.isfinite(x) or float(f) != x:
        return x  # a double attribute: keep it as read
    return float(np.format_float_positional(f, unique=True, trim="-"))


@dataclasses.dataclass
class ActuationDraw:
    """Actuation of ``n`` environments: numpy arrays (from :meth:`ActuationDistribution.sample` /
    :meth:`~ActuationDistribution.nominal`) or torch tensors (``sample_torch`` / ``nominal_torch``)."""

    delay: object
    """(n,) integer delay d [asset control steps]."""
    motor_tau: object
    """(n,) float32 tau_m [s]."""
    eff_force: object
    """(n,) float32 eta_F."""
    eff_torque: object
    """(n, 3) float32 eta_tau,x/y/z."""


@dataclasses.dataclass(frozen=True)
class ActuationDistribution:
    """Delay, time-constant and effectiveness distribution of paper §II-C (Table II) and its nominal
    values. Field names match :class:`warphop.env.EnvConfig`'s overrides."""

    delay_range: tuple[int, int]
    """Delay d [asset control steps], uniform integers, inclusive."""
    nominal_delay: int
    """d of the play protocol and of un-randomised evaluation [asset control steps]."""
    motor_tau_range: tuple[float, float]
    """tau_m [s], uniform."""
    nominal_motor_tau: float
    """tau_m of the play protocol [s]."""
    eff_force_range: tuple[float, float]
    """Thrust effectiveness eta_F, uniform (nominal 1)."""
    eff_torque_range: tuple[float, float]
    """Torque effectiveness eta_tau per body axis, uniform and independent (nominal 1)."""
    source: str = dataclasses.field(default="", compare=False)
    """Where the numbers come from: the asset file, plus ``(overridden: ...)`` for explicit overrides."""

    def __post_init__(self):
        lo, hi = self.delay_range
        if int(lo) != lo or int(hi) != hi or lo < 0 or lo > hi:
            raise ValueError(
                f"delay_range must be (low, high) integers with 0 <= low <= high, got {self.delay_range} " f"({self.source})"
            )
        if int(self.nominal_delay) != self.nominal_delay or self.nominal_delay < 0:
            raise ValueError(f"nominal_delay must be a non-negative integer, got {self.nominal_delay} ({self.source})")
        for name in ("motor_tau_range", "eff_force_range", "eff_torque_range"):
            lo, hi = getattr(self, name)
            if not (math.isfinite(lo) and math.isfinite(hi)) or lo <= 0 or lo > hi:
                raise ValueError(f"{name} must be (low, high) with 0 < low <= high, got {(lo, hi)} ({self.source})")
        if not (math.isfinite(self.nominal_motor_tau) and self.nominal_motor_tau > 0):
            raise ValueError(f"nominal_motor_tau must be positive, got {self.nominal_motor_tau} ({self.source})")
        object.__setattr__(self, "delay_range", (int(self.delay_range[0]), int(self.delay_range[1])))
        object.__setattr__(self, "nominal_delay", int(self.nominal_delay))
        for name in ("motor_tau_range", "eff_force_range", "eff_torque_range"):
            object.__setattr__(self, name, tuple(float(c) for c in getattr(self, name)))
        object.__setattr__(self, "nominal_motor_tau", float(self.nominal_motor_tau))

    @classmethod
    def from_asset(cls, asset) -> "ActuationDistribution":
        """The distribution a :class:`~warphop.asset.HopperAsset` carries (``asset.actuation``)."""
        return cls(
            delay_range=tuple(asset.motor_delay_range),
            nominal_delay=asset.motor_delay_steps,
            motor_tau_range=tuple(_decimal32(c) for c in asset.motor_time_constant_range),
            nominal_motor_tau=_decimal32(asset.motor_time_constant),
            eff_force_range=tuple(_decimal32(c) for c in asset.thrust_effectiveness_range),
            eff_torque_range=tuple(_decimal32(c) for c in asset.torque_effectiveness_range),
            source=f"{asset.path}: prim {getattr(asset, 'actuation_prim', '/Hopper')}",
        )

    def replace(self, **overrides) -> "ActuationDistribution":
        """A copy with the non-None ``overrides`` (field name -> value); None keeps the asset's value."""
        given = {k: v for k, v in overrides.items() if v is not None}
        unknown = set(given) - {f.name for f in dataclasses.fields(self)} - {"source"}
        if unknown:
            raise TypeError(f"unknown actuation fields {sorted(unknown)}")
        if not given:
            return self
        given = {k: tuple(v) if isinstance(v, list) else v for k, v in given.items()}
        src = f"{self.source} (overridden: {', '.join(sorted(given))})"
        return dataclasses.replace(self, **given, source=src)

    def as_dict(self) -> dict:
        """The six numbers by field name (no ``source``)."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name != "source"}

    def describe_nominal(self, effectiveness: bool = True) -> str:
        """One line for records and plots: ``delay 3, tau_m 0.125 s, unit effectiveness`` (delay in
        asset control steps) for the shipped asset."""
        return f"delay {self.nominal_delay}, tau_m {self.nominal_motor_tau:g} s" + (
            ", unit effectiveness" if effectiveness else ""
        )

    # -- numpy draws (evaluation, reward tuning, viewer) -----------------------------------------
    def sample(self, rng: np.random.Generator, n: int) -> ActuationDraw:
        """``n`` draws from ``rng`` in the order delay, tau_m, eta_F, eta_tau (n x 3)."""
        lo, hi = self.delay_range
        d = rng.integers(lo, hi + 1, n)
        tau = rng.uniform(*self.motor_tau_range, n).astype(np.float32)
        ef = rng.uniform(*self.eff_force_range, n).astype(np.float32)
        et = rng.uniform(*self.eff_torque_range, (n, 3)).astype(np.float32)
        return ActuationDraw(d, tau, ef, et)

    def nominal(self, n: int) -> ActuationDraw:
        """The nominal actuation of ``n`` environments (unit effectiveness)."""
        return ActuationDraw(
            np.full(n, self.nominal_delay, np.int64),
            np.full(n, self.nominal_motor_tau, np.float32),
            np.ones(n, np.float32),
            np.ones((n, 3), np.float32),
        )

    def draw(self, randomize: bool, rng: np.random.Generator, n: int) -> ActuationDraw:
        """:meth:`sample` when ``randomize`` (consuming ``rng``), else :meth:`nominal`."""
        return self.sample(rng, n) if randomize else self.nominal(n)

    # -- torch draws (the env's seeded generator) ------------------------------------------------
    def sample_torch(self, gen, n: int, device) -> ActuationDraw:
        """``n`` draws from the torch generator ``gen`` (order: delay, tau_m, eta_F, eta_tau)."""
        import torch

        def uniform(lo, hi, shape=()):
            return lo + (hi - lo) * torch.rand((n, *shape), generator=gen, device=device)

        lo, hi = self.delay_range
        d = torch.randint(lo, hi + 1, (n,), generator=gen, device=device)
        return ActuationDraw(
            d, uniform(*self.motor_tau_range), uniform(*self.eff_force_range), uniform(*self.eff_torque_range, (3,))
        )

    def nominal_torch(self, n: int, device) -> ActuationDraw:
        import torch

        return ActuationDraw(
            torch.full((n,), self.nominal_delay, device=device),
            torch.full((n,), self.nominal_motor_tau, device=device),
            torch.ones(n, device=device),
            torch.ones(n, 3, device=device),
        )

    # -- applying a numpy draw to a simulator's per-environment arrays --------------------------
    @staticmethod
    def apply(actuation, draw: ActuationDraw) -> None:
        """Write a numpy ``draw`` of ``actuation.num_envs`` environments into a
        :class:`warphop.sim.Actuation` (delays converted to the simulator's control steps)."""
        actuation.set_motor_delay(actuation.delay_steps(np.asarray(draw.delay)))
        actuation.motor_tau.assign(np.asarray(draw.motor_tau, np.float32))
        actuation.eff_force.assign(np.asarray(draw.eff_force, np.float32))
        actuation.eff_torque.assign(np.asarray(draw.eff_torque, np.float32).reshape(-1, 3))
