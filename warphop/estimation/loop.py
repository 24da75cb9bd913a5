"""The estimated closed loop: sensors -> estimators -> observation -> controller -> safety -> PWM.

:class:`EstimationStack` runs the sensor models, the ESKF, the PID stack's estimator, the spring
reconstruction and the safety supervisor for N environments, advanced by the simulator's truth
states at every control step (ticks of 5 ms in between: see :mod:`warphop.estimation.sensors`).

:class:`EstimatedController` wraps any :class:`warphop.controllers.ControllerProtocol` so it runs on
estimated state instead of simulator truth; ``run_rollout`` and ``warphop simulate --estimated``
use it like any controller. The inner controller is driven through one of these protocols
(docs/deployment.md, "Controller protocol"; the ``typing.Protocol`` classes of
:mod:`warphop.controllers`):

* ``compute_from_obs(obs) -> actions`` (:class:`~warphop.controllers.ObservationConsumer`): the
  PPO/ONNX policy. ``obs`` is the (N, 37) observation of paper §II-D built by
  :func:`warphop.observation.observe` from the ESKF estimates, as a float32 ``torch.Tensor`` on the
  CPU (numpy if torch is missing); it returns the actor actions a_t (N, 4) in [-1, 1]. The wrapper
  keeps the five-action history and applies u = clip(0.5 a + 0.5, 0, 1). Called every
  ``policy_dt`` (0.01 s: ONNX at 100 Hz).
* ``compute_from_estimate(est) -> u_target`` (:class:`~warphop.controllers.EstimateConsumer`): the
  PID stack. ``est`` is the dict of :meth:`EstimationStack.estimate` (from the PID estimator by
  default), it returns u_target (N, 4) in [0, 1].
* ``state_inputs`` (:class:`~warphop.controllers.DeclaresStateInputs`): a controller that reads
  only estimable fields of the ``State`` it is handed (``body_p body_v body_q body_w leg_q leg_qd
  contact foot_p``) declares them in a ``state_inputs`` tuple (or is listed in
  :data:`STATE_INPUTS`: the scripted hopper and the PID controller); it then runs unchanged on a
  *shadow* State filled from the estimate (motor fields copied from the simulator: the vehicle
  knows the commands it sent).
* constant/off/zero controllers are open loop and run as they are.

Anything else raises :class:`~warphop.controllers.ControllerSpecError` naming the controller.
"""

from __future__ import annotations

import math

import numpy as np
import warp as wp

from warphop.controllers import (
    ConstantController,
    Controller,
    ControllerSpecError,
    EstimateConsumer,
    ObservationConsumer,
    check_controller,
)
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
from warphop.estimation.pid_estimator import PidEstimator
from warphop.estimation.safety import SafetySupervisor, sample_health
from warphop.estimation.sensors import Imu, MotionCapture, calibrate_biases, interpolate_truth
from warphop.estimation.so3 import euler_from_quat, quat_angle, quat_exp, quat_mul, quat_to_rot, wxyz_to_xyzw, xyzw_to_wxyz
from warphop.estimation.spring import SpringEstimator

__all__ = [
    "EstimationStack",
    "EstimatedController",
    "read_truth",
    "estimation_errors",
    "ESTIMATE_KEYS",
    "STATE_INPUTS",
    "ESTIMABLE_FIELDS",
]

ESTIMABLE_FIELDS = ("body_p", "body_v", "body_q", "body_w", "leg_q", "leg_qd", "contact", "foot_p")
"""State fields the shadow State fills from the estimate."""

STATE_INPUTS: dict[str, tuple[tuple[str, ...], str]] = {
    "warphop.controllers.ScriptedHopController": (("body_p", "body_v", "contact"), "eskf"),
    "warphop.pid.controller.PIDController": (("body_p", "body_v", "body_q", "body_w"), "pid"),
}
"""Controllers known to read only estimable State fields: qualified class name -> (fields, the
estimator ``auto`` picks: the PID stack uses its own, §III-A). A controller's own ``state_inputs``
attribute takes precedence."""

