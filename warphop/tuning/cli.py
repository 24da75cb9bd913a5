"""``warphop reward-tune``: meta-gradient tuning of the reward weights (docs/reward_tuning.md).

``add_subcommands(subparsers)`` is called by :mod:`warphop.cli` (SUBCOMMAND_MODULES); the tuner is
imported inside the handler so ``warphop --help`` stays fast.
"""

from __future__ import annotations

import json
import pathlib
import shlex
import shutil
import sys

__all__ = ["add_subcommands", "cmd_reward_tune"]


def cmd_reward_tune(args) -> int:
    from warphop.tuning.reward import (TUNABLE, RewardTuneConfig, RewardWeightsError, compare_ppo,
                                       load_reward_weights, tune)

    # the command line that made the outputs, recorded in them (None when called in-process, e.g. tests)
    command = "warphop " + " ".join(shlex.quote(a) for a in sys.argv[1:]) if "reward-tune" in sys.argv else None
    try:
        init = load_reward_weights(args.init) if args.init else None
        eval_weights = load_reward_weights(args.eval_weights) if args.eval_weights else None
    except RewardWeightsError as exc:
        print(f"warphop reward-tune: {exc}", file=sys.stderr)
        return 2
    params = tuple(args.params) if args.params else (TUNABLE if args.tune_sigmas else RewardTuneConfig.params)
    over = {k: v for k, v in {
        "policy": args.policy, "params": params, "init": init, "iterations": args.iters, "num_envs": args.num_envs,
        "burn_in_s": args.burn_in, "burn_in_spread_s": args.spread, "horizon_s": args.horizon,
        "inner_step": args.inner_step, "meta_lr": args.meta_lr, "max_ratio": args.max_ratio, "seed": args.seed,
        "device": args.device, "torch_threads": args.threads, "select": args.select}.items() if v is not None}
    if args.no_carry:
        over["carry_policy"] = False
    if args.no_validation:
        over["validation"] = False
    summary: dict = {}
    if eval_weights is None:
        cfg = RewardTuneConfig(**over)
        try:
            cfg.validate()
        except ValueError as exc:
            print(f"warphop reward-tune: {exc}", file=sys.stderr)
            return 2
        from warphop.rl.checkpoint import CheckpointError

        try:
            res = tune(cfg, args.out_dir, progress=args.progress and not args.json, command=command)
        except CheckpointError as exc:
            print(f"warphop reward-tune: --policy: {exc}", file=sys.stderr)
            return 2
        tuned = {k: res["tuned"][k] for k in cfg.params}
        if args.weights_out:  # the same file, provenance included
            pathlib.Path(args.weights_out).parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(pathlib.Path(args.out_dir) / "reward_weights_tuned.json", args.weights_out)
        summary = {"out_dir": args.out_dir, "tuned": tuned, "initial": {k: res["initial"][k] for k in cfg.params},
                   "wall_s": res["wall_s"], "iterations": len(res["iterations"]),
                   "objective_first": _val(res["iterations"][0]), "objective_last": _val(res["iterations"][-1])}
        eval_weights = tuned if args.compare else None
    if eval_weights is not None:
        cmp = compare_ppo(eval_weights, args.out_dir, seeds=args.eval_seeds, iterations=args.eval_iterations,
                          eval_per_height=args.eval_per_height, eval_duration=args.eval_duration,
                          train_overrides={"torch_threads": args.threads} if args.threads else None,
                          progress=args.progress and not args.json, eval_checkpoints=args.eval_checkpoints)
        summary["comparison"] = cmp["mean"]
        summary["comparison_runs"] = [{k: r[k] for k in ("arm", "seed", "sustained_fraction", "apex_error_mean",
                                                         "cycle_power_mean")} for r in cmp["runs"]]
    if args.json:
        print(json.dumps(summary, indent=2, default=float))
    else:
        if "tuned" in summary:
            pairs = ", ".join(f"{k} {summary['initial'][k]:g} -> {v:.4g}" for k, v in summary["tuned"].items())
            print(f"tuned: {pairs}  ({args.out_dir}/reward_weights_tuned.json)")
        for arm, m in summary.get("comparison", {}).items():
            print(f"PPO {arm}: sustained {m['sustained_fraction']:.0%}, apex error {m['apex_error_mean']:.3f} m, "
                  f"cycle power {m['cycle_power_mean']:.2f} W")
    return 0


def _val(rec):
    v = rec.get("validation")
    return v["objective"] if v else rec.get("O_outer")


