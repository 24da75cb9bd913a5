"""Typed configuration of the deployment stack (paper §II-M, §III-A): sensors, filters, safety, faults.

Every config is a flat dataclass (no nesting) with a docstring per field giving its unit and where
the default comes from: "paper" (the seed paper), "datasheet" (MPU6050 / Vicon public figures) or
"choice" (ours, written down in docs/deployment.md). ``validate()`` raises ``ValueError`` naming the
field and the bad value; the stack calls it on construction.
"""

from __future__ import annotations

import dataclasses
import math

__all__ = ["MocapConfig", "ImuConfig", "EskfConfig", "PidEstimatorConfig", "SafetyConfig", "FaultConfig", "SpringConfig"]

_DEG = math.pi / 180.0


def _check(cfg, name: str, ok: bool, what: str) -> None:
    if not ok:
        raise ValueError(f"{type(cfg).__name__}.{name} = {getattr(cfg, name)!r}: {what}")


def _nonneg(cfg, *names):
    for n in names:
        v = getattr(cfg, n)
        _check(cfg, n, isinstance(v, (int, float)) and math.isfinite(v) and v >= 0, "must be a finite number >= 0")


def _positive(cfg, *names):
    for n in names:
        v = getattr(cfg, n)
        _check(cfg, n, isinstance(v, (int, float)) and math.isfinite(v) and v > 0, "must be a finite number > 0")


def _prob(cfg, *names):
    for n in names:
        v = getattr(cfg, n)
        _check(cfg, n, isinstance(v, (int, float)) and 0.0 <= v < 1.0, "must be a probability in [0, 1)")


@dataclasses.dataclass
class MocapConfig:
    """Motion capture (the paper's eight-camera Vicon): timestamped body pose."""

    rate_hz: float = 200.0
    """Capture rate [Hz] (paper: Vicon at 200 Hz). Must be an integer multiple of the control rate
    (100 Hz) and equal to the IMU rate, so every capture stamp falls on a filter tick."""
    latency_s: float = 0.010
    """Capture-to-filter latency [s] (choice: Vicon processing + network + radio, typical 5-15 ms).
    Rounded to whole ticks of 1 / rate_hz."""
    latency_jitter_s: float = 0.0
    """Extra latency drawn uniformly from {0, 1, ..., round(jitter * rate)} ticks per sample [s]
    (choice: 0; > 0 makes samples arrive out of order, which the replay handles)."""
    pos_noise_std: float = 0.0005
    """Position noise per axis, 1 sigma [m] (choice: sub-millimetre, typical of a calibrated Vicon)."""
    att_noise_std: float = 0.2 * _DEG
    """Attitude noise per axis (body-frame rotation vector), 1 sigma [rad] (choice: 0.2 deg)."""
    dropout_prob: float = 0.01
    """Probability that one capture is lost (marker occlusion), independent per sample and
    environment (choice: 1 %)."""

    def validate(self) -> None:
        _positive(self, "rate_hz")
        _nonneg(self, "latency_s", "latency_jitter_s", "pos_noise_std", "att_noise_std")
        _prob(self, "dropout_prob")


