"""Calibration figures and numbers of the electrical plant (docs/power.md, section 1).

``warphop power calibrate`` writes:
  * ``power_thrust_map.png``: steady-state plant thrust vs the paper's thrust map over u;
  * ``power_step_transient.png``: battery current and power after PWM steps, with the static
    (steady-state) map that a memoryless estimator would predict;
  * ``calibration.json``: the measured figures (thrust-map error, spin-up time constant, hover
    power, inrush ratio, hover endurance to the 3.0 V reference).
"""

from __future__ import annotations

import json
import os

import numpy as np
import warp as wp

from warphop.power.plant import PowerPlant, load_plant_spec, run_pwm_series, steady_state

__all__ = ["run_calibration", "thrust_map", "spin_up_tau", "hover_endurance"]


def thrust_map(u):
    return -0.237 * u**2 + 0.813 * u + 0.0113


def _thrust_inv(T):
    return (0.813 - np.sqrt(0.813**2 - 4 * 0.237 * (T - 0.0113))) / (2 * 0.237)


def spin_up_tau(spec, u_from=0.0, u_to=0.669, dt=0.01) -> float:
    """63% rise time [s] of the thrust expressed as a command (F^-1(T), the simulator's u_t) after a
    PWM step, starting at the steady state of ``u_from``."""
    w0 = steady_state(spec, np.array([u_from]))["rotor_speed"][0] if u_from > 0 else 0.0
    r = run_pwm_series(np.full((300, 4), u_to), dt, spec, w0=np.full(4, w0))
    T0 = spec.thrust(w0)
    ueq = np.concatenate([[_thrust_inv(T0)], _thrust_inv(r["thrust"][:, 0])])
    t = np.concatenate([[0.0], r["t"]])
    tgt = ueq[0] + 0.632 * (ueq[-1] - ueq[0])
    k = int(np.argmax(ueq >= tgt))
    return float(t[k - 1] + (tgt - ueq[k - 1]) / (ueq[k] - ueq[k - 1]) * (t[k] - t[k - 1]))


def hover_endurance(spec, mass=0.183, g=9.81, dt=0.01, max_min=10.0) -> dict:
    """Minutes to the cut-off voltage: (a) fixed u = 0.669; (b) PID-style: the duty is raised as the
    battery sags so that the plant's thrust keeps 4 T = m g (integral control on the plant thrust)."""
    steps = int(max_min * 60 / dt)
    r = run_pwm_series(np.full((steps, 4), 0.669), dt, spec)
    below = np.nonzero(r["voltage"] < spec.cutoff_voltage)[0]
    fixed = float(r["t"][below[0]] / 60) if len(below) else None
    plant = PowerPlant(spec, 1, "cpu")
    p0, p1 = plant.state(), plant.state()
    plant.reset(p0, soc=1.0, rotor_speed=steady_state(spec, np.array([0.669]))["rotor_speed"][0])
    u, ua, held, t_cut = 0.669, wp.zeros(1, dtype=wp.vec4), None, None
    ki = 0.5
    for k in range(steps):
        ua.fill_(wp.vec4(u, u, u, u))
        plant.step(p0, p1, ua, dt)
        p0, p1 = p1, p0
        T = float(p0.thrust.numpy()[0][0])
        u = float(np.clip(u + ki * dt * (mass * g / 4 - T) / 0.45, 0.0, 1.0))
        if u >= 1.0 and held is None:
            held = (k + 1) * dt / 60
        if float(p0.voltage.numpy()[0]) < spec.cutoff_voltage:
            t_cut = (k + 1) * dt / 60
            break
    return {"fixed_u_min": fixed, "thrust_holding_min": t_cut, "thrust_holding_saturates_min": held, "thrust_holding_final_u": u}