ESTIMATE_KEYS = {
    "t": "time [s] (scalar)",
    "dt": "control period of the consumer [s] (scalar)",
    "p": "COM position, world [m] (N, 3)",
    "v": "COM velocity, world [m/s] (N, 3)",
    "q_wxyz": "orientation, scalar first (N, 4)",
    "euler": "ZYX roll, pitch, yaw [rad] (N, 3)",
    "omega_b": "body-frame angular velocity (bias-corrected gyro) [rad/s] (N, 3)",
    "z": "COM height [m] (N,)",
    "vz": "vertical velocity [m/s] (N,)",
    "q_s": "spring compression from geometry [m] (N,)",
    "qd_s": "its differenced rate [m/s] (N,)",
    "contact": "1[z < 0.295 m] (N,) float",
    "mocap_p": "newest raw motion-capture position that arrived [m] (N, 3)",
    "target": "commanded (x*, y*, z*) [m] (N, 3)",
    "source": "'eskf' or 'pid'",
}
"""Keys of the estimate dict handed to ``compute_from_estimate``."""


def read_truth(state) -> dict:
    """Host float64 copies of a simulator State: p, v (world), q (w, x, y, z), w (body), qs, qsd."""
    return {
        "p": state.body_p.numpy().astype(np.float64),
        "v": state.body_v.numpy().astype(np.float64),
        "q": xyzw_to_wxyz(state.body_q.numpy().astype(np.float64)),
        "w": state.body_w.numpy().astype(np.float64),
        "qs": state.leg_q.numpy().astype(np.float64),
        "qsd": state.leg_qd.numpy().astype(np.float64),
    }