@dataclasses.dataclass
class ImuConfig:
    """Inertial measurement unit (the paper's MPU6050): gyro and accelerometer in the body frame."""

    rate_hz: float = 200.0
    """Sample rate [Hz] (choice: the 200 Hz loop of the flight controller; paper: PID at 200 Hz).
    Each sample is the mean over its sample interval (a box-car anti-alias filter, comparable to
    the MPU6050's digital low-pass filter)."""
    gyro_noise_density: float = 0.005 * _DEG
    """Gyro white-noise density [rad/s/sqrt(Hz)] (datasheet: 0.005 deg/s/sqrt(Hz)); the per-sample
    sigma is density * sqrt(rate_hz)."""
    accel_noise_density: float = 400e-6 * 9.81
    """Accelerometer white-noise density [m/s^2/sqrt(Hz)] (datasheet: 400 ug/sqrt(Hz))."""
    gyro_bias_std: float = 2.0 * _DEG
    """Turn-on gyro bias, 1 sigma per axis [rad/s] (choice inside the datasheet's +-20 deg/s
    zero-rate tolerance; the pre-flight calibration removes it)."""
    accel_bias_std: float = 0.3
    """Turn-on accelerometer bias, 1 sigma per axis [m/s^2] (choice inside the datasheet's
    +-50..80 mg tolerance)."""
    gyro_bias_walk: float = 2e-4
    """Gyro bias random walk [rad/s/sqrt(s)] (choice: in-run drift)."""
    accel_bias_walk: float = 2e-3
    """Accelerometer bias random walk [m/s^2/sqrt(s)] (choice)."""
    gyro_range: float = 2000.0 * _DEG
    """Gyro full scale [rad/s]; readings saturate here (datasheet: +-2000 deg/s, the widest)."""
    accel_range: float = 16.0 * 9.81
    """Accelerometer full scale [m/s^2]; readings saturate here (datasheet: +-16 g, the widest;
    stance peaks of a 1.3 m hop exceed it, about 23 g)."""
    calibration_samples: int = 400
    """Stationary, level samples averaged by the pre-flight bias calibration (paper §III-A: 400)."""

    def validate(self) -> None:
        _positive(self, "rate_hz", "gyro_range", "accel_range")
        _nonneg(
            self,
            "gyro_noise_density",
            "accel_noise_density",
            "gyro_bias_std",
            "accel_bias_std",
            "gyro_bias_walk",
            "accel_bias_walk",
        )
        _check(
            self,
            "calibration_samples",
            isinstance(self.calibration_samples, int) and self.calibration_samples >= 1,
            "must be an integer >= 1",
        )


@dataclasses.dataclass
class EskfConfig:
    """The 15-state error-state Kalman filter (position, velocity, attitude error, gyro bias,
    accelerometer bias) fusing IMU and delayed motion-capture poses.

    The noise values are the filter's *model*; they default to the sensor model's values
    inflated where the filter's model is knowingly wrong (``accel_noise_density``: the box-car
    mean over a stance impact is not the instantaneous force)."""

    gyro_noise_density: float = 0.01 * _DEG
    """Assumed gyro noise density [rad/s/sqrt(Hz)] (choice: 2x the datasheet)."""
    accel_noise_density: float = 0.05
    """Assumed accelerometer noise density [m/s^2/sqrt(Hz)] (choice: covers IMU noise and the
    within-sample variation of the stance force)."""
    gyro_bias_walk: float = 4e-4
    """Assumed gyro bias random walk [rad/s/sqrt(s)] (choice: 2x the sensor model)."""
    accel_bias_walk: float = 4e-3
    """Assumed accelerometer bias random walk [m/s^2/sqrt(s)] (choice: 2x the sensor model)."""
    saturated_accel_std: float = 20.0
    """Extra accelerometer sigma for a sample at the full-scale rail [m/s^2] (choice: a clipped
    reading says only that the force is at least the range)."""
    mocap_pos_std: float = 0.0005
    """Assumed motion-capture position noise [m] (choice: the sensor model's)."""
    mocap_att_std: float = 0.2 * _DEG
    """Assumed motion-capture attitude noise [rad] (choice: the sensor model's)."""
    init_pos_std: float = 0.002
    """Initial position sigma [m] (choice: the filter starts on a motion-capture pose)."""
    init_vel_std: float = 0.1
    """Initial velocity sigma [m/s] (choice: starts at rest)."""
    init_att_std: float = 1.0 * _DEG
    """Initial attitude sigma [rad] (choice)."""
    init_gyro_bias_std: float = 0.2 * _DEG
    """Gyro bias sigma after the pre-flight calibration [rad/s] (choice)."""
    init_accel_bias_std: float = 0.1
    """Accelerometer bias sigma after the calibration [m/s^2] (choice: level-surface error)."""
    innovation_gate: float = 50.0
    """Normalised innovation squared above which a pose is rejected as an outlier and the sample
    counted unhealthy (choice; the 6-dof chi-square 99.99 % point is 27.9)."""
    buffer_s: float = 0.1
    """Replay window [s]: how far back a late pose may be applied (choice; must exceed the
    mocap latency plus jitter)."""

    def validate(self) -> None:
        _positive(
            self,
            "gyro_noise_density",
            "accel_noise_density",
            "mocap_pos_std",
            "mocap_att_std",
            "init_pos_std",
            "init_vel_std",
            "init_att_std",
            "init_gyro_bias_std",
            "init_accel_bias_std",
            "innovation_gate",
            "buffer_s",
        )
        _nonneg(self, "gyro_bias_walk", "accel_bias_walk", "saturated_accel_std")


