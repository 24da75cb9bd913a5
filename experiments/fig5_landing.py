"""Figs. 6 and 7 of the paper: target-centred landing positions and paired radial landing-error box plots.

    python experiments/fig5_landing.py              # full: 20 trials per height per stack, 0.8-1.4 m
    python experiments/fig5_landing.py --test       # 3 trials per height, short records (seconds)
    python experiments/fig5_landing.py --nominal    # without actuation randomisation

Paper (§IV-D): 20 landing trials per height and stack; the next post-liftoff contact gives the radial
error sqrt((p_x - p_x*)^2 + (p_y - p_y*)^2). Medians PID/PPO approximately 0.19/0.10, 0.21/0.06,
0.25/0.05 and 0.11/0.08 m at 0.8, 1.0, 1.2 and 1.4 m; PPO stays near or below 0.10 m, PID has
wider boxes and errors up to 0.40 m.

Here: a trial is one hopper (environment). Per commanded height, 20 hoppers start at rest at
(0, 0, z0), z0 seeded-uniform in 0.8-1.5 m, command (0, 0, h), with the training's actuation
randomisation (delay 2-4 steps, tau_m 0.10-0.14 s, thrust and torque effectiveness; choice: the
real vehicle's trial-to-trial variation has to come from somewhere, and a deterministic simulator
with identical starts would land every trial on the same spot) and each stack's observation noise.
Both stacks get the same seeded starts and actuation draws (warphop.rl.evaluate.evaluate with
the same seed), so the box plots are paired. The landing of a trial is the first touchdown that
follows a lift-off at or after t = 2 s (the drop and the first bounces are left out); its error is
the COM's horizontal distance from the target at that sample (as warphop.metrics.landing_errors).

Writes fig5_landing.png (scatter of p_x - p_x*, p_y - p_y*; PPO left, PID right),
fig6_landing_error.png (paired boxes, PID left and PPO right in each pair, dashed 0.10 m),
fig5_landing.json and fig5_landings.csv (every trial).
"""

from __future__ import annotations

import sys

import _common as C
import _explain as E

NAME = "fig5_landing"
HEIGHTS = (0.8, 1.0, 1.2, 1.4)
PAPER_MEDIANS = {0.8: (0.19, 0.10), 1.0: (0.21, 0.06), 1.2: (0.25, 0.05), 1.4: (0.11, 0.08)}  # (PID, PPO)


def first_landing(arrays: dict, env: int, t_start: float):
    """(t, dx, dy) of the first post-liftoff touchdown at or after ``t_start`` [s], or None."""
    import numpy as np

    t = arrays["t"]
    c = arrays["contact"][:, env] > 0.5
    td = np.nonzero(~c[:-1] & c[1:])[0] + 1
    lift = np.nonzero(c[:-1] & ~c[1:])[0]
    if not len(lift):
        return None
    td = td[(td > lift[0]) & (t[td] >= t_start)]
    if not len(td):
        return None
    k = int(td[0])
    d = arrays["p"][k, env, :2] - arrays["target"][k, env, :2]
    return float(t[k]), float(d[0]), float(d[1])


def run_stack(spec: str, n: int, duration: float, seed: int, randomize: bool, t_start: float, show: bool, label: str) -> dict:
    from warphop import metrics
    from warphop.rl.evaluate import evaluate

    out = {}
    for i, h in enumerate(HEIGHTS):
        arrays, _ = evaluate(
            C.spec_at(spec, h),
            heights=(h,),
            per_height=n,
            seed=seed + 1000 * i,
            duration=duration,
            randomize=randomize,
            progress=C.progress(show, f"{label} {h:.1f} m"),
        )
        trials = []
        for e in range(n):
            fl = metrics.fell(arrays["p"][:, e, 2], arrays["q"][:, e])
            r = first_landing(arrays, e, t_start)
            if r is None:
                trials.append({"env": e, "t_s": None, "dx_m": None, "dy_m": None, "error_m": None, "fell": fl is not None})
                continue
            t, dx, dy = r
            trials.append(
                {
                    "env": e,
                    "t_s": t,
                    "dx_m": dx,
                    "dy_m": dy,
                    "error_m": (dx * dx + dy * dy) ** 0.5,
                    "fell": fl is not None and arrays["t"][fl] <= t,
                }
            )
        out[f"{h:.1f}"] = trials
    return out


