"""The library's headline result: PPO (and APG, where shipped) vs hand-tuned PID vs gradient-tuned PID
vs burst-shaped PID on identical seeded starts.

    python experiments/headline_compare.py               # full: 1.0-1.5 m, 4 starts per height, 15 s
    python experiments/headline_compare.py --test        # one height, one start, 3 s (seconds)
    python experiments/headline_compare.py --randomize   # with the training's actuation randomisation

Not a figure of the paper: the paper compares PPO with its hand-tuned PID (30.7 % less cycle power,
49.8 % less F_z/(m g) in Fig. 3's runs); warphop adds the PID whose gains were tuned by gradients
through the differentiable simulator (``warphop pid-tune``, shipped as assets/pid_tuned.json) and the
PID whose gains give its hop the minimum-energy shape (experiments/pid_burst_search.py, shipped as
assets/pid_burst.json; docs/pid.md, section 8).
Runs warphop.compare.compare (``warphop compare``): every controller on the same seeded starts
(rest at (0, 0, z0), z0 ~ U[0.8, 1.5] m) at each commanded height, metrics of warphop.metrics
(sustained hopping, cycle-averaged plant power and F_z/(m g), apex error, landing error, touchdown
speed, Delta z_steady).

Writes compare.json, compare.csv, compare.png (warphop.compare) and headline_compare.json (the
comparisons with the paper's PPO-vs-PID reductions).
"""

from __future__ import annotations

import sys

import _common as C
import _explain as E

NAME = "headline_compare"
PAPER = {"power_reduction_pct": 30.7, "thrust_reduction_pct": 49.8}


# ---- the report's sentences -------------------------------------------------------------------


