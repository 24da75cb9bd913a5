"""PPO and analytic policy gradients from the same clone: learning curves against wall-clock time.

    python experiments/apg_vs_ppo.py --ppo-run runs/collective_s42 --apg-run runs/apg_s42   # compare two finished runs
    python experiments/apg_vs_ppo.py --ppo-run runs/burst_s42 --apg-run runs/apg_fast_s42   # the shipped policies' runs
    python experiments/apg_vs_ppo.py                 # train both first (PPO collective preset, APG defaults; ~45 min)
    python experiments/apg_vs_ppo.py --ppo-preset finetune   # PPO by another recipe
    python experiments/apg_vs_ppo.py --test          # tiny runs of both (under a minute)

Not a figure of the paper: the comparison of ``warphop train --preset collective`` (PPO,
docs/ppo.md; ``--ppo-preset`` picks another) and ``warphop train --algo apg`` (docs/apg.md) on
this model. Trained here, both start from the shipped behaviour clone of the hand-tuned PID
(``assets/policy/pid_clone.pt``); given as finished runs, they should share their start (the
shipped policies' runs both start from ``assets/policy/burst_clone.pt``). Both train on the
paper's full reward with the training randomisation, and are judged by one protocol: every saved checkpoint runs
``warphop evaluate`` at 1.0 / 1.3 / 1.5 m (two seeded drops each, 10 s, nominal actuation, the
plant on; the checkpoint selection of ``select_best``), placed on the time axis by the wall time
its run had spent when it was written (the run's per-iteration clock). The table compares
the two at equal wall time (the shorter run's length): the best checkpoint of each by the
selection rule (most sustained, then least power at apex error <= 0.06 m), with the hand-tuned PID
and the model's open-loop limit (docs/min_energy.md) for reference.

Writes apg_vs_ppo.json, apg_vs_ppo.csv and apg_vs_ppo.png (sustained fraction, apex error and
cycle power against wall time).
"""

from __future__ import annotations

import json
import pathlib
import sys

import _common as C

NAME = "apg_vs_ppo"
HEIGHTS = (1.0, 1.3, 1.5)


def _it(path: pathlib.Path) -> int:
    return 0 if path.stem == "policy" else int(path.stem.split("_")[1])


def curve(run: pathlib.Path, seed: int, duration: float) -> list[dict]:
    """Every model_<it>.pt of ``run`` evaluated by the selection protocol, with its wall time."""
    from warphop.rl.evaluate import evaluate

    rec = json.loads((run / "training_record.json").read_text())
    rows = []
    for ck in sorted(run.glob("model_*.pt"), key=_it):
        k = _it(ck)
        wall = checkpoint_wall(rec, k)
        _, m = evaluate(f"ppo:{ck}", heights=HEIGHTS, per_height=2, seed=seed + 1000, duration=duration)
        s = m["summary"]
        rows.append(
            {
                "checkpoint": ck.name,
                "iteration": k,
                "wall_s": wall,
                "sustained_fraction": s["sustained_fraction"],
                "apex_error_mean": s["apex_error_mean"],
                "cycle_power_mean": s.get("cycle_power_mean"),
                "thrust_ratio_mean": s.get("cycle_thrust_ratio_mean", s.get("thrust_ratio_mean")),
            }
        )
    return rows


def checkpoint_wall(rec: dict, k: int) -> float:
    """Wall time [s] the run had spent when it wrote ``model_<k>.pt`` (after k iterations): the
    history's own clock (``wall_s``, cumulative over ``--resume`` segments, in APG's and PPO's
    records); for a record whose history has none, each segment's mean pace, the segments laid end
    to end (``warphop.rl.runner.record_segments``); else the run's mean pace."""
    from warphop.rl.runner import record_segments

    hist = {r["iteration"]: r for r in rec.get("history") or []}
    if k == 0:
        return 0.0
    if "wall_s" in hist.get(k - 1, {}):
        return float(hist[k - 1]["wall_s"])
    start = 0.0
    for seg in record_segments(rec):
        first, last = seg["iterations"]
        n = last - first + 1
        if n > 0 and first <= k - 1 <= last:
            return start + (k - first) * seg["wall_s"] / n
        start += seg["wall_s"]
    return k * rec["wall_time_s"] / max(len(hist), 1)


def best_until(rows: list[dict], wall: float) -> dict | None:
    from warphop.rl.runner import pick_checkpoint

    ok = [r for r in rows if r["wall_s"] <= wall + 1e-9]
    return pick_checkpoint(ok, "power", 0.06) if ok else None


def ppo_label(run: pathlib.Path, default: str) -> str:
    """``PPO (<preset>)`` from the run record's preset, else from ``default``."""
    try:
        name = json.loads((run / "training_record.json").read_text()).get("preset") or default
    except (OSError, json.JSONDecodeError):
        name = default
    return f"PPO ({name})"


