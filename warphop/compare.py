"""``warphop compare``: PPO, hand-tuned PID and gradient-tuned PID on identical seeded starts.

Every controller runs :func:`warphop.rl.evaluate.evaluate` with the same seed, so the drop heights
(and, with ``randomize``, the actuation draws) are paired across controllers. Writes
``compare.json``, ``compare.csv`` and ``compare.png`` (cycle power, F_z/(m g), apex error per
commanded height, landing error, touchdown speed).
"""

from __future__ import annotations

import csv
import json
import pathlib

__all__ = ["default_lineup", "compare", "plot_compare"]

METRICS = ("sustained_fraction", "cycle_power_mean", "cycle_thrust_ratio_mean", "apex_error_mean", "apex_mean",
           "landing_error_mean", "touchdown_speed_mean", "dz_steady")


def default_lineup() -> list[str]:
    """The shipped PPO policy, the paper's PID and the shipped gradient-tuned gains, where present."""
    from warphop.rl.policy import default_policy_path

    root = default_policy_path().parents[1]
    out = []
    if default_policy_path().is_file():
        out.append("ppo")
    out.append("pid")
    if (root / "pid_tuned.json").is_file():
        out.append(f"pid:{(root / 'pid_tuned.json')}")
    return out


def _label(spec: str) -> str:
    if spec == "ppo" or spec.startswith("ppo:"):
        return "PPO"
    if spec == "pid":
        return "PID (hand-tuned)"
    if spec.startswith("pid:"):
        return "PID (gradient-tuned)"
    return spec


def compare(specs=None, heights=(1.0, 1.2, 1.3, 1.4, 1.5), per_height: int = 4, seed: int = 0,
            duration: float = 15.0, randomize: bool = False, out_dir=None, progress=None) -> dict:
    """Evaluate each controller spec on the same seeded starts; returns (and writes) the table."""
    from warphop.rl.evaluate import evaluate

    specs = list(specs or default_lineup())
    rows = {}
    for i, spec in enumerate(specs):
        _, m = evaluate(spec, heights=heights, per_height=per_height, seed=seed, duration=duration,
                        randomize=randomize)
        s = m["summary"]
        row = {k: s.get(k, float("nan")) for k in METRICS}
        row["per_target"] = s["per_target"]
        row["label"] = _label(spec)
        rows[spec] = row
        if progress:
            progress(i + 1, len(specs))
    table = {"seed": seed, "heights": list(heights), "per_height": per_height, "duration_s": duration,
             "randomize": randomize, "controllers": rows}
    if out_dir is not None:
        out = pathlib.Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        (out / "compare.json").write_text(json.dumps(table, indent=2, default=float))
        with open(out / "compare.csv", "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["controller", *METRICS])
            for spec, r in rows.items():
                w.writerow([r["label"], *[f"{r[k]:.4f}" for k in METRICS]])
        plot_compare(table, out / "compare.png")
    return table


def plot_compare(table: dict, path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = table["controllers"]
    labels = [r["label"] for r in rows.values()]
    fig, ax = plt.subplots(1, 5, figsize=(17, 3.6))
    for a, (key, name) in zip(ax[:2], (("cycle_power_mean", "cycle power [W] (plant)"),
                                       ("cycle_thrust_ratio_mean", "F_z / (m g)"))):
        a.bar(labels, [r[key] for r in rows.values()], color=["C0", "C1", "C2", "C3"][:len(rows)])
        a.set_title(name)
        a.tick_params(axis="x", rotation=20)
    for i, r in enumerate(rows.values()):
        hs = sorted(r["per_target"])
        ax[2].plot([float(h) for h in hs], [r["per_target"][h]["apex_error_mean"] for h in hs], "o-",
                   label=r["label"], color=f"C{i}")
    ax[2].set_xlabel("commanded apex [m]")
    ax[2].set_title("apex error [m]")
    ax[2].legend(fontsize=7)
    for a, (key, name) in zip(ax[3:], (("landing_error_mean", "landing error [m]"),
                                       ("touchdown_speed_mean", "touchdown speed [m/s]"))):
        a.bar(labels, [r[key] for r in rows.values()], color=["C0", "C1", "C2", "C3"][:len(rows)])
        a.set_title(name)
        a.tick_params(axis="x", rotation=20)
    fig.suptitle(f"paired starts, seed {table['seed']}, {table['per_height']} per height, "
                 f"{table['duration_s']:g} s" + (", randomised actuation" if table["randomize"] else ""))
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
