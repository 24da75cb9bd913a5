"""Fig. 5 of the paper: commanded apex-height tracking at 0.8, 1.0, 1.2 and 1.4 m, 20 apexes each.

    python experiments/fig4_apex_tracking.py               # full: 30 s per height, first 20 apexes after 2 s
    python experiments/fig4_apex_tracking.py --test        # 5 s (seconds)
    python experiments/fig4_apex_tracking.py --stacks ppo  # PPO only (the paper's figure)

Paper (§IV-C, PPO): apex means 0.852 +- 0.021, 0.998 +- 0.028, 1.164 +- 0.021, 1.345 +- 0.025 m
(signed errors +0.052, -0.002, -0.036, -0.055 m); every setting within 0.055 m mean error.

Here: one hopper per commanded height (all heights in one batched rollout), play actuation (delay
3 steps, tau_m 0.125 s, unit effectiveness), start at rest at (0, 0, 1.0) m, command (0, 0, h).
Apexes are the maxima of z between contacts (warphop.metrics.apexes, parabola-refined); the first
20 at or after t = 2 s are used. The PID stack runs the same protocol as a reference (not in the
paper's figure). 0.8 m lies below the 1.0-1.5 m training range of the policy, as in the paper.

Writes fig4_apex_tracking.png (z(t) with the detected apexes, mean and mean +- SD band per
height), fig4_apex_tracking.json and fig4_apexes.csv (every apex).
"""

from __future__ import annotations

import sys

import _common as C
import _explain as E

NAME = "fig4_apex_tracking"
HEIGHTS = (0.8, 1.0, 1.2, 1.4)
PAPER = {0.8: (0.852, 0.021), 1.0: (0.998, 0.028), 1.2: (1.164, 0.021), 1.4: (1.345, 0.025)}
PAPER_MAX_ERR = 0.055
N_APEX = 20


def apex_stats(arrays: dict, heights, n_apex: int, t_start: float) -> list[dict]:
    import numpy as np

    from warphop import metrics

    t = arrays["t"]
    rows = []
    for i, h in enumerate(heights):
        z, c = arrays["p"][:, i, 2], arrays["contact"][:, i]
        kf = metrics.fell(z, arrays["q"][:, i])
        end = len(t) if kf is None else kf  # no apexes from the crash on
        ap = [(ta, za) for ta, za in metrics.apexes(t[:end], z[:end], c[:end]) if ta >= t_start][:n_apex]
        zs = np.asarray([a[1] for a in ap])
        fell = kf is not None
        m, s = C.mean_sd(zs)
        rows.append(
            {
                "height_m": h,
                "n": int(len(zs)),
                "apex_times_s": [a[0] for a in ap],
                "apexes_m": zs.tolist(),
                "mean_m": m,
                "sd_m": s,
                "signed_error_m": m - h,
                "fell": fell,
                "fell_at_s": None if kf is None else float(t[kf]),
            }
        )
    return rows


