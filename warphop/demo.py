"""``make demo``: a passive drop and a thrust-pulse hop, simulated and plotted.

Until the PPO-PID comparison exists (issue 5), the demo shows the foundation: the hopper dropped
from 1.2 m with rotors off (touchdown, stance on the spring, passive rebound) and the same drop with
a 0.15 s full-collective pulse (u = 0.9) fired at maximum compression, then u = 0.15 in flight.
Writes ``demo.png``, both trajectories (.npz) and ``demo.json`` with their event metrics.
"""

from __future__ import annotations

import json
import os

import numpy as np
import warp as wp


class _PulseAtCompression:
    """u = 0 until the spring reaches maximum compression, then 0.9 for 0.15 s, then 0.15."""

    name = "pulse"
    rotors_on = True

    def __init__(self, u_low=0.0, u_pulse=0.9, pulse_s=0.15, u_air=0.15):
        self.u_low, self.u_pulse, self.pulse_s, self.u_air = u_low, u_pulse, pulse_s, u_air

    def reset(self, sim, state, control):
        control.rotors_on = True
        self.fired_at = None
        self._prev_qsd = 0.0
        control.u_target.fill_(0.0)

    def compute(self, sim, state, t, control):
        # host logic is fine here: a one-environment demo, not a hot path
        qsd = float(state.leg_qd.numpy()[0])
        qs = float(state.leg_q.numpy()[0])
        if self.fired_at is None and qs > 0.01 and self._prev_qsd > 0 >= qsd:
            self.fired_at = t
        self._prev_qsd = qsd
        if self.fired_at is None:
            u = self.u_low
        elif (t - self.fired_at) * sim.dt < self.pulse_s:
            u = self.u_pulse
        else:
            u = self.u_air
        control.u_target.fill_(wp.vec4(u, u, u, u))


def run_demo(out_dir: str = "out/demo") -> dict:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    import warphop
    from warphop import metrics
    from warphop.controllers import parse_controller
    from warphop.rollout import run_rollout
    from warphop.trajectory import save_trajectory

    os.makedirs(out_dir, exist_ok=True)
    sim = warphop.Simulator(num_envs=1)
    g = sim.asset.g
    runs = {
        "passive drop (rotors off)": (parse_controller("off"), "drop.npz"),
        "thrust-pulse hop": (_PulseAtCompression(), "hop.npz"),
    }
    summary = {}
    fig, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    for label, (ctrl, fname) in runs.items():
        a = run_rollout(sim, ctrl, 2.0, init_pos=(0.0, 0.0, 1.2), target=(0.0, 0.0, 1.2))
        save_trajectory(os.path.join(out_dir, fname), a, {"asset": "assets/usd/hopper.usda", "dt": sim.dt,
                        "substeps": sim.config.substeps, "seed": 0, "controller": ctrl.name, "backend": "fused"})
        t = a["t"]
        z = a["p"][:, 0, 2]
        td = metrics.touchdown_speeds(a["v"][:, 0, 2], a["foot"][:, 0, 2], accel=-g)
        st = metrics.stance_intervals(t, a["qs"][:, 0], a["foot"][:, 0, 2])
        ap = metrics.apexes(t, z, a["contact"][:, 0])
        summary[label] = {"touchdown_speed_m_s": [float(x) for x in td[:3]],
                          "stance_s": [b - a_ for a_, b in st[:3]], "apexes_m": [h for _, h in ap[:3]]}
        axes[0].plot(t, z, label=label)
        axes[1].plot(t, a["qs"][:, 0] * 1000, label=label)
        axes[2].plot(t, a["thrust"][:, 0].sum(axis=1), label=label)
        for tt, hh in ap[:3]:
            axes[0].plot([tt], [hh], "o", color="tab:red", ms=4)
    axes[0].axhline(sim.asset.foot_offset, color="k", lw=0.6, ls="--", label="touchdown height 0.295 m")
    axes[0].set_ylabel("body COM z [m]")
    axes[1].set_ylabel("leg compression q_s [mm]")
    axes[2].set_ylabel("total rotor thrust [N]")
    axes[2].set_xlabel("time [s]")
    axes[0].legend(fontsize=8)
    axes[0].set_title("warphop demo: drop from 1.2 m, passive vs thrust pulse at max compression")
    fig.tight_layout()
    png = os.path.join(out_dir, "demo.png")
    fig.savefig(png, dpi=120)
    with open(os.path.join(out_dir, "demo.json"), "w") as f:
        json.dump(summary, f, indent=2)
    for label, s in summary.items():
        print(f"{label}: touchdown {s['touchdown_speed_m_s'][:1]} m/s, stance {np.round(s['stance_s'][:1], 4)} s, "
              f"apexes {np.round(s['apexes_m'], 3)} m")
    print(f"wrote {png}")
    return summary
