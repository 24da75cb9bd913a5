"""Deployment stack in simulation (paper §II-M, §III-A): sensor models, the 15-state ESKF with
delayed-update replay, the PID stack's estimator, spring reconstruction, the safety supervisor,
and :class:`EstimatedController`, which runs any controller on estimated state.

See docs/deployment.md.
"""

from warphop.estimation.config import (
    EskfConfig,
    FaultConfig,
    ImuConfig,
    MocapConfig,
    PidEstimatorConfig,
    SafetyConfig,
    SpringConfig,
)
from warphop.estimation.eskf import ErrorStateKF
from warphop.estimation.loop import EstimatedController, EstimationStack, estimation_errors, read_truth
from warphop.estimation.pid_estimator import LowPass, PidEstimator
from warphop.estimation.safety import SafetySupervisor, sample_health
from warphop.estimation.sensors import Imu, MotionCapture, calibrate_biases, interpolate_truth
from warphop.estimation.spring import SpringEstimator, compression_from_pose

__all__ = [
    "MocapConfig",
    "ImuConfig",
    "EskfConfig",
    "SpringConfig",
    "PidEstimatorConfig",
    "SafetyConfig",
    "FaultConfig",
    "ErrorStateKF",
    "EstimationStack",
    "EstimatedController",
    "estimation_errors",
    "read_truth",
    "LowPass",
    "PidEstimator",
    "SafetySupervisor",
    "sample_health",
    "Imu",
    "MotionCapture",
    "calibrate_biases",
    "interpolate_truth",
    "SpringEstimator",
    "compression_from_pose",
]
