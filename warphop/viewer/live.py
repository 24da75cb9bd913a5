"""One live hopper of the viewer: simulator, controller and electrical plant, plus rolling signals.

Nothing here depends on viser: :class:`LiveHopper` is a plain host class that the viewer's
simulation thread steps and reads, and that tests can drive directly.

Each hopper owns its own :class:`~warphop.sim.Simulator` (one environment), because its
controller may run at its own control rate (``Controller.control_dt``, e.g. 5 ms for the PID).
All hoppers advance in lock-step *frames* of ``frame_dt`` (10 ms) simulated time, so the plots
share one time axis whatever the control rates are.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import warp as wp

from warphop.asset import HopperAsset

__all__ = [
    "RunSettings",
    "Randomisation",
    "actuation_distribution",
    "randomisation_hints",
    "draw_randomisation",
    "make_simulator",
    "CycleTracker",
    "LiveHopper",
]


@dataclasses.dataclass
class RunSettings:
    """What a reset applies to every live hopper, so that all start identically."""

    init_pos: tuple[float, float, float] = (0.0, 0.0, 1.0)
    """Initial body COM position in each hopper's own lane [m] (the paper's play protocol, §II-L)."""
    target: tuple[float, float, float] = (0.0, 0.0, 1.3)
    """Commanded (x*, y*, apex z*) in each hopper's lane [m]; applied at once, not only on reset."""
    randomize_delay: bool = False
    """Draw the motor delay d uniformly from the asset's ``warphop:motorDelayRange`` [steps]."""
    randomize_tau: bool = False
    """Draw tau_m uniformly from the asset's ``warphop:motorTimeConstantRange`` [s]."""
    randomize_effectiveness: bool = False
    """Draw eta_F ~ U(eff_force_range), eta_tau ~ U(eff_torque_range) per axis (paper §II-C)."""
    eff_force_range: tuple[float, float] | None = None
    """Thrust effectiveness range; None = the asset's ``warphop:thrustEffectivenessRange``."""
    eff_torque_range: tuple[float, float] | None = None
    """Torque effectiveness range, each axis; None = the asset's ``warphop:torqueEffectivenessRange``."""
    spring_stiffness: float | None = None
    """Override of k_s [N/m]; None keeps the asset's."""
    spring_damping: float | None = None
    """Override of d_s [N s/m]; None keeps the asset's."""
    seed: int = 0
    """Seed of the randomisation; reset k draws from ``seed + k`` so every reset is reproducible."""


@dataclasses.dataclass
class Randomisation:
    """One draw of the actuation parameters, the same for every hopper of a reset."""

    motor_delay: int
    """d [asset control steps of 10 ms]."""
    motor_tau: float
    """tau_m [s]."""
    eff_force: float
    """eta_F."""
    eff_torque: tuple[float, float, float]
    """eta_tau per body axis."""


def actuation_distribution(settings: RunSettings, asset: HopperAsset):
    """The asset's :class:`~warphop.actuation.ActuationDistribution` (paper §II-C), the one training
    draws from, with the effectiveness ranges of ``settings`` where given."""
    return asset.actuation.replace(eff_force_range=settings.eff_force_range, eff_torque_range=settings.eff_torque_range)


def randomisation_hints(dist) -> dict:
    """The viewer's hint texts for the randomisation toggles, from an ActuationDistribution."""
    return {
        "delay": "d ~ U{%d..%d} steps (nominal %d)" % (*dist.delay_range, dist.nominal_delay),
        "tau": "tau_m ~ U(%g, %g) s (nominal %g s)" % (*dist.motor_tau_range, dist.nominal_motor_tau),
        "effectiveness": "eta_F ~ U(%g, %g), eta_tau ~ U(%g, %g)" % (*dist.eff_force_range, *dist.eff_torque_range),
    }


def draw_randomisation(settings: RunSettings, asset: HopperAsset, rng: np.random.Generator) -> Randomisation:
    """The asset's nominal values, or a draw from its ranges for each switched-on toggle of ``settings``."""
    dist = actuation_distribution(settings, asset)
    d = dist.nominal_delay
    if settings.randomize_delay:
        lo, hi = dist.delay_range
        d = int(rng.integers(lo, hi + 1))
    tau = dist.nominal_motor_tau
    if settings.randomize_tau:
        tau = float(rng.uniform(*dist.motor_tau_range))
    ef, et = 1.0, (1.0, 1.0, 1.0)
    if settings.randomize_effectiveness:
        ef = float(rng.uniform(*dist.eff_force_range))
        et = tuple(float(x) for x in rng.uniform(*dist.eff_torque_range, size=3))
    return Randomisation(d, tau, ef, et)