@dataclasses.dataclass
class SpringConfig:
    """Spring state and contact reconstructed from the estimated pose (paper §II-M)."""

    contact_height: float | None = None
    """Contact if the estimated COM height is below this [m]; None: the asset's foot offset
    (0.295 m, the paper's touchdown height)."""
    rate_source: str = "difference"
    """How qd_s is obtained: ``"difference"`` backward difference of q_s over the control period
    (paper), or ``"velocity"`` the time derivative of the geometry, -(v_z R_zz - z dR_zz/dt) / R_zz^2,
    from the estimated velocity and body rate (no half-period lag)."""
    rate_filter_hz: float = 0.0
    """Optional first-order low-pass on the compression rate [Hz]; 0 = none (choice)."""

    def validate(self) -> None:
        if self.contact_height is not None:
            _positive(self, "contact_height")
        _check(self, "rate_source", self.rate_source in ("difference", "velocity"), "must be 'difference' or 'velocity'")
        _nonneg(self, "rate_filter_hz")


@dataclasses.dataclass
class PidEstimatorConfig:
    """The PID stack's own estimator (paper §III-A): bias calibration, 40 Hz low-pass, three
    position-velocity Kalman filters, three motion-capture/gyro angle filters."""

    lowpass_hz: float = 40.0
    """Cut-off of the IMU low-pass [Hz] (paper: 40 Hz). First order, bilinear with pre-warping,
    so the gain at the cut-off is exactly 1/sqrt(2)."""
    accel_noise_std: float = 3.0
    """Process noise of each position-velocity filter: white acceleration, 1 sigma per sample
    [m/s^2] (choice: covers stance-impact error of the low-passed accelerometer)."""
    pos_meas_std: float = 0.0005
    """Motion-capture position noise assumed by the filters [m] (choice)."""
    angle_time_constant_s: float = 0.05
    """Complementary-filter crossover: gyro above 1 / (2 pi tau), motion capture below [s] (choice)."""
    compensate_latency: bool = True
    """Compare a capture with the state predicted back to its stamp, p - v age + a age^2 / 2, instead
    of the current state (choice: without it a 10 ms latency at 4 m/s is a 4 cm bias)."""

    def validate(self) -> None:
        _positive(self, "lowpass_hz", "accel_noise_std", "pos_meas_std", "angle_time_constant_s")