def summary(trials: list[dict]) -> dict:
    import numpy as np

    e = np.asarray([t["error_m"] for t in trials if t["error_m"] is not None], np.float64)
    if not len(e):
        return {
            "n": 0,
            "median_m": float("nan"),
            "q1_m": float("nan"),
            "q3_m": float("nan"),
            "max_m": float("nan"),
            "frac_below_0.10": float("nan"),
            "missing": len(trials),
        }
    return {
        "n": int(len(e)),
        "median_m": float(np.median(e)),
        "q1_m": float(np.percentile(e, 25)),
        "q3_m": float(np.percentile(e, 75)),
        "max_m": float(e.max()),
        "mean_m": float(e.mean()),
        "frac_below_0.10": float(np.mean(e <= 0.10)),
        "missing": len(trials) - int(len(e)),
    }


def figures(res: dict, out) -> None:
    import numpy as np

    plt = C.pyplot()
    labels = list(res)
    fig, axes = plt.subplots(1, len(labels), figsize=(5.0 * len(labels), 4.6), squeeze=False)
    lim = 0.05
    for j, lab in enumerate(labels):
        ax = axes[0, j]
        for i, h in enumerate(HEIGHTS):
            tr = [t for t in res[lab][f"{h:.1f}"] if t["dx_m"] is not None]
            x, y = [t["dx_m"] for t in tr], [t["dy_m"] for t in tr]
            lim = max([lim] + [abs(v) for v in x + y])
            ax.scatter(x, y, s=16, color=f"C{i}", alpha=0.8, label=f"{h:.1f} m")
        ax.axhline(0, color="0.6", lw=0.6)
        ax.axvline(0, color="0.6", lw=0.6)
        ax.add_patch(plt.Circle((0, 0), 0.10, fill=False, ls="--", color="k", lw=0.7))
        ax.set_aspect("equal")
        ax.set_title(lab)
        ax.set_xlabel("p_x - p_x* [m]")
        ax.set_ylabel("p_y - p_y* [m]")
        ax.legend(fontsize=7, title="command", title_fontsize=7)
    for ax in axes[0]:
        ax.set_xlim(-1.1 * lim, 1.1 * lim)
        ax.set_ylim(-1.1 * lim, 1.1 * lim)
    fig.suptitle("Landing positions relative to the target (dashed: 0.10 m)", fontsize=10)
    fig.tight_layout()
    fig.savefig(out / "fig5_landing.png", dpi=120)
    plt.close(fig)

    # Fig. 7: PID left, PPO right within each height pair
    order = [lab for lab in labels if lab == "PID"] + [lab for lab in labels if lab != "PID"]
    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    data, pos, cols = [], [], []
    for i, h in enumerate(HEIGHTS):
        for k, lab in enumerate(order):
            e = [t["error_m"] for t in res[lab][f"{h:.1f}"] if t["error_m"] is not None]
            data.append(e if e else [np.nan])
            pos.append(3 * i + k)
            cols.append("C1" if lab == "PID" else "C0")
    bp = ax.boxplot(data, positions=pos, widths=0.7, patch_artist=True, showfliers=True)
    for patch, c in zip(bp["boxes"], cols):
        patch.set_facecolor(c)
        patch.set_alpha(0.5)
    ax.set_xticks([3 * i + 0.5 * (len(order) - 1) for i in range(len(HEIGHTS))])
    ax.set_xticklabels([f"{h:.1f} m" for h in HEIGHTS])
    ax.axhline(0.10, color="k", ls="--", lw=0.8)
    ax.set_ylabel("radial landing error [m]")
    handles = [plt.Rectangle((0, 0), 1, 1, fc=c, alpha=0.5) for c in ("C1", "C0")][: len(order)]
    ax.legend(handles, order, fontsize=8)
    ax.set_title("Paired radial landing errors per commanded height (dashed: 0.10 m)", fontsize=10)
    fig.tight_layout()
    fig.savefig(out / "fig6_landing_error.png", dpi=120)
    plt.close(fig)


# ---- the report's sentences -------------------------------------------------------------------