class EstimationStack:
    """Sensors, ESKF, PID estimator, spring reconstruction and safety for ``num_envs`` hoppers.

    ``sim_dt`` [s] is the simulator step; the sensors tick ``m = rate * sim_dt`` times per step
    (an integer >= 1). ``asset`` supplies gravity, the foot offset (0.295 m) and the compression
    limit. All noise comes from ``numpy.random.default_rng(seed)``.
    """

    def __init__(
        self,
        num_envs: int,
        sim_dt: float,
        asset,
        mocap: MocapConfig | None = None,
        imu: ImuConfig | None = None,
        eskf: EskfConfig | None = None,
        spring: SpringConfig | None = None,
        pid_estimator: PidEstimatorConfig | None = None,
        safety: SafetyConfig | None = None,
        faults: FaultConfig | None = None,
        seed: int = 0,
        log_ticks: bool = False,
    ):
        self.mocap_cfg, self.imu_cfg = mocap or MocapConfig(), imu or ImuConfig()
        self.eskf_cfg, self.spring_cfg = eskf or EskfConfig(), spring or SpringConfig()
        self.pid_cfg, self.safety_cfg = pid_estimator or PidEstimatorConfig(), safety or SafetyConfig()
        self.faults = faults or FaultConfig()
        for c in (self.mocap_cfg, self.imu_cfg, self.eskf_cfg, self.spring_cfg, self.pid_cfg, self.safety_cfg, self.faults):
            c.validate()
        if not math.isclose(self.mocap_cfg.rate_hz, self.imu_cfg.rate_hz):
            raise ValueError(
                f"MocapConfig.rate_hz = {self.mocap_cfg.rate_hz} must equal ImuConfig.rate_hz = "
                f"{self.imu_cfg.rate_hz} (captures are stamped on IMU ticks)"
            )
        m = self.imu_cfg.rate_hz * sim_dt
        if m < 1 - 1e-9 or abs(m - round(m)) > 1e-6:
            raise ValueError(
                f"ImuConfig.rate_hz = {self.imu_cfg.rate_hz}: the sensor rate must be an integer "
                f"multiple of the simulator rate {1 / sim_dt:g} Hz"
            )
        lat = self.mocap_cfg.latency_s + self.mocap_cfg.latency_jitter_s
        if lat >= self.eskf_cfg.buffer_s:
            raise ValueError(
                f"EskfConfig.buffer_s = {self.eskf_cfg.buffer_s} must exceed the motion-capture " f"latency + jitter = {lat} s"
            )
        self.n, self.sim_dt, self.m = int(num_envs), float(sim_dt), int(round(m))
        self.h = self.sim_dt / self.m
        self.asset = asset
        self.g = np.asarray(asset.gravity, np.float64)
        self.foot_offset, self.q_max = float(asset.foot_offset), float(asset.joint_upper)
        zc = self.spring_cfg.contact_height if self.spring_cfg.contact_height is not None else self.foot_offset
        self.contact_height = float(zc)
        self.seed = seed
        self.rng = np.random.default_rng(seed)
        self.log_ticks = log_ticks

    # ------------------------------------------------------------------------------------
    def reset(self, truth0: dict) -> None:
        """Pre-flight calibration, then filters started on a noisy capture of ``truth0``
        (a :func:`read_truth` dict) at tick 0, at rest."""
        n, rng = self.n, self.rng
        self.imu = Imu(self.imu_cfg, n, rng, self.faults)
        self.mocap = MotionCapture(self.mocap_cfg, n, rng, self.faults)
        g_cal, a_cal = self.imu.stationary(self.g)
        self.cal_gyro_bias, self.cal_accel_bias = calibrate_biases(g_cal, a_cal, self.g)
        c = self.mocap_cfg
        p0 = truth0["p"] + c.pos_noise_std * rng.standard_normal((n, 3))
        q0 = quat_mul(truth0["q"], quat_exp(c.att_noise_std * rng.standard_normal((n, 3))))
        self.eskf = ErrorStateKF(self.eskf_cfg, n, self.h, self.g, accel_range=self.imu_cfg.accel_range)
        self.eskf.initialize(0, p0, q0, None, self.cal_gyro_bias, self.cal_accel_bias)
        self.eskf.newest_stamp[:] = 0  # the initial pose counts as fused at tick 0
        self.pid = PidEstimator(self.pid_cfg, n, self.h, self.g, self.cal_gyro_bias, self.cal_accel_bias)
        self.pid.reset(p0, euler_from_quat(q0))
        # the IMU runs before the first step: a tick-0 gyro reading gives the first body-rate estimate
        gyro0, _ = self.imu._read(truth0["w"], np.zeros((n, 3)))
        self.eskf.last_gyro = gyro0
        self.pid.omega = gyro0 - self.cal_gyro_bias
        self.spring = {
            s: SpringEstimator(
                n, self.foot_offset, self.q_max, self.contact_height, self.spring_cfg.rate_filter_hz, self.spring_cfg.rate_source
            )
            for s in ("eskf", "pid")
        }
        self.safety = SafetySupervisor(self.safety_cfg, n)
        self.mocap_p = p0.copy()
        self.tick = 0
        self.last_imu_tick = np.zeros(n, np.int64)
        self.last_radio_rx = np.zeros(n)
        self.last_health = np.zeros(n, np.int64)
        self.tick_log: list[dict] = []
        self.mocap.capture(0, 0.0, truth0["p"], truth0["q"])
        self._spring_out = {
            s: self.spring[s].update(p0[:, 2], q0, self.sim_dt, np.zeros(n), gyro0 - self.cal_gyro_bias) for s in self.spring
        }

    @property
    def time(self) -> float:
        return self.tick * self.h

    def advance(self, prev: dict, cur: dict) -> None:
        """Run the ticks of one simulator step from truth ``prev`` to ``cur`` (read_truth dicts)."""
        tt = interpolate_truth(prev, cur, self.sim_dt, self.m, self.g)
        h, cfg = self.h, self.safety_cfg
        for j in range(self.m):
            k = self.tick + 1
            t = k * h
            gyro, accel, valid = self.imu.sample(t, tt.omega_b[j], tt.f_b[j])
            self.last_imu_tick = np.where(valid, k, self.last_imu_tick)
            self.eskf.propagate(k, gyro, accel, valid)
            self.mocap.capture(k, t, tt.p[j], tt.q[j])
            arrived = self.mocap.arrivals(k)
            for smp in arrived:
                self.mocap_p = np.where(smp.mask[:, None], smp.p, self.mocap_p)
            _, rejected, _ = self.eskf.fuse(arrived)
            self.pid.step(gyro, accel, valid, arrived, k)
            self.tick = k
            e = self.eskf
            mocap_age = (k - e.newest_stamp) * h
            health = sample_health(cfg, e.p, e.v, e.q, e.finite(), rejected, mocap_age)
            imu_age = (k - self.last_imu_tick) * h
            radio_age = t - self.last_radio_rx
            self.safety.tick(t, health, imu_age, radio_age)
            self.last_health = health
            if self.log_ticks:
                self.tick_log.append(
                    {
                        "t": t,
                        "health": health.copy(),
                        "imu_age": imu_age.copy(),
                        "mocap_age": mocap_age.copy(),
                        "radio_age": radio_age.copy(),
                        "tripped": self.safety.tripped.copy(),
                        "reason": self.safety.reason.copy(),
                    }
                )
        e, pe = self.eskf, self.pid
        self._spring_out = {
            "eskf": self.spring["eskf"].update(e.p[:, 2], e.q, self.sim_dt, e.v[:, 2], e.body_rate()),
            "pid": self.spring["pid"].update(pe.p[:, 2], pe.q, self.sim_dt, pe.v[:, 2], pe.omega),
        }

    def radio_receive(self, t: float, received) -> None:
        """Record that a command packet reached the environments in ``received`` (N,) at ``t`` [s]."""
        self.last_radio_rx = np.where(received, t, self.last_radio_rx)

    def estimate(self, source: str = "eskf") -> dict:
        """The current estimate as a dict (keys: :data:`ESTIMATE_KEYS`, minus ``dt`` and ``target``)."""
        if source == "eskf":
            e = self.eskf
            p, v, q, w = e.p.copy(), e.v.copy(), e.q.copy(), e.body_rate()
        elif source == "pid":
            e = self.pid
            p, v, q, w = e.p.copy(), e.v.copy(), e.q, e.omega.copy()
        else:
            raise ValueError(f"estimate source must be 'eskf' or 'pid', got {source!r}")
        qs, qd, c = self._spring_out[source]
        return {
            "t": self.time,
            "p": p,
            "v": v,
            "q_wxyz": q,
            "euler": euler_from_quat(q),
            "omega_b": w,
            "z": p[:, 2].copy(),
            "vz": v[:, 2].copy(),
            "q_s": qs,
            "qd_s": qd,
            "contact": c,
            "mocap_p": self.mocap_p.copy(),
            "source": source,
        }


