"""Fig. 10 of the paper: prediction-level validation of the history-aware power estimator.

    python experiments/estimator_validation.py            # full: 1754-sample hopping record, 1082-sample held-out
    python experiments/estimator_validation.py --test     # tiny records, seconds (smoke test)

Writes fig9a_hopping.png, fig9b_threshold.png, fig9c_heldout.png and fig9.json (the table, watts)
into --out-dir, plus the CSV records (bench schema) it measured on. Same code as
`warphop power validate`.
"""

from __future__ import annotations

import argparse
import json
import sys


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--estimator", default=None, help="checkpoint (default: the shipped assets/power_estimator.pt)")
    ap.add_argument("--out-dir", default="out/experiments/estimator_validation")
    ap.add_argument("--test", action="store_true", help="tiny records")
    ap.add_argument("--json", action="store_true", help="print the table as JSON")
    args = ap.parse_args(argv)

    import warphop  # noqa: F401
    from warphop.power.validate import run_validation

    res = run_validation(
        args.out_dir, estimator=args.estimator, hop_seconds=6.0 if args.test else 35.1, heldout_samples=200 if args.test else 1082
    )
    if args.json:
        print(json.dumps(res["heldout"], indent=2))
    else:
        for k, v in res["heldout"].items():
            print(f"{k:14s} MAE {v['mae']:.2f} W  RMSE {v['rmse']:.2f} W  R2 {v['r2']:.3f}")
        h = res["hopping_1p3m"]
        print(
            f"hopping: beta_oracle {h['beta_oracle']:.3f}, MAE quartic*beta {h['static_d4_beta']['mae']:.2f} W, "
            f"history-aware {h['history_aware']['mae']:.2f} W; wrote {args.out_dir}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
