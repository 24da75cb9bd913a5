"""Plant records the estimator never saw (Fig. 10 validation) and a scripted hopping controller.

* :func:`hopping_record` -- the "independent 1.3 m hopping record" of Fig. 10(A), hopped by any
  controller (``experiments/fig9_estimator.py`` uses the shipped PPO policy, as the paper's record
  is a policy's hopping). Its default, the scripted height-regulated pulse controller, depends on
  no trained policy:
  u = 0 in stance until the body moves up (positive rebound velocity, as the paper's PID), then a
  pulse at u = 0.9 whose length adapts once per cycle to the last apex error, then u = 0.15 in
  flight until touchdown. It runs in :class:`warphop.Simulator`; the PWM at the motors (the target command
  delayed by the motor delay, 3 steps) drives the plant; the plant is logged like the bench and
  resampled at 20 ms.
* :func:`heldout_record` -- the separate held-out record of Fig. 10(C): a different protocol (random
  PWM levels in [0, 850] counts with random 0.2-1.5 s holds and the bench's perturbations), a
  different seed, 1082 samples (paper: 1,082).

Every record starts from a fully charged battery (soc = 1, consistent with s_0 = 0 of eq. 16).
"""

from __future__ import annotations

import os

import numpy as np

from warphop.power.bench import PLANT_DT, RESAMPLE_DT, Record, load_record, simulate_log, write_log

__all__ = ["hopping_pwm", "hopping_record", "heldout_pwm", "heldout_record"]


def _apexes(t: np.ndarray, z: np.ndarray, contact: np.ndarray) -> list[tuple[float, float]]:
    """(time, height) of the highest point of every flight phase (contact 0 between two contacts)."""
    out, start = [], None
    for k in range(1, len(z)):
        if contact[k - 1] > 0.5 and contact[k] < 0.5:
            start = k
        elif contact[k - 1] < 0.5 and contact[k] > 0.5 and start is not None:
            j = start + int(np.argmax(z[start:k]))
            out.append((float(t[j]), float(z[j])))
            start = None
    return out


def _label(controller: str) -> str:
    """A controller spec without directories (records are committed: no machine paths in them)."""
    prefix, sep, rest = controller.partition(":")
    return f"{prefix}{sep}{os.path.basename(rest)}" if sep else controller


def hopping_pwm(duration: float = 35.1, target_apex: float = 1.3, init_z: float = 1.0, asset=None, controller: str = "scripted"):
    """Simulate hopping; returns (PWM counts at the motors (T, 4) at 100 Hz, sim arrays).

    ``controller``: ``"scripted"`` (the height-regulated pulse controller, the same command on every
    motor) or a ``--controller`` spec (e.g. ``"ppo"``, the shipped policy: four commands)."""
    import warphop
    from warphop.controllers import ScriptedHopController, parse_controller
    from warphop.rollout import run_rollout

    sim = warphop.Simulator(num_envs=1, asset=asset)
    ctrl = ScriptedHopController(target_apex) if controller == "scripted" else parse_controller(controller)
    a = run_rollout(sim, ctrl, duration, init_pos=(0.0, 0.0, init_z), target=(0.0, 0.0, target_apex), plant=False)
    steps = len(a["t"]) - 1
    ut = a["u_target"][1:, 0, :].astype(np.float64)  # sample k + 1 holds the command of step k, (T, 4)
    d = int(sim.asset.motor_delay_steps)
    pwm_motor = np.concatenate([np.zeros((d, ut.shape[1])), ut[: len(ut) - d]])  # u_target[t - d] reaches the driver
    pwm = np.round(1000 * pwm_motor)
    t = np.arange(steps) * sim.dt
    z = a["p"][:-1, 0, 2].astype(np.float64)
    contact = a["contact"][:-1, 0].astype(np.float64)
    return pwm, {
        "t": t,
        "z": z,
        "contact": contact,
        "apexes": ctrl.apexes[0] if controller == "scripted" else _apexes(t, z, contact),
        "u_target": ut[:, 0] if controller == "scripted" else ut.mean(axis=1),
    }


def _log_and_load(pwm_100hz, seed, path, comment, asset=None, plant_dt=PLANT_DT, src_dt=0.01):
    rep = int(round(src_dt / plant_dt))
    pwm = np.repeat(pwm_100hz, rep, axis=0)
    log, _ = simulate_log(pwm, plant_dt, seed, asset=asset)
    write_log(path, log, comment=comment)
    return load_record(path)


def hopping_record(
    path: str, seed: int = 1, duration: float = 35.1, target_apex: float = 1.3, asset=None, controller: str = "scripted"
):
    """Write the hopping record's bench-schema CSV to ``path``; returns (Record, info, sim arrays).
    ``controller`` as :func:`hopping_pwm`."""
    pwm, sim = hopping_pwm(duration, target_apex, asset=asset, controller=controller)
    comment = f"warphop {_label(controller)} hopping record, target apex {target_apex} m, seed {seed}"
    rec = _log_and_load(pwm, seed, path, comment, asset)
    ap = np.array([h for t, h in sim["apexes"] if t > 3.0])
    info = {
        "samples": len(rec),
        "duration_s": float(rec.t[-1]),
        "apex_mean_m": float(ap.mean()) if len(ap) else None,
        "apex_std_m": float(ap.std()) if len(ap) else None,
        "hops": int(len(sim["apexes"])),
        "controller": _label(controller),
        "u_max": float(rec.u.max()),
    }
    return rec, info, sim


def heldout_pwm(
    seed: int, n_samples: int = 1082, lo=0.0, hi=850.0, hold=(0.2, 1.5), common=30.0, per_motor=20.0, segment_s=0.3, dt=0.01
):
    rng = np.random.default_rng([int(seed), 7])
    T = int(np.ceil(n_samples * RESAMPLE_DT / dt)) + 10
    out, seg = [], int(round(segment_s / dt))
    while sum(len(b) for b in out) < T:
        level = rng.uniform(lo, hi)
        n_hold = int(round(rng.uniform(*hold) / dt))
        k = 0
        while k < n_hold:
            m = min(seg, n_hold - k)
            val = np.clip(level + rng.uniform(-common, common) + rng.uniform(-per_motor, per_motor, 4), 0, 1000)
            out.append(np.repeat(np.round(val)[None], m, axis=0))
            k += m
    return np.concatenate(out)[:T]


def heldout_record(path: str, seed: int = 2, n_samples: int = 1082, asset=None) -> Record:
    pwm = heldout_pwm(seed, n_samples)
    rec = _log_and_load(pwm, seed, path, f"warphop held-out record (random levels/holds), seed {seed}", asset)
    return rec.slice(0, n_samples)