def add_subcommands(sub) -> None:
    from warphop.cli import _finite_floats, _positive_int

    p = sub.add_parser(
        "reward-tune",
        help="tune the Energy-Manifold and Efficiency weights by meta-gradients through differentiable rollouts",
        description="Meta-gradient tuning of w_E, w_A, lambda_P, lambda_air, lambda_hov (and optionally the sigmas): "
                    "an analytic-policy-gradient look-ahead step of the warm-start policy on the weighted reward, "
                    "then the gradient of the true objective (plant energy per hop + apex error + failure) after "
                    "that step, all through the differentiable simulator (docs/reward_tuning.md). Writes the "
                    "weight trajectory and objective (JSON, CSV, PNG) and the tuned weights (JSON) to --out-dir; "
                    "--compare then trains PPO with paper and tuned weights on the same seeds and evaluates both.")
    p.add_argument("--policy", default=None, help="warm-start PPO checkpoint (default assets/policy/ppo_hopper.pt)")
    p.add_argument("--iters", type=_positive_int("--iters"), default=None, help="meta iterations (default 30)")
    p.add_argument("--num-envs", type=_positive_int("--num-envs"), default=None,
                   help="hoppers per rollout (default 128)")
    p.add_argument("--horizon", type=_finite_floats("--horizon", positive=True), default=None,
                   help="differentiable window [s] (default 0.5)")
    p.add_argument("--burn-in", type=_finite_floats("--burn-in"), default=None,
                   help="graph-free lead-in before each window [s] (default 1)")
    p.add_argument("--spread", type=_finite_floats("--spread"), default=None,
                   help="staggered drops over this many seconds (default 1)")
    p.add_argument("--inner-step", type=_finite_floats("--inner-step", positive=True), default=None,
                   help="look-ahead step as RMS action change (default 0.01)")
    p.add_argument("--meta-lr", type=_finite_floats("--meta-lr", positive=True), default=None,
                   help="Adam step on the log weights (default 0.05)")
    p.add_argument("--max-ratio", type=_finite_floats("--max-ratio", positive=True), default=None,
                   help="keep each value within initial /x .. *x (default 4)")
    p.add_argument("--params", nargs="+", default=None, metavar="NAME",
                   help="parameters to tune (default w_E w_A lambda_P lambda_air lambda_hov)")
    p.add_argument("--tune-sigmas", action="store_true", help="also tune sigma_E, sigma_z, sigma_v")
    p.add_argument("--init", default=None, help="start from this weights file (default: the paper's values)")
    p.add_argument("--no-carry", action="store_true",
                   help="re-evaluate every iteration at the warm start instead of keeping the look-ahead policy")
    p.add_argument("--no-validation", action="store_true", help="skip the fixed-batch objective per iteration")
    p.add_argument("--select", choices=("best", "last"), default=None,
                   help="weights to keep: best validation objective (default) or the last iterate")
    p.add_argument("--seed", type=int, default=None, help="seed of starts, randomisation and noise")
    p.add_argument("--out-dir", default="out/reward_tune", help="where the history, plot and weights go")
    p.add_argument("--weights-out", default=None, help="also write the tuned weights here (e.g. assets/...)")
    p.add_argument("--compare", action="store_true",
                   help="after tuning, train PPO (cpu preset) with paper and tuned weights and evaluate both")
    p.add_argument("--eval-weights", default=None, metavar="FILE",
                   help="skip tuning: compare PPO with the weights of FILE against the paper's")
    p.add_argument("--eval-seeds", type=int, nargs="+", default=[42], help="training seeds of the comparison")
    p.add_argument("--eval-iterations", type=_positive_int("--eval-iterations"), default=20,
                   help="PPO iterations per comparison run (cpu preset: BC warm start from the PID first)")
    p.add_argument("--eval-per-height", type=_positive_int("--eval-per-height"), default=2,
                   help="evaluation starts per commanded height (1.0..1.5 m)")
    p.add_argument("--eval-duration", type=_finite_floats("--eval-duration", positive=True), default=15.0,
                   help="seconds per evaluation rollout")
    p.add_argument("--eval-checkpoints", action="store_true",
                   help="also evaluate every saved checkpoint of the comparison runs (training curves)")
    p.add_argument("--threads", type=_positive_int("--threads"), default=None, help="torch threads")
    p.add_argument("--device", default=None, help="Warp / torch device (default cpu)")
    p.add_argument("--json", action="store_true", help="print a JSON summary on stdout")
    p.add_argument("--no-progress", dest="progress", action="store_false", help="no progress display")
    p.set_defaults(func=cmd_reward_tune)
