"""Host side of the electrical plant: parameters from USD, the batched :class:`PowerPlant`, and
:func:`run_pwm_series` (numpy in, numpy out) for bench and validation records.

The plant's equations are in ``kernels/plant.py``; its calibration in docs/power.md. What drives
the plant in the simulator is the PWM duty at the motor driver: the *delayed target* command
``u_target[t-d]`` (the realized command ``u_t`` of the simulator is a first-order lag model of the
rotor; in the plant the rotor's own dynamics produce that lag).
"""

from __future__ import annotations

import dataclasses
import os

import numpy as np
import warp as wp

from warphop.asset import AssetError, AttributeReader, open_stage
from warphop.kernels.plant import PlantParams, delayed_command, make_plant_series_kernel, make_plant_step_kernel

__all__ = ["PlantSpec", "PlantState", "PowerPlant", "load_plant_spec", "run_pwm_series", "steady_state", "OCV_GRID"]

OCV_GRID = 101
"""Points of the uniform soc grid the kernel interpolates on (knots at multiples of 0.01 are exact)."""

POWER_PRIM = "Power"


@dataclasses.dataclass(frozen=True)
class PlantSpec:
    """Every number of the electrical plant, read from ``/Hopper/Power`` (SI units)."""

    path: str
    prim: str
    armature_resistance: float
    driver_resistance: float
    back_emf_constant: float
    rotor_inertia: float
    drag_coefficient: float
    viscous_friction: float
    thrust_speed_coeffs: tuple[float, float, float]
    calibration_soc: float
    battery_capacity_wh: float
    battery_internal_resistance: float
    ocv_soc: tuple[float, ...]
    ocv_voltage: tuple[float, ...]
    cutoff_voltage: float
    quiescent_current: float

    @property
    def r_total(self) -> float:
        return self.armature_resistance + self.driver_resistance

    def ocv(self, soc) -> np.ndarray:
        """Open-circuit voltage [V] at ``soc`` (the asset's table, linear interpolation)."""
        return np.interp(np.clip(soc, 0.0, 1.0), self.ocv_soc, self.ocv_voltage)

    def ocv_table(self) -> np.ndarray:
        return self.ocv(np.linspace(0.0, 1.0, OCV_GRID)).astype(np.float32)

    def thrust(self, w) -> np.ndarray:
        c2, c1, c0 = self.thrust_speed_coeffs
        w = np.asarray(w, np.float64)
        return c2 * w * w + c1 * w + c0

    def params(self) -> PlantParams:
        P = PlantParams()
        P.r_total = self.r_total
        P.k_e = self.back_emf_constant
        P.j_rotor = self.rotor_inertia
        P.k_drag = self.drag_coefficient
        P.b_visc = self.viscous_friction
        P.thrust_c2, P.thrust_c1, P.thrust_c0 = self.thrust_speed_coeffs
        P.r_int = self.battery_internal_resistance
        P.i_quiescent = self.quiescent_current
        P.e_cap = self.battery_capacity_wh * 3600.0
        return P