def explain(r: dict, verdicts) -> list[str]:
    """The sentences REPORT.md prints under this result (``r``: its result file; ``verdicts``:
    the report's verdict rules, experiments/_explain.py)."""
    out = []
    p = E.ours(r, "PPO cycle-power reduction")
    if E.ok(p):
        out.append(
            f"Over 1.0-1.5 m, PPO's cycle power is {abs(p):.1f} % {'below' if p >= 0 else 'above'} the "
            f"hand-tuned PID's (paper, 1.2 m: {E.paper(r, 'PPO cycle-power reduction'):.1f} % below): the row "
            f"{verdicts.phrase('PPO cycle-power reduction')}."
        )
    t = E.ours(r, "gradient-tuned PID cycle-power reduction")
    tuned, hand = E.row(r, "PID (gradient-tuned)"), E.row(r, "PID (hand-tuned)")
    if E.ok(t):
        line = (
            f"The gradient-tuned PID (gains tuned through the differentiable simulator) draws {abs(t):.1f} % "
            f"{'less' if t >= 0 else 'more'} cycle power than the hand-tuned one"
        )
        if tuned and hand and len(tuned["ours"]) == 3 and len(hand["ours"]) == 3 and E.ok(*tuned["ours"], *hand["ours"]):
            (st, _, et), (sh, _, eh) = tuned["ours"], hand["ours"]
            line += (
                f", with a sustained fraction of {st:.2f} against {sh:.2f} and an apex error of {et:.3f} against " f"{eh:.3f} m"
            )
        out.append(line + ".")
    elif E.row(r, "gradient-tuned") is None:
        out.append("No gradient-tuned gains were present (assets/pid_tuned.json), so that row is missing.")
    b = E.ours(r, "PPO cycle-power reduction vs burst-shaped PID")
    if E.ok(b):
        out.append(
            f"Against the burst-shaped PID (the paper's controller with gains that give its hop the minimum-energy "
            f"shape, docs/pid.md), PPO draws {abs(b):.1f} % {'less' if b >= 0 else 'more'} cycle power."
        )
    return out


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    ap = C.parser(NAME, __doc__)
    ap.add_argument("--heights", default=None, help="comma-separated commanded heights [m] (default 1.0,1.2,1.3,1.4,1.5)")
    ap.add_argument("--per-height", type=int, default=None, help="seeded starts per height (default 4, --test 1)")
    ap.add_argument("--duration", type=float, default=None, help="seconds per rollout (default 15, --test 3)")
    ap.add_argument("--randomize", action="store_true", help="training actuation randomisation (paired draws)")
    args = ap.parse_args(argv)
    out = C.setup(args)
    from warphop.compare import compare

    heights = tuple(float(h) for h in (args.heights or ("1.2" if args.test else "1.0,1.2,1.3,1.4,1.5")).split(","))
    per_height = args.per_height or (1 if args.test else 4)
    duration = args.duration or (3.0 if args.test else 15.0)
    ppo, ppo_label, note = C.resolve_ppo(args)
    tuned = C.resolve_pid_tuned(args)
    apg_path = C.ROOT / "assets" / "policy" / "apg_hopper.pt"
    apg = f"ppo:{C.rel(apg_path)}" if apg_path.is_file() else None  # the shipped APG policy (docs/apg.md)
    burst_path = C.ROOT / "assets" / "pid_burst.json"
    burst = f"pid:{C.rel(burst_path)}" if burst_path.is_file() else None  # the burst-shaped PID (docs/pid.md)
    specs = ([ppo] if ppo else []) + ([apg] if apg else []) + ["pid"] + ([tuned] if tuned else []) + ([burst] if burst else [])
    notes = [note, None if tuned else f"no gradient-tuned gains at {C.rel(args.pid_tuned)}: that row is missing"]
    table = compare(
        specs=specs,
        heights=heights,
        per_height=per_height,
        seed=args.seed,
        duration=duration,
        randomize=args.randomize,
        out_dir=out,
        progress=C.progress(args.progress, "controllers"),
    )
    rows = table["controllers"]
    for spec, r in rows.items():
        C.log(
            f"{C.spec_label(spec):28s} sustained {r['sustained_fraction']:.2f}, cycle power {r['cycle_power_mean']:.2f} W, "
            f"F_z/(m g) {r['cycle_thrust_ratio_mean']:.3f}, apex error {r['apex_error_mean']:.3f} m, landing "
            f"{r['landing_error_mean']:.3f} m"
        )
    comps = []
    if ppo and ppo in rows:
        pp, pd_ = rows[ppo], rows["pid"]
        comps.append(
            C.comparison(
                "PPO cycle-power reduction vs hand-tuned PID",
                PAPER["power_reduction_pct"],
                100 * (1 - pp["cycle_power_mean"] / pd_["cycle_power_mean"]),
                "%",
                f"{len(heights)} heights x {per_height} starts",
            )
        )
        comps.append(
            C.comparison(
                "PPO F_z/(m g) reduction vs hand-tuned PID",
                PAPER["thrust_reduction_pct"],
                100 * (1 - pp["cycle_thrust_ratio_mean"] / pd_["cycle_thrust_ratio_mean"]),
                "%",
            )
        )
    if apg and apg in rows:
        ap_, pd_ = rows[apg], rows["pid"]
        comps.append(
            C.comparison(
                "APG cycle-power reduction vs hand-tuned PID (warphop, no paper number)",
                None,
                100 * (1 - ap_["cycle_power_mean"] / pd_["cycle_power_mean"]),
                "%",
                f"{len(heights)} heights x {per_height} starts",
            )
        )
    if ppo and burst and ppo in rows and burst in rows:
        comps.append(
            C.comparison(
                "PPO cycle-power reduction vs burst-shaped PID (warphop, no paper number)",
                None,
                100 * (1 - rows[ppo]["cycle_power_mean"] / rows[burst]["cycle_power_mean"]),
                "%",
                f"{len(heights)} heights x {per_height} starts",
            )
        )
    if tuned and tuned in rows:
        tr, pd_ = rows[tuned], rows["pid"]
        comps.append(
            C.comparison(
                "gradient-tuned PID cycle-power reduction vs hand-tuned (warphop, no paper number)",
                None,
                100 * (1 - tr["cycle_power_mean"] / pd_["cycle_power_mean"]),
                "%",
            )
        )
        comps.append(
            C.comparison(
                "gradient-tuned PID apex error vs hand-tuned (warphop)",
                None,
                [tr["apex_error_mean"], pd_["apex_error_mean"]],
                "m",
                "tuned, hand-tuned",
            )
        )
    for spec, r in rows.items():
        comps.append(
            C.comparison(
                f"{r['label']}: sustained fraction / cycle power / apex error",
                None,
                [r["sustained_fraction"], r["cycle_power_mean"], r["apex_error_mean"]],
                "- / W / m",
            )
        )
    C.write_result(
        out,
        NAME,
        NAME,
        argv,
        args,
        comps,
        {"controllers": {C.spec_label(k): v for k, v in rows.items()}},
        {
            "heights_m": list(heights),
            "per_height": per_height,
            "duration_s": duration,
            "seed": args.seed,
            "randomize": args.randomize,
            "controllers": [C.spec_label(s) for s in specs],
        },
        notes=notes,
        figures=["compare.png"],
        tables=[f"{NAME}.json", "compare.json", "compare.csv"],
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
