"""Settings and weights files of ``warphop reward-tune`` (the tuner itself is warphop.tuning.reward).

This module imports neither torch nor Warp, so ``warphop reward-tune --help`` (generated from
:class:`RewardTuneConfig`) and ``warphop train --reward-weights`` load fast.
"""

from __future__ import annotations

import dataclasses
import json
import math
import pathlib
from typing import Literal

from warphop.task import PARAMS, RESET

__all__ = [
    "RewardTuneConfig",
    "TUNABLE",
    "PAPER_WEIGHTS",
    "WEIGHTS_FORMAT",
    "RewardWeightsError",
    "load_reward_weights",
    "save_reward_weights",
]

TUNABLE = ("w_E", "w_A", "lambda_P", "lambda_air", "lambda_hov", "sigma_E", "sigma_z", "sigma_v")
"""Reward parameters the tuner may move (``EnvConfig`` field names; all positive)."""
PAPER_WEIGHTS = {k: PARAMS[k] for k in TUNABLE}
"""The paper's values (§II-F, §II-H; ``warphop.task.PARAMS``, the ``EnvConfig`` defaults)."""
WEIGHTS_FORMAT = "warphop.reward_weights/1"


@dataclasses.dataclass
class RewardTuneConfig:
    """Settings of ``warphop reward-tune``. Defaults fit two CPU cores (a few minutes)."""

    policy: str = ""
    """Warm-start PPO checkpoint (``""``: the shipped assets/policy/ppo_hopper.pt)."""
    params: tuple[str, ...] = ("w_E", "w_A", "lambda_P", "lambda_air", "lambda_hov")
    """Reward parameters to tune (subset of ``TUNABLE``); the others keep their initial values."""
    init: dict | None = None
    """Initial values of reward parameters (default: the paper's); keys from ``TUNABLE``."""
    iterations: int = 30
    """Meta-gradient iterations."""
    num_envs: int = 128
    """Hoppers per rollout (one batch for the inner and the outer rollout)."""
    burn_in_s: float = 1.0
    """Graph-free lead-in under the current policy before each window [s]: the window starts from
    hopping states, not from the drop."""
    burn_in_spread_s: float = 1.0
    """Each start is held at rest for a further uniform [0, spread] s before it drops, so the
    windows cover every phase of the hop cycle (without it the batch stays nearly in phase)."""
    horizon_s: float = 0.5
    """Window of the differentiable inner and outer rollouts [s]. Through contact the gradient
    grows with the window (|grad J| ~40 at 0.5 s, ~1000 at 1 s for the BC warm start) and its
    first-order validity shrinks; 0.5 s spans half a hop cycle at 1.3 m."""
    inner_step: float = 0.01
    """Size of the look-ahead ascent step as the RMS change of the actor's mean action over the
    inner window's own observations (action units, [-1, 1] scale). For a Gaussian policy of
    std sigma this is a KL trust region: KL = 4 inner_step^2 / (2 sigma^2) per state (0.02 at
    sigma = 0.1). Parameter-space step lengths are meaningless here: the gradient concentrates in
    the output layer, where 0.05 in L2 already moves the actions by ~0.3."""
    carry_policy: bool = True
    """Keep the look-ahead policy as the next iteration's policy (online meta-gradients); False
    re-evaluates every iteration at the warm start."""
    meta_lr: float = 0.05
    """Adam step on log phi per iteration (0.05 = ~5 % per step)."""
    max_ratio: float = 4.0
    """Each tuned value stays within [initial / max_ratio, initial * max_ratio] (trust region)."""
    w_energy: float = 1.0
    """Outer objective weight per joule of plant electrical energy per hop (mean power times the
    target's ballistic hop period), as ``warphop pid-tune``."""
    w_apex: float = 300.0
    """Outer objective weight per m^2 of mean squared apex-height error (10 cm -> 3)."""
    w_fail: float = 20.0
    """Outer objective weight of the soft failure probability (the env's terminations, Table III r_term)."""
    fail_scale_z: float = 0.02
    """Softness of the z < 0.05 m termination in the failure probability [m]."""
    fail_scale_tilt: float = 0.05
    """Softness of the q_x^2 + q_y^2 > 0.5 termination in the failure probability."""
    hover_z: float = 0.05
    """Smooth surrogate temperature of 1[z > z_hov] in the hover term [m] (0 = hard, no gradient)."""
    hover_v: float = 0.05
    """Smooth surrogate temperature of 1[|v_z| < v_hov] [m/s] (0 = hard, no gradient)."""
    contact_smooth: float = 0.0
    """Smooth surrogate of c_t = 1[q_s > 2 mm] in the airborne terms [m] (0 = the simulator's flag)."""
    target_z_range: tuple[float, float] = RESET.target_z
    """Commanded apex heights [m] (training range, §II-L)."""
    init_z_range: tuple[float, float] = RESET.init_z
    """Drop heights of the starts [m]."""
    randomize: bool = True
    """Sample delay 2-4 steps, tau_m 0.10-0.14 s and effectiveness per start as in training."""
    obs_noise_std: float = 0.01
    """Observation noise (§II-D); the inner and outer rollouts of an iteration share the draw."""
    seed: int = 0
    """Seeds starts, randomisation and noise (iteration k uses seed * 1000 + k)."""
    device: str = "cpu"
    """Warp / torch device."""
    torch_threads: int = 0
    """torch intra-op threads (0 = torch's default)."""
    validation: bool = True
    """After each iteration, evaluate O of the (carried) policy on one fixed batch of starts (one
    graph-free rollout): the comparable objective curve of the plot."""
    select: Literal["best", "last"] = "best"
    """Which weights the tuned file gets: ``best`` = those of the iteration whose look-ahead policy
    has the lowest validation objective (3-iteration moving average; early stopping against the
    short-horizon bias, docs/reward_tuning.md), ``last`` = the final values."""

    def validate(self) -> "RewardTuneConfig":
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, float) and not math.isfinite(v):
                raise ValueError(f"RewardTuneConfig.{f.name} must be finite, got {v}")
        bad = [p for p in self.params if p not in TUNABLE]
        if bad or not self.params or len(set(self.params)) != len(self.params):
            raise ValueError(f"RewardTuneConfig.params must be distinct names from {TUNABLE}, got {self.params}")
        for name in ("iterations", "num_envs"):
            if getattr(self, name) < 1:
                raise ValueError(f"RewardTuneConfig.{name} must be >= 1, got {getattr(self, name)}")
        for name in ("horizon_s", "inner_step", "meta_lr"):
            if getattr(self, name) <= 0:
                raise ValueError(f"RewardTuneConfig.{name} must be > 0, got {getattr(self, name)}")
        if self.max_ratio < 1:
            raise ValueError(f"RewardTuneConfig.max_ratio must be >= 1, got {self.max_ratio}")
        for name in (
            "burn_in_s",
            "burn_in_spread_s",
            "w_energy",
            "w_apex",
            "w_fail",
            "hover_z",
            "hover_v",
            "contact_smooth",
            "obs_noise_std",
        ):
            if getattr(self, name) < 0:
                raise ValueError(f"RewardTuneConfig.{name} must be >= 0, got {getattr(self, name)}")
        for name in ("fail_scale_z", "fail_scale_tilt"):
            if getattr(self, name) <= 0:
                raise ValueError(f"RewardTuneConfig.{name} must be > 0, got {getattr(self, name)}")
        for name in ("target_z_range", "init_z_range"):
            lo, hi = getattr(self, name)
            if not 0.3 < lo <= hi:
                raise ValueError(f"RewardTuneConfig.{name} must be (low, high) with 0.3 < low <= high, got {(lo, hi)}")
        if self.init is not None:
            _check_weights(self.init, "RewardTuneConfig.init")
        if self.select not in ("best", "last"):
            raise ValueError(f"RewardTuneConfig.select must be 'best' or 'last', got {self.select!r}")
        return self

    def initial_values(self) -> dict[str, float]:
        vals = dict(PAPER_WEIGHTS)
        vals.update({k: float(v) for k, v in (self.init or {}).items()})
        return vals