@dataclasses.dataclass
class SafetyConfig:
    """Rules that zero the PWM (paper §II-M): three unhealthy samples, IMU age above 50 ms, or a
    command/radio fault. A sample is one 200 Hz filter tick; it is unhealthy when any of the
    checks below fails (see docs/deployment.md)."""

    unhealthy_samples: int = 3
    """Consecutive unhealthy samples that trip the supervisor (paper: three)."""
    max_imu_age_s: float = 0.050
    """Trip when the newest IMU sample is older than this [s] (paper: 50 ms)."""
    max_mocap_age_s: float = 0.025
    """A sample is unhealthy when the newest motion-capture capture fused is older than this [s]
    (choice: latency 10 ms plus two lost 200 Hz frames pass)."""
    max_radio_age_s: float = 0.030
    """Radio fault: no command packet received for more than this [s] (choice: three lost 100 Hz
    packets)."""
    pos_bounds: tuple[float, float, float] = (5.0, 5.0, 4.0)
    """Flight volume |x|, |y| <= bx, by and -0.1 <= z <= bz [m] (choice: a room-sized box)."""
    max_speed: float = 10.0
    """Estimated speed bound [m/s] (choice: 2x the 4.4 m/s touchdown of a 1.3 m hop)."""
    max_tilt: float = 60.0 * _DEG
    """Estimated tilt bound from vertical [rad] (choice)."""
    latch: bool = True
    """Once tripped, keep the PWM at zero for the rest of the run (choice: a kill switch)."""

    def validate(self) -> None:
        _check(
            self,
            "unhealthy_samples",
            isinstance(self.unhealthy_samples, int) and self.unhealthy_samples >= 1,
            "must be an integer >= 1",
        )
        _positive(self, "max_imu_age_s", "max_mocap_age_s", "max_radio_age_s", "max_speed", "max_tilt")
        _check(
            self,
            "pos_bounds",
            len(self.pos_bounds) == 3 and all(b > 0 for b in self.pos_bounds),
            "must be three positive numbers",
        )


@dataclasses.dataclass
class FaultConfig:
    """Fault injection for tests and experiments. Each fault is a time window
    [start, start + duration) in seconds of simulated time; ``start = inf`` (default) disables it."""

    envs: tuple[int, ...] | None = None
    """Environment indices the faults apply to; None: all."""
    mocap_outage_start_s: float = math.inf
    """Motion capture delivers nothing in the window (all markers occluded)."""
    mocap_outage_duration_s: float = 0.0
    """Length of the motion-capture outage [s]."""
    mocap_outlier_start_s: float = math.inf
    """Captures in the window are displaced by ``mocap_outlier_offset_m`` (a mislabelled marker)."""
    mocap_outlier_duration_s: float = 0.0
    """Length of the outlier window [s]."""
    mocap_outlier_offset_m: float = 0.3
    """Displacement of an outlier pose along world x [m]."""
    imu_stall_start_s: float = math.inf
    """The IMU delivers no new samples in the window (bus stall)."""
    imu_stall_duration_s: float = 0.0
    """Length of the IMU stall [s]."""
    radio_outage_start_s: float = math.inf
    """No command packet reaches the vehicle in the window."""
    radio_outage_duration_s: float = 0.0
    """Length of the radio outage [s]."""
    radio_loss_prob: float = 0.0
    """Independent loss probability of each command packet."""
    command_fault_start_s: float = math.inf
    """The controller's command is replaced by NaN in the window (a crashed policy)."""
    command_fault_duration_s: float = 0.0
    """Length of the command fault [s]."""

    def validate(self) -> None:
        for f in dataclasses.fields(self):
            if f.name.endswith("_start_s"):
                v = getattr(self, f.name)
                _check(self, f.name, isinstance(v, (int, float)) and not math.isnan(v), "must be a number (inf = off)")
        _nonneg(
            self,
            "mocap_outage_duration_s",
            "mocap_outlier_duration_s",
            "imu_stall_duration_s",
            "radio_outage_duration_s",
            "command_fault_duration_s",
        )
        _prob(self, "radio_loss_prob")
        if self.envs is not None:
            _check(
                self,
                "envs",
                all(isinstance(i, int) and i >= 0 for i in self.envs),
                "must be None or non-negative environment indices",
            )

    def window(self, name: str, t: float) -> bool:
        """True if fault ``name`` (e.g. ``"imu_stall"``) is active at time ``t`` [s]."""
        s = getattr(self, f"{name}_start_s")
        return s <= t < s + getattr(self, f"{name}_duration_s")

    def mask(self, num_envs: int):
        """Boolean (num_envs,) of the environments the faults apply to."""
        import numpy as np

        m = np.zeros(num_envs, bool)
        if self.envs is None:
            m[:] = True
        else:
            for i in self.envs:
                if i >= num_envs:
                    raise ValueError(f"FaultConfig.envs: index {i} >= num_envs {num_envs}")
                m[i] = True
        return m