def load_plant_spec(path: str | os.PathLike | None = None) -> PlantSpec:
    """Read the ``Power`` scope under the articulation root (``/Hopper/Power``) of a hopper USD.

    Raises:
        AssetError: naming file, prim and attribute, for a missing file, prim or attribute or an
            invalid value (non-positive resistance, inertia, capacity; a non-monotone OCV table...).
    """
    path, stage = open_stage(path)
    root = stage.GetDefaultPrim() or stage.GetPrimAtPath("/Hopper")
    if not root or not root.IsValid():
        raise AssetError(path, "/Hopper", None, "no default prim (the hopper's articulation root)")
    prim_path = f"{root.GetPath()}/{POWER_PRIM}"
    prim = stage.GetPrimAtPath(prim_path)
    if not prim or not prim.IsValid():
        raise AssetError(path, prim_path, None, "missing: the electrical plant's parameters live on this Scope")

    r = AttributeReader(path)

    def fail(attr, problem):
        r.fail(prim, attr, problem)

    def num(name, positive=True, nonnegative=False):
        return r.num(prim, name, positive=positive, nonnegative=nonnegative)

    def arr(name):
        return r.array(prim, name)

    coeffs = arr("warphop:thrustSpeedCoeffs")
    if len(coeffs) != 3:
        fail("warphop:thrustSpeedCoeffs", f"must have 3 components (c2, c1, c0), got {len(coeffs)}")
    soc = arr("warphop:batteryOcvSoc")
    volt = arr("warphop:batteryOcvVoltage")
    if len(soc) < 2:
        fail("warphop:batteryOcvSoc", "needs at least 2 points")
    if len(volt) != len(soc):
        fail("warphop:batteryOcvVoltage", f"must have as many entries as warphop:batteryOcvSoc ({len(soc)}), got {len(volt)}")
    if abs(soc[0]) > 1e-9 or abs(soc[-1] - 1.0) > 1e-9 or any(b <= a for a, b in zip(soc, soc[1:])):
        fail("warphop:batteryOcvSoc", f"must increase strictly from 0 to 1, got {soc}")
    if any(v <= 0 for v in volt) or any(b < a for a, b in zip(volt, volt[1:])):
        fail("warphop:batteryOcvVoltage", f"must be positive and non-decreasing in soc, got {volt}")
    cal = num("warphop:calibrationSoc", positive=False, nonnegative=True)
    if cal > 1:
        fail("warphop:calibrationSoc", f"must lie in [0, 1], got {cal}")
    c2, c1, _c0 = coeffs
    if c1 < 0 and c2 <= 0:
        fail("warphop:thrustSpeedCoeffs", f"thrust must increase with rotor speed, got {coeffs}")
    cutoff = num("warphop:cutoffVoltage")
    if cutoff >= volt[-1]:
        fail("warphop:cutoffVoltage", f"must lie below the full-charge voltage {volt[-1]} V, got {cutoff}")
    return PlantSpec(
        path=path,
        prim=prim_path,
        armature_resistance=num("warphop:armatureResistance"),
        driver_resistance=num("warphop:driverResistance", positive=False, nonnegative=True),
        back_emf_constant=num("warphop:backEmfConstant"),
        rotor_inertia=num("warphop:rotorInertia"),
        drag_coefficient=num("warphop:dragCoefficient"),
        viscous_friction=num("warphop:viscousFriction", positive=False, nonnegative=True),
        thrust_speed_coeffs=coeffs,
        calibration_soc=cal,
        battery_capacity_wh=num("warphop:batteryCapacityWh"),
        battery_internal_resistance=num("warphop:batteryInternalResistance", positive=False, nonnegative=True),
        ocv_soc=soc,
        ocv_voltage=volt,
        cutoff_voltage=cutoff,
        quiescent_current=num("warphop:quiescentCurrent", positive=False, nonnegative=True),
    )


class PlantState:
    """Plant state of N environments (device arrays).

    * ``rotor_speed`` (N,) vec4 [rad/s]; ``soc`` (N,) state of charge in [0, 1]
    * outputs of the last step: ``voltage`` battery terminal voltage [V], ``current`` battery
      current [A], ``power`` P_elec = V I [W] (all (N,)), ``thrust`` plant rotor thrust (N,) vec4
      [N] (diagnostic: the simulator's thrust uses the thrust map), ``motor_current`` (N,) vec4 [A]
    """

    FIELDS = ("rotor_speed", "soc", "voltage", "current", "power", "thrust", "motor_current")

    def __init__(self, num_envs: int, device, requires_grad: bool = False):
        n, d, rg = num_envs, device, requires_grad
        self.rotor_speed = wp.zeros(n, dtype=wp.vec4, device=d, requires_grad=rg)
        self.soc = wp.ones(n, dtype=float, device=d, requires_grad=rg)
        self.voltage = wp.zeros(n, dtype=float, device=d, requires_grad=rg)
        self.current = wp.zeros(n, dtype=float, device=d, requires_grad=rg)
        self.power = wp.zeros(n, dtype=float, device=d, requires_grad=rg)
        self.thrust = wp.zeros(n, dtype=wp.vec4, device=d, requires_grad=rg)
        self.motor_current = wp.zeros(n, dtype=wp.vec4, device=d, requires_grad=rg)

    def numpy(self) -> dict[str, np.ndarray]:
        return {f: getattr(self, f).numpy().copy() for f in self.FIELDS}


