"""Settings of ``warphop min-energy-hop`` (:class:`MinEnergyConfig`; the optimiser is
warphop.tuning.min_energy). Imports neither torch nor Warp: the command's --help is generated here.
"""

from __future__ import annotations

import dataclasses
import math

__all__ = ["MinEnergyConfig", "MAX_APEX"]

MAX_APEX = 3.0
"""Highest commanded apex accepted [m]."""


@dataclasses.dataclass
class MinEnergyConfig:
    """Settings of one ``min-energy-hop`` run (every field a flag of the command; ``FLAGS`` names the
    flags that differ from the field names)."""

    height: float = 1.2
    """Commanded apex height z* [m] (COM). Must lie above the touchdown height (the foot's offset
    below the COM, 0.295 m) and at most ``MAX_APEX``."""
    heights: tuple[float, ...] | None = None
    """Several commanded apexes [m], each optimised on its own (overrides ``height``)."""
    hops: int = 2
    """Measured hop cycles: energy and power are taken from apex ``lead_in`` to apex ``lead_in + hops``."""
    lead_in: int = 1
    """Hop cycles before the measured window. They carry the transient from the motors-off start."""
    iters: int = 1000
    """Adam iterations."""
    starts: int = 8
    """Starting sequences optimised side by side, one simulator environment each (start 0: the
    reference pulse). On the CPU, 8 cost about as much per iteration as 4."""
    lr: float = 0.1
    """Adam step on the command logits theta (u = sigmoid(theta)) at the first iteration."""
    lr_final: float = 0.1
    """The step decays along a cosine to ``lr * lr_final`` at the last iteration (late iterates settle)."""
    rho: float = 2000.0
    """Augmented-Lagrangian penalty [J per squared residual]. Apex residuals are in metres, the
    periodicity residuals are dimensionless (realized command; rotor speed over its full-duty
    steady state)."""
    al_every: int = 25
    """Multiplier update lambda += rho c every this many iterations (0: pure penalty)."""
    apex_tol: float = 0.01
    """Feasible: every apex within this distance of z* [m]."""
    periodic_tol: float = 0.02
    """Feasible: both periodicity residuals at most this (dimensionless)."""
    margin_s: float = 0.3
    """Horizon beyond the last needed apex of the starts [s]."""
    ref_trigger_z: float = 0.35
    """Reference pulse: it fires when the falling body's COM drops below this height [m]."""
    ref_u: float = 0.9
    """Reference pulse amplitude (collective u in [0, 1])."""
    start_trigger_z: tuple[float, float] = (0.30, 0.40)
    """Range of the random starts' trigger heights [m]."""
    start_u: tuple[float, float] = (0.8, 1.0)
    """Range of the random starts' pulse amplitudes."""
    u_floor: float = 1e-3
    """Initial commands are clipped to [u_floor, 1 - u_floor], so that their logits are finite."""
    log_every: int = 25
    """Progress line every this many iterations."""
    seed: int = 0
    """Seeds the random starts. On CPU the same seed gives the same result, bit for bit."""
    device: str = "cpu"
    """Warp device."""
    asset: str | None = None
    """USD file of the robot (None: the shipped asset)."""

    FLAGS = {
        "height": "--height",
        "heights": "--heights",
        "hops": "--hops",
        "lead_in": "--lead-in",
        "iters": "--iterations",
        "starts": "--starts",
        "lr": "--lr",
        "lr_final": "--lr-final",
        "rho": "--rho",
        "al_every": "--al-every",
        "apex_tol": "--apex-tol",
        "periodic_tol": "--periodic-tol",
        "margin_s": "--margin",
        "ref_trigger_z": "--ref-trigger-z",
        "ref_u": "--ref-u",
        "log_every": "--log-every",
    }

    def targets(self) -> list[float]:
        return [float(h) for h in (self.heights if self.heights else [self.height])]

    def validate(self, foot_offset: float) -> "MinEnergyConfig":
        """Raise ValueError naming the flag and the value of the first bad setting."""
        F = self.FLAGS

        def bad(field, value, why):
            raise ValueError(f"{F.get(field, field)} {value!r}: {why}")

        name = "heights" if self.heights else "height"
        if self.heights is not None and len(self.heights) == 0:
            bad("heights", list(self.heights), "give at least one commanded apex")
        for h in self.targets():
            if not math.isfinite(h) or h <= foot_offset or h > MAX_APEX:
                bad(
                    name,
                    h,
                    f"the commanded apex must lie above the touchdown height {foot_offset:.3f} m "
                    f"(the foot below the COM; lower is no hop) and at most {MAX_APEX:g} m",
                )
        for f in ("hops", "iters", "starts", "log_every"):
            if int(getattr(self, f)) < 1:
                bad(f, getattr(self, f), "must be >= 1")
        for f in ("lead_in", "al_every"):
            if int(getattr(self, f)) < 0:
                bad(f, getattr(self, f), "must be >= 0")
        for f in ("lr", "rho", "apex_tol", "periodic_tol", "margin_s"):
            x = getattr(self, f)
            if not math.isfinite(x) or x <= 0:
                bad(f, x, "must be a finite number > 0")
        if not foot_offset < self.ref_trigger_z < min(self.targets()):
            bad(
                "ref_trigger_z",
                self.ref_trigger_z,
                f"must lie between the touchdown height {foot_offset:.3f} m and the commanded apex",
            )
        if not 0 < self.lr_final <= 1:
            bad("lr_final", self.lr_final, "must lie in (0, 1]")
        if not 0 < self.ref_u <= 1:
            bad("ref_u", self.ref_u, "must lie in (0, 1]")
        return self
