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

__all__ = ["default_lineup", "compare", "plot_compare", "model_limit", "LIMIT_FILE"]

LIMIT_FILE = pathlib.Path("docs/figures/min_energy/min_energy.json")
"""Where ``warphop min-energy-hop --out-dir docs/figures/min_energy`` writes the model's limit."""

METRICS = (
    "sustained_fraction",
    "cycle_power_mean",
    "cycle_thrust_ratio_mean",
    "apex_error_mean",
    "apex_mean",
    "landing_error_mean",
    "touchdown_speed_mean",
    "dz_steady",
)


APG_POLICY = pathlib.Path("policy") / "apg_hopper.pt"
"""Where the shipped APG policy (``warphop train --algo apg``, docs/apg.md) lives below assets/."""


def default_lineup(root=None) -> list[str]:
    """The shipped PPO policy, the shipped APG policy, the paper's PID, the shipped gradient-tuned
    gains and the shipped burst-shaped gains (``pid_burst.json``, experiments/pid_burst_search.py),
    each where present (``root``: the assets folder, default the shipped one)."""
    from warphop.rl.policy import default_policy_path

    root = pathlib.Path(root) if root is not None else default_policy_path().parents[1]
    out = []
    if (root / "policy" / "ppo_hopper.pt").is_file():
        out.append("ppo" if root == default_policy_path().parents[1] else f"ppo:{root / 'policy' / 'ppo_hopper.pt'}")
    if (root / APG_POLICY).is_file():
        out.append(f"ppo:{root / APG_POLICY}")
    out.append("pid")
    if (root / "pid_tuned.json").is_file():
        out.append(f"pid:{(root / 'pid_tuned.json')}")
    if (root / "pid_burst.json").is_file():
        out.append(f"pid:{(root / 'pid_burst.json')}")
    return out


def model_limit(path=LIMIT_FILE) -> dict | None:
    """The least energy per hop and cycle power the model allows, per commanded apex, from a
    ``warphop min-energy-hop`` result (docs/min_energy.md); None if the file is absent."""
    p = pathlib.Path(path)
    if not p.is_file():
        return None
    try:
        d = json.loads(p.read_text())
        rows = {
            f"{float(r['target_m']):.2f}": {
                "energy_per_hop_J": float(r["energy_per_hop_J"]),
                "cycle_power_W": float(r["cycle_power_W"]),
            }
            for r in d["results"]
            if r["feasible"]
        }
    except (ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"{p}: not a warphop min-energy-hop result ({type(exc).__name__}: {exc})") from None
    return {
        "source": str(p),
        "per_target": rows,
        "cycle_power_mean_W": sum(r["cycle_power_W"] for r in rows.values()) / len(rows) if rows else None,
    }


def _label(spec: str) -> str:
    if spec.startswith("ppo:"):
        from warphop.rl.checkpoint import CheckpointError, load_checkpoint

        try:  # a checkpoint written by ``warphop train --algo apg`` is labelled by its learner
            algo = load_checkpoint(spec.partition(":")[2])["warphop"].get("algo", "ppo")
        except CheckpointError:
            algo = "ppo"
        return "APG" if algo == "apg" else "PPO"
    if spec == "ppo":
        return "PPO"
    if spec == "pid":
        return "PID (hand-tuned)"
    if spec.startswith("pid:"):
        if spec.endswith("pid_tuned.json"):
            return "PID (gradient-tuned)"
        if spec.endswith("pid_burst.json"):
            return "PID (burst-shaped)"
        return f"PID ({pathlib.Path(spec.partition(':')[2]).name})"
    return spec


def compare(
    specs=None,
    heights=(1.0, 1.2, 1.3, 1.4, 1.5),
    per_height: int = 4,
    seed: int = 0,
    duration: float = 15.0,
    randomize: bool = False,
    out_dir=None,
    progress=None,
) -> dict:
    """Evaluate each controller spec on the same seeded starts; returns (and writes) the table."""
    from warphop.rl.evaluate import evaluate

    specs = list(specs or default_lineup())
    rows = {}
    for i, spec in enumerate(specs):
        _, m = evaluate(spec, heights=heights, per_height=per_height, seed=seed, duration=duration, randomize=randomize)
        s = m["summary"]
        row = {k: s.get(k, float("nan")) for k in METRICS}
        row["per_target"] = s["per_target"]
        row["label"] = _label(spec)
        rows[spec] = row
        if progress:
            progress(i + 1, len(specs))
    table = {
        "seed": seed,
        "heights": list(heights),
        "per_height": per_height,
        "duration_s": duration,
        "randomize": randomize,
        "controllers": rows,
        "model_limit": model_limit(),
    }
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
    for a, (key, name) in zip(
        ax[:2], (("cycle_power_mean", "cycle power [W] (plant)"), ("cycle_thrust_ratio_mean", "F_z / (m g)"))
    ):
        a.bar(labels, [r[key] for r in rows.values()], color=["C0", "C1", "C2", "C3"][: len(rows)])
        a.set_title(name)
        a.tick_params(axis="x", rotation=20)
    limit = table.get("model_limit") or {}
    if limit.get("cycle_power_mean_W"):
        hs = "/".join(sorted(limit["per_target"]))
        ax[0].axhline(limit["cycle_power_mean_W"], color="k", ls="--", lw=1, label=f"model limit (open loop, {hs} m)")
        ax[0].legend(fontsize=7, loc="lower right")
    for i, r in enumerate(rows.values()):
        hs = sorted(r["per_target"])
        ax[2].plot(
            [float(h) for h in hs], [r["per_target"][h]["apex_error_mean"] for h in hs], "o-", label=r["label"], color=f"C{i}"
        )
    ax[2].set_xlabel("commanded apex [m]")
    ax[2].set_title("apex error [m]")
    ax[2].legend(fontsize=7)
    for a, (key, name) in zip(
        ax[3:], (("landing_error_mean", "landing error [m]"), ("touchdown_speed_mean", "touchdown speed [m/s]"))
    ):
        a.bar(labels, [r[key] for r in rows.values()], color=["C0", "C1", "C2", "C3"][: len(rows)])
        a.set_title(name)
        a.tick_params(axis="x", rotation=20)
    fig.suptitle(
        f"paired starts, seed {table['seed']}, {table['per_height']} per height, "
        f"{table['duration_s']:g} s" + (", randomised actuation" if table["randomize"] else "")
    )
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