def explain(r: dict, verdicts) -> list[str]:
    """The sentences REPORT.md prints under this result (``r``: its result file; ``verdicts``:
    the report's verdict rules, experiments/_explain.py)."""
    out = []
    rows = [c for c in r.get("comparisons", []) if "median landing error" in c["quantity"]]
    ppo = [c for c in rows if c["quantity"].startswith("PPO")]
    pid = [c for c in rows if c["quantity"].startswith("PID")]
    if ppo and pid and len(ppo) == len(pid) and all(E.ok(c["ours"]) for c in ppo + pid):
        better = sum(a["ours"] < b["ours"] for a, b in zip(ppo, pid))
        paper_better = sum(E.first(a["paper"]) < E.first(b["paper"]) for a, b in zip(ppo, pid))
        lo = lambda cs: min(c["ours"] for c in cs)  # noqa: E731
        hi = lambda cs: max(c["ours"] for c in cs)  # noqa: E731
        out.append(
            f"PPO's median landing error is below the PID's at {better} of {len(ppo)} heights (paper: "
            f"{paper_better} of {len(ppo)}); here PPO's medians are {lo(ppo):.3f}-{hi(ppo):.3f} m and the PID's "
            f"{lo(pid):.3f}-{hi(pid):.3f} m. "
            + ("The ordering agrees with the paper." if better == paper_better else "The ordering disagrees with the paper.")
        )
    out.append(
        "Trial-to-trial spread comes from the training's actuation randomisation and observation noise, a "
        "stand-in for the hardware's; both stacks see identical draws (paired boxes)."
    )
    return out


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    ap = C.parser(NAME, __doc__)
    ap.add_argument("--trials", type=int, default=None, help="trials per height per stack (default 20, --test 3)")
    ap.add_argument("--duration", type=float, default=None, help="record length [s] (default 5, --test 2.5)")
    ap.add_argument("--nominal", action="store_true", help="no actuation randomisation (play actuation)")
    args = ap.parse_args(argv)
    out = C.setup(args)
    n = args.trials or (3 if args.test else 20)
    duration = args.duration or (2.5 if args.test else 5.0)
    t_start = 0.8 if args.test else 2.0
    ppo, ppo_label, note = C.resolve_ppo(args)
    stacks = ([(ppo_label, ppo)] if ppo else []) + [("PID", "pid")]
    res = {}
    for lab, spec in stacks:
        res[lab] = run_stack(spec, n, duration, args.seed, not args.nominal, t_start, args.progress, lab)
    summ = {lab: {h: summary(tr) for h, tr in r.items()} for lab, r in res.items()}
    for lab, s in summ.items():
        C.log(
            f"{lab:8s} "
            + "  ".join(f"{h} m: median {v['median_m']:.3f} (max {v['max_m']:.3f}, n {v['n']})" for h, v in s.items())
        )
    figures(res, out)
    C.write_csv(
        out / "fig5_landings.csv",
        ["stack", "command_m", "trial", "t_s", "dx_m", "dy_m", "error_m", "fell"],
        [
            [lab, h, t["env"], t["t_s"], t["dx_m"], t["dy_m"], t["error_m"], t["fell"]]
            for lab, r in res.items()
            for h, tr in r.items()
            for t in tr
        ],
    )
    comps = []
    for h in HEIGHTS:
        key = f"{h:.1f}"
        pid_p, ppo_p = PAPER_MEDIANS[h]
        if "PID" in summ:
            comps.append(
                C.comparison(
                    f"PID median landing error at {key} m",
                    pid_p,
                    summ["PID"][key]["median_m"],
                    "m",
                    f"n = {summ['PID'][key]['n']}, max {summ['PID'][key]['max_m']:.3f} m",
                    tol=0.03,
                )
            )
        if ppo_label in summ:
            comps.append(
                C.comparison(
                    f"PPO median landing error at {key} m",
                    ppo_p,
                    summ[ppo_label][key]["median_m"],
                    "m",
                    f"n = {summ[ppo_label][key]['n']}, max {summ[ppo_label][key]['max_m']:.3f} m",
                    tol=0.03,
                )
            )
    if "PID" in summ:
        comps.append(
            C.comparison(
                "PID largest landing error",
                0.40,
                max((v["max_m"] for v in summ["PID"].values()), default=float("nan")),
                "m",
                "paper: 'errors up to 0.40 m'",
                tol=0.1,
            )
        )
    C.write_result(
        out,
        NAME,
        NAME,
        argv,
        args,
        comps,
        {"summary": summ, "trials": res},
        {
            "heights_m": list(HEIGHTS),
            "trials_per_height": n,
            "duration_s": duration,
            "t_start_s": t_start,
            "seed": args.seed,
            "randomize_actuation": not args.nominal,
            "init": "rest at (0, 0, z0), z0 ~ U[0.8, 1.5] m (seeded, paired across stacks)",
            "controllers": {lab: C.spec_label(s) for lab, s in stacks},
        },
        notes=[note],
        figures=["fig5_landing.png", "fig6_landing_error.png"],
        tables=[f"{NAME}.json", "fig5_landings.csv"],
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