# -- weights files ----------------------------------------------------------------------------


class RewardWeightsError(ValueError):
    """A reward-weights file that is missing, malformed or names unknown parameters."""


def _check_weights(d, where: str) -> dict[str, float]:
    if not isinstance(d, dict):
        raise RewardWeightsError(f"{where}: expected an object of reward parameters, got {type(d).__name__}")
    out = {}
    for k, v in d.items():
        if k not in TUNABLE:
            raise RewardWeightsError(f"{where}: unknown reward parameter {k!r}; allowed: {', '.join(TUNABLE)}")
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
            raise RewardWeightsError(f"{where}: {k} must be a finite number > 0, got {v!r}")
        out[k] = float(v)
    return out


def load_reward_weights(path) -> dict[str, float]:
    """Reward parameters from a weights file, as ``EnvConfig`` overrides (``{"w_E": 14.2, ...}``).

    Accepts the tuner's file (``{"format": "warphop.reward_weights/1", "weights": {...}, ...}``) or a
    flat JSON object of parameters. Keys must be from :data:`TUNABLE`, values finite and > 0.

    Raises:
        RewardWeightsError: naming the file and the problem (missing file, not JSON, wrong format,
            unknown key, bad value).
    """
    p = pathlib.Path(path)
    if not p.is_file():
        raise RewardWeightsError(f"{p}: no such reward-weights file")
    try:
        d = json.loads(p.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise RewardWeightsError(f"{p}: not valid JSON ({exc})") from None
    if isinstance(d, dict) and ("format" in d or "weights" in d):
        if d.get("format") != WEIGHTS_FORMAT:
            raise RewardWeightsError(f"{p}: format must be {WEIGHTS_FORMAT!r}, got {d.get('format')!r}")
        d = d.get("weights")
    w = _check_weights(d, str(p))
    if not w:
        raise RewardWeightsError(f"{p}: no reward parameters in the file")
    return w


def save_reward_weights(path, weights: dict, **info) -> pathlib.Path:
    """Write ``weights`` (checked) with provenance ``info`` (command, source, ...) as JSON."""
    p = pathlib.Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    doc = {"format": WEIGHTS_FORMAT, "weights": _check_weights(dict(weights), str(p)), **info}
    p.write_text(json.dumps(doc, indent=2) + "\n")
    return p