class EstimatedController(Controller):
    """Run ``inner`` (a Controller or a ``--controller`` spec) on estimated state.

    Keyword arguments: the configs of :class:`EstimationStack`; ``seed`` for all noise;
    ``estimator`` ``"auto"`` (the PID stack's own estimator for ``compute_from_estimate`` consumers
    and the PID controller, the ESKF otherwise), ``"eskf"`` or ``"pid"``; ``policy_dt`` [s] the command period (default: the inner
    controller's ``control_dt``, else 0.01 s for observation consumers (ONNX at 100 Hz) and the
    simulator step otherwise); ``mode`` ``"estimated"`` (default) or ``"monitor"`` (the inner
    controller runs on truth, the stack runs alongside and is only logged: estimator evaluation on
    the truth-run trajectory; safety never acts). In estimated mode an inner controller's
    ``obs_noise_std`` (the synthetic observation noise of training and truth runs) is set to 0
    unless ``keep_obs_noise``: the modelled sensors are the noise. ``log_ticks`` keeps a per-tick
    record (``stack.tick_log``: health bits, IMU / capture / radio ages, trip state).
    """

    def __init__(
        self,
        inner,
        *,
        mocap: MocapConfig | None = None,
        imu: ImuConfig | None = None,
        eskf: EskfConfig | None = None,
        spring: SpringConfig | None = None,
        pid_estimator: PidEstimatorConfig | None = None,
        safety: SafetyConfig | None = None,
        faults: FaultConfig | None = None,
        seed: int = 0,
        estimator: str = "auto",
        policy_dt: float | None = None,
        mode: str = "estimated",
        log_ticks: bool = False,
        keep_obs_noise: bool = False,
    ):
        if isinstance(inner, str):
            from warphop.controllers import parse_controller

            inner = parse_controller(inner)
        check_controller(inner, "EstimatedController(inner)")
        if mode not in ("estimated", "monitor"):
            raise ValueError(f"EstimatedController: mode must be 'estimated' or 'monitor', got {mode!r}")
        if estimator not in ("auto", "eskf", "pid"):
            raise ValueError(f"EstimatedController: estimator must be 'auto', 'eskf' or 'pid', got {estimator!r}")
        self.inner, self.mode = inner, mode
        if mode == "estimated" and not keep_obs_noise and getattr(inner, "obs_noise_std", 0.0):
            # synthetic observation noise stands in for sensors; here the sensors are modelled
            inner.obs_noise_std = 0.0
        qual = f"{type(inner).__module__}.{type(inner).__qualname__}"
        fields = getattr(inner, "state_inputs", None)
        auto = "eskf"
        if fields is None and qual in STATE_INPUTS:
            fields, auto = STATE_INPUTS[qual]
        if isinstance(inner, ObservationConsumer):
            self.protocol = "obs"
        elif isinstance(inner, EstimateConsumer):
            self.protocol, auto = "estimate", "pid"
        elif fields is not None:
            bad = [f for f in fields if f not in ESTIMABLE_FIELDS]
            if bad:
                raise ControllerSpecError(
                    f"controller {inner.name!r} reads State fields {bad} that the deployment "
                    f"stack does not estimate (estimable: {', '.join(ESTIMABLE_FIELDS)})"
                )
            self.protocol = "state"
        elif isinstance(inner, ConstantController):
            self.protocol = "open_loop"
        elif mode == "monitor":
            self.protocol = "truth"
        else:
            raise ControllerSpecError(
                f"controller {getattr(inner, 'name', type(inner).__name__)!r} cannot run on estimated state: it has "
                "neither compute_from_obs(obs) nor compute_from_estimate(est) nor state_inputs "
                "(see docs/deployment.md, 'Controller protocol')"
            )
        if estimator == "auto":
            estimator = auto
        self.source = estimator
        self.policy_dt = policy_dt
        self.configs = dict(
            mocap=mocap, imu=imu, eskf=eskf, spring=spring, pid_estimator=pid_estimator, safety=safety, faults=faults
        )
        self.seed, self.log_ticks = seed, log_ticks
        self.rotors_on = inner.rotors_on
        self.name = f"estimated({inner.name})" if mode == "estimated" else f"monitor({inner.name})"
        self.control_dt = getattr(inner, "control_dt", None)

    def set_target(self, target) -> None:
        super().set_target(target)
        self.inner.set_target(target)

    def reset(self, sim, state, control) -> None:
        n = sim.num_envs
        if self.target is None:
            self.set_target(np.tile(np.array([0.0, 0.0, 1.3], np.float32), (n, 1)))
        self.stack = EstimationStack(n, sim.dt, sim.asset, seed=self.seed, log_ticks=self.log_ticks, **self.configs)
        self.prev = read_truth(state)
        self.stack.reset(self.prev)
        self.shadow = None
        if self.protocol == "state" and self.mode == "estimated":
            self.shadow = sim.state()
            self._fill_shadow(self.stack.estimate(self.source), state)
            self.inner.reset(sim, self.shadow, control)
        else:
            self.inner.reset(sim, state, control)
        self.rotors_on = self.inner.rotors_on
        control.rotors_on = self.rotors_on
        pdt = self.policy_dt if self.policy_dt is not None else self.control_dt
        if pdt is None:
            pdt = 0.01 if self.protocol == "obs" else sim.dt
        self.period = max(1, int(round(pdt / sim.dt)))
        self.sim_dt = sim.dt
        self.faults = self.stack.faults
        self.fault_mask = self.faults.mask(n)
        self.action_hist = np.zeros((n, 20), np.float32)
        self.u_open = control.u_target.numpy().astype(np.float64)
        self.mcu_cmd = self.u_open.copy()  # what the vehicle holds (the last command it received)
        if self.protocol == "obs":
            from warphop.observation import OBS_DIM

            d = sim.device
            self._wp = {
                k: wp.zeros(n, dtype=dt_, device=d)
                for k, dt_ in (
                    ("p", wp.vec3),
                    ("v", wp.vec3),
                    ("q", wp.quat),
                    ("w", wp.vec3),
                    ("qs", float),
                    ("qsd", float),
                    ("c", float),
                    ("target", wp.vec3),
                )
            }
            self._wp["hist"] = wp.zeros((n, 20), dtype=float, device=d)
            self._wp["obs"] = wp.zeros((n, OBS_DIM), dtype=float, device=d)
        self.log: list[dict] = []

    # ------------------------------------------------------------------------------------
    def observation(self, est: dict):
        """The (N, 37) observation of paper §II-D from an ESKF estimate and the action history
        (via :func:`warphop.observation.observe`; no added noise: the sensors are noisy)."""
        from warphop.observation import observe

        a = self._wp
        a["p"].assign(est["p"].astype(np.float32))
        a["v"].assign(est["v"].astype(np.float32))
        a["q"].assign(wxyz_to_xyzw(est["q_wxyz"]).astype(np.float32))
        a["w"].assign(est["omega_b"].astype(np.float32))
        a["qs"].assign(est["q_s"].astype(np.float32))
        a["qsd"].assign(est["qd_s"].astype(np.float32))
        a["c"].assign(est["contact"].astype(np.float32))
        a["target"].assign(np.asarray(self.target, np.float32))
        a["hist"].assign(self.action_hist)
        observe(a["p"], a["v"], a["q"], a["w"], a["qs"], a["qsd"], a["c"], a["target"], a["hist"], a["obs"])
        try:
            return wp.to_torch(a["obs"]).cpu()  # on the host, as PolicyController hands its actor
        except Exception:  # torch not installed: numpy
            return a["obs"].numpy()

    def _command(self, est: dict, sim, state, t: int, control) -> np.ndarray:
        if self.protocol == "obs":
            act = self.inner.compute_from_obs(self.observation(est))
            act = act.detach().cpu().numpy() if hasattr(act, "detach") else np.asarray(act)
            act = np.asarray(act, np.float64).reshape(self.stack.n, 4)
            self.action_hist = np.concatenate([self.action_hist[:, 4:], act.astype(np.float32)], axis=1)
            return np.clip(0.5 * act + 0.5, 0.0, 1.0)
        if self.protocol == "estimate":
            e = dict(est, dt=self.period * self.sim_dt, target=np.asarray(self.target, np.float64))
            return np.asarray(self.inner.compute_from_estimate(e), np.float64).reshape(self.stack.n, 4)
        if self.protocol == "state":
            self._fill_shadow(est, state)
            self.inner.compute(sim, self.shadow, t, control)
            return control.u_target.numpy().astype(np.float64)
        return self.u_open

    def _fill_shadow(self, est: dict, truth_state) -> None:
        """Write the estimate into the shadow State (the foot point from geometry); the motor
        command history is the vehicle's own, so it is copied from the simulator."""
        sh = self.shadow
        q = est["q_wxyz"]
        sh.body_p.assign(est["p"].astype(np.float32))
        sh.body_v.assign(est["v"].astype(np.float32))
        sh.body_q.assign(wxyz_to_xyzw(q).astype(np.float32))
        sh.body_w.assign(est["omega_b"].astype(np.float32))
        sh.leg_q.assign(est["q_s"].astype(np.float32))
        sh.leg_qd.assign(est["qd_s"].astype(np.float32))
        sh.contact.assign(est["contact"].astype(np.float32))
        axis = quat_to_rot(q)[:, :, 2]  # body +Z in world
        foot = est["p"] + axis * (est["q_s"] - self.stack.foot_offset)[:, None]
        sh.foot_p.assign(foot.astype(np.float32))
        for f in ("motor_u", "motor_hist", "rotor_thrust", "ground"):
            wp.copy(getattr(sh, f), getattr(truth_state, f))

    def compute(self, sim, state, t, control) -> None:
        cur = read_truth(state)
        st = self.stack
        if t > 0:
            st.advance(self.prev, cur)
        self.prev = cur
        est = st.estimate(self.source)
        now = t * sim.dt
        if self.mode == "monitor":  # no radio in the loop: every command counts as received
            st.radio_receive(now, np.ones(st.n, bool))
            self.inner.compute(sim, state, t, control)
            self._log(est, cur, control.u_target.numpy())
            return
        if t % self.period == 0:
            u = self._command(est, sim, state, t, control)
            if self.faults.window("command_fault", now):
                u = np.where(self.fault_mask[:, None], np.nan, u)
            received = st.rng.random(st.n) >= self.faults.radio_loss_prob
            if self.faults.window("radio_outage", now):
                received &= ~self.fault_mask
            self.mcu_cmd = np.where(received[:, None], u, self.mcu_cmd)
            st.radio_receive(now, received)
            st.safety.check_command(now, u, received)
        out = st.safety.apply(self.mcu_cmd)
        control.u_target.assign(out.astype(np.float32))
        self._log(est, cur, out)

    def _log(self, est, truth, u) -> None:
        st = self.stack
        s = st.safety
        self.log.append(
            {
                "p": est["p"],
                "v": est["v"],
                "q": est["q_wxyz"],
                "w": est["omega_b"],
                "qs": est["q_s"],
                "qsd": est["qd_s"],
                "contact": est["contact"],
                "tripped": s.tripped.copy(),
                "reason": s.reason.copy(),
                "u_cmd": np.asarray(u, np.float64).copy(),
                "health": st.last_health.copy(),
                "eskf_p": st.eskf.p.copy(),
                "eskf_v": st.eskf.v.copy(),
                "eskf_q": st.eskf.q.copy(),
                "pid_p": st.pid.p.copy(),
                "pid_v": st.pid.v.copy(),
                "pid_q": st.pid.q,
            }
        )

    # ------------------------------------------------------------------------------------
    def history(self, length: int | None = None) -> dict[str, np.ndarray]:
        """The logged estimates as arrays (T, N, ...) named ``est_p est_v est_q est_w est_qs est_qsd
        est_contact`` (from the estimator the controller used), ``eskf_p eskf_v eskf_q`` and ``pid_p
        pid_v pid_q`` (both estimators, for comparisons), ``safety_tripped safety_reason est_u_cmd``
        (the command after the supervisor) and ``est_health`` (sample_health bits of the last
        tick); sample k is what the controller used at step k. ``length`` pads with NaN (0 for integer/bool keys) to match a
        trajectory (which has one more sample: the final state no controller saw)."""
        out = {}
        if not self.log:
            raise ValueError("EstimatedController.history: nothing logged yet (run a rollout first)")
        for k in self.log[0]:
            a = np.stack([r[k] for r in self.log])
            if length is not None and length > len(a):
                pad = np.zeros((length - len(a),) + a.shape[1:], a.dtype)
                if a.dtype.kind == "f":
                    pad[:] = np.nan
                a = np.concatenate([a, pad])
            name = {"tripped": "safety_tripped", "reason": "safety_reason", "u_cmd": "est_u_cmd", "health": "est_health"}.get(
                k, k if k.startswith(("eskf_", "pid_")) else "est_" + k
            )
            out[name] = a
        return out

    def summary(self, arrays: dict) -> dict:
        """Estimation errors vs truth and safety trips of a finished rollout's ``arrays``."""
        h = self.history()
        err = estimation_errors(arrays, h)
        s = self.stack.safety
        err["safety"] = [
            {
                "env": i,
                "tripped": bool(s.tripped[i]),
                "reason": r,
                "trip_time": None if math.isnan(s.trip_time[i]) else float(s.trip_time[i]),
            }
            for i, r in zip(range(min(s.n, 8)), s.reason_names())
        ]
        err["estimator"], err["protocol"] = self.source, self.protocol
        return err