def figure(results: dict, arrays: dict, path) -> None:
    import numpy as np

    plt = C.pyplot()
    labels = list(results)
    fig, axes = plt.subplots(
        len(labels), len(HEIGHTS), figsize=(3.6 * len(HEIGHTS), 2.8 * len(labels)), squeeze=False, sharey=True
    )
    for r, lab in enumerate(labels):
        a = arrays[lab]
        t = a["t"]
        for j, row in enumerate(results[lab]):
            ax = axes[r, j]
            ax.plot(t, a["p"][:, j, 2], lw=0.7, color="0.3")
            if row["n"]:
                ax.plot(row["apex_times_s"], row["apexes_m"], "o", ms=4, mfc="none", color="r")
                m, s = row["mean_m"], row["sd_m"]
                ax.axhline(m, color="r", lw=1.0)
                ax.axhspan(m - s, m + s, color="r", alpha=0.15, lw=0)
            ax.axhline(row["height_m"], color="k", ls=":", lw=0.8)
            ax.set_title(
                f"{lab}, command {row['height_m']:.1f} m: {row['mean_m']:.3f} +- {row['sd_m']:.3f} m " f"(n = {row['n']})",
                fontsize=8,
            )
            if j == 0:
                ax.set_ylabel("z [m]")
            if r == len(labels) - 1:
                ax.set_xlabel("t [s]")
            ax.set_ylim(0.15, max(HEIGHTS) + 0.35)
    fig.suptitle("Apex-height tracking (red: detected apexes, mean and mean +- SD; dotted: command)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    del np


# ---- the report's sentences -------------------------------------------------------------------


def explain(r: dict, verdicts) -> list[str]:
    """The sentences REPORT.md prints under this result (``r``: its result file; ``verdicts``:
    the report's verdict rules, experiments/_explain.py)."""
    out = []
    e = E.ours(r, "PPO max |mean apex error|")
    bound = E.paper(r, "PPO max |mean apex error|")
    rows = next((rows for lab, rows in (r.get("data") or {}).get("stacks", {}).items() if lab != "PID"), [])
    if E.ok(e, bound) and rows:
        errs = ", ".join(f"{x['signed_error_m']:+.3f} m at {x['height_m']:.1f} m" for x in rows)
        within = [x for x in rows if E.ok(x["signed_error_m"]) and abs(x["signed_error_m"]) <= bound]
        worst = max(rows, key=lambda x: abs(x["signed_error_m"]) if E.ok(x["signed_error_m"]) else -1)
        out.append(
            f"PPO's mean apex errors are {errs} (paper: every height within {bound:.3f} m); "
            f"{len(within)} of {len(rows)} heights are within {bound:.3f} m here"
            + ("." if len(within) == len(rows) else f", the worst at {worst['height_m']:.1f} m.")
        )
    pe = E.ours(r, "PID max |mean apex error|")
    if E.ok(pe):
        fell = [f"{x['height_m']:.1f} m" for x in (r.get("data") or {}).get("stacks", {}).get("PID", []) if x.get("fell")]
        out.append(
            f"For reference, the simulated PID's largest mean apex error is {pe:.3f} m"
            + (f"; it falls at {', '.join(fell)} (fewer than 20 apexes there)." if fell else ".")
        )
    ppo_fell = [
        f"{x['height_m']:.1f} m"
        for lab, rows in (r.get("data") or {}).get("stacks", {}).items()
        if lab != "PID"
        for x in rows
        if x.get("fell")
    ]
    if ppo_fell:
        out.append(f"PPO falls during the 30 s record at {', '.join(ppo_fell)}: fewer than 20 apexes there.")
    return out


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    ap = C.parser(NAME, __doc__)
    ap.add_argument("--duration", type=float, default=None, help="record length [s] (default 30, --test 5)")
    ap.add_argument("--stacks", default="ppo,pid", help="comma-separated: ppo, pid (default %(default)s)")
    args = ap.parse_args(argv)
    out = C.setup(args)
    import numpy as np

    duration = args.duration or (5.0 if args.test else 30.0)
    t_start = 1.0 if args.test else 2.0
    n_apex = 2 if args.test else N_APEX
    ppo, ppo_label, note = C.resolve_ppo(args)
    want = [s.strip() for s in args.stacks.split(",") if s.strip()]
    stacks = ([(ppo_label, ppo)] if "ppo" in want and ppo else []) + ([("PID", "pid")] if "pid" in want else [])
    target = np.stack([np.zeros(len(HEIGHTS)), np.zeros(len(HEIGHTS)), np.asarray(HEIGHTS)], 1)
    results, arrays = {}, {}
    for lab, spec in stacks:
        if spec.startswith("scripted"):  # the scripted stand-in takes its apex from the spec: one rollout per height
            parts = [
                C.play_record(C.spec_at(spec, h), target[i], (0, 0, 1.0), duration, args.seed) for i, h in enumerate(HEIGHTS)
            ]
            a = {
                k: (np.concatenate([p[k] for p in parts], axis=1) if np.ndim(parts[0][k]) >= 2 else parts[0][k])
                for k in parts[0]
                if k != "meta"
            }
        else:
            a = C.play_record(spec, target, (0.0, 0.0, 1.0), duration, args.seed, args.progress, lab)
        arrays[lab] = a
        results[lab] = apex_stats(a, HEIGHTS, n_apex, t_start)
        for r in results[lab]:
            C.log(
                f"{lab:8s} {r['height_m']:.1f} m: {r['mean_m']:.3f} +- {r['sd_m']:.3f} m (n = {r['n']}), "
                f"error {r['signed_error_m']:+.3f} m"
            )
    figure(results, arrays, out / f"{NAME}.png")
    C.write_csv(
        out / "fig4_apexes.csv",
        ["stack", "command_m", "k", "t_s", "apex_m"],
        [
            [lab, r["height_m"], k + 1, ta, za]
            for lab, rs in results.items()
            for r in rs
            for k, (ta, za) in enumerate(zip(r["apex_times_s"], r["apexes_m"]))
        ],
    )
    comps = []
    for lab, rs in results.items():
        if lab == "PID":
            continue
        for r in rs:
            pm, ps = PAPER[r["height_m"]]
            comps.append(
                C.comparison(
                    f"PPO apex at {r['height_m']:.1f} m, mean (SD)",
                    [pm, ps],
                    [r["mean_m"], r["sd_m"]],
                    "m",
                    f"n = {r['n']}, signed error " f"{r['signed_error_m']:+.3f} m (paper {pm - r['height_m']:+.3f})",
                    tol=0.03,
                )
            )
        comps.append(
            C.comparison(
                "PPO max |mean apex error| over heights",
                PAPER_MAX_ERR,
                float(np.nanmax([abs(r["signed_error_m"]) for r in rs])),
                "m",
                "paper: every height within 0.055 m",
                bound="upper",
            )
        )
    if "PID" in results:
        comps.append(
            C.comparison(
                "PID max |mean apex error| over heights (not in the paper)",
                None,
                float(np.nanmax([abs(r["signed_error_m"]) for r in results["PID"]])),
                "m",
            )
        )
    C.write_result(
        out,
        NAME,
        NAME,
        argv,
        args,
        comps,
        {"stacks": results},
        {
            "heights_m": list(HEIGHTS),
            "init_pos": [0, 0, 1.0],
            "duration_s": duration,
            "t_start_s": t_start,
            "apexes_per_height": n_apex,
            "seed": args.seed,
            "controllers": {lab: C.spec_label(s) for lab, s in stacks},
            "actuation": C.play_actuation_label(),
        },
        notes=[note],
        figures=[f"{NAME}.png"],
        tables=[f"{NAME}.json", "fig4_apexes.csv"],
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