class PowerPlant:
    """The electrical plant of N hoppers, stepped by one Warp kernel launch.

    Example (inside a rollout loop, next to ``Simulator.step``)::

        plant = PowerPlant(None, num_envs, "cpu")
        p0, p1 = plant.state(), plant.state()
        plant.reset(p0, soc=1.0)
        ...
        plant.step(p0, p1, pwm, sim.dt)   # pwm: wp.array(dtype=wp.vec4), the delayed target command
        p0, p1 = p1, p0                  # p0.power is P_elec [W] of the step

    Args:
        asset: USD path (or None for the shipped asset), or a :class:`PlantSpec`.
        substeps: explicit-Euler substeps per step, statically unrolled (1 ms at dt = 0.01 s).
    """

    def __init__(self, asset=None, num_envs: int = 1, device=None, substeps: int = 10):
        if num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        if substeps < 1:
            raise ValueError(f"substeps must be >= 1, got {substeps}")
        self.spec = asset if isinstance(asset, PlantSpec) else load_plant_spec(asset)
        self.num_envs = int(num_envs)
        self.device = wp.get_device(device)
        self.substeps = int(substeps)
        self.params = self.spec.params()
        self.ocv_table = wp.array(self.spec.ocv_table(), dtype=float, device=self.device)
        self._kernel = make_plant_step_kernel(self.substeps)

    def state(self, requires_grad: bool = False) -> PlantState:
        return PlantState(self.num_envs, self.device, requires_grad)

    def reset(self, state: PlantState, soc=1.0, rotor_speed=0.0, env_mask=None) -> None:
        """Set soc (scalar or (N,)) and rotor speeds (scalar, (N,) or (N, 4)) and the outputs at zero duty.

        ``env_mask`` (bool (N,), host) resets only those environments.
        """
        n = self.num_envs
        soc = np.broadcast_to(np.asarray(soc, np.float32), (n,))
        if not np.all(np.isfinite(soc)) or soc.min() < 0 or soc.max() > 1:
            raise ValueError(f"soc must lie in [0, 1], got {soc.min()}..{soc.max()}")
        w = np.asarray(rotor_speed, np.float32)
        w = np.broadcast_to(w[..., None] if w.ndim <= 1 else w, (n, 4))
        if env_mask is not None:
            m = np.asarray(env_mask, bool)
            soc = np.where(m, soc, state.soc.numpy())
            w = np.where(m[:, None], w, state.rotor_speed.numpy())
        state.soc.assign(np.ascontiguousarray(soc))
        state.rotor_speed.assign(np.ascontiguousarray(w))
        # outputs consistent with the state at zero duty
        zero = wp.zeros(n, dtype=wp.vec4, device=self.device)
        tmp = self.state()
        self.step(state, tmp, zero, 0.0)
        for f in ("voltage", "current", "power", "thrust", "motor_current"):
            getattr(state, f).assign(getattr(tmp, f))

    def step(self, state_in: PlantState, state_out: PlantState, u_cmd: wp.array, dt: float) -> None:
        """Advance every environment by ``dt`` seconds with PWM duty ``u_cmd`` (vec4 in [0, 1], clipped)."""
        if state_in is state_out:
            raise ValueError("step needs distinct state_in and state_out (double buffering keeps it differentiable)")
        wp.launch(
            self._kernel,
            dim=self.num_envs,
            inputs=[self.params, self.ocv_table, u_cmd, float(dt), state_in.rotor_speed, state_in.soc],
            outputs=[
                state_out.rotor_speed,
                state_out.soc,
                state_out.voltage,
                state_out.current,
                state_out.power,
                state_out.thrust,
                state_out.motor_current,
            ],
            device=self.device,
        )

    def pwm_from_sim(self, actuation, sim_state_in, sim_control, out: wp.array | None = None) -> wp.array:
        """The PWM duty that drives the plant during ``Simulator.step(sim_state_in, ...)``: the delayed
        target ``u_target[t-d]`` per environment (one kernel launch). Typical use::

            pwm = plant.pwm_from_sim(sim.actuation, s0, control, pwm)
            sim.step(s0, s1, control); plant.step(p0, p1, pwm, sim.dt)
        """
        if out is None:
            out = wp.zeros(self.num_envs, dtype=wp.vec4, device=self.device)
        wp.launch(
            delayed_command,
            dim=self.num_envs,
            inputs=[sim_state_in.motor_hist, actuation.motor_delay, sim_control.u_target],
            outputs=[out],
            device=self.device,
        )
        return out


