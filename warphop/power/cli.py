"""``warphop power bench|train|validate|proxy|calibrate`` (register with :func:`add_power_subcommands`).

Standalone: ``python -m warphop.power.cli power train ...`` works the same.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import platform
import sys
import time

from warphop._cli_common import finite_float, positive_int, run_argparse

__all__ = ["add_power_subcommands", "main"]

logger = logging.getLogger(__name__)

DEFAULT_PT = os.path.join("assets", "power_estimator.pt")


def _say(args):
    def log(msg):
        if not getattr(args, "json", False):
            logger.info(msg)

    return log


def cmd_bench(args) -> int:
    from warphop.power.bench import run_bench

    res = run_bench(args.out, seed=args.seed, asset=args.asset, hold_s=args.hold)
    if args.json:
        print(json.dumps(res, indent=2))
    else:
        print(
            f"wrote {res['out']}: {res['samples']} samples over {res['duration_s']:.1f} s "
            f"({res['transitions']} transitions), log interval {res['log_interval_ms']['mean']:.1f} "
            f"+- {res['log_interval_ms']['std']:.1f} ms, power mean {res['power_w']['mean']:.1f} W "
            f"max {res['power_w']['max']:.1f} W, soc at end {res['soc_end']:.3f}"
        )
    return 0


def cmd_train(args) -> int:
    import numpy as np
    import torch

    from warphop.power.bench import load_record, run_bench
    from warphop.power.estimator import TrainConfig, predict, save_estimator, train_estimator

    log = _say(args)
    t0 = time.perf_counter()
    if args.data:
        data, generated = args.data, False
    else:
        data = os.path.join(args.work_dir, f"bench_seed{args.seed}.csv")
        log(f"running the bench protocol on the plant (seed {args.seed}) -> {data}")
        run_bench(data, seed=args.seed, asset=args.asset, hold_s=args.hold)
        generated = True
    rec = load_record(data)
    cfg = TrainConfig(epochs=args.epochs, batch_size=args.batch_size, lr=args.lr, seed=args.seed, threads=args.threads)
    model, hist = train_estimator(rec.u, rec.power, cfg, log=log)
    fit = predict(model, rec.u)
    record = {
        "command": " ".join(["warphop power train"] + list(args.argv[2:])),
        "data": {
            "source": "simulated plant bench (warphop power bench)" if generated else os.path.basename(data),
            "seed": args.seed,
            "hold_s": args.hold,
            "samples": len(rec),
            "duration_s": float(rec.t[-1]),
            "resample_s": 0.02,
            "power_w": {"mean": float(rec.power.mean()), "max": float(rec.power.max())},
        },
        "seed": args.seed,
        "hold_s": args.hold,
        "epochs": cfg.epochs,
        "batch_size": cfg.batch_size,
        "lr": cfg.lr,
        "optimizer": "Adam",
        "loss": "MSE",
        "split": "temporal 85/15",
        "n_train": hist["n_train"],
        "n_val": hist["n_val"],
        "best_epoch": hist["best_epoch"],
        "best_val_loss_normalised": hist["best_val_loss"],
        "best_val_rmse_w": float(np.sqrt(hist["best_val_mse_w2"])),
        "p_scale_w": hist["p_scale_w"],
        "train_record_mae_w": float(np.mean(np.abs(fit - rec.power))),
        "training_wall_time_s": hist["wall_time_s"],
        "total_wall_time_s": time.perf_counter() - t0,
        "threads": cfg.threads,
        "torch": torch.__version__,
        "machine": f"{platform.machine()}, {os.cpu_count()} cpus",
        "val_loss_curve": hist["val_loss"],
        "train_loss_curve": hist["train_loss"],
    }
    save_estimator(args.out, model, {"seed": args.seed, "hold_s": args.hold, "best_epoch": hist["best_epoch"]})
    json_path = os.path.splitext(args.out)[0] + ".json"
    if args.proxy:
        from warphop.power.proxy import compute_k
        from warphop.power.estimator import load_estimator

        record["power_proxy"] = compute_k(load_estimator(args.out), asset=args.asset)
    with open(json_path, "w") as f:
        json.dump(record, f, indent=2)
    summary = {k: v for k, v in record.items() if not k.endswith("_curve")}
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(
            f"wrote {args.out} and {json_path}: best epoch {record['best_epoch']}/{cfg.epochs}, val RMSE "
            f"{record['best_val_rmse_w']:.2f} W, training {record['training_wall_time_s']:.1f} s"
        )
    return 0


def cmd_validate(args) -> int:
    from warphop.power.validate import run_validation

    res = run_validation(
        args.out_dir,
        estimator=args.estimator,
        fit_csv=args.fit_data,
        hop_seconds=6.0 if args.test else 35.1,
        heldout_samples=200 if args.test else 1082,
        plots=not args.no_plots,
    )
    if args.json:
        print(json.dumps(res, indent=2))
    else:
        t = res["heldout"]
        print(f"held-out record ({res['records']['heldout']['samples']} samples), watts:")
        for k in ("static_d1", "static_d2", "static_d3", "static_d4", "history_aware"):
            print(f"  {k:14s} MAE {t[k]['mae']:6.2f}  RMSE {t[k]['rmse']:6.2f}  R2 {t[k]['r2']:.3f}")
        h = res["hopping_1p3m"]
        print(
            f"hopping record: beta_oracle {h['beta_oracle']:.3f}; MAE static-quartic*beta/history-aware "
            f"{h['static_d4_beta']['mae']:.2f}/{h['history_aware']['mae']:.2f} W overall, "
            f"{h['above_40w']['static_d4_beta_mae']}/{h['above_40w']['history_aware_mae']} W for P >= 40 W"
        )
        print(f"wrote {args.out_dir}/fig9.json and figures")
    return 0


def cmd_proxy(args) -> int:
    from warphop.power.proxy import compute_k, write_k

    res = compute_k(args.estimator, n=args.n, steps=args.steps, seed=args.seed, asset=args.asset)
    written = write_k(res, args.estimator) if args.write else None
    print(
        json.dumps(res, indent=2)
        if args.json
        else f"Power Proxy k = {res['k_w']:.4f} W "
        f"(N = {res['n']}, {res['steps']} steps, seed {res['seed']}, on the {res['signal']}, delay "
        f"{res['delay_steps']} steps; paper: 24.7608 W)" + (f"; stored in {written}" if written else "")
    )
    return 0


def cmd_calibrate(args) -> int:
    from warphop.power.calibration import run_calibration

    res = run_calibration(args.out_dir, asset=args.asset, plots=not args.no_plots)
    if args.json:
        print(json.dumps(res, indent=2))
    else:
        print(
            f"thrust map max error on u in [0.2, 1]: {100 * res['thrust_map_max_rel_err_u_0.2_1']:.2f}%; spin-up "
            f"tau {res['spin_up_tau_s']['0_to_0.669']:.3f} s; hover {res['hover_u0.669']['power_w']:.1f} W; "
            f"step inrush x{res['step_0.2_to_0.8']['overshoot_ratio']:.2f}; hover endurance "
            f"{res['endurance']['fixed_u_min']:.2f} min (fixed u), {res['endurance']['thrust_holding_min']} min "
            f"(thrust holding); wrote {args.out_dir}"
        )
    return 0


def add_power_subcommands(subparsers) -> argparse.ArgumentParser:
    """Register ``power`` with its ``bench|train|validate|proxy`` subcommands on an argparse
    subparsers object; each leaf sets ``func(args) -> int``."""
    p = subparsers.add_parser(
        "power",
        help="electrical plant bench, history-aware power estimator, Fig. 10, Power Proxy",
        description="Electrical plant bench, history-aware power estimator (paper Sec. II-G), "
        "its validation (Fig. 10) and the Power Proxy constant. See docs/power.md.",
    )
    sub = p.add_subparsers(dest="power_command", required=True)

    b = sub.add_parser("bench", help="run the paper's 36-transition bench protocol on the plant, write a CSV log")
    b.add_argument("--out", default="out/power/bench.csv", help="CSV log to write (schema: time,pwm1-4,voltage,current)")
    b.add_argument("--seed", type=int, default=0, help="fixes transition order, perturbations, jitter, noise")
    b.add_argument("--hold", type=finite_float("--hold", positive=True), default=1.5, help="hold per node [s] (default 1.5)")
    b.add_argument("--asset", default=None, help="USD file (default: the shipped asset)")
    b.add_argument("--json", action="store_true", help="print a JSON summary")
    b.set_defaults(func=cmd_bench)

    t = sub.add_parser("train", help="train the history-aware estimator (paper recipe) and write it frozen")
    t.add_argument("--data", default=None, help="bench CSV log (simulated or real); default: run the bench with --seed")
    t.add_argument("--out", default=DEFAULT_PT, help=f"checkpoint to write (default {DEFAULT_PT}; record beside it as .json)")
    t.add_argument("--seed", type=int, default=0, help="bench and training seed")
    t.add_argument("--hold", type=finite_float("--hold", positive=True), default=1.5, help="bench hold [s] when generating data")
    t.add_argument("--epochs", type=positive_int("--epochs"), default=150)
    t.add_argument("--batch-size", type=positive_int("--batch-size"), default=512)
    t.add_argument("--lr", type=finite_float("--lr", positive=True), default=1e-3)
    t.add_argument("--threads", type=positive_int("--threads"), default=2, help="torch CPU threads (default 2)")
    t.add_argument("--work-dir", default="out/power", help="where a generated bench log goes")
    t.add_argument("--asset", default=None)
    t.add_argument("--no-proxy", dest="proxy", action="store_false", help="do not add the Power Proxy k to the record")
    t.add_argument("--json", action="store_true")
    t.set_defaults(func=cmd_train)

    v = sub.add_parser("validate", help="reproduce Fig. 10 (A, B, C) on plant records the estimator never saw")
    v.add_argument("--estimator", default=None, help="checkpoint (default: the shipped assets/power_estimator.pt)")
    v.add_argument(
        "--fit-data",
        default=None,
        help="fitting record for the static baselines (default: regenerate " "the estimator's own training bench from its seed)",
    )
    v.add_argument("--out-dir", default="out/power_validation")
    v.add_argument("--test", action="store_true", help="tiny records (smoke test)")
    v.add_argument("--no-plots", action="store_true")
    v.add_argument("--json", action="store_true", help="print the Fig. 10 table as JSON")
    v.set_defaults(func=cmd_validate)

    c = sub.add_parser("calibrate", help="the plant's calibration figures (thrust map, spin-up, hover power, transient)")
    c.add_argument("--out-dir", default="out/power_calibration")
    c.add_argument("--asset", default=None)
    c.add_argument("--no-plots", action="store_true")
    c.add_argument("--json", action="store_true")
    c.set_defaults(func=cmd_calibrate)

    x = sub.add_parser("proxy", help="the Power Proxy constant k for an estimator (ratio of means, seed 20260718)")
    x.add_argument("--estimator", default=None, help="checkpoint (default: the shipped assets/power_estimator.pt)")
    x.add_argument("--asset", default=None, help="USD file whose nominal delay the sequences use (default: the shipped asset)")
    x.add_argument(
        "--write",
        action="store_true",
        help="store k as 'power_proxy' in the estimator's record (the " ".json beside the checkpoint), where the env reads it",
    )
    x.add_argument("--n", type=positive_int("--n"), default=4096)
    x.add_argument("--steps", type=positive_int("--steps"), default=250)
    x.add_argument("--seed", type=int, default=20260718)
    x.add_argument("--json", action="store_true")
    x.set_defaults(func=cmd_proxy)
    return p


def main(argv=None) -> int:
    """``python -m warphop.power.cli ...`` is ``warphop power ...``."""
    argv = list(sys.argv[1:] if argv is None else argv)
    return run_argparse("power", add_power_subcommands, argv[1:] if argv[:1] == ["power"] else argv)


if __name__ == "__main__":
    sys.exit(main())
