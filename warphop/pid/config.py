"""Typed configuration of the PID baseline: gains with the paper's values, relaxation, gains files.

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

__all__ = ["PIDConfig", "RelaxConfig", "GAIN_KEYS", "FILE_FORMAT", "load_gains", "save_gains"]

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
        for k in ("pulse_s", "pulse_min_s", "pulse_max_s", "landing_ttc", "tilt_limit_deg", "speed_limit",
                  "corr_limit", "touchdown_z", "contact_on_z"):
            if getattr(self, k) <= 0:
                raise ValueError(f"{where}: gain {k!r} must be > 0, got {getattr(self, k)}")
        if self.contact_on_z >= self.contact_off_z:
            raise ValueError(f"{where}: 'contact_on_z' ({self.contact_on_z}) must lie below 'contact_off_z' "
                             f"({self.contact_off_z}) for the hysteresis")
        if self.pulse_min_s > self.pulse_max_s:
            raise ValueError(f"{where}: 'pulse_min_s' ({self.pulse_min_s}) must not exceed 'pulse_max_s' "
                             f"({self.pulse_max_s})")
        if self.final_ttc >= self.landing_ttc:
            raise ValueError(f"{where}: 'final_ttc' ({self.final_ttc}) must lie below 'landing_ttc' "
                             f"({self.landing_ttc})")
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
