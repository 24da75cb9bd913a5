"""Fig. 10 of the paper beside ours: prediction-level validation of the history-aware power estimator.

    python experiments/fig9_estimator.py            # full: 1754-sample 1.3 m hopping record, 1082-sample held-out record
    python experiments/fig9_estimator.py --test     # tiny records (seconds)

Paper (§IV-G, Fig. 10): (A, B) on an independent 1.3 m record the static quartic scaled by the
label-informed beta_oracle = 1.35 has MAE 2.78 W overall and 11.63 W for P_elec >= 40 W, the
history-aware estimator 1.46 and 4.04 W; (C) on a separate 1082-sample held-out record static
D = 1..4 estimators reduce MAE from 5.78 to 3.71 W and saturate at 6.82 W RMSE, the history-aware
estimator achieves 1.61 W MAE and 3.04 W RMSE.

This is the estimator's validation (warphop.power.validate.run_validation, the code of
`warphop power validate` and experiments/estimator_validation.py) on records of the electrical
plant the estimator never saw, with the paper's numbers put beside ours. Writes fig9a_hopping.png,
fig9b_threshold.png, fig9c_heldout.png, fig9.json (the table of docs/power.md, section 4), the CSV records and
fig9_estimator.json (comparisons).
"""

from __future__ import annotations

import sys

import _common as C
import _explain as E

NAME = "fig9_estimator"
PAPER = {
    "beta_oracle": 1.35,
    "hop_mae_quartic": 2.78,
    "hop_mae_history": 1.46,
    "hop40_mae_quartic": 11.63,
    "hop40_mae_history": 4.04,
    "heldout_mae_d1": 5.78,
    "heldout_mae_d4": 3.71,
    "heldout_rmse_static": 6.82,
    "heldout_mae_history": 1.61,
    "heldout_rmse_history": 3.04,
    "heldout_n": 1082,
    "hop_n": 1754,
}


# ---- the report's sentences -------------------------------------------------------------------


def explain(r: dict, verdicts) -> list[str]:
    """The sentences REPORT.md prints under this result (``r``: its result file; ``verdicts``:
    the report's verdict rules, experiments/_explain.py)."""
    out = []
    ha, d4 = E.ours(r, "(C) held-out MAE, history-aware"), E.ours(r, "(C) held-out MAE, static D = 4")
    if E.ok(ha, d4):
        pha, pd4 = E.paper(r, "(C) held-out MAE, history-aware"), E.paper(r, "(C) held-out MAE, static D = 4")
        out.append(
            f"Held-out MAE: history-aware {ha:.2f} W vs static quartic {d4:.2f} W (paper {pha:.2f} vs {pd4:.2f} W): "
            f"the ordering {'agrees' if (ha < d4) == (pha < pd4) else 'disagrees'}."
        )
    sa, ha_a = E.ours(r, "(A) hopping MAE, static"), E.ours(r, "(A) hopping MAE, history-aware")
    u_max = ((r.get("data") or {}).get("hopping_1p3m") or {}).get("record", {}).get("u_max", 0.9)
    if E.ok(sa, ha_a):
        psa, pha_a = E.paper(r, "(A) hopping MAE, static"), E.paper(r, "(A) hopping MAE, history-aware")
        out.append(
            f"On the hopping record the history-aware estimator's MAE is {abs(sa - ha_a):.2f} W "
            f"{'below' if sa >= ha_a else 'above'} the scaled static quartic's (paper {psa - pha_a:.2f} W "
            f"below). That record's commands reach u = {u_max:.2f}, above "
            "the bench's 0-0.85 range, so both estimators extrapolate there."
        )
    b = E.ours(r, "(A) beta_oracle")
    if E.ok(b):
        out.append(
            f"beta_oracle is {b:.3f} (paper {E.paper(r, '(A) beta_oracle'):.2f}); here the static fit and the records "
            "it is scored on come from the same plant. All numbers are on the plant model, not INA260 logs."
        )
    return out


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    ap = C.parser(NAME, __doc__)
    ap.add_argument("--estimator", default=None, help="checkpoint (default: the shipped assets/power_estimator.pt)")
    args = ap.parse_args(argv)
    out = C.setup(args)
    from warphop.power.validate import run_validation

    # the 1.3 m record is hopped by the shipped PPO policy (the paper's record is its policy's
    # hopping); without a policy file the scripted pulse controller hops it
    spec, _, _ = C.resolve_ppo(args)
    hop_controller = spec if spec is not None and spec.startswith("ppo:") else "scripted"
    res = run_validation(
        str(out),
        estimator=args.estimator,
        hop_seconds=6.0 if args.test else 35.1,
        heldout_samples=200 if args.test else PAPER["heldout_n"],
        hop_controller=hop_controller,
    )
    h, hop = res["heldout"], res["hopping_1p3m"]
    comps = [
        C.comparison("(A) beta_oracle of the static quartic", PAPER["beta_oracle"], hop["beta_oracle"], ""),
        C.comparison(
            "(A) hopping MAE, static quartic x beta_oracle",
            PAPER["hop_mae_quartic"],
            hop["static_d4_beta"]["mae"],
            "W",
            f"{hop['record']['samples']} samples (paper 1754)",
        ),
        C.comparison("(A) hopping MAE, history-aware", PAPER["hop_mae_history"], hop["history_aware"]["mae"], "W"),
        C.comparison(
            "(B) MAE for P_elec >= 40 W, static quartic x beta",
            PAPER["hop40_mae_quartic"],
            hop["above_40w"]["static_d4_beta_mae"],
            "W",
            f"{hop['above_40w']['n']} samples",
        ),
        C.comparison(
            "(B) MAE for P_elec >= 40 W, history-aware", PAPER["hop40_mae_history"], hop["above_40w"]["history_aware_mae"], "W"
        ),
        C.comparison(
            "(C) held-out MAE, static D = 1",
            PAPER["heldout_mae_d1"],
            h["static_d1"]["mae"],
            "W",
            f"{h['history_aware']['n']} samples",
        ),
        C.comparison("(C) held-out MAE, static D = 4", PAPER["heldout_mae_d4"], h["static_d4"]["mae"], "W"),
        C.comparison(
            "(C) held-out RMSE, static D = 4 (paper: saturates at)", PAPER["heldout_rmse_static"], h["static_d4"]["rmse"], "W"
        ),
        C.comparison("(C) held-out MAE, history-aware", PAPER["heldout_mae_history"], h["history_aware"]["mae"], "W"),
        C.comparison("(C) held-out RMSE, history-aware", PAPER["heldout_rmse_history"], h["history_aware"]["rmse"], "W"),
    ]
    for c in comps:
        C.log(f"{c['quantity']:52s} paper {c['paper']:>6}  ours {c['ours']:.3f} {c['unit']}")
    C.write_result(
        out,
        NAME,
        NAME,
        argv,
        args,
        comps,
        {"heldout": h, "hopping_1p3m": {k: v for k, v in hop.items() if k != "threshold_mae"}},
        {
            "estimator": args.estimator or "assets/power_estimator.pt",
            "hopping_record": hop["record"],
            "hopping_controller": C.spec_label(hop_controller),
            "heldout_samples": h["history_aware"]["n"],
        },
        notes=[
            "records come from the electrical plant (docs/power.md); the 1.3 m record is hopped by "
            + ("the shipped PPO policy" if hop_controller != "scripted" else "the scripted controller")
            + " (warphop.power.records)"
        ],
        figures=["fig9a_hopping.png", "fig9b_threshold.png", "fig9c_heldout.png"],
        tables=[f"{NAME}.json", "fig9.json"],
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
