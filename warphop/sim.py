"""Host side of the simulator: Model / State / Control and ``Simulator.step``.

Follows Newton's split: a :class:`Model` holds what does not change during a rollout (the asset's
parameters as a ``HopperParams`` struct plus per-environment arrays that domain randomisation or
gradient-based tuning may change), a :class:`State` holds what does, a :class:`Control` holds the
motor command. ``Simulator.step(state_in, state_out, control)`` advances one control step
(``model.dt``: the asset's 0.01 s, or ``SimConfig.control_dt``) with one kernel launch; double-buffered
states keep it differentiable.

Arrays live on the simulator's device (``cpu`` by default, ``cuda`` unchanged). ``State.torch()``
gives zero-copy torch views for the env.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Protocol, Sequence, runtime_checkable

import numpy as np
import warp as wp

from warphop.asset import HopperAsset, load_asset
from warphop.kernels.dynamics import BODY_POINTS_MAX, BodyPoints, HopperParams, make_step_kernel

__all__ = [
    "SimConfig",
    "resolve_control_dt",
    "body_point_count",
    "Actuation",
    "Model",
    "State",
    "Control",
    "Simulator",
    "STATE_FIELDS",
    "STEP_FIELDS",
    "allocate_state",
    "Backend",
    "initial_conditions",
]


@dataclasses.dataclass
class SimConfig:
    """Integrator settings (not physics: the physics is in the USD asset)."""

    substeps: int = 8
    """Physics substeps per 10 ms control step (1.25 ms each). tests/test_dynamics.py shows
    halving the substep changes the passive rebound height by 0.6% (the design bound: < 1 %)."""
    pgs_iterations: int = 2
    """Projected Gauss-Seidel sweeps over contact, friction and joint stops per substep."""
    baumgarte: float = 0.2
    """Fraction of an existing penetration corrected per substep (speculative contacts prevent
    most penetration; this only mops up rotation-induced residue)."""
    friction_reg: float = 1e-6
    """Smoothing of the friction cap [N s] so gradients exist through stick/slip."""
    requires_grad: bool = False
    """Allocate gradient buffers for states and the differentiable model arrays."""
    body_collision: bool = True
    """The main body's collision prims touch the ground too (docs/dynamics.md, "Body-ground
    contact"); False builds the foot-only kernel. While the body stays clear of the ground both
    give the same numbers bit for bit."""
    control_dt: float | None = None
    """Control step [s]; None (default) = the asset's ``warphop:controlDt`` (0.01 s). Another
    value (0.005 s for the paper's 200 Hz PID, §III-A) keeps the physics substep: the kernel runs
    ``substeps * control_dt / asset_dt`` substeps (must be a whole number >= 1), the motor lag uses
    alpha = control_dt / (tau_m + control_dt), and delays given in asset steps become
    ``round(d * asset_dt / control_dt)`` simulator steps (:meth:`Actuation.delay_steps`)."""


def resolve_control_dt(asset: HopperAsset, config: SimConfig) -> tuple[float, int]:
    """(control step [s], kernel substeps per control step) for an asset and a config.

    With ``config.control_dt`` None this is (asset dt, ``config.substeps``) unchanged; otherwise the
    substep count scales so the substep length ``asset_dt / config.substeps`` stays the same.
    """
    if config.control_dt is None:
        return float(asset.control_dt), int(config.substeps)
    dt = float(config.control_dt)
    if not math.isfinite(dt) or dt <= 0:
        raise ValueError(f"SimConfig.control_dt must be a positive number of seconds, got {config.control_dt}")
    x = config.substeps * dt / asset.control_dt
    sub = int(round(x))
    if sub < 1 or abs(x - sub) > 1e-6:
        raise ValueError(
            f"SimConfig.control_dt = {dt} s with substeps = {config.substeps} per {asset.control_dt} s "
            f"asset step gives {x:g} substeps per control step; it must be a whole number >= 1"
        )
    return dt, sub


def _vec(v) -> wp.vec3:
    return wp.vec3(float(v[0]), float(v[1]), float(v[2]))


def make_params(asset: HopperAsset, config: SimConfig) -> HopperParams:
    """Build the kernel parameter struct from an asset (all physics) and a config (numerics);
    ``dt`` is the control step (:func:`resolve_control_dt`)."""
    P = HopperParams()
    P.gravity = _vec(asset.gravity)
    P.body_mass = asset.body_mass
    P.leg_mass = asset.leg_mass
    P.inertia = _vec(np.add(asset.body_inertia, asset.leg_inertia))
    P.inv_body_mass = 1.0 / asset.body_mass
    P.inv_leg_mass = 1.0 / asset.leg_mass
    P.inv_inertia_z = 1.0 / (asset.body_inertia[2] + asset.leg_inertia[2])
    P.leg_com_z = asset.leg_com[2]
    P.foot_z = -asset.foot_offset
    P.q_lower = asset.joint_lower
    P.q_upper = asset.joint_upper
    P.joint_max_force = asset.joint_max_force
    P.joint_max_vel = asset.joint_max_velocity
    P.friction = asset.friction_dynamic
    P.contact_threshold = asset.contact_threshold
    R = asset.rotors
    P.rotor_x = wp.vec4(*[r.position[0] for r in R])
    P.rotor_y = wp.vec4(*[r.position[1] for r in R])
    P.thrust_c2 = wp.vec4(*[r.thrust_coeffs[0] for r in R])
    P.thrust_c1 = wp.vec4(*[r.thrust_coeffs[1] for r in R])
    P.thrust_c0 = wp.vec4(*[r.thrust_coeffs[2] for r in R])
    P.yaw_coeff = wp.vec4(*[r.spin * r.yaw_coeff for r in R])
    P.dt = resolve_control_dt(asset, config)[0]
    P.baumgarte = config.baumgarte
    P.friction_reg = config.friction_reg
    pts = np.asarray(asset.body_collision_points, np.float64).reshape(-1, 4)
    if len(pts) > BODY_POINTS_MAX:
        raise ValueError(
            f"{asset.path}: the main body has {len(pts)} collision points (box corners and "
            f"spheres); the kernels take at most {BODY_POINTS_MAX}"
        )
    rows = np.zeros((BODY_POINTS_MAX, 4), np.float32)
    rows[: len(pts)] = pts
    P.body_points = BodyPoints(*rows.ravel().tolist())
    P.body_reach = float(np.max(np.linalg.norm(pts[:, :3], axis=1) + pts[:, 3])) if len(pts) else 0.0
    P.body_friction = asset.body_friction_dynamic
    return P


def body_point_count(asset: HopperAsset, config: SimConfig) -> int:
    """Contact points of the main body the step kernel checks: all of the asset's, or 0 when
    ``config.body_collision`` is off (the foot-only kernel)."""
    return len(asset.body_collision_points) if config.body_collision else 0


class Actuation:
    """Per-environment actuation arrays, shape (num_envs,), at the asset's nominal values.

    Shared by the fused :class:`Model` and the Newton backend, so domain randomisation and tuning
    address both engines the same way:

    * ``motor_tau`` motor time constant tau_m [s], ``motor_delay`` delay d [simulator control steps]
    * ``eff_force`` thrust effectiveness eta_F, ``eff_torque`` torque effectiveness eta_tau (vec3)

    ``dt`` is the control step [s] (default the asset's). Delays are stored and set in steps of
    ``dt``; the asset's delay and range (in asset steps) are converted with :meth:`delay_steps`,
    so at the asset's rate nothing changes.
    """

    def __init__(self, asset: HopperAsset, num_envs: int, device=None, requires_grad: bool = False, dt: float | None = None):
        if num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        self.num_envs = int(num_envs)
        self.device = wp.get_device(device)
        self.asset_dt = float(asset.control_dt)
        self.dt = self.asset_dt if dt is None else float(dt)
        self.max_delay = self.delay_steps(asset.motor_delay_range[1])
        n, d, rg = self.num_envs, self.device, requires_grad
        self.motor_tau = wp.array(np.full(n, asset.motor_time_constant, np.float32), dtype=float, device=d, requires_grad=rg)
        self.motor_delay = wp.array(np.full(n, self.delay_steps(asset.motor_delay_steps), np.int32), dtype=wp.int32, device=d)
        self.eff_force = wp.array(np.ones(n, np.float32), dtype=float, device=d, requires_grad=rg)
        self.eff_torque = wp.array(np.ones((n, 3), np.float32), dtype=wp.vec3, device=d, requires_grad=rg)

    def delay_steps(self, delay_asset_steps):
        """A delay in asset control steps (the paper's 10 ms steps) as simulator steps:
        ``round(d * asset_dt / dt)`` (the identity at the asset's rate)."""
        r = np.rint(np.asarray(delay_asset_steps, np.float64) * (self.asset_dt / self.dt)).astype(np.int64)
        return r if r.ndim else int(r)

    def set_motor_delay(self, delay) -> None:
        """Set the per-environment delay in simulator steps (int or array of ints in [0, max_delay]);
        convert paper delays (10 ms steps) with :meth:`delay_steps` first when ``dt`` differs."""
        arr = np.broadcast_to(np.asarray(delay, dtype=np.int64), (self.num_envs,))
        if arr.min() < 0 or arr.max() > self.max_delay:
            raise ValueError(
                f"motor delay must lie in [0, {self.max_delay}] steps (asset warphop:motorDelayRange), "
                f"got {arr.min()}..{arr.max()}"
            )
        self.motor_delay.assign(arr.astype(np.int32))

    @property
    def history_len(self) -> int:
        """Columns of the target-command history (the longest delay, at least 1)."""
        return max(self.max_delay, 1)


class Model(Actuation):
    """Static description of N hoppers: the asset's parameters and per-environment arrays.

    Besides the :class:`Actuation` arrays, ``leg_ke`` (spring stiffness k_s [N/m]) and ``leg_kd``
    (damping d_s [N s/m]), shape (num_envs,), start at the asset's values; domain randomisation and
    tuning overwrite them.
    """

    def __init__(self, asset: HopperAsset, num_envs: int, config: SimConfig, device: str | None = None):
        dt, self.substeps = resolve_control_dt(asset, config)
        super().__init__(asset, num_envs, device, config.requires_grad, dt=dt)
        self.asset = asset
        self.config = config
        self.params = make_params(asset, config)
        n, d, rg = self.num_envs, self.device, config.requires_grad
        self.leg_ke = wp.array(np.full(n, asset.spring_stiffness, np.float32), dtype=float, device=d, requires_grad=rg)
        self.leg_kd = wp.array(np.full(n, asset.spring_damping, np.float32), dtype=float, device=d, requires_grad=rg)


def initial_conditions(num_envs: int, pos, vel, quat_wxyz, omega, u0):
    """Validate and broadcast ``reset`` arguments over environments (shared by both backends).

    Returns float32 contiguous arrays: pos (N, 3), vel (N, 3), quat (N, 4) in Warp's (x, y, z, w)
    order, normalised, omega (N, 3), u0 (N,).
    """
    n = num_envs

    def vec3(name, x):
        a = np.ascontiguousarray(np.broadcast_to(np.asarray(x, np.float32), (n, 3)))
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{name} must be finite, got {a[~np.isfinite(a).all(axis=1)][0]}")
        return a

    q = np.broadcast_to(np.asarray(quat_wxyz, np.float64), (n, 4)).copy()
    norm = np.linalg.norm(q, axis=1, keepdims=True)
    if not np.all(np.isfinite(q)) or np.any(norm < 1e-9):
        raise ValueError("quat_wxyz must be a finite non-zero quaternion (w, x, y, z)")
    q = np.ascontiguousarray((q / norm)[:, [1, 2, 3, 0]].astype(np.float32))
    u0 = np.ascontiguousarray(np.broadcast_to(np.asarray(u0, np.float32), (n,)))
    return vec3("pos", pos), vec3("vel", vel), q, vec3("omega", omega), u0


STATE_FIELDS: dict[str, type] = {
    "body_p": wp.vec3,
    "body_v": wp.vec3,
    "body_q": wp.quat,
    "body_w": wp.vec3,
    "leg_q": wp.float32,
    "leg_qd": wp.float32,
    "motor_u": wp.vec4,
    "motor_hist": wp.vec4,
    "rotor_thrust": wp.vec4,
    "foot_p": wp.vec3,
    "contact": wp.float32,
    "ground": wp.float32,
}
"""The state arrays of N hoppers and their Warp dtypes, one table for every backend (:class:`State`,
``warphop.newton_backend.NewtonState``) and the differentiable bridge (``warphop.tuning.differentiable``).
Each is shape (num_envs,), ``motor_hist`` (num_envs, history_len); meanings in :class:`State`."""

STEP_FIELDS = ("body_p", "body_v", "body_q", "body_w", "leg_q", "leg_qd", "motor_u", "motor_hist")
"""The fields a control step reads and writes (the rest are outputs of the last step)."""


def allocate_state(obj, num_envs: int, history_len: int, device, requires_grad: bool = False) -> None:
    """Set every :data:`STATE_FIELDS` array on ``obj``: zeros, ``body_q`` the identity rotation."""
    for f, dtype in STATE_FIELDS.items():
        shape = (num_envs, history_len) if f == "motor_hist" else num_envs
        setattr(obj, f, wp.zeros(shape, dtype=dtype, device=device, requires_grad=requires_grad))
    obj.body_q = wp.array(
        np.tile(np.array([0, 0, 0, 1], np.float32), (num_envs, 1)), dtype=wp.quat, device=device, requires_grad=requires_grad
    )


class State:
    """Dynamic state of N hoppers (all arrays shape (num_envs,) unless noted).

    * ``body_p`` main-body COM position, world [m]; ``body_v`` its velocity, world [m/s]
    * ``body_q`` orientation, ``wp.quat`` (x, y, z, w; files and observations use w, x, y, z)
    * ``body_w`` angular velocity, body frame [rad/s]
    * ``leg_q`` compression q_s [m]; ``leg_qd`` its rate [m/s]
    * ``motor_u`` realized commands u_t in [0, 1]; ``motor_hist`` past targets, shape (num_envs, H):
      column j holds u_target of step t-1-j
    * outputs of the last step: ``rotor_thrust`` F_i [N], ``foot_p`` foot contact point, world [m],
      ``contact`` c_t = 1[q_s > 0.002 m] (paper eq. 9), ``ground`` 1 if the foot touched the
      ground in the last substep
    * ``contact_vz``: the main body's COM vertical velocity [m/s] at the end of the step's first
      substep with foot contact, NaN if none had it (where a touchdown is read, the trajectory's
      ``vz_contact``); a record outside ``FIELDS``, so :meth:`numpy` and :meth:`torch` leave it out
    """

    FIELDS = tuple(STATE_FIELDS)

    def __init__(self, model: Model, requires_grad: bool = False):
        n, d = model.num_envs, model.device
        allocate_state(self, n, model.history_len, d, requires_grad)
        self.contact_vz = wp.full(n, wp.nan, dtype=float, device=d)
        self.model = model

    def numpy(self) -> dict[str, np.ndarray]:
        """Host copies of every array; quaternions converted to (w, x, y, z)."""
        out = {f: getattr(self, f).numpy().copy() for f in self.FIELDS}
        out["body_q"] = out["body_q"][:, [3, 0, 1, 2]]
        return out

    def torch(self) -> dict:
        """Zero-copy torch views of every array (quaternions stay x, y, z, w)."""
        return {f: wp.to_torch(getattr(self, f)) for f in self.FIELDS}


@runtime_checkable
class Backend(Protocol):
    """What every simulator backend offers (:class:`Simulator`, ``warphop.newton_backend.NewtonSimulator``):
    the explicit State / Control API the rollouts, controllers and experiments are written against."""

    num_envs: int
    asset: HopperAsset

    def state(self):
        """A fresh state (arrays of :data:`STATE_FIELDS`)."""

    def control(self) -> "Control":
        """A fresh control (``u_target``, ``rotors_on``)."""

    def reset(
        self, state, pos=(0.0, 0.0, 1.0), vel=(0.0, 0.0, 0.0), quat_wxyz=(1.0, 0.0, 0.0, 0.0), omega=(0.0, 0.0, 0.0), u0=0.0
    ) -> None:
        """Place every environment at rest-leg initial conditions."""

    def step(self, state_in, state_out, control, dt=None) -> None:
        """Advance one control step from ``state_in`` into ``state_out``."""


class Control:
    """Motor command for one control step.

    * ``u_target`` normalized target commands in [0, 1] (PWM / 1000), shape (num_envs,) of vec4
    * ``rotors_on``: False switches the rotors off entirely (no thrust-map offset), for the
      passive analytic checks; the ``off`` controller of ``warphop simulate``.

    ``u_target`` may be an existing array (e.g. one row of a differentiable command sequence).
    """

    def __init__(self, model: Actuation, requires_grad: bool = False, u_target: wp.array | None = None):
        if u_target is None:
            u_target = wp.zeros(model.num_envs, dtype=wp.vec4, device=model.device, requires_grad=requires_grad)
        self.u_target = u_target
        self.rotors_on = True


class Simulator:
    """N hoppers stepped by the fused Warp kernel.

    Example::

        sim = Simulator(num_envs=1024)
        s0, s1 = sim.state(), sim.state()
        sim.reset(s0, pos=(0, 0, 1.2))
        c = sim.control()
        for _ in range(200):
            sim.step(s0, s1, c)
            s0, s1 = s1, s0
    """

    def __init__(
        self,
        num_envs: int = 1,
        asset: HopperAsset | str | None = None,
        config: SimConfig | None = None,
        device: str | None = "cpu",
    ):
        self.config = config or SimConfig()
        if self.config.substeps < 1 or self.config.pgs_iterations < 1:
            raise ValueError(
                f"substeps and pgs_iterations must be >= 1, got {self.config.substeps}, " f"{self.config.pgs_iterations}"
            )
        if not isinstance(asset, HopperAsset):
            asset = load_asset(asset)
        self.asset = asset
        self.model = Model(asset, num_envs, self.config, device)
        self.device = self.model.device
        self.num_envs = self.model.num_envs
        self.dt = self.model.dt
        self.substeps = self.model.substeps  # kernel substeps per control step (scaled with control_dt)
        self.actuation: Actuation = self.model  # the per-env actuation arrays (same name on the Newton backend)
        self._kernel = make_step_kernel(self.substeps, self.config.pgs_iterations, body_point_count(self.asset, self.config))

    # -- allocation ------------------------------------------------------------------------
    def state(self, requires_grad: bool | None = None) -> State:
        rg = self.config.requires_grad if requires_grad is None else requires_grad
        return State(self.model, requires_grad=rg)

    def control(self, requires_grad: bool | None = None) -> Control:
        rg = self.config.requires_grad if requires_grad is None else requires_grad
        return Control(self.model, requires_grad=rg)

    # -- initial conditions -----------------------------------------------------------------
    def reset(
        self,
        state: State,
        pos: Sequence[float] | np.ndarray = (0.0, 0.0, 1.0),
        vel: Sequence[float] | np.ndarray = (0.0, 0.0, 0.0),
        quat_wxyz: Sequence[float] | np.ndarray = (1.0, 0.0, 0.0, 0.0),
        omega: Sequence[float] | np.ndarray = (0.0, 0.0, 0.0),
        u0: float | np.ndarray = 0.0,
    ) -> None:
        """Set every environment's state (arguments broadcast over environments).

        The leg starts uncompressed and at rest, motors at ``u0`` with a history of ``u0``.
        """
        pos, vel, q, om, u0 = initial_conditions(self.num_envs, pos, vel, quat_wxyz, omega, u0)
        state.body_p.assign(pos)
        state.body_v.assign(vel)
        state.body_q.assign(q)
        state.body_w.assign(om)
        state.leg_q.zero_()
        state.leg_qd.zero_()
        u4 = np.repeat(u0[:, None], 4, axis=1)
        state.motor_u.assign(u4)
        state.motor_hist.assign(np.repeat(u4[:, None, :], self.model.history_len, axis=1))
        state.rotor_thrust.zero_()
        foot = pos.copy()
        foot[:, 2] -= self.asset.foot_offset
        state.foot_p.assign(foot)
        state.contact.zero_()
        state.ground.zero_()
        if hasattr(state, "contact_vz"):
            state.contact_vz.fill_(wp.nan)

    # -- stepping ---------------------------------------------------------------------------
    def step(self, state_in: State, state_out: State, control: Control, dt: float | None = None) -> None:
        """Advance one control step from ``state_in`` into ``state_out`` (distinct objects)."""
        if dt is not None and not math.isclose(dt, self.dt, rel_tol=1e-9):
            raise ValueError(
                f"dt is fixed at construction (SimConfig.control_dt, default the asset's "
                f"warphop:controlDt) = {self.dt} s, got {dt}"
            )
        if state_in is state_out:
            raise ValueError("step needs distinct state_in and state_out (double buffering keeps it differentiable)")
        m = self.model
        contact_vz = getattr(state_out, "contact_vz", None)
        if contact_vz is None:  # a duck-typed state without the record: write it to scratch
            if getattr(self, "_scratch_contact_vz", None) is None:
                self._scratch_contact_vz = wp.full(self.num_envs, wp.nan, dtype=float, device=self.device)
            contact_vz = self._scratch_contact_vz
        wp.launch(
            self._kernel,
            dim=self.num_envs,
            inputs=[
                m.params,
                m.leg_ke,
                m.leg_kd,
                m.motor_tau,
                m.motor_delay,
                m.eff_force,
                m.eff_torque,
                state_in.body_p,
                state_in.body_v,
                state_in.body_q,
                state_in.body_w,
                state_in.leg_q,
                state_in.leg_qd,
                state_in.motor_u,
                state_in.motor_hist,
                control.u_target,
                1.0 if control.rotors_on else 0.0,
            ],
            outputs=[
                state_out.body_p,
                state_out.body_v,
                state_out.body_q,
                state_out.body_w,
                state_out.leg_q,
                state_out.leg_qd,
                state_out.motor_u,
                state_out.motor_hist,
                state_out.rotor_thrust,
                state_out.foot_p,
                state_out.contact,
                state_out.ground,
                contact_vz,
            ],
            device=self.device,
        )