def estimation_errors(truth: dict, est: dict, start: int = 0) -> dict:
    """RMS errors of logged estimates (:meth:`EstimatedController.history`) against a trajectory's
    truth arrays, over samples ``start`` .. T_est - 1 and all environments.

    Returns pos_rms_m, vel_rms_mps, att_rms_deg, att_max_deg, omega_rms_radps, qs_rms_m,
    qsd_rms_mps, contact_agreement (fraction of samples where 1[z_hat < 0.295 m] equals the
    truth's c_t = 1[q_s > 0.002 m]).
    """
    T = len(est["est_p"])
    sl = slice(start, T)
    tp, ep = truth["p"][sl], est["est_p"][sl]
    ok = np.all(np.isfinite(ep), axis=-1)

    def rms(x):
        return float(np.sqrt(np.mean(x[ok] ** 2))) if ok.any() else float("nan")

    ang = quat_angle(truth["q"][sl], est["est_q"][sl])
    return {
        "pos_rms_m": rms(np.linalg.norm(ep - tp, axis=-1)),
        "vel_rms_mps": rms(np.linalg.norm(est["est_v"][sl] - truth["v"][sl], axis=-1)),
        "att_rms_deg": float(np.degrees(rms(ang))),
        "att_max_deg": float(np.degrees(np.max(ang[ok]))) if ok.any() else float("nan"),
        "omega_rms_radps": rms(np.linalg.norm(est["est_w"][sl] - truth["w"][sl], axis=-1)),
        "qs_rms_m": rms(est["est_qs"][sl] - truth["qs"][sl]),
        "qsd_rms_mps": rms(est["est_qsd"][sl] - truth["qsd"][sl]),
        "contact_agreement": float(np.mean((est["est_contact"][sl] > 0.5)[ok] == (truth["contact"][sl] > 0.5)[ok])),
    }
