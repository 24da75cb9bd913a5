"""Table IV of the paper: estimator-level ablation, Full (history-aware estimator) vs Power Proxy, seeds 42-46.

    python experiments/table4_power_proxy.py                  # full: 2 variants x 5 seeds, cpu preset
    python experiments/table4_power_proxy.py --test           # 1 PPO iteration on 8 envs, seeds 42, 43 (seconds)
    python experiments/table4_power_proxy.py --address auto   # on a Ray cluster

Paper (Table IV): sustained target hopping 5/5 (Full) vs 0/5 (Power Proxy); mean seed-level median
apex error 0.043 vs 0.639 m; mean seed-level median apex height 1.043 vs 0.361 m; model-estimated
energy over 0 < t <= 2.5 s 24.78 vs 19.37 J (both with the same frozen history-aware estimator;
the proxy's lower value reflects task failure, not economy).

Here: Full and Power Proxy (reward power P_proxy = k sum_i u_i^2 of the delayed target command
u_target[t-d], the signal the estimator reads; k from the estimator's record, `warphop power proxy
--write`, 22.66 W for the shipped estimator; paper 24.76 W) are trained per seed like Fig. 9 (the Full runs
are shared with it through ``--runs-dir``) and evaluated under the ablation protocol: start at rest
at (0, 0, 1.0) m, target (0, 0, 1.0) m, 15 s, play actuation. Sustained target hopping is
``warphop.metrics.SustainedCriterion`` (no fall, an apex at least every 1.5 s after 2 s, each
within 0.25 m of the command; the paper's criterion, §II-J, is behavioural). Seed-level medians are over the apexes after 2 s;
energy is the frozen estimator's P_hat on the PWM (the rollout's ``power_est``) summed over
0 < t <= 2.5 s.

Writes table4_power_proxy.json, table4_power_proxy.csv (per seed) and table4_power_proxy.png.
"""

from __future__ import annotations

import json
import sys

import _ablation as A
import _common as C
import _explain as E
from _sweep import run_jobs

NAME = "table4_power_proxy"
VARIANTS = ("full", "power_proxy")
LABELS = {"full": "Full", "power_proxy": "Power Proxy"}
PAPER = {
    "full": {"sustained": "5/5", "apex_error": 0.043, "apex_height": 1.043, "energy": 24.78},
    "power_proxy": {"sustained": "0/5", "apex_error": 0.639, "apex_height": 0.361, "energy": 19.37},
}


def table(results: list[dict]) -> dict:
    import numpy as np

    out = {}
    for v in VARIANTS:
        rs = [r for r in results if r["variant"] == v]
        if not rs:
            continue
        err = np.asarray([r["eval"]["apex_error_median_m"] for r in rs], np.float64)
        hgt = np.asarray([r["eval"]["apex_median_m"] for r in rs], np.float64)
        en = np.asarray([r["eval"]["energy_est_0_2p5_j"] for r in rs], np.float64)
        with np.errstate(all="ignore"):
            out[v] = {
                "n": len(rs),
                "sustained": int(sum(r["eval"]["sustained"] for r in rs)),
                "apex_error_m": float(np.nanmean(err)) if np.isfinite(err).any() else float("nan"),
                "apex_height_m": float(np.nanmean(hgt)) if np.isfinite(hgt).any() else float("nan"),
                "energy_est_j": float(en.mean()),
                "seeds_without_apex": int((~np.isfinite(hgt)).sum()),
                "falls": int(sum(r["eval"]["fell_at_s"] is not None for r in rs)),
            }
    return out