def run_calibration(out_dir: str = "out/power_calibration", asset=None, plots: bool = True) -> dict:
    spec = load_plant_spec(asset)
    os.makedirs(out_dir, exist_ok=True)
    u = np.linspace(0.0, 1.0, 101)
    ss = steady_state(spec, u)
    band = (u >= 0.2) & (u <= 1.0)
    rel = ss["thrust"][band] / thrust_map(u[band]) - 1
    hover = steady_state(spec, np.array([0.669]))
    # PWM step transient 0.2 -> 0.8 at t = 1 s (10 ms plant steps) and 0.8 -> 0.4
    seq = np.concatenate([np.full((100, 4), 0.2), np.full((150, 4), 0.8), np.full((150, 4), 0.4)])
    tr = run_pwm_series(seq, 0.01, spec)
    static_p = np.interp(seq[:, 0], u, ss["power"])
    settled = tr["current"][240]
    res = {
        "thrust_map_max_rel_err_u_0.2_1": float(np.max(np.abs(rel))),
        "thrust_map_rel_err_at": {
            f"{x:.1f}": float(steady_state(spec, np.array([x]))["thrust"][0] / thrust_map(x) - 1)
            for x in (0.2, 0.4, 0.6, 0.8, 1.0)
        },
        "spin_up_tau_s": {
            "0_to_0.669": spin_up_tau(spec, 0.0, 0.669),
            "0.6_to_0.7": spin_up_tau(spec, 0.6, 0.7),
            "0.2_to_0.8": spin_up_tau(spec, 0.2, 0.8),
        },
        "hover_u0.669": {
            "power_w": float(hover["power"][0]),
            "battery_current_a": float(hover["current"][0]),
            "voltage_v": float(hover["voltage"][0]),
            "motor_current_a": float(hover["motor_current"][0]),
            "rotor_speed_rpm": float(hover["rotor_speed"][0] * 60 / (2 * np.pi)),
            "thrust_total_n": float(4 * hover["thrust"][0]),
        },
        "step_0.2_to_0.8": {
            "peak_current_a": float(tr["current"][100:250].max()),
            "settled_current_a": float(settled),
            "overshoot_ratio": float(tr["current"][100:250].max() / settled),
            "peak_power_w": float(tr["power"][100:250].max()),
            "static_map_power_w": float(np.interp(0.8, u, ss["power"])),
        },
        "step_0.8_to_0.4": {"min_power_w": float(tr["power"][250:].min()), "settled_power_w": float(tr["power"][-1])},
        "endurance": hover_endurance(spec),
        "soc": spec.calibration_soc,
    }
    with open(os.path.join(out_dir, "calibration.json"), "w") as f:
        json.dump(res, f, indent=2)
    if plots:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(1, 2, figsize=(10, 3.6))
        ax[0].plot(u, thrust_map(u), "k", lw=2, label="paper thrust map F(u)")
        ax[0].plot(u, ss["thrust"], "tab:red", ls="--", label="plant steady state (soc = 1)")
        ax[0].axvspan(0.2, 1.0, color="0.9", zorder=0)
        ax[0].set_xlabel("PWM duty u")
        ax[0].set_ylabel("thrust per rotor [N]")
        ax[0].legend(fontsize=8)
        ax[1].plot(u[band], 100 * rel, "tab:red")
        ax[1].axhline(3, color="k", ls=":")
        ax[1].axhline(-3, color="k", ls=":")
        ax[1].set_xlabel("PWM duty u")
        ax[1].set_ylabel("plant / map - 1 [%]")
        ax[1].set_title("within the 3% band on u in [0.2, 1]")
        fig.tight_layout()
        fig.savefig(os.path.join(out_dir, "power_thrust_map.png"), dpi=110)
        plt.close(fig)

        fig, ax = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
        t = tr["t"]
        ax[0].plot(t, tr["current"], "tab:blue", label="plant battery current")
        ax[0].plot(t, np.interp(seq[:, 0], u, ss["current"]), "k:", label="static (steady-state) map")
        ax[0].set_ylabel("current [A]")
        ax[0].legend(fontsize=8)
        ax[1].plot(t, tr["power"], "tab:red", label="plant P = V I")
        ax[1].plot(t, static_p, "k:", label="static (steady-state) map")
        ax[1].set_ylabel("power [W]")
        ax[1].set_xlabel("time [s]  (PWM 0.2 -> 0.8 at 1 s, 0.8 -> 0.4 at 2.5 s)")
        ax[1].legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(os.path.join(out_dir, "power_step_transient.png"), dpi=110)
        plt.close(fig)
    return res