def make_simulator(controller, asset: HopperAsset, device=None, num_envs: int = 1):
    """A fused-kernel simulator at the controller's control rate.

    A controller may declare ``control_dt`` [s]; the simulator is then built with
    ``SimConfig(control_dt=...)`` where ``SimConfig`` has that field (the asset's 10 ms otherwise).
    Returns (simulator, note): ``note`` explains a rate that could not be honoured, else None.
    """
    from warphop.sim import SimConfig, Simulator

    cdt = getattr(controller, "control_dt", None)
    config, note = SimConfig(), None
    if cdt is not None and not math.isclose(float(cdt), asset.control_dt, rel_tol=1e-9):
        if "control_dt" in {f.name for f in dataclasses.fields(SimConfig)}:
            config = SimConfig(control_dt=float(cdt))
        else:
            note = (
                f"{getattr(controller, 'name', 'controller')} wants control_dt = {cdt} s; this simulator "
                f"steps at the asset's {asset.control_dt} s"
            )
    return Simulator(num_envs=num_envs, asset=asset, config=config, device=device), note


class CycleTracker:
    """Streaming hop cycles (paper §III-B): between successive lowest-height points.

    The lowest point of a cycle is the sample of least z in a complete stance phase (contact
    c_t = 1 from touchdown to lift-off), the same rule as :func:`warphop.metrics.cycle_boundaries`
    uses on whole records; it is known at lift-off. A cycle runs from one lowest point up to the
    next, and reports its duration and the sample means of plant power and F_z/(m g) over
    [b_k, b_k+1). Apexes are the maxima of z over flight phases that began at a lift-off.
    """

    def __init__(self, keep: int = 20):
        self.keep = int(keep)
        self.reset()

    def reset(self) -> None:
        self.cycles: list[dict] = []
        """Completed cycles, oldest first (at most ``keep``): t_start, duration [s], power [W], fz_mg."""
        self.apexes: list[tuple[float, float]] = []
        """(time [s], height [m]) of each apex."""
        self._buf: list[tuple[float, float, float]] = []  # (t, power, fz_mg) from the last lowest point on
        self._have_bottom = False
        self._stance_min: tuple[int, float] | None = None  # (index into _buf, z) of the running stance
        self._flight_max: tuple[float, float] | None = None
        self._prev_contact = False  # a flight counts only once it started from a contact

    def update(self, t: float, z: float, contact: bool, power: float, fz_mg: float) -> None:
        """Add the sample at time ``t`` [s]."""
        self._buf.append((t, power, fz_mg))
        if contact:
            if self._stance_min is None or z < self._stance_min[1]:
                self._stance_min = (len(self._buf) - 1, z)
            if not self._prev_contact and self._flight_max is not None:
                self.apexes.append(self._flight_max)
                del self.apexes[: -self.keep]
            self._flight_max = None
        else:
            if self._prev_contact:  # lift-off: the stance that just ended gives a lowest point
                k = self._stance_min[0]
                if self._have_bottom and k > 0:
                    c = np.asarray(self._buf[:k])
                    self.cycles.append(
                        {
                            "t_start": float(c[0, 0]),
                            "duration": float(self._buf[k][0] - c[0, 0]),
                            "power": float(c[:, 1].mean()),
                            "fz_mg": float(c[:, 2].mean()),
                        }
                    )
                    del self.cycles[: -self.keep]
                self._buf = self._buf[k:]
                self._have_bottom = True
                self._stance_min = None
                self._flight_max = (t, z)
            elif self._flight_max is not None and z > self._flight_max[1]:
                self._flight_max = (t, z)
            if not self._have_bottom and len(self._buf) > 1:
                self._buf = self._buf[-1:]  # before the first lowest point nothing is kept
        self._prev_contact = contact

    def summary(self, last: int = 3) -> dict:
        """Last cycle and the mean of the ``last`` cycles (NaN before the first one)."""
        c = self.cycles[-last:]
        nan = float("nan")
        return {
            "cycles": len(self.cycles),
            "power_last": self.cycles[-1]["power"] if c else nan,
            "power_mean": float(np.mean([x["power"] for x in c])) if c else nan,
            "fz_mg_mean": float(np.mean([x["fz_mg"] for x in c])) if c else nan,
            "period": float(np.mean([x["duration"] for x in c])) if c else nan,
            "apex_last": self.apexes[-1][1] if self.apexes else nan,
        }


