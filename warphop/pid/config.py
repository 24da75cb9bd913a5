"""Typed configuration of the PID baseline: gains with the paper's values, relaxation, gains files,
and the settings of ``warphop pid-tune`` (:class:`TuneConfig`). Imports nothing heavy (no Warp).

Every number of the paper's §III-A is a default below (docs/pid.md lists each and where it acts);
the few numbers the paper does not give are marked "choice". A gains file is JSON::

    {"format": "warphop-pid-gains", "version": 1, "gains": {"pulse_u": 0.9, ...}, "meta": {...}}

``gains`` may name any subset of :data:`GAIN_KEYS` (the rest keep the paper's values); an unknown
key, a non-finite or out-of-range value raises ``ValueError`` naming the file and the key.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os

from warphop.task import RESET

__all__ = ["PIDConfig", "RelaxConfig", "TuneConfig", "TUNED_KEYS", "GAIN_KEYS", "FILE_FORMAT", "load_gains", "save_gains"]

FILE_FORMAT = "warphop-pid-gains"


@dataclasses.dataclass
class PIDConfig:
    """Gains and thresholds of the phase-scheduled cascaded PID (SI units unless noted).

    PWM corrections are in raw counts (PWM 0..1000, u = PWM / 1000); rates in deg/s, angles in deg
    (the units of the paper's numbers, docs/pid.md).
    """

    # -- phase scheduling (paper §III-A)
    contact_on_z: float = 0.291
    """Contact starts when the estimated height z drops below this [m] (paper 0.291)."""
    contact_off_z: float = 0.295
    """Contact ends when z rises above this [m] (paper 0.295)."""
    stance_u: float = 0.0
    """Collective during stance before the rebound [u] (paper: zero stance commands)."""
    rebound_vz: float = 0.0
    """The rebound pulse starts when v_z exceeds this in stance [m/s] (paper: positive rebound velocity)."""
    pulse_u: float = 0.90
    """Rebound-pulse normalized collective [u] (paper 0.90)."""
    pulse_s: float = 0.15
    """Rebound-pulse duration at zero apex error [s] (paper 0.15)."""
    aerial_u: float = 0.15
    """Normalized aerial baseline collective after the pulse [u] (paper 0.15)."""
    # -- commanded-apex tracking (choice: the paper gives no height law, docs/pid.md)
    apex_kp: float = 0.3
    """Pulse lengthening per metre of the last apex's shortfall, T = pulse_s + k_p (z* - apex) + I
    [s/m] (choice; the start height counts as the apex before the first hop)."""
    apex_ki: float = 0.1
    """Integral of the apex shortfall, I += k_i (z* - apex) after each hop [s/m] (choice)."""
    pulse_min_s: float = 0.03
    """Shortest adapted pulse [s] (choice)."""
    pulse_max_s: float = 0.40
    """Longest adapted pulse [s] (choice)."""
    # -- ballistic touchdown prediction and landing feedback (paper §III-A)
    touchdown_z: float = 0.295
    """Body height at touchdown for the ballistic prediction [m] (paper 0.295, the touchdown height)."""
    landing_ttc: float = 0.55
    """Horizontal feedback acts below this time to contact [s] (paper 0.55)."""
    final_ttc: float = 0.06
    """Final phase below this time to contact: level target attitude [s] (paper 0.06)."""
    tilt_limit_deg: float = 7.0
    """Limit of the target tilt [deg] (paper 7)."""
    landing_kp: float = 1.2
    """Touchdown-position error to horizontal velocity command [1/s] (paper 1.2)."""
    landing_kv: float = 0.65
    """Velocity-error gain [-] (paper 0.65)."""
    deadband_m: float = 0.05
    """Radial deadband on the predicted touchdown-position error [m] (paper 0.05)."""
    speed_limit: float = 0.6
    """Limit of the horizontal velocity command [m/s] (paper 0.6)."""
    tilt_per_speed: float = 5.0
    """Velocity-to-tilt factor [deg/(m/s)] (paper 5.0)."""
    # -- cascaded attitude control (paper §III-A)
    att_gain: float = 5.0
    """Outer attitude gain: rate setpoint [deg/s] per angle error [deg] (paper 5.0)."""
    rate_kp: float = 1.8
    """Roll/pitch rate P [counts/(deg/s)] (paper 1.8)."""
    rate_ki: float = 0.5
    """Roll/pitch rate I [counts/deg] (paper 0.5)."""
    rate_kd: float = 0.05
    """Roll/pitch rate D on the measured rate [counts/(deg/s^2)] (paper 0.05)."""
    yaw_kp: float = 3.0
    """Yaw rate P [counts/(deg/s)] (paper 3.0)."""
    yaw_ki: float = 0.5
    """Yaw rate I [counts/deg] (paper 0.5)."""
    yaw_kd: float = 0.05
    """Yaw rate D [counts/(deg/s^2)] (paper 0.05)."""
    corr_limit: float = 200.0
    """Per-motor attitude correction limit [PWM counts] (paper +-200)."""

    def validate(self, where: str = "PIDConfig") -> "PIDConfig":
        """Raise ``ValueError`` naming ``where`` and the key for a non-finite or inconsistent value."""
        for k in GAIN_KEYS:
            x = getattr(self, k)
            if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(float(x)):
                raise ValueError(f"{where}: gain {k!r} must be a finite number, got {x!r}")
            if k not in _SIGNED and float(x) < 0:
                raise ValueError(f"{where}: gain {k!r} must be >= 0, got {x}")
        for k in ("stance_u", "pulse_u", "aerial_u"):
            if getattr(self, k) > 1.0:
                raise ValueError(f"{where}: gain {k!r} is a normalized command in [0, 1], got {getattr(self, k)}")
        for k in (
            "pulse_s",
            "pulse_min_s",
            "pulse_max_s",
            "landing_ttc",
            "tilt_limit_deg",
            "speed_limit",
            "corr_limit",
            "touchdown_z",
            "contact_on_z",
        ):
            if getattr(self, k) <= 0:
                raise ValueError(f"{where}: gain {k!r} must be > 0, got {getattr(self, k)}")
        if self.contact_on_z >= self.contact_off_z:
            raise ValueError(
                f"{where}: 'contact_on_z' ({self.contact_on_z}) must lie below 'contact_off_z' "
                f"({self.contact_off_z}) for the hysteresis"
            )
        if self.pulse_min_s > self.pulse_max_s:
            raise ValueError(
                f"{where}: 'pulse_min_s' ({self.pulse_min_s}) must not exceed 'pulse_max_s' " f"({self.pulse_max_s})"
            )
        if self.final_ttc >= self.landing_ttc:
            raise ValueError(f"{where}: 'final_ttc' ({self.final_ttc}) must lie below 'landing_ttc' " f"({self.landing_ttc})")
        return self

    def replace(self, **kw) -> "PIDConfig":
        return dataclasses.replace(self, **kw)

    def to_dict(self) -> dict[str, float]:
        return {k: float(getattr(self, k)) for k in GAIN_KEYS}


GAIN_KEYS: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(PIDConfig))
"""Names of every gain, in the order of :class:`warphop.kernels.pid.PIDGains`."""

_SIGNED = {"rebound_vz"}


@dataclasses.dataclass
class RelaxConfig:
    """Smooth relaxation of the phase logic (docs/pid.md): each switch 1[x > 0] becomes the
    logistic sigmoid(x / (temperature scale)); temperature 0 is the exact controller."""

    temperature: float = 1.0
    """Gate width relative to the scales below; annealed during tuning."""
    scale_z: float = 0.01
    """Height scale of the contact gates [m]."""
    scale_v: float = 0.1
    """Velocity scale of the rebound and descent gates [m/s]."""
    scale_t: float = 0.01
    """Time scale of the pulse and landing-window gates [s]."""

    def validate(self) -> "RelaxConfig":
        if not math.isfinite(self.temperature) or self.temperature < 0:
            raise ValueError(f"RelaxConfig.temperature must be >= 0, got {self.temperature}")
        for k in ("scale_z", "scale_v", "scale_t"):
            x = getattr(self, k)
            if not math.isfinite(x) or x <= 0:
                raise ValueError(f"RelaxConfig.{k} must be > 0, got {x}")
        return self


def save_gains(path: str | os.PathLike, config: PIDConfig, meta: dict | None = None) -> None:
    """Write a gains file (every key), with optional ``meta`` (how it was made)."""
    config.validate()
    doc = {"format": FILE_FORMAT, "version": 1, "gains": config.to_dict(), "meta": meta or {}}
    d = os.path.dirname(os.path.abspath(path))
    os.makedirs(d, exist_ok=True)
    with open(path, "w") as f:
        json.dump(doc, f, indent=2)
        f.write("\n")


def load_gains(path: str | os.PathLike, base: PIDConfig | None = None) -> PIDConfig:
    """Read a gains file onto ``base`` (default: the paper's gains).

    Raises:
        ValueError: naming the file (and the key) for a missing or unreadable file, a wrong
            format, an unknown key, or a non-finite / out-of-range value.
    """
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise ValueError(f"PID gains file {path!r}: no such file")
    try:
        with open(path) as f:
            doc = json.load(f)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"PID gains file {path!r}: not readable JSON ({exc})") from None
    if not isinstance(doc, dict) or doc.get("format") != FILE_FORMAT:
        raise ValueError(f"PID gains file {path!r}: key 'format' must be {FILE_FORMAT!r}")
    gains = doc.get("gains")
    if not isinstance(gains, dict):
        raise ValueError(f"PID gains file {path!r}: key 'gains' must be an object of gain names to numbers")
    cfg = dataclasses.replace(base or PIDConfig())
    for k, v in gains.items():
        if k not in GAIN_KEYS:
            raise ValueError(f"PID gains file {path!r}: unknown key 'gains.{k}' (known: {', '.join(GAIN_KEYS)})")
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
            raise ValueError(f"PID gains file {path!r}: key 'gains.{k}' must be a finite number, got {v!r}")
        setattr(cfg, k, float(v))
    return cfg.validate(where=f"PID gains file {path!r}")


# ------------------------------------------------------------------------------------------------
# settings of `warphop pid-tune` (warphop.pid.tune); here so that its --help needs no Warp

TUNED_KEYS: tuple[str, ...] = (
    "pulse_u",
    "pulse_s",
    "aerial_u",
    "rebound_vz",
    "apex_kp",
    "apex_ki",
    "landing_kp",
    "landing_kv",
    "tilt_per_speed",
    "landing_ttc",
    "deadband_m",
    "speed_limit",
    "tilt_limit_deg",
    "att_gain",
    "rate_kp",
    "rate_ki",
    "rate_kd",
    "yaw_kp",
    "yaw_ki",
    "yaw_kd",
)
"""Gains Adam moves by default: collective, pulse timing and height law, landing feedback, attitude
loops. Fixed: the contact thresholds and touchdown height (geometry), the final-phase time, the
correction and PWM limits (hardware), the pulse-duration clamps, and the stance collective (thrust
while the spring compresses only costs energy)."""


@dataclasses.dataclass
class TuneConfig:
    """Settings of ``warphop pid-tune`` (flat; every field has a command-line flag or a default)."""

    iters: int = 100
    """Adam iterations (one gradient each)."""
    num_envs: int = 256
    """Rollouts per gradient."""
    horizon: float = 3.0
    """Seconds per training rollout."""
    lr: float = 0.03
    """Adam step size on log-gains (0.03: about 3 % per step at most)."""
    beta1: float = 0.9
    """Adam first-moment decay."""
    beta2: float = 0.999
    """Adam second-moment decay."""
    temperature_start: float = 0.3
    """Relaxation temperature of the first iteration."""
    temperature_end: float = 0.1
    """Temperature of the last iteration (geometric schedule in between)."""
    seed: int = 0
    """Training seed: batch k is drawn from seed and k (starts, targets, noise)."""
    resample: bool = True
    """Draw a new batch every iteration (False: one fixed batch, for tests)."""
    obs_noise_std: float = 0.01
    """The controller's observation noise in training and evaluation (the policy's)."""
    init_z: tuple[float, float] = RESET.init_z
    """Start heights, uniform [m] (the paper's 0.8-1.5 m initial drops)."""
    target_z: tuple[float, float] = RESET.target_z
    """Commanded apex heights, uniform [m] (the paper's 1.0-1.5 m training targets)."""
    init_xy_radius: float = 0.3
    """Start offsets from the xy target, area-uniform within this radius [m]."""
    init_tilt: float = 0.05
    """Start roll and pitch, uniform in +- this [rad]; yaw uniform in +-pi."""
    w_energy: float = 1.0
    """Loss weight per joule of plant energy per hop (LossConfig.w_energy)."""
    w_apex: float = 400.0
    """Loss weight per m^2 of mean squared apex error (LossConfig.w_apex; 5 cm RMSE -> 1 J)."""
    w_landing: float = 20.0
    """Loss weight per m^2 of mean squared landing error (LossConfig.w_landing)."""
    w_failure: float = 20.0
    """Loss added per failed rollout (LossConfig.w_failure)."""
    tuned_keys: tuple[str, ...] = TUNED_KEYS
    """Gains Adam moves."""
    clip_factor: float = 3.0
    """Each rollout's gradient is clipped to this many times the batch's median gradient norm."""
    eval_envs: int = 128
    """Held-out rollouts per controller in the evaluation."""
    eval_duration: float = 10.0
    """Seconds per evaluation rollout."""
    eval_seed: int = 10_000
    """Evaluation seed (disjoint from the training draws, which use seed * 100_003 + k)."""
    select_every: int = 1
    """Every this many iterations (and after the last) the gains become a candidate; the tuner
    returns the candidate that uses the least plant energy per hop on a validation batch among
    those that track the apex at least as well as, and fail no more often than, the initial gains
    (the tuner's goal, less energy at no worse tracking, as a constraint; docs/pid.md). 0 returns
    the final gains."""
    val_envs: int = 64
    """Validation rollouts of ``eval_duration`` seconds for the selection (exact controller)."""
    val_seed: int = 20_000
    """Validation seed, disjoint from the training draws and from ``eval_seed``."""

    def loss_config(self):
        """The tuning loss weights (:class:`warphop.pid.diff.LossConfig`; that module imports Warp)."""
        from warphop.pid.diff import LossConfig

        return LossConfig(w_energy=self.w_energy, w_apex=self.w_apex, w_landing=self.w_landing, w_failure=self.w_failure)

    def validate(self) -> "TuneConfig":
        for k in ("iters", "num_envs", "eval_envs", "val_envs"):
            if int(getattr(self, k)) < 1:
                raise ValueError(f"TuneConfig.{k} must be >= 1, got {getattr(self, k)}")
        if int(self.select_every) < 0:
            raise ValueError(f"TuneConfig.select_every must be >= 0 (0: keep the final gains), got {self.select_every}")
        for k in ("horizon", "lr", "temperature_start", "temperature_end", "eval_duration"):
            x = getattr(self, k)
            if not math.isfinite(x) or x <= 0:
                raise ValueError(f"TuneConfig.{k} must be > 0, got {x}")
        for k in ("init_z", "target_z"):
            lo, hi = getattr(self, k)
            if not (0.3 < lo <= hi < 5.0):
                raise ValueError(f"TuneConfig.{k} must be a range within (0.3, 5) m, got {(lo, hi)}")
        unknown = [k for k in self.tuned_keys if k not in GAIN_KEYS]
        if unknown:
            raise ValueError(f"TuneConfig.tuned_keys: unknown gains {unknown}")
        self.loss_config().validate()
        return self
