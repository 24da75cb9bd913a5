"""Safety supervisor (paper §II-M): "three unhealthy samples, IMU age above 50 ms, or
command/radio faults zero PWM". Vectorised per environment.

Rules, evaluated every filter tick (5 ms) except the command rule (every command):

* ``UNHEALTHY``: ``unhealthy_samples`` (3) consecutive unhealthy ticks. A tick is unhealthy when
  (see :func:`sample_health`) the estimate is non-finite, outside the flight volume, faster than
  ``max_speed`` or tilted past ``max_tilt``; or a pose arriving this tick failed the innovation gate;
  or the newest fused pose is older than ``max_mocap_age_s`` (a motion-capture dropout).
* ``IMU_AGE``: the newest IMU sample is older than ``max_imu_age_s`` (50 ms).
* ``RADIO``: no command packet received for more than ``max_radio_age_s``.
* ``COMMAND``: a received command is not finite.

A tripped environment gets u_target = 0 (zero PWM); with ``latch`` it stays tripped.
"""

from __future__ import annotations

import numpy as np

from warphop.estimation.config import SafetyConfig

__all__ = [
    "SafetySupervisor",
    "sample_health",
    "UNHEALTHY",
    "IMU_AGE",
    "RADIO",
    "COMMAND",
    "REASONS",
    "H_NONFINITE",
    "H_BOUNDS",
    "H_INNOVATION",
    "H_MOCAP_AGE",
]

UNHEALTHY, IMU_AGE, RADIO, COMMAND = 1, 2, 4, 8
REASONS = {UNHEALTHY: "unhealthy", IMU_AGE: "imu_age", RADIO: "radio", COMMAND: "command"}
"""Trip reason bit -> name."""

H_NONFINITE, H_BOUNDS, H_INNOVATION, H_MOCAP_AGE = 1, 2, 4, 8
"""Bits of :func:`sample_health`'s per-tick diagnosis."""


def sample_health(cfg: SafetyConfig, p, v, q_wxyz, finite, rejected, mocap_age_s) -> np.ndarray:
    """Diagnosis bits (N,) int of one tick; 0 = healthy.

    ``p``, ``v`` (N, 3) estimated position [m] and velocity [m/s], ``q_wxyz`` (N, 4); ``finite``
    (N,) bool from the filter; ``rejected`` (N,) bool: a pose failed the innovation gate this
    tick; ``mocap_age_s`` (N,) [s] since the capture time of the newest fused pose.
    """
    p, v, q = np.asarray(p), np.asarray(v), np.asarray(q_wxyz)
    bits = np.zeros(p.shape[0], np.int64)
    ok = finite & np.all(np.isfinite(p), 1) & np.all(np.isfinite(v), 1) & np.all(np.isfinite(q), 1)
    bits |= np.where(ok, 0, H_NONFINITE)
    bx, by, bz = cfg.pos_bounds
    with np.errstate(invalid="ignore"):
        rzz = 1.0 - 2.0 * (q[:, 1] ** 2 + q[:, 2] ** 2)
        inside = (np.abs(p[:, 0]) <= bx) & (np.abs(p[:, 1]) <= by) & (p[:, 2] >= -0.1) & (p[:, 2] <= bz)
        inside &= np.linalg.norm(v, axis=1) <= cfg.max_speed
        inside &= rzz >= np.cos(cfg.max_tilt)
    bits |= np.where(ok & ~inside, H_BOUNDS, 0)
    bits |= np.where(rejected, H_INNOVATION, 0)
    bits |= np.where(np.asarray(mocap_age_s) > cfg.max_mocap_age_s, H_MOCAP_AGE, 0)
    return bits


class SafetySupervisor:
    """Per-environment trip state. ``tripped`` (N,) bool; ``reason`` (N,) int bits of the rules
    that fired first; ``trip_time`` (N,) [s] (NaN while healthy)."""

    def __init__(self, config: SafetyConfig, num_envs: int):
        config.validate()
        self.cfg, self.n = config, int(num_envs)
        self.reset()

    def reset(self) -> None:
        n = self.n
        self.count = np.zeros(n, np.int64)
        self.tripped = np.zeros(n, bool)
        self.reason = np.zeros(n, np.int64)
        self.trip_time = np.full(n, np.nan)
        self.bits = np.zeros(n, np.int64)  # rules firing at the latest evaluation
        self.cmd_bad = np.zeros(n, bool)  # the latest received command was not finite

    def _fire(self, t: float, bits: np.ndarray) -> None:
        self.bits = bits
        firing = bits != 0
        new = firing & ~self.tripped
        if self.cfg.latch:
            self.reason = np.where(new, bits, self.reason)
            self.trip_time = np.where(new, t, self.trip_time)
            self.tripped = self.tripped | firing
        else:  # the PWM comes back as soon as every rule is satisfied again
            self.reason = bits.copy()
            self.trip_time = np.where(new, t, np.where(firing, self.trip_time, np.nan))
            self.tripped = firing

    def tick(self, t: float, health_bits, imu_age_s, radio_age_s) -> np.ndarray:
        """One filter tick at time ``t`` [s]: ``health_bits`` (N,) from :func:`sample_health`,
        ``imu_age_s`` and ``radio_age_s`` (N,) [s]. Returns ``tripped``."""
        c = self.cfg
        bad = np.asarray(health_bits) != 0
        self.count = np.where(bad, self.count + 1, 0)
        bits = np.where(self.count >= c.unhealthy_samples, UNHEALTHY, 0)
        bits |= np.where(np.asarray(imu_age_s) > c.max_imu_age_s + 1e-9, IMU_AGE, 0)
        bits |= np.where(np.asarray(radio_age_s) > c.max_radio_age_s + 1e-9, RADIO, 0)
        bits |= np.where(self.cmd_bad, COMMAND, 0)
        self._fire(t, bits)
        return self.tripped

    def check_command(self, t: float, u, received) -> np.ndarray:
        """A command (N, 4) that reached the vehicle (``received`` (N,) bool) at time ``t``:
        a non-finite one is a command fault. Returns ``tripped``."""
        received = np.asarray(received, bool)
        nonfinite = ~np.all(np.isfinite(np.asarray(u, np.float64)), axis=1)
        self.cmd_bad = np.where(received, nonfinite, self.cmd_bad)
        self._fire(t, (self.bits & ~COMMAND) | np.where(self.cmd_bad, COMMAND, 0))
        return self.tripped

    def apply(self, u: np.ndarray) -> np.ndarray:
        """u_target (N, 4) with tripped environments at zero PWM (a non-finite command also
        becomes zero: the motors never see NaN)."""
        u = np.asarray(u, np.float64)
        u = np.where(np.isfinite(u), u, 0.0)
        return np.where(self.tripped[:, None], 0.0, u)

    def reason_names(self) -> list[str]:
        """Per environment, the names of the rules that tripped it ('' if healthy), joined by '+'."""
        return ["+".join(name for b, name in REASONS.items() if r & b) for r in self.reason]