def run_pwm_series(
    u, dt: float, spec: PlantSpec | str | None = None, soc0=1.0, w0=None, substeps: int = 10, device="cpu"
) -> dict[str, np.ndarray]:
    """Run the plant on duty time series (numpy in, numpy out), one kernel launch.

    Args:
        u: duties in [0, 1], shape (T, 4) or (N, T, 4); sample t is held during step t.
        dt: step [s]. soc0: initial soc (scalar or (N,)). w0: initial rotor speeds (default: rest).

    Returns:
        dict of arrays with a leading N axis only when ``u`` had one: ``t`` (T,) time at the end of
        each step, ``voltage current power soc`` (T,), ``rotor_speed thrust motor_current`` (T, 4).
    """
    spec = spec if isinstance(spec, PlantSpec) else load_plant_spec(spec)
    u = np.asarray(u, np.float32)
    single = u.ndim == 2
    if single:
        u = u[None]
    if u.ndim != 3 or u.shape[2] != 4:
        raise ValueError(f"u must have shape (T, 4) or (N, T, 4), got {u.shape}")
    if not np.all(np.isfinite(u)):
        raise ValueError("u must be finite")
    N, T, _ = u.shape
    d = wp.get_device(device)
    soc0 = np.broadcast_to(np.asarray(soc0, np.float32), (N,)).copy()
    w0 = np.zeros((N, 4), np.float32) if w0 is None else np.broadcast_to(np.asarray(w0, np.float32), (N, 4)).copy()
    outs = {
        k: wp.zeros((N, T), dtype=dt_, device=d)
        for k, dt_ in (
            ("rotor_speed", wp.vec4),
            ("soc", float),
            ("voltage", float),
            ("current", float),
            ("power", float),
            ("thrust", wp.vec4),
            ("motor_current", wp.vec4),
        )
    }
    wp.launch(
        make_plant_series_kernel(int(substeps)),
        dim=N,
        inputs=[
            spec.params(),
            wp.array(spec.ocv_table(), dtype=float, device=d),
            wp.array(u, dtype=wp.vec4, device=d),
            float(dt),
            wp.array(w0, dtype=wp.vec4, device=d),
            wp.array(soc0, dtype=float, device=d),
        ],
        outputs=[outs[k] for k in ("rotor_speed", "soc", "voltage", "current", "power", "thrust", "motor_current")],
        device=d,
    )
    res = {k: v.numpy().astype(np.float64) for k, v in outs.items()}
    res["t"] = (np.arange(T) + 1) * float(dt)
    if single:
        res = {k: (v[0] if k != "t" else v) for k, v in res.items()}
    return res


def steady_state(spec: PlantSpec, u, soc=None, iters: int = 200) -> dict[str, np.ndarray]:
    """Algebraic steady state with all four motors at duty ``u`` (array), battery at ``soc``
    (default: the calibration soc). Returns rotor speed, per-motor current, terminal voltage,
    battery current, power and per-motor thrust (float64, host)."""
    u = np.clip(np.asarray(u, np.float64), 0.0, 1.0)
    soc = spec.calibration_soc if soc is None else soc
    ocv = spec.ocv(soc)
    R, ke, kq, b = spec.r_total, spec.back_emf_constant, spec.drag_coefficient, spec.viscous_friction
    V = np.full_like(u, ocv)
    for _ in range(iters):
        B = b + ke * ke / R
        w = (-B + np.sqrt(B * B + 4 * kq * ke * u * V / R)) / (2 * kq)
        i = np.maximum(0.0, (u * V - ke * w) / R)
        Ib = spec.quiescent_current + 4 * u * i
        V = ocv - spec.battery_internal_resistance * Ib
    return {"rotor_speed": w, "motor_current": i, "voltage": V, "current": Ib, "power": V * Ib, "thrust": spec.thrust(w)}
