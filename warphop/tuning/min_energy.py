"""``warphop min-energy-hop``: the least electrical plant energy per hop of a periodic vertical hop.

An open-loop trajectory optimisation. The collective motor command is a free sequence
``u[t] = sigmoid(theta[t])``, one value per 10 ms control step, the same on all four motors (the hop
is vertical and symmetric). The robot starts at rest at the commanded apex ``z*``, motors off, and
runs ``lead_in + hops`` hop cycles. The objective is the electrical plant energy between apex
``lead_in`` and apex ``lead_in + hops``, per hop, under these constraints:

* every apex after the start is at ``z*``;
* the motor state at the last apex equals the state at the first measured apex: the realized
  command ``u_t`` of the lag (paper eq. 6) and the plant's rotor speed. Together with ``z`` and
  ``v_z = 0`` at both apexes, the measured cycles are then one periodic orbit, and the lead-in hop
  carries the start transient.

The constraints are handled by an augmented Lagrangian, and Adam minimises it from several starts at
once (one simulator environment per start) through ``wp.Tape``. The gradient path is the fused
simulator (hybrid dynamics, paper §II-A eq. 2-4; motor delay, lag and thrust map, §II-C
eq. 5-8) and the electrical plant that stands in for the paper's INA260 measurement
(``P_elec = V I``, §II-G eq. 15; docs/power.md). Events (lift-off, apex) come from the simulator's
contact indicator ``c_t = 1[q_s > 0.002 m]`` (§II-D eq. 9). Nothing is relaxed: the forward pass of
each iteration is the exact simulator, so every iterate is an exact evaluation, and the optimiser
keeps each start's cheapest feasible iterate. That iterate is then re-run through the independent
recording path (``warphop.power.rollout.run_rollout`` with the shared metrics of ``warphop.metrics``),
and that re-run gives the reported numbers. Cycle power follows §III-B: the mean of
``P_elec`` over a cycle.

The starts are height-triggered collective pulses. Each fires once per descent when the body falls
below a trigger height, with nothing in flight, and each start's pulse length is bisected until its
first apex reaches ``z*``. Start 0 is the *reference pulse* (``ref_trigger_z``, ``ref_u``); the other
starts draw trigger height and amplitude at random. The replayed command record of a start is its
initial sequence.

Actuation is the play protocol's nominal one (``warphop.rl.evaluate.play_actuation``: the asset's
nominal delay and ``tau_m``, 3 control steps and 0.125 s in the shipped asset; effectiveness 1).
There is no noise.

Units: SI. Shapes: ``(T, N)`` for T control steps and N starts; recordings ``(T + 1, N)`` (sample 0
is the initial state, sample t + 1 follows step t).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import pathlib
import platform
import time

import numpy as np
import torch
import warp as wp

from warphop.controllers import Controller
from warphop.kernels.record import record_hop
from warphop.tuning.min_energy_config import MAX_APEX, MinEnergyConfig

__all__ = [
    "MinEnergyConfig",
    "OpenLoopRollout",
    "PulseController",
    "SequenceController",
    "hop_objective",
    "flight_apexes",
    "calibrate_pulses",
    "verify_sequence",
    "optimize_height",
    "run_min_energy",
    "write_outputs",
    "MAX_APEX",
]

HISTORY_STRIDE = 5
"""Iterations between the rows of ``min_energy_history.csv`` (the JSON keeps every start's best)."""
DUTY_FULL, DUTY_OFF = 0.7, 0.02
"""Duty classes of the verification's energy split: full at or above, off at or below."""


# ------------------------------------------------------------------------------------------------
# the differentiable open-loop rollout (simulator + plant on one tape)


REC_KEYS = ("z", "vz", "u_real", "fz", "contact", "power", "rotor")


def nominal_actuation(sim) -> dict:
    """Set the play protocol's nominal actuation (the asset's delay and tau_m, unit effectiveness) on
    ``sim`` and return it."""
    from warphop.rl.evaluate import play_actuation

    dist = play_actuation(sim)
    return {
        "delay_steps": int(sim.actuation.delay_steps(dist.nominal_delay)),
        "motor_tau_s": dist.nominal_motor_tau,
        "eff_force": 1.0,
        "control_dt_s": float(sim.dt),
    }


class OpenLoopRollout:
    """T control steps of N hoppers under a given collective command sequence, with the plant,
    on ``wp.Tape``.

    ``forward(u)`` takes ``u`` of shape (T, N), in [0, 1], and returns the recording: a dict of
    float32 torch tensors, each of shape (T + 1, N) (:data:`REC_KEYS`). ``backward(grads)`` takes
    d loss / d recording with the same keys and shapes and returns d loss / d u, shape (T, N).
    Every step writes fresh arrays, and their gradients live in one arena that is zeroed per backward.
    """

    def __init__(self, steps: int, num_envs: int, asset=None, device="cpu"):
        from warphop.pid.diff import GradArena
        from warphop.power import PowerPlant
        from warphop.sim import Control, SimConfig, Simulator

        if steps < 1 or num_envs < 1:
            raise ValueError(f"steps and num_envs must be >= 1, got {steps}, {num_envs}")
        self.steps, self.n = int(steps), int(num_envs)
        self.sim = Simulator(self.n, asset, SimConfig(requires_grad=True), device=device)
        self.actuation = nominal_actuation(self.sim)
        self.device, self.dt = self.sim.device, self.sim.dt
        self.plant = PowerPlant(self.sim.asset.path, self.n, self.device, substeps=max(1, int(round(self.dt / 1e-3))))
        T, n, d = self.steps, self.n, self.device
        self.states = [self.sim.state(requires_grad=False) for _ in range(T + 1)]
        self.pstates = [self.plant.state(requires_grad=False) for _ in range(T + 1)]
        self.u = wp.zeros((T, n), dtype=wp.vec4, device=d)
        self.pwm = wp.zeros((T, n), dtype=wp.vec4, device=d)
        self.rec = {k: wp.zeros((T + 1, n), dtype=float, device=d) for k in REC_KEYS}
        arrays = [getattr(s, f) for s in self.states for f in s.FIELDS]
        arrays += [getattr(p, f) for p in self.pstates for f in p.FIELDS]
        arrays += [self.u, self.pwm, *self.rec.values()]
        self.arena = GradArena(arrays, d)
        self.u_rows = [self.u[t] for t in range(T)]
        self.pwm_rows = [self.pwm[t] for t in range(T)]
        self.controls = [Control(self.sim.model, u_target=self.u_rows[t]) for t in range(T)]
        self.init_pos = (0.0, 0.0, 1.0)
        self.init_vel = (0.0, 0.0, 0.0)
        self.tape: wp.Tape | None = None

    def set_initial(self, pos, vel=(0.0, 0.0, 0.0)) -> None:
        """Initial COM position and velocity (broadcast), level, leg extended, motors and rotors at rest."""
        self.init_pos, self.init_vel = pos, vel

    def _record(self, t: int) -> None:
        s, p, r = self.states[t], self.pstates[t], self.rec
        wp.launch(
            record_hop,
            dim=self.n,
            inputs=[t, s.body_p, s.body_v, s.motor_u, s.rotor_thrust, s.contact, p.power, p.rotor_speed],
            outputs=[r[k] for k in REC_KEYS],
            device=self.device,
        )

    def forward(self, u, tape: bool = True) -> dict[str, torch.Tensor]:
        from warphop.kernels.plant import delayed_command

        u = np.asarray(u.detach().cpu().numpy() if torch.is_tensor(u) else u, np.float32)
        if u.shape != (self.steps, self.n):
            raise ValueError(f"u must have shape {(self.steps, self.n)}, got {u.shape}")
        self.u.assign(np.ascontiguousarray(np.repeat(u[..., None], 4, axis=2)))
        self.sim.reset(self.states[0], pos=self.init_pos, vel=self.init_vel, u0=0.0)
        self.plant.reset(self.pstates[0], soc=1.0)
        self._record(0)
        self.tape = wp.Tape() if tape else None
        m = self.sim.model
        with self.tape if tape else contextlib.nullcontext():
            for t in range(self.steps):
                wp.launch(
                    delayed_command,
                    dim=self.n,
                    inputs=[self.states[t].motor_hist, m.motor_delay, self.u_rows[t]],
                    outputs=[self.pwm_rows[t]],
                    device=self.device,
                )
                self.sim.step(self.states[t], self.states[t + 1], self.controls[t])
                self.plant.step(self.pstates[t], self.pstates[t + 1], self.pwm_rows[t], self.dt)
                self._record(t + 1)
        return {k: wp.to_torch(v).detach().clone() for k, v in self.rec.items()}

    def backward(self, grads: dict[str, torch.Tensor]) -> torch.Tensor:
        if self.tape is None:
            raise RuntimeError("call forward(u, tape=True) before backward()")
        self.arena.zero()
        m = self.sim.model
        for a in (m.leg_ke, m.leg_kd, m.motor_tau, m.eff_force, m.eff_torque):
            if a.grad is not None:
                a.grad.zero_()
        g = {self.rec[k]: wp.from_torch(v.detach().to(torch.float32).contiguous()) for k, v in grads.items() if v is not None}
        self.tape.backward(grads=g)
        return torch.from_numpy(self.u.grad.numpy().sum(axis=2).astype(np.float32))


# ------------------------------------------------------------------------------------------------
# events and the objective


def flight_apexes(contact: np.ndarray, z: np.ndarray) -> list[tuple[int, bool]]:
    """Apexes of one environment's recording: (sample index of max z, cut) per flight phase.

    Flight phases are maximal runs of ``contact == 0``; the first one starts at sample 0 (the
    robot starts in flight). ``cut``: the run reaches the end of the recording with z still rising,
    so the apex lies beyond it.
    """
    c = np.asarray(contact) > 0.5
    z = np.asarray(z)
    out, k, n = [], 0, len(c)
    while k < n:
        if c[k]:
            k += 1
            continue
        j = k
        while j + 1 < n and not c[j + 1]:
            j += 1
        m = k + int(np.argmax(z[k : j + 1]))
        out.append((m, j == n - 1 and m == j))
        k = j + 1
    return out


def hop_objective(
    rec: dict,
    z_target: float,
    lead_in: int,
    hops: int,
    dt: float,
    w_ref: float,
    lam: torch.Tensor | None = None,
    rho: float = 0.0,
) -> dict:
    """Augmented Lagrangian of the periodic hop, per environment, from a recording (torch, differentiable
    in the recorded values; the event indices are fixed by the contact flags).

    Per environment with apex indices a_0 (the start) ... a_K (K = lead_in + hops):

    * ``energy_per_hop`` [J] = sum of P_elec dt over samples a_L + 1 ... a_K, divided by ``hops`` (L = lead_in);
    * ``residuals`` (N, K + 2): apex_j - z* for j = 1..K [m], then u_real(a_K) - u_real(a_L) and
      (w(a_K) - w(a_L)) / w_ref (the motor lag state and the plant's rotor speed at the two apexes);
    * ``loss`` (N,) = energy_per_hop + lambda . c + rho / 2 |c|^2.

    A missing apex (too few hops) has the residual (z at the end - z*) and the energy window runs
    to the end; ``valid`` is False then, and also when the last apex is cut by the horizon.
    """
    z, P, u, w = rec["z"], rec["power"], rec["u_real"], rec["rotor"]
    T1, N = z.shape
    K = lead_in + hops
    c_np, z_np = rec["contact"].detach().numpy(), z.detach().numpy()
    idx = np.full((N, K + 1), T1 - 1, np.int64)
    valid = np.ones(N, bool)
    for i in range(N):
        ap = flight_apexes(c_np[:, i], z_np[:, i])
        for j in range(min(K + 1, len(ap))):
            idx[i, j] = ap[j][0]
        if len(ap) < K + 1 or ap[K][1]:
            valid[i] = False
    cols = torch.arange(N)
    ii = torch.from_numpy(idx)
    apex = z[ii, cols[:, None]]  # (N, K + 1)
    cum = torch.cat([torch.zeros(1, N, dtype=P.dtype), torch.cumsum(P[1:] * dt, 0)], 0)  # energy up to sample t
    aL, aK = ii[:, lead_in], ii[:, K]
    energy = cum[aK, cols] - cum[aL, cols]
    e_hop = energy / hops
    duration = (aK - aL).to(P.dtype) * dt
    res = torch.cat(
        [apex[:, 1:] - z_target, (u[aK, cols] - u[aL, cols])[:, None], ((w[aK, cols] - w[aL, cols]) / w_ref)[:, None]], 1
    )
    loss = e_hop.clone()
    if lam is not None:
        loss = loss + (lam * res).sum(1)
    if rho > 0:
        loss = loss + 0.5 * rho * (res * res).sum(1)
    return {
        "loss": loss,
        "energy_per_hop": e_hop,
        "power": energy / torch.clamp(duration, min=dt),
        "residuals": res,
        "apex": apex,
        "apex_index": idx,
        "valid": valid,
    }


def feasible(obj: dict, lead_in: int, hops: int, apex_tol: float, periodic_tol: float) -> np.ndarray:
    """(N,) bool: valid, every apex residual within ``apex_tol``, both periodicity residuals within
    ``periodic_tol``."""
    r = obj["residuals"].detach().numpy()
    K = lead_in + hops
    return obj["valid"] & (np.abs(r[:, :K]).max(1) <= apex_tol) & (np.abs(r[:, K:]).max(1) <= periodic_tol)


# ------------------------------------------------------------------------------------------------
# starts (height-triggered pulses), replay and verification


class PulseController(Controller):
    """Height-triggered collective pulse, one per descent, nothing in flight (numpy, per environment).

    It fires when the body is falling (v_z < 0) below ``trigger_z`` [m] and holds ``u`` for
    ``duration`` [s]. The last step carries the fraction of a step that is left, so the apex is
    continuous in the duration. It re-arms once the body rises above the trigger height after the
    pulse. Arguments are scalars or (N,) arrays.
    """

    name = "pulse"

    def __init__(self, trigger_z, u, duration):
        self.trigger_z, self.u_pulse, self.duration = trigger_z, u, duration

    def reset(self, sim, state, control) -> None:
        super().reset(sim, state, control)
        n = sim.num_envs
        self.zt = np.broadcast_to(np.asarray(self.trigger_z, np.float64), (n,)).copy()
        self.up = np.broadcast_to(np.asarray(self.u_pulse, np.float64), (n,)).copy()
        self.dur = np.broadcast_to(np.asarray(self.duration, np.float64), (n,)).copy()
        self.armed = np.ones(n, bool)
        self.t_fire = np.full(n, -np.inf)
        control.u_target.zero_()

    def compute(self, sim, state, t, control) -> None:
        z = state.body_p.numpy()[:, 2].astype(np.float64)
        vz = state.body_v.numpy()[:, 2].astype(np.float64)
        now = t * sim.dt
        fire = self.armed & (vz < 0) & (z < self.zt)
        self.t_fire = np.where(fire, now, self.t_fire)
        self.armed &= ~fire
        left = (self.t_fire + self.dur - now) / sim.dt  # steps of the pulse still to run
        u = self.up * np.clip(left, 0.0, 1.0)
        self.armed |= (left <= 0) & (vz > 0) & (z > self.zt)
        control.u_target.assign(np.repeat(u[:, None], 4, axis=1).astype(np.float32))


class SequenceController(Controller):
    """Replays a collective command sequence open loop: ``u`` of shape (T,) or (T, N), then 0."""

    name = "sequence"

    def __init__(self, u):
        self.u_seq = np.asarray(u, np.float32)

    def reset(self, sim, state, control) -> None:
        super().reset(sim, state, control)
        u = self.u_seq
        self.seq = np.broadcast_to(u[:, None] if u.ndim == 1 else u, (len(u), sim.num_envs))
        control.u_target.zero_()

    def compute(self, sim, state, t, control) -> None:
        u = self.seq[t] if t < len(self.seq) else np.zeros(sim.num_envs, np.float32)
        control.u_target.assign(np.repeat(np.asarray(u, np.float32)[:, None], 4, axis=1))


def _make_sim(num_envs: int, asset=None, device="cpu"):
    from warphop.sim import SimConfig, Simulator

    sim = Simulator(num_envs, asset, SimConfig(), device=device)
    nominal_actuation(sim)
    return sim


def _apexes_after(arrays: dict, env: int) -> list[tuple[float, float]]:
    """(time, height) of every apex of env's flights after the start (metrics.apexes: the maxima
    between contacts, parabola-refined)."""
    from warphop.metrics import apexes

    return apexes(arrays["t"], arrays["p"][:, env, 2], arrays["contact"][:, env])


def calibrate_pulses(
    z_target: float, trigger_z, u, steps: int, asset=None, device="cpu", bisections: int = 16, max_duration: float = 0.5
) -> tuple[np.ndarray, np.ndarray, dict]:
    """Bisect each environment's pulse length so its first apex reaches ``z_target``; then record
    the pulse controller's commands over ``steps`` control steps from rest at the apex.

    Returns (durations (N,) [s], command record (steps, N), trajectory arrays of the recording run).
    """
    from warphop.rollout import run_rollout

    trigger_z = np.asarray(trigger_z, np.float64)
    n = len(trigger_z)
    sim = _make_sim(n, asset, device)
    fall = math.sqrt(2.0 * (z_target - sim.asset.foot_offset) / sim.asset.g)
    cal_s = 3.0 * fall + 2.0 * max_duration  # past the first apex for any pulse length up to max_duration
    lo, hi = np.zeros(n), np.full(n, max_duration)
    for _ in range(bisections):
        mid = 0.5 * (lo + hi)
        arr = run_rollout(sim, PulseController(trigger_z, u, mid), cal_s, init_pos=(0.0, 0.0, z_target), plant=False)
        first = np.array([(_apexes_after(arr, i) or [(0.0, -np.inf)])[0][1] for i in range(n)])
        low = first < z_target
        lo, hi = np.where(low, mid, lo), np.where(low, hi, mid)
    dur = 0.5 * (lo + hi)
    arr = run_rollout(sim, PulseController(trigger_z, u, dur), steps * sim.dt, init_pos=(0.0, 0.0, z_target), plant=False)
    return dur, arr["u_target"][1:, :, 0].astype(np.float32), arr


def verify_sequence(u: np.ndarray, z_target: float, lead_in: int, hops: int, asset=None, device="cpu") -> tuple[dict, dict]:
    """Re-run the collective sequences ``u`` (T,) or (T, N) open loop from rest at the apex, with the
    standard recorder and plant (``run_rollout``), and measure each environment's hop with
    ``warphop.metrics``.

    Per environment (a list when ``u`` is 2-D): ``feasible_hops`` (enough apexes, the last one
    inside the horizon), ``apexes_m`` (every apex after the start), ``apex_error_max_m`` (over the
    apexes 1..lead_in+hops), ``energy_per_hop_J`` and ``cycle_power_W`` (plant energy from apex
    ``lead_in`` to apex ``lead_in + hops``, per hop and per second), ``energy_each_hop_J`` (apex
    to apex, each measured hop), ``hop_period_s``,
    ``thrust_ratio_mean`` (F_z / (m g) over the window), ``cycle_power_lowest_point_W`` (the
    cycles between lowest points that lie inside the window), ``periodic_u`` (the realized
    command's change between the window's apexes), ``plant_thrust_impulse_ratio`` (the thrust
    impulse of the plant's own rotor model over the simulator's, in the window: how far the two
    motor models agree), ``by_duty`` (per hop: energy [J], simulator thrust impulse [N s] and time
    [s] of the steps whose duty at the driver is full (>= ``DUTY_FULL``), partial or off
    (<= ``DUTY_OFF``)) and ``command`` (per measured hop: command
    onset relative to touchdown [s], body z at the onset [m], time above half the peak [s], peak).
    Returns (summaries, trajectory arrays).
    """
    from warphop import metrics
    from warphop.power.plant import run_pwm_series
    from warphop.power.rollout import run_rollout

    u = np.asarray(u, np.float32)
    single = u.ndim == 1
    U = u[:, None] if single else u
    n = U.shape[1]
    sim = _make_sim(n, asset, device)
    a = sim.asset
    arr = run_rollout(sim, SequenceController(U), len(U) * sim.dt, init_pos=(0.0, 0.0, z_target))
    dt, t = sim.dt, arr["t"]
    delay = int(sim.actuation.motor_delay.numpy()[0])
    K = lead_in + hops
    out = []
    for i in range(n):
        ap = _apexes_after(arr, i)
        z, c = arr["p"][:, i, 2], arr["contact"][:, i]
        # the start (t = 0, at rest at the apex) is apex 0; metrics.apexes lists the flights after a contact
        ap = [(0.0, float(z[0]))] + ap
        ok = len(ap) > K and ap[K][0] < t[-1] - dt
        s = {"target_m": z_target, "feasible_hops": bool(ok), "apexes_m": [h for _, h in ap[1:]]}
        if ok:
            tL, tK = ap[lead_in][0], ap[K][0]
            kL, kK = int(round(tL / dt)), int(round(tK / dt))
            P = arr["power_plant"][:, i].astype(np.float64)
            E = float(P[kL + 1 : kK + 1].sum() * dt)
            errs = [abs(h - z_target) for _, h in ap[1 : K + 1]]
            fz = metrics.thrust_ratio(arr["thrust"][kL + 1 : kK + 1, i], a.total_mass, a.g)
            b = metrics.cycle_boundaries(z, c)
            b = b[(b >= kL) & (b <= kK)]
            low = metrics.cycle_means(P, b) if len(b) > 1 else np.zeros(0)
            # the plant's own rotor thrust (a diagnostic: the simulator's thrust is the lag + thrust map)
            pwm = np.concatenate([np.zeros(delay, np.float32), U[: len(U) - delay, i]])
            plant_thrust = run_pwm_series(np.repeat(pwm[:, None], 4, axis=1), dt, sim.asset.path)["thrust"].sum(1)
            k_ap = [int(round(ap[j][0] / dt)) for j in range(lead_in, K + 1)]
            # per hop, by the duty at the driver during each step: energy, simulator thrust impulse, time
            duty, Pw = pwm[kL:kK], P[kL + 1 : kK + 1]
            Fw = arr["thrust"][kL + 1 : kK + 1, i].sum(1).astype(np.float64)
            classes = {"full": duty >= DUTY_FULL, "partial": (duty > DUTY_OFF) & (duty < DUTY_FULL), "off": duty <= DUTY_OFF}
            split = {
                name: {
                    "energy_J": float(Pw[m].sum() * dt / hops),
                    "impulse_Ns": float(Fw[m].sum() * dt / hops),
                    "time_s": float(m.sum() * dt / hops),
                }
                for name, m in classes.items()
            }
            s.update(
                {
                    "energy_each_hop_J": [float(P[k0 + 1 : k1 + 1].sum() * dt) for k0, k1 in zip(k_ap[:-1], k_ap[1:])],
                    "apex_error_max_m": float(max(errs)),
                    "apex_error_mean_m": float(np.mean(errs)),
                    "energy_per_hop_J": E / hops,
                    "cycle_power_W": E / (kK - kL) / dt,
                    "hop_period_s": (tK - tL) / hops,
                    "thrust_ratio_mean": float(fz.mean()),
                    "cycle_power_lowest_point_W": float(low.mean()) if len(low) else float("nan"),
                    "lowest_point_cycles": int(len(low)),
                    "periodic_u": float(arr["u"][kK, i].mean() - arr["u"][kL, i].mean()),
                    "plant_thrust_impulse_ratio": float(plant_thrust[kL:kK].sum() / arr["thrust"][kL + 1 : kK + 1, i].sum()),
                    "by_duty": split,
                    "window_s": [float(tL), float(tK)],
                    "command": _command_summary(arr, i, U[:, i], ap, lead_in, K),
                }
            )
        out.append(s)
    return (out[0] if single else out), arr


def _command_summary(arr, i, u, ap, lead_in, K) -> list[dict]:
    """Per measured hop (apex j-1 to apex j): where the command rises relative to touchdown."""
    t, dt = arr["t"], arr["t"][1] - arr["t"][0]
    c = arr["contact"][:, i] > 0.5
    z = arr["p"][:, i, 2]
    out = []
    for j in range(lead_in + 1, K + 1):
        k0, k1 = int(round(ap[j - 1][0] / dt)), int(round(ap[j][0] / dt))
        seg = u[k0:k1]  # command of steps k0 .. k1 - 1 (sample k + 1 follows step k)
        peak = float(seg.max()) if len(seg) else 0.0
        on = np.nonzero(seg > 0.5 * peak)[0] if peak > 0 else np.zeros(0, int)
        td = np.nonzero(c[k0:k1])[0]
        rec = {"peak_u": peak, "time_above_half_peak_s": float(len(on) * dt), "impulse_u_s": float(seg.sum() * dt)}
        if len(on) and len(td):
            k_on = k0 + int(on[0])
            rec["onset_minus_touchdown_s"] = float(t[k_on] - t[k0 + int(td[0])])
            rec["z_at_onset_m"] = float(z[k_on])
            rec["stance_s"] = float(len(td) * dt)
        out.append(rec)
    return out


# ------------------------------------------------------------------------------------------------
# the optimisation


def _rotor_ref(asset_path) -> float:
    """Plant rotor speed at full duty, steady state [rad/s] (scale of the rotor periodicity residual)."""
    from warphop.power.plant import load_plant_spec, steady_state

    return float(steady_state(load_plant_spec(asset_path), np.array([1.0]))["rotor_speed"][0])


def _logit(u, floor):
    u = np.clip(np.asarray(u, np.float64), floor, 1.0 - floor)
    return np.log(u / (1.0 - u))


def optimize_height(cfg: MinEnergyConfig, z_target: float, progress=None) -> dict:
    """Optimise the open-loop sequence for one commanded apex; returns the result record (see
    :func:`run_min_energy`)."""
    from warphop.asset import load_asset

    t_start = time.perf_counter()
    asset = load_asset(cfg.asset)
    # keyed by the height, so a height's result does not depend on the other heights of the run
    rng = np.random.default_rng([int(cfg.seed), int(round(z_target * 1000))])
    S, L, H = int(cfg.starts), int(cfg.lead_in), int(cfg.hops)
    K = L + H
    trig = np.concatenate([[cfg.ref_trigger_z], rng.uniform(*cfg.start_trigger_z, S - 1)])
    amp = np.concatenate([[cfg.ref_u], rng.uniform(*cfg.start_u, S - 1)])
    # starts: calibrated pulses recorded over a generous horizon, cut after the last needed apex
    fall = math.sqrt(2.0 * (z_target - asset.foot_offset) / asset.g)
    dt = float(asset.control_dt)
    gen_steps = int(math.ceil((fall + (K + 1) * (2.0 * fall + 0.5)) / dt))
    dur, u0, arr = calibrate_pulses(z_target, trig, amp, gen_steps, cfg.asset, cfg.device)
    last = []
    for i in range(S):
        ap = flight_apexes(arr["contact"][:, i], arr["p"][:, i, 2])
        last.append(ap[K][0] if len(ap) > K else len(arr["t"]) - 1)
    T = min(gen_steps, int(max(last)) + int(math.ceil(cfg.margin_s / dt)))
    u0 = u0[:T]

    roll = OpenLoopRollout(T, S, cfg.asset, cfg.device)
    roll.set_initial((0.0, 0.0, z_target))
    w_ref = _rotor_ref(roll.sim.asset.path)
    theta = torch.tensor(_logit(u0, cfg.u_floor), dtype=torch.float32, requires_grad=True)
    opt = torch.optim.Adam([theta], lr=cfg.lr)
    sched = torch.optim.lr_scheduler.LambdaLR(
        opt, lambda k: cfg.lr_final + (1.0 - cfg.lr_final) * 0.5 * (1.0 + math.cos(math.pi * k / max(cfg.iters, 1)))
    )
    lam = torch.zeros(S, K + 2)
    best = [None] * S  # (energy per hop, iteration, u) of each start's cheapest feasible iterate
    history = []
    for it in range(cfg.iters + 1):  # the last pass only evaluates the final iterate
        u = torch.sigmoid(theta)
        rec = roll.forward(u, tape=it < cfg.iters)
        leaves = {k: v.requires_grad_(True) for k, v in rec.items() if k in ("z", "power", "u_real", "rotor")}
        obj = hop_objective(rec, z_target, L, H, roll.dt, w_ref, lam, cfg.rho)
        feas = feasible(obj, L, H, cfg.apex_tol, cfg.periodic_tol)
        e = obj["energy_per_hop"].detach().numpy().astype(np.float64)
        u_np = u.detach().numpy()
        for i in np.nonzero(feas)[0]:
            if best[i] is None or e[i] < best[i][0]:
                best[i] = (float(e[i]), it, u_np[:, i].copy())
        r = obj["residuals"].detach().numpy()
        history.append(
            {
                "iter": it,
                "loss": obj["loss"].detach().numpy().astype(float).tolist(),
                "energy_per_hop": e.tolist(),
                "feasible": feas.tolist(),
                "apex_error_max": np.abs(r[:, :K]).max(1).astype(float).tolist(),
            }
        )
        if progress is not None and (it % cfg.log_every == 0 or it == cfg.iters):
            bf = [b[0] for b in best if b is not None]
            progress(
                f"min-energy-hop {z_target:.2f} m: iter {it}/{cfg.iters}  loss {obj['loss'].mean().item():.3f}  "
                f"E/hop [J] {' '.join(f'{x:.2f}' for x in e)}  "
                f"max |apex err| {100 * np.abs(r[:, :K]).max():.1f} cm  "
                + (f"best feasible {min(bf):.3f} J" if bf else "best feasible: none yet")
            )
        if it == cfg.iters:
            break
        obj["loss"].sum().backward()
        du = roll.backward({k: v.grad for k, v in leaves.items()})
        opt.zero_grad()
        u.backward(du)
        opt.step()
        sched.step()
        if cfg.al_every and (it + 1) % cfg.al_every == 0:
            lam = lam + cfg.rho * obj["residuals"].detach()
    # verify each start's best feasible iterate (or, if none, its last one) on the recording path
    chosen = np.stack([(b[2] if b is not None else u_np[:, i]) for i, b in enumerate(best)], 1)
    ver, _ = verify_sequence(chosen, z_target, L, H, cfg.asset, cfg.device)
    ref_seq = u0[:, 0].copy()
    ref, _ = verify_sequence(ref_seq, z_target, L, H, cfg.asset, cfg.device)
    tol_ok = [
        v["feasible_hops"] and v["apex_error_max_m"] <= cfg.apex_tol and abs(v["periodic_u"]) <= cfg.periodic_tol for v in ver
    ]
    cand = [i for i in range(S) if best[i] is not None and tol_ok[i]]
    if cand:
        k = min(cand, key=lambda i: ver[i]["energy_per_hop_J"])
    else:  # no feasible iterate: report the least infeasible final iterate
        k = min(range(S), key=lambda i: ver[i].get("apex_error_max_m", np.inf))
    res = dict(ver[k])
    res.update(
        {
            "feasible": bool(k in cand),
            "start": int(k),
            "iteration": best[k][1] if best[k] is not None else cfg.iters,
            "steps": int(T),
            "dt_s": dt,
            "u_target": [round(float(x), 5) for x in chosen[:, k]],
            "reference_pulse": dict(
                ref,
                trigger_z_m=float(trig[0]),
                u=float(amp[0]),
                duration_s=float(dur[0]),
                u_target=[round(float(x), 5) for x in ref_seq],
            ),
            "starts": [
                {
                    "trigger_z_m": float(trig[i]),
                    "u": float(amp[i]),
                    "duration_s": float(dur[i]),
                    "best_iteration": best[i][1] if best[i] is not None else None,
                    "optimizer_energy_per_hop_J": best[i][0] if best[i] is not None else None,
                    "verified": {
                        kk: ver[i].get(kk) for kk in ("feasible_hops", "energy_per_hop_J", "cycle_power_W", "apex_error_max_m")
                    },
                }
                for i in range(S)
            ],
            "history": history,
            "actuation": roll.actuation,
            "wall_s": time.perf_counter() - t_start,
        }
    )
    return res


def run_min_energy(cfg: MinEnergyConfig, progress=None) -> dict:
    """Optimise every commanded apex of ``cfg``; returns the summary.

    Per height (``results``): the verified numbers of :func:`verify_sequence` for the best start,
    plus ``feasible``, ``start``, ``iteration``, the best ``u_target`` sequence, the verified
    ``reference_pulse``, every start's outcome and the optimisation ``history``. ``minimum``: the
    heights with the least energy per hop and the least cycle power among the feasible results.
    """
    from warphop.asset import load_asset

    cfg.validate(load_asset(cfg.asset).foot_offset)
    t0 = time.perf_counter()
    results = [optimize_height(cfg, h, progress) for h in cfg.targets()]
    ok = [r for r in results if r["feasible"]]
    minimum = {}
    if ok:
        e = min(ok, key=lambda r: r["energy_per_hop_J"])
        p = min(ok, key=lambda r: r["cycle_power_W"])
        minimum = {
            "energy_per_hop_J": e["energy_per_hop_J"],
            "at_height_m": e["target_m"],
            "cycle_power_W": p["cycle_power_W"],
            "cycle_power_at_height_m": p["target_m"],
        }
    conf = {f.name: getattr(cfg, f.name) for f in dataclasses.fields(cfg)}
    return {
        "config": conf,
        "results": results,
        "minimum": minimum,
        "wall_s": time.perf_counter() - t0,
        "machine": {"cpus": os.cpu_count(), "arch": platform.machine(), "device": cfg.device},
    }


# ------------------------------------------------------------------------------------------------
# outputs


def _tag(h: float) -> str:
    return f"{h:.2f}".replace(".", "p")


def write_outputs(summary: dict, out_dir, command: str | None = None) -> list[str]:
    """Write ``min_energy.json`` (the summary without the optimisation history),
    ``min_energy_history.csv`` (height, iteration, start, objective, energy per hop, feasible, max
    apex error; every ``HISTORY_STRIDE``-th iteration and the last) and one ``min_energy_<height>.png`` per
    height; returns the paths. Everything is
    written to temporaries first and renamed at the end."""
    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    tmp = []
    try:
        for r in summary["results"]:
            p = out / f"min_energy_{_tag(r['target_m'])}.png"
            plot_result(r, out / (p.stem + ".tmp.png"), summary["config"])
            tmp.append((out / (p.stem + ".tmp.png"), p))
        rows = ["height_m,iter,start,objective,energy_per_hop_J,feasible,apex_error_max_m"]
        for r in summary["results"]:
            last = r["history"][-1]["iter"]
            for h in r["history"]:
                if h["iter"] % HISTORY_STRIDE and h["iter"] != last:
                    continue
                cols = zip(h["loss"], h["energy_per_hop"], h["feasible"], h["apex_error_max"])
                for i, (lo, e, f, a) in enumerate(cols):
                    rows.append(f"{r['target_m']:g},{h['iter']},{i},{lo:.5f},{e:.5f},{int(f)},{a:.5f}")
        (out / "min_energy_history.tmp.csv").write_text("\n".join(rows) + "\n")
        tmp.append((out / "min_energy_history.tmp.csv", out / "min_energy_history.csv"))
        data = dict(
            summary, command=command, results=[{k: v for k, v in r.items() if k != "history"} for r in summary["results"]]
        )
        (out / "min_energy.tmp.json").write_text(json.dumps(data, indent=1, default=_json_default))
        tmp.append((out / "min_energy.tmp.json", out / "min_energy.json"))
    except BaseException:
        for a, _ in tmp:
            a.unlink(missing_ok=True)
        raise
    for a, b in tmp:
        os.replace(a, b)
        written.append(str(b))
    return written


def _json_default(x):
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    return str(x)


def plot_result(r: dict, path, conf: dict) -> None:
    """z(t), command u(t) and plant power(t) of the verified best sequence and of the reference
    pulse, with the measured window shaded, and the optimisation history."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    u = np.asarray(r["u_target"], np.float32)
    _, arr = verify_sequence(u, r["target_m"], conf["lead_in"], conf["hops"], conf["asset"], conf["device"])
    fig, ax = plt.subplots(4, 1, figsize=(8, 9.5), sharex=False)
    t = arr["t"]
    rp = r["reference_pulse"]
    ref_seq = np.asarray(rp["u_target"], np.float32)
    _, ref_arr = verify_sequence(ref_seq, r["target_m"], conf["lead_in"], conf["hops"], conf["asset"], conf["device"])
    w0, w1 = r.get("window_s", (0.0, 0.0))
    for a in ax[:3]:
        a.axvspan(w0, w1, color="0.92", zorder=0)
    ax[0].plot(t, ref_arr["p"][:, 0, 2], color="0.6", ls="--", label="reference pulse")
    ax[0].plot(t, arr["p"][:, 0, 2], color="C0", label="optimised")
    ax[0].axhline(r["target_m"], color="k", lw=0.6, ls=":")
    ax[0].set_ylabel("COM z [m]")
    ax[0].legend(loc="upper right", fontsize=8)
    ax[1].step(t[1:], ref_arr["u_target"][1:, 0, 0], where="post", color="0.6", ls="--", label="reference u_target")
    ax[1].step(t[1:], arr["u_target"][1:, 0, 0], where="post", color="C1", label="command u_target")
    ax[1].plot(t, arr["u"][:, 0, 0], color="C2", lw=1, label="realized u (lag)")
    ax[1].fill_between(t, 0, arr["contact"][:, 0], color="C3", alpha=0.12, step="post", label="contact c_t")
    ax[1].set_ylabel("command")
    ax[1].set_ylim(-0.02, 1.05)
    ax[1].legend(loc="upper right", fontsize=7, ncol=2)
    ax[2].plot(
        t, ref_arr["power_plant"][:, 0], color="0.6", ls="--", label=f"reference {rp.get('cycle_power_W', float('nan')):.2f} W"
    )
    ax[2].plot(t, arr["power_plant"][:, 0], color="C3", label=f"optimised {r.get('cycle_power_W', float('nan')):.2f} W")
    ax[2].set_ylabel("plant power [W]")
    ax[2].set_xlabel("t [s] (shaded: measured window)")
    ax[2].legend(loc="upper right", fontsize=8)
    for a in ax[:3]:
        a.set_xlim(t[0], t[-1])
    h = r["history"]
    E = np.array([x["energy_per_hop"] for x in h])
    F = np.array([x["feasible"] for x in h])
    for i in range(E.shape[1]):
        ax[3].plot(E[:, i], color=f"C{i}", lw=0.8, alpha=0.5)
        ax[3].plot(np.where(F[:, i], E[:, i], np.nan), color=f"C{i}", lw=1.5, label=f"start {i}")
    ax[3].set_xlabel("Adam iteration (bold: feasible iterates)")
    ax[3].set_ylabel("energy per hop [J]")
    ax[3].legend(fontsize=7, ncol=4)
    fig.suptitle(
        f"min-energy hop at z* = {r['target_m']:.2f} m: {r.get('energy_per_hop_J', float('nan')):.2f} J/hop, "
        f"{r.get('cycle_power_W', float('nan')):.2f} W "
        f"(reference pulse {rp.get('energy_per_hop_J', float('nan')):.2f} J)",
        fontsize=10,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110, format="png")
    plt.close(fig)