class _Ring:
    """Fixed-capacity rolling buffer of float64 rows."""

    def __init__(self, capacity: int, width: int):
        self.data = np.zeros((capacity, width))
        self.n = 0
        self.i = 0

    def push(self, row) -> None:
        self.data[self.i] = row
        self.i = (self.i + 1) % len(self.data)
        self.n = min(self.n + 1, len(self.data))

    def clear(self) -> None:
        self.n = self.i = 0

    def view(self) -> np.ndarray:
        """Rows oldest first, shape (n, width) (a copy)."""
        if self.n < len(self.data):
            return self.data[: self.n].copy()
        return np.concatenate([self.data[self.i :], self.data[: self.i]])


SIGNALS = ("t", "z", "power", "fz_mg", "qs", "x", "y", "contact")
"""Columns of :meth:`LiveHopper.signals`: time [s], body height [m], plant power P = V I [W],
F_z/(m g), spring compression q_s [m], body x, y [m], contact c_t."""


class LiveHopper:
    """One hopper simulated live: its controller, simulator and electrical plant.

    Args:
        spec: ``--controller`` string (``pid``, ``ppo:PATH``, ``scripted:1.3``, ...).
        asset: the loaded asset (shared by all hoppers).
        history_s: length of the rolling signal window [s].
        frame_dt: simulated time per :meth:`advance_frame` [s]; the control rate must divide it.
        controller: an already built controller (``spec`` is then only its label).

    Raises whatever :func:`~warphop.controllers.parse_controller` raises for a bad spec
    (``ControllerSpecError``, a missing file, an import error of an optional dependency).
    """

    def __init__(
        self, spec: str, asset: HopperAsset, device=None, history_s: float = 8.0, frame_dt: float = 0.01, controller=None
    ):
        from warphop.controllers import parse_controller
        from warphop.power import PowerPlant

        self.spec = spec
        self.asset = asset
        self.controller = controller if controller is not None else parse_controller(spec)
        self.name = getattr(self.controller, "name", spec) or spec
        self.sim, self.note = make_simulator(self.controller, asset, device)
        self.frame_dt = float(frame_dt)
        self.steps_per_frame = max(1, int(round(self.frame_dt / self.sim.dt)))
        self.s0, self.s1 = self.sim.state(), self.sim.state()
        self.control = self.sim.control()
        self.plant = PowerPlant(asset.path, 1, self.sim.device)
        self.p0, self.p1 = self.plant.state(), self.plant.state()
        self.pwm = wp.zeros(1, dtype=wp.vec4, device=self.sim.device)
        self.weight = asset.total_mass * asset.g  # m g [N] of body and leg
        self.signals_ring = _Ring(max(2, int(round(history_s / self.frame_dt))), len(SIGNALS))
        self.trail_ring = _Ring(max(2, int(round(2.0 / self.frame_dt))), 3)  # the last 2 s of the COM path
        self.cycles = CycleTracker()
        self.error: str | None = None
        """Set when the controller raised or the state went non-finite; the hopper then stops."""
        self.fell_at: float | None = None
        """Time [s] the env's termination rule first fired (z < 0.05 m or q_x^2 + q_y^2 > 0.5,
        r_term of paper Table III); the viewer keeps simulating and marks the hopper."""
        self.time = 0.0
        self.step_count = 0
        self.target = np.zeros(3, np.float32)
        self.randomisation: Randomisation | None = None
        self._snap: dict | None = None

    # -- configuration ------------------------------------------------------------------------
    def set_target(self, target) -> None:
        """Command (x*, y*, apex z*) [m], effective from the next control step."""
        self.target = np.asarray(target, np.float32).reshape(3)
        self.controller.set_target(self.target[None].copy())
        # the scripted baseline keeps its commanded apex in its own field rather than in ``target``
        if hasattr(self.controller, "target_apex"):
            self.controller.target_apex = float(self.target[2])

    def reset(self, settings: RunSettings, draw: Randomisation) -> None:
        """Initial state, actuation draw and spring overrides of ``settings``; clears the signals."""
        m = self.sim.model
        a = self.sim.actuation
        # the draw is in the paper's 10 ms steps; a simulator at another control rate converts it
        to_steps = getattr(a, "delay_steps", None)
        a.set_motor_delay(to_steps(draw.motor_delay) if to_steps else draw.motor_delay)
        a.motor_tau.fill_(draw.motor_tau)
        a.eff_force.fill_(draw.eff_force)
        a.eff_torque.fill_(wp.vec3(*draw.eff_torque))
        m.leg_ke.fill_(self.asset.spring_stiffness if settings.spring_stiffness is None else settings.spring_stiffness)
        m.leg_kd.fill_(self.asset.spring_damping if settings.spring_damping is None else settings.spring_damping)
        self.randomisation = draw
        self.sim.reset(self.s0, pos=settings.init_pos)
        self.plant.reset(self.p0, soc=1.0)
        self.set_target(settings.target)
        if hasattr(self.controller, "seed"):  # controllers that observe with noise take the run's seed
            self.controller.seed = settings.seed
        self.controller.reset(self.sim, self.s0, self.control)
        self.time, self.step_count, self.error, self.fell_at = 0.0, 0, None, None
        self.signals_ring.clear()
        self.trail_ring.clear()
        self.cycles.reset()
        self._record(power=float(self.p0.power.numpy()[0]))

    # -- stepping -----------------------------------------------------------------------------
    def advance_frame(self) -> None:
        """Simulate ``frame_dt`` seconds (``steps_per_frame`` control steps) and record one sample."""
        if self.error is not None:
            return
        energy = 0.0
        try:
            for _ in range(self.steps_per_frame):
                self.controller.compute(self.sim, self.s0, self.step_count, self.control)
                self.plant.pwm_from_sim(self.sim.actuation, self.s0, self.control, self.pwm)
                self.sim.step(self.s0, self.s1, self.control)
                self.s0, self.s1 = self.s1, self.s0
                self.plant.step(self.p0, self.p1, self.pwm, self.sim.dt)
                self.p0, self.p1 = self.p1, self.p0
                self.step_count += 1
                energy += float(self.p0.power.numpy()[0]) * self.sim.dt
        except Exception as exc:  # a controller bug must not take the viewer down
            self.error = f"{self.name}: {type(exc).__name__}: {exc}"
            return
        self.time = self.step_count * self.sim.dt
        self._record(power=energy / (self.steps_per_frame * self.sim.dt))

    def _record(self, power: float) -> None:
        s = self.s0
        p = s.body_p.numpy()[0].astype(np.float64)
        q = s.body_q.numpy()[0][[3, 0, 1, 2]].astype(np.float64)  # (w, x, y, z)
        qs = float(s.leg_q.numpy()[0])
        contact = float(s.contact.numpy()[0])
        thrust = s.rotor_thrust.numpy()[0].astype(np.float64)
        eta_f = self.randomisation.eff_force if self.randomisation else 1.0
        fz_mg = float(thrust.sum() / eta_f / self.weight) if self.control.rotors_on else 0.0
        if not (np.all(np.isfinite(p)) and np.all(np.isfinite(q)) and math.isfinite(qs)):
            self.error = f"{self.name}: the state became non-finite at t = {self.time:.2f} s"
            return
        if self.fell_at is None and (p[2] < 0.05 or q[1] ** 2 + q[2] ** 2 > 0.5):
            self.fell_at = self.time
        self.signals_ring.push([self.time, p[2], power, fz_mg, qs, p[0], p[1], contact])
        self.trail_ring.push(p)
        if self.step_count > 0:
            self.cycles.update(self.time, p[2], contact > 0.5, power, fz_mg)
        self._snap = {
            "p": p,
            "q": q,
            "qs": qs,
            "contact": contact > 0.5,
            "foot": s.foot_p.numpy()[0].astype(np.float64),
            "power": power,
            "fz_mg": fz_mg,
        }

    # -- reading ------------------------------------------------------------------------------
    def snapshot(self) -> dict:
        """Pose and signals of the latest sample (host numpy, safe to hand to another thread)."""
        snap = dict(self._snap or {})
        snap.update(
            time=self.time,
            name=self.name,
            spec=self.spec,
            error=self.error,
            fell_at=self.fell_at,
            trail=self.trail_ring.view(),
            target=self.target.copy(),
        )
        return snap

    def signals(self) -> np.ndarray:
        """Rolling window, shape (n, len(SIGNALS)), oldest first; columns as :data:`SIGNALS`."""
        return self.signals_ring.view()
