"""``make demo``: the shipped PPO policy and the PID baselines hopping, compared.

1. The play protocol (target (0, 0, 1.3) m, start (0, 0, 1.0) m, the asset's nominal delay and tau_m, 15 s)
   for each controller of the default lineup (shipped PPO policy, the paper's PID, the shipped
   gradient-tuned PID): COM height, plant power and F_z / (m g) over time -> ``demo.png``, the
   trajectories as .npz.
2. ``warphop compare`` on paired seeded starts at 1.0 / 1.3 / 1.5 m -> ``compare.png``,
   ``compare.json``, ``compare.csv``.
"""

from __future__ import annotations

import json
import os

__all__ = ["run_demo"]


def run_demo(out_dir: str = "out/demo", duration: float = 15.0, per_height: int = 2) -> dict:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from warphop.asset import load_asset
    from warphop.compare import _label, compare, default_lineup
    from warphop.metrics import thrust_ratio
    from warphop.rl.evaluate import play
    from warphop.trajectory import save_trajectory

    os.makedirs(out_dir, exist_ok=True)
    asset = load_asset()
    mg = (asset.body_mass + asset.leg_mass) * asset.g
    lineup = default_lineup()
    fig, ax = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
    summary = {"play": {}}
    for i, spec in enumerate(lineup):
        arrays, m = play(spec, seed=0, duration=duration)
        meta = arrays.pop("meta")
        save_trajectory(os.path.join(out_dir, f"play_{i}.npz"), arrays, meta)
        e = m["envs"][0]
        summary["play"][spec] = e
        t = arrays["t"]
        lab = f"{_label(spec)}: apex {e['apex_mean']:.3f} m, {e.get('cycle_power_mean', float('nan')):.1f} W"
        ax[0].plot(t, arrays["p"][:, 0, 2], lw=1, label=lab, color=f"C{i}")
        ax[1].plot(t, arrays["power_plant"][:, 0], lw=0.8, color=f"C{i}")
        ax[2].plot(t, thrust_ratio(arrays["thrust"][:, 0], mg / asset.g, asset.g), lw=0.8, color=f"C{i}")
        print(
            f"play {_label(spec)}: {'sustained' if e['sustained'] else e['reason']}, apex {e['apex_mean']:.3f} m "
            f"(error {e['apex_error_mean']:.3f}), cycle power {e.get('cycle_power_mean', float('nan')):.2f} W, "
            f"F_z/mg {e.get('cycle_thrust_ratio_mean', float('nan')):.3f}",
            flush=True,
        )
    ax[0].axhline(1.3, color="k", ls=":", lw=0.8)
    ax[0].set_ylabel("COM height [m]")
    ax[0].legend(fontsize=8, loc="lower right")
    ax[1].set_ylabel("plant power [W]")
    ax[2].set_ylabel("F_z / (m g)")
    ax[2].set_xlabel("t [s]")
    ax[0].set_title(f"play protocol: target 1.3 m, start 1.0 m, {asset.actuation.describe_nominal(False)}")
    fig.tight_layout()
    fig.savefig(os.path.join(out_dir, "demo.png"), dpi=120)
    plt.close(fig)
    table = compare(lineup, heights=(1.0, 1.3, 1.5), per_height=per_height, seed=0, duration=duration, out_dir=out_dir)
    summary["compare"] = table
    with open(os.path.join(out_dir, "demo.json"), "w") as f:
        json.dump(summary, f, indent=2, default=float)
    for r in table["controllers"].values():
        print(
            f"compare {r['label']:22s} sustained {r['sustained_fraction']:.0%}, cycle power "
            f"{r['cycle_power_mean']:.2f} W, F_z/mg {r['cycle_thrust_ratio_mean']:.3f}, apex error "
            f"{r['apex_error_mean']:.3f} m, landing error {r['landing_error_mean']:.3f} m"
        )
    print(f"wrote {out_dir}/demo.png, compare.png, compare.json")
    return summary
