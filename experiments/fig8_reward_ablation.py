"""Fig. 9 of the paper: reward-module ablation (Full, No Energy, No Efficiency) over training seeds 42-46.

    python experiments/fig8_reward_ablation.py                    # full: 3 variants x 5 seeds, cpu preset (hours on 2 cores)
    python experiments/fig8_reward_ablation.py --test             # 1 PPO iteration on 8 envs, seeds 42, 43 (seconds)
    python experiments/fig8_reward_ablation.py --address auto     # the same sweep on a Ray cluster
    python experiments/fig8_reward_ablation.py --iterations 20    # a cheaper sweep (say so when you report it)

Paper (§IV-F): height trajectories of the preselected seed 42 for every variant (start level and
motionless at (0, 0, 1) m, target (0, 0, 1) m), and the steady vertical excursion
Delta z_steady = P95 - P5 of z over 2 <= t <= 15 s per seed; medians approximately 0.781 m (Full),
0.122 m (No Energy) and 0.00356 m (No Efficiency): removing Energy-Manifold Shaping kills the
hopping, removing Efficiency Shaping gives an almost stationary rotor-supported hover.

Here: every (variant, seed) is trained with warphop.rl.runner.train (``--preset cpu``: behaviour
cloning of the PID, then PPO fine-tuning on the variant's reward; ``--preset paper``: Table II,
sized for a GPU) and its final checkpoint is evaluated under that protocol (_ablation.py). The
sweep runs through Ray when it is installed (locally, or on a cluster with ``--address``) and
sequentially otherwise (_sweep.py). Finished runs in ``--runs-dir`` are reused (Table IV shares the
Full runs).

Writes fig8_reward_ablation.png (top: z(t) of seed 42 per variant; bottom: Delta z_steady per seed,
median bars), fig8_reward_ablation.json and fig8_seeds.csv.
"""

from __future__ import annotations

import json
import sys

import _ablation as A
import _common as C
import _explain as E
from _sweep import run_jobs

NAME = "fig8_reward_ablation"
VARIANTS = ("full", "no_energy", "no_efficiency")
LABELS = {"full": "Full", "no_energy": "No Energy", "no_efficiency": "No Efficiency", "power_proxy": "Power Proxy"}
PAPER_MEDIAN = {"full": 0.781, "no_energy": 0.122, "no_efficiency": 0.00356}