def figure(results: list[dict], path) -> None:
    plt = C.pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    for i, v in enumerate(VARIANTS):
        for r in results:
            if r["variant"] == v:
                axes[i].plot(
                    r["eval"]["t"],
                    r["eval"]["z"],
                    lw=0.7,
                    label=f"seed {r['seed']}" + ("" if r["eval"]["sustained"] else " (not sustained)"),
                )
        axes[i].axhline(1.0, color="k", ls=":", lw=0.8)
        axes[i].set_title(LABELS[v], fontsize=9)
        axes[i].set_xlabel("t [s]")
        axes[i].legend(fontsize=6, loc="upper right")
    axes[0].set_ylabel("z [m]")
    fig.suptitle("Estimator-level ablation: every seed, start and target (0, 0, 1) m", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


# ---- the report's sentences -------------------------------------------------------------------


def explain(r: dict, verdicts) -> list[str]:
    """The sentences REPORT.md prints under this result (``r``: its result file; ``verdicts``:
    the report's verdict rules, experiments/_explain.py)."""
    out = []
    t = (r.get("data") or {}).get("table", {})
    if "full" in t and "power_proxy" in t:
        f, p = t["full"], t["power_proxy"]
        out.append(
            f"Full sustains target hopping in {f['sustained']}/{f['n']} seeds, Power Proxy in "
            f"{p['sustained']}/{p['n']} (paper {E.paper(r, 'Full: sustained')} vs "
            f"{E.paper(r, 'Power Proxy: sustained')}); "
            f"estimated energy over 0-2.5 s {f['energy_est_j']:.2f} vs {p['energy_est_j']:.2f} J (paper "
            f"{E.paper(r, 'Full: estimated energy'):.2f} vs {E.paper(r, 'Power Proxy: estimated energy'):.2f} J). Full's "
            f"apex error {verdicts.phrase('Full: mean seed-level median apex error')}; the Power Proxy's "
            f"{verdicts.phrase('Power Proxy: mean seed-level median apex error')}."
        )
    cfg = r.get("config", {})
    out.append(
        f"Scale: preset `{cfg.get('preset')}` with overrides {json.dumps(cfg.get('overrides', {}))}, "
        f"{E.iterations(r)}, seeds {cfg.get('seeds')}. Both variants start from the same behaviour-cloned PID "
        "hopper; the paper's are trained from scratch, so a Power Proxy that hops here does not test the "
        "paper's 0/5."
    )
    if "full" in t and "power_proxy" in t and t["full"]["sustained"] == 0:
        out.append("Full fails as well, so the Power Proxy's failure here says nothing about the history-aware " "estimator.")
    return out


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    ap = C.parser(NAME, __doc__)
    A.add_sweep_options(ap, "out/experiments/ablation_runs")
    args = ap.parse_args(argv)
    out = C.setup(args)
    seeds, overrides = A.sweep_settings(args)
    duration = 3.0 if args.test else A.ABLATION_PROTOCOL["duration"]
    jobs = A.make_jobs(VARIANTS, seeds, args.runs_dir, args.preset, overrides, args.seed, duration, args.threads, args.retrain)
    C.log(f"{len(jobs)} training jobs ({args.preset} preset{', test overrides' if args.test else ''}) -> {args.runs_dir}")
    results, backend = run_jobs(
        A.train_and_evaluate, jobs, args.backend, args.address, args.cpus_per_job, C.progress(args.progress, "ablation jobs")
    )
    tab = table(results)
    for v, r in tab.items():
        C.log(
            f"{LABELS[v]:12s} sustained {r['sustained']}/{r['n']}, apex error {r['apex_error_m']:.3f} m, apex height "
            f"{r['apex_height_m']:.3f} m, estimated energy 0-2.5 s {r['energy_est_j']:.2f} J"
        )
    figure(results, out / f"{NAME}.png")
    C.write_csv(
        out / f"{NAME}.csv",
        [
            "variant",
            "seed",
            "sustained",
            "reason",
            "apex_error_median_m",
            "apex_median_m",
            "energy_est_0_2p5_j",
            "energy_plant_0_2p5_j",
        ],
        [
            [
                r["variant"],
                r["seed"],
                r["eval"]["sustained"],
                r["eval"]["reason"],
                r["eval"]["apex_error_median_m"],
                r["eval"]["apex_median_m"],
                r["eval"]["energy_est_0_2p5_j"],
                r["eval"]["energy_plant_0_2p5_j"],
            ]
            for r in results
        ],
    )
    comps = []
    for v in VARIANTS:
        if v not in tab:
            continue
        r, p = tab[v], PAPER[v]
        comps += [
            C.comparison(f"{LABELS[v]}: sustained target hopping", p["sustained"], f"{r['sustained']}/{r['n']}"),
            C.comparison(
                f"{LABELS[v]}: mean seed-level median apex error",
                p["apex_error"],
                r["apex_error_m"],
                "m",
                f"{r['seeds_without_apex']} seed(s) without an apex after 2 s" if r["seeds_without_apex"] else "",
                tol=0.05,
            ),
            C.comparison(f"{LABELS[v]}: mean seed-level median apex height", p["apex_height"], r["apex_height_m"], "m", tol=0.05),
            C.comparison(f"{LABELS[v]}: estimated energy 0 < t <= 2.5 s", p["energy"], r["energy_est_j"], "J"),
        ]
    C.write_result(
        out,
        NAME,
        NAME,
        argv,
        args,
        comps,
        {"table": tab, "runs": [{k: v for k, v in r.items() if k != "run_dir"} for r in results]},
        {
            "variants": list(VARIANTS),
            "seeds": seeds,
            "preset": args.preset,
            "overrides": overrides,
            "backend": backend,
            "eval_seed": args.seed,
            "eval_duration_s": duration,
            "protocol": "start (0, 0, 1.0) m at rest, level; target (0, 0, 1.0) m; play actuation",
            "runs_dir": C.rel(args.runs_dir),
        },
        figures=[f"{NAME}.png"],
        tables=[f"{NAME}.json", f"{NAME}.csv"],
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