def train_both(out: pathlib.Path, test: bool, seed: int, ppo_preset: str) -> tuple[pathlib.Path, pathlib.Path]:
    from warphop.rl.apg import APGConfig, train_apg
    from warphop.rl.config import preset
    from warphop.rl.runner import train

    ppo_kw = dict(seed=seed, select_best=False)
    apg_kw = dict(seed=seed, select_best=False)
    if test:
        ppo_kw.update(num_envs=64, num_steps_per_env=8, max_iterations=2, save_interval=1, critic_warmup_iterations=1)
        apg_kw.update(
            num_envs=16, horizon=8, max_iterations=2, save_interval=1, critic_warmup_iterations=1, eval_interval=1, eval_s=0.5
        )
    ppo_dir, apg_dir = out / "runs" / f"ppo_{ppo_preset}_s{seed}", out / "runs" / f"apg_s{seed}"
    train(preset(ppo_preset, **ppo_kw), ppo_dir, quiet=True)
    train_apg(APGConfig(**apg_kw), apg_dir, progress=None)
    return ppo_dir, apg_dir


def figure(curves: dict, ref: dict, path) -> None:
    plt = C.pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(14, 4))
    for label, rows in curves.items():
        t = [r["wall_s"] / 60 for r in rows]
        axes[0].plot(t, [r["sustained_fraction"] for r in rows], "o-", label=label)
        axes[1].plot(t, [r["apex_error_mean"] for r in rows], "o-", label=label)
        axes[2].plot(t, [r["cycle_power_mean"] for r in rows], "o-", label=label)
    axes[1].axhline(0.06, color="k", ls=":", lw=1, label="0.06 m")
    if ref.get("pid_W"):
        axes[2].axhline(ref["pid_W"], color="tab:red", ls="--", lw=1, label="hand-tuned PID")
        axes[2].axhline(0.8 * ref["pid_W"], color="tab:red", ls=":", lw=1, label="20 % below the PID")
    if ref.get("limit_W"):
        axes[2].axhline(ref["limit_W"], color="k", ls="--", lw=1, label="open-loop limit (1.2 m)")
    for ax, lab in zip(axes, ("sustained fraction", "apex error [m]", "cycle power [W] (plant)")):
        ax.set_xlabel("wall time [min]")
        ax.set_ylabel(lab)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle("PPO vs APG from one clone: selection protocol (1.0 / 1.3 / 1.5 m x 2, 10 s) per checkpoint")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    ap = C.parser(NAME, __doc__)
    ap.add_argument("--ppo-run", default=None, help="a finished PPO run folder (default: train one)")
    ap.add_argument("--apg-run", default=None, help="a finished APG run folder (default: train one)")
    ap.add_argument(
        "--ppo-preset",
        default="collective",
        choices=["collective", "finetune", "cpu"],
        help="the PPO recipe trained when no --ppo-run is given (default %(default)s, from the PID clone as APG's defaults)",
    )
    args = ap.parse_args(argv)
    out = C.setup(args)
    seed = 42 if args.seed == 0 else args.seed
    duration = 4.0 if args.test else 10.0
    if args.ppo_run and args.apg_run:
        ppo_dir, apg_dir = pathlib.Path(args.ppo_run), pathlib.Path(args.apg_run)
    else:
        ppo_dir, apg_dir = train_both(out, args.test, seed, args.ppo_preset)
    ppo = ppo_label(ppo_dir, args.ppo_preset)
    curves = {ppo: curve(ppo_dir, seed, duration), "APG": curve(apg_dir, seed, duration)}
    wall = min(rows[-1]["wall_s"] for rows in curves.values())
    table = {label: best_until(rows, wall) for label, rows in curves.items()}
    from warphop.compare import model_limit

    limit = model_limit()
    ref = {"limit_W": limit["per_target"]["1.20"]["cycle_power_W"] if limit else None}
    from warphop.rl.evaluate import evaluate

    _, m = evaluate("pid", heights=HEIGHTS, per_height=2, seed=seed + 1000, duration=duration)
    ref["pid_W"] = m["summary"].get("cycle_power_mean")
    ref["pid_apex_error_m"] = m["summary"]["apex_error_mean"]
    rows = [
        [
            label,
            r["checkpoint"],
            r["iteration"],
            r["wall_s"],
            r["sustained_fraction"],
            r["apex_error_mean"],
            r["cycle_power_mean"],
            r["thrust_ratio_mean"],
        ]
        for label, rs in curves.items()
        for r in rs
    ]
    C.write_csv(
        out / f"{NAME}.csv",
        [
            "run",
            "checkpoint",
            "iteration",
            "wall_s",
            "sustained_fraction",
            "apex_error_mean",
            "cycle_power_mean",
            "thrust_ratio_mean",
        ],
        rows,
    )
    figure(curves, ref, out / f"{NAME}.png")
    for label, r in table.items():
        if r:
            C.log(
                f"{label:16s} at {wall / 60:.1f} min: {r['checkpoint']} sustained {r['sustained_fraction']:.0%}, "
                f"apex error {r['apex_error_mean']:.3f} m, {r['cycle_power_mean']:.2f} W"
            )
    C.write_study(
        out,
        NAME,
        argv,
        args,
        {
            "seed": seed,
            "heights": list(HEIGHTS),
            "duration_s": duration,
            "runs": {ppo: str(ppo_dir), "APG": str(apg_dir)},
            "ppo_label": ppo,
            "equal_wall_s": wall,
            "at_equal_wall": table,
            "reference": ref,
            "curves": curves,
        },
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