def figure(results: list[dict], seeds, path, show_seed: int) -> None:
    import numpy as np

    plt = C.pyplot()
    variants = list(dict.fromkeys(r["variant"] for r in results))
    drift = any(r.get("checkpoints") for r in results)
    fig, axs = plt.subplots(
        3 if drift else 2,
        1,
        figsize=(8.0, 9.2 if drift else 6.4),
        gridspec_kw={"height_ratios": [1.3, 1, 1] if drift else [1.3, 1]},
    )
    ax, bx = axs[0], axs[1]
    for i, v in enumerate(variants):
        r = next((r for r in results if r["variant"] == v and r["seed"] == show_seed), None)
        if r is None:
            continue
        ax.plot(r["eval"]["t"], r["eval"]["z"], lw=0.9, color=f"C{i}", label=f"{LABELS.get(v, v)} (seed {show_seed})")
    ax.axhline(1.0, color="k", ls=":", lw=0.8)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("z [m]")
    ax.legend(fontsize=8, loc="upper right")
    ax.set_title("Body height, unsmoothed; start and target (0, 0, 1) m", fontsize=9)
    for i, v in enumerate(variants):
        vals = [(r["seed"], r["eval"]["dz_steady_m"]) for r in results if r["variant"] == v]
        y = np.asarray([d for _, d in vals], np.float64)
        x = i + np.linspace(-0.18, 0.18, max(len(vals), 1))[: len(vals)]
        fell = {r["seed"] for r in results if r["variant"] == v and r["eval"]["fell_at_s"] is not None}
        for (s, d), xx in zip(vals, x):
            bx.plot(xx, d, "x" if s in fell else "o", color=f"C{i}", ms=6 if s in fell else 5)
            bx.annotate(str(s), (xx, d), fontsize=6, xytext=(3, 2), textcoords="offset points")
        if len(y):
            med = float(np.nanmedian(y))
            bx.hlines(med, i - 0.3, i + 0.3, color="k", lw=1.8)
        if v in PAPER_MEDIAN:
            bx.hlines(PAPER_MEDIAN[v], i - 0.3, i + 0.3, color="r", lw=1.0, ls="--")
    bx.set_xticks(range(len(variants)))
    bx.set_xticklabels([LABELS.get(v, v) for v in variants])
    bx.set_ylabel("Delta z_steady = P95 - P5 [m]")
    bx.set_yscale("symlog", linthresh=0.01)
    bx.set_ylim(bottom=0)
    bx.set_title(
        "Final policies per seed (labelled; x: fell during the 15 s); black: median; red dashed: paper median", fontsize=9
    )
    if drift:
        cx = axs[2]
        for i, v in enumerate(variants):
            its = sorted({c["iteration"] for r in results if r["variant"] == v for c in r.get("checkpoints", [])})
            med = [
                float(
                    np.nanmedian(
                        [
                            c["dz_steady_m"]
                            for r in results
                            if r["variant"] == v
                            for c in r.get("checkpoints", [])
                            if c["iteration"] == it
                        ]
                    )
                )
                for it in its
            ]
            fin = [r for r in results if r["variant"] == v]
            if fin:
                its = its + [fin[0]["training_record"]["iterations"]]
                med = med + [float(np.nanmedian([r["eval"]["dz_steady_m"] for r in fin]))]
            cx.plot(its, med, "o-", color=f"C{i}", label=LABELS.get(v, v))
        cx.set_xlabel("PPO iteration (0: behaviour-cloned start; last: final policy)")
        cx.set_ylabel("median Delta z_steady [m]")
        cx.set_yscale("symlog", linthresh=0.01)
        cx.set_ylim(bottom=0)
        cx.legend(fontsize=8)
        cx.set_title("How each reward moves the policy during training (median over seeds)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


# ---- the report's sentences -------------------------------------------------------------------


def _all_fell(data: dict) -> bool:
    falls, runs = data.get("falls", {}), data.get("runs", [])
    return bool(falls) and all(falls[v] == sum(x["variant"] == v for x in runs) for v in falls)


def _seed_spread(data: dict) -> dict:
    """{variant: (min, max) of the per-seed Delta z_steady}."""
    by: dict = {}
    for x in data.get("runs", []):
        dz = (x.get("eval") or {}).get("dz_steady_m")
        if E.ok(dz):
            by.setdefault(x["variant"], []).append(dz)
    return {v: (min(z), max(z)) for v, z in by.items() if len(z) >= 2}


def explain(r: dict, verdicts) -> list[str]:
    """The sentences REPORT.md prints under this result (``r``: its result file; ``verdicts``:
    the report's verdict rules, experiments/_explain.py)."""
    out = []
    data = r.get("data") or {}
    m = data.get("medians_m", {})
    if m:
        s = ", ".join(f"{k} {v:.3g} m" for k, v in m.items())
        out.append(
            f"Median Delta z_steady: {s} (paper: full {E.paper(r, 'Full'):.3g}, no_energy {E.paper(r, 'No Energy'):.3g}, "
            f"no_efficiency {E.paper(r, 'No Efficiency'):.3g} m)."
        )
    vals = [v for v in m.values() if E.ok(v)]
    start = (data.get("medians_by_iteration_m", {}).get("full") or {}).get("0")
    spread = _seed_spread(data)
    if len(vals) == len(m) >= 2 and spread:
        between = max(vals) - min(vals)
        within = max(hi - lo for lo, hi in spread.values())
        out.append(
            f"The variants' medians span {between:.3f} m; the seeds of one variant span up to {within:.3f} m. "
            + (
                "The variants do not differ beyond the spread over seeds, so these runs show no effect of the " "reward modules."
                if between <= within
                else "The variants differ by more than the spread over seeds."
            )
        )
    if len(vals) == len(m) >= 2 and E.ok(start) and max(vals + [start]) <= 1.1 * min(vals + [start]):
        out.append(
            f"Every variant's median is within 10 % of the behaviour-cloned start ({start:.3g} m at iteration 0): "
            f"the Full row, which {verdicts.phrase('Full median')}, measures the cloned PID's hop."
        )
    falls, runs = data.get("falls", {}), data.get("runs", [])
    n = {v: sum(x["variant"] == v for x in runs) for v in falls} if falls and runs else {}
    if n:
        out.append(
            "Final policies that fall within the 15 s evaluation: "
            + ", ".join(f"{v} {k}/{n[v]}" for v, k in falls.items())
            + "."
            + (" Every final policy falls, so these excursions measure crashes, not gaits." if _all_fell(data) else "")
        )
    by_it = data.get("medians_by_iteration_m", {})
    if any(by_it.values()):
        parts = []
        for v, d in by_it.items():
            if d:
                fi = data.get("falls_by_iteration", {}).get(v, {})
                parts.append(
                    f"{v}: " + ", ".join(f"it {k}: {x:.3g} m" + (f" ({fi[k]} fell)" if k in fi else "") for k, x in d.items())
                )
        out.append(
            "Median Delta z_steady of the intermediate checkpoints (iteration 0 is the behaviour-cloned start): "
            + "; ".join(parts)
            + "."
        )
        first = {}
        for v, fi in data.get("falls_by_iteration", {}).items():
            bad = [int(k) for k, c in fi.items() if c > n.get(v, 1) / 2] if n else []
            first[v] = min(bad) if bad else None
        if first and len(set(first.values())) == 1 and None not in first.values():
            out.append(
                f"Most seeds of every variant crash from iteration {next(iter(first.values()))} on, under all "
                "three rewards alike."
            )
    cfg = r.get("config", {})
    out.append(
        f"Scale: preset `{cfg.get('preset')}` with overrides {json.dumps(cfg.get('overrides', {}))}, "
        f"{E.iterations(r)}, seeds {cfg.get('seeds')}, backend {cfg.get('backend')}. Every variant starts from "
        "the same behaviour-cloned PID hopper; the paper trains each variant from scratch (262 M transitions), "
        "so these runs do not test the paper's contrast between the variants."
    )
    return out


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    ap = C.parser(NAME, __doc__)
    A.add_sweep_options(ap, "out/experiments/ablation_runs")
    ap.add_argument("--variants", default=",".join(VARIANTS), help="comma-separated (default %(default)s)")
    ap.add_argument(
        "--checkpoints",
        default=None,
        help="also evaluate these saved iterations (model_<it>.pt) to show how each reward moves the policy "
        "during training (default 0,10,20: the cpu preset saves every 5th of its 30; --test 0; "
        "'none' for the final "
        "policy only)",
    )
    args = ap.parse_args(argv)
    out = C.setup(args)
    import numpy as np

    seeds, overrides = A.sweep_settings(args)
    variants = [v.strip() for v in args.variants.split(",") if v.strip()]
    duration = 3.0 if args.test else A.ABLATION_PROTOCOL["duration"]
    ck = args.checkpoints or ("0" if args.test else "0,10,20")
    checkpoints = [] if ck == "none" else [int(x) for x in ck.split(",") if x.strip()]
    jobs = A.make_jobs(
        variants, seeds, args.runs_dir, args.preset, overrides, args.seed, duration, args.threads, args.retrain, checkpoints
    )
    C.log(f"{len(jobs)} training jobs ({args.preset} preset{', test overrides' if args.test else ''}) -> {args.runs_dir}")
    results, backend = run_jobs(
        A.train_and_evaluate, jobs, args.backend, args.address, args.cpus_per_job, C.progress(args.progress, "ablation jobs")
    )
    for r in results:
        e = r["eval"]
        how = "reused" if r["reused"] else f"trained {r['train_wall_s']:.0f} s"
        C.log(
            f"{LABELS.get(r['variant'], r['variant']):14s} seed {r['seed']}: dz_steady {e['dz_steady_m']:.4f} m, "
            f"{'sustained' if e['sustained'] else e['reason']}, apex median {e['apex_median_m']:.3f} m ({how})"
        )
    figure(results, seeds, out / f"{NAME}.png", seeds[0])
    C.write_csv(
        out / "fig8_seeds.csv",
        ["variant", "seed", "dz_steady_m", "sustained", "apex_median_m", "power_plant_mean_w", "reason"],
        [
            [
                r["variant"],
                r["seed"],
                r["eval"]["dz_steady_m"],
                r["eval"]["sustained"],
                r["eval"]["apex_median_m"],
                r["eval"]["power_plant_mean_w"],
                r["eval"]["reason"],
            ]
            for r in results
        ],
    )
    medians = {v: float(np.nanmedian([r["eval"]["dz_steady_m"] for r in results if r["variant"] == v])) for v in variants}
    by_it, falls_it = {}, {}
    for v in variants:
        falls_it[v] = {}
        for r in results:
            for c in r.get("checkpoints", []) if r["variant"] == v else []:
                falls_it[v][str(c["iteration"])] = falls_it[v].get(str(c["iteration"]), 0) + (c["fell_at_s"] is not None)
        its = sorted({c["iteration"] for r in results if r["variant"] == v for c in r.get("checkpoints", [])})
        by_it[v] = {
            str(it): float(
                np.nanmedian(
                    [
                        c["dz_steady_m"]
                        for r in results
                        if r["variant"] == v
                        for c in r.get("checkpoints", [])
                        if c["iteration"] == it
                    ]
                )
            )
            for it in its
        }
    # No Efficiency's 3.6 mm means "almost stationary": judge it within 1 cm, the others relatively
    falls = {v: sum(r["variant"] == v and r["eval"]["fell_at_s"] is not None for r in results) for v in variants}
    comps = [
        C.comparison(
            f"{LABELS.get(v, v)} median Delta z_steady",
            PAPER_MEDIAN.get(v),
            medians[v],
            "m",
            f"{sum(r['variant'] == v for r in results)} seeds, {falls[v]} fell (their z after the fall " "enters the excursion)",
            tol=0.01 if v == "no_efficiency" else None,
        )
        for v in variants
    ]
    C.write_result(
        out,
        NAME,
        NAME,
        argv,
        args,
        comps,
        {
            "medians_m": medians,
            "falls": falls,
            "medians_by_iteration_m": by_it,
            "falls_by_iteration": falls_it,
            "runs": [{k: v for k, v in r.items() if k != "run_dir"} for r in results],
        },
        {
            "variants": variants,
            "seeds": seeds,
            "preset": args.preset,
            "overrides": overrides,
            "backend": backend,
            "eval_seed": args.seed,
            "eval_duration_s": duration,
            "checkpoints": checkpoints,
            "protocol": "start (0, 0, 1.0) m at rest, level; target (0, 0, 1.0) m; play actuation",
            "runs_dir": C.rel(args.runs_dir),
        },
        figures=[f"{NAME}.png"],
        tables=[f"{NAME}.json", "fig8_seeds.csv"],
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
