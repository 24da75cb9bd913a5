"""Subcommands ``train``, ``play``, ``evaluate`` and ``export-onnx`` (registered in warphop.cli)."""

from __future__ import annotations

import argparse
import json
import pathlib
import time

from warphop.cli import _finite_floats, _positive_int, _progress_printer

__all__ = ["add_subcommands"]


def cmd_train(args) -> int:
    if args.algo == "apg":
        return _train_apg(args)
    from warphop.rl.config import preset
    from warphop.rl.runner import train

    overrides = {k: v for k, v in {"seed": args.seed, "max_iterations": args.iterations, "num_envs": args.num_envs,
                                   "num_steps_per_env": args.steps, "variant": args.variant, "device": args.device,
                                   "torch_threads": args.threads, "curriculum_max": args.curriculum_max,
                                   "action_noise": args.action_noise, "noise_beta": args.noise_beta,
                                   "init_noise_std": args.noise_std, "privileged_critic": args.privileged_critic,
                                   "init_actor": args.init_actor}.items()
                 if v is not None}
    cfg = preset(args.preset, **overrides)
    run_dir = pathlib.Path(args.run_dir or f"runs/{cfg.preset}_{cfg.variant}_seed{cfg.seed}_{time.strftime('%Y%m%d-%H%M%S')}")
    env_overrides = None
    if args.reward_weights:
        from warphop.tuning.reward import load_reward_weights

        env_overrides = load_reward_weights(args.reward_weights)
    record = train(cfg, run_dir, resume=args.resume, quiet=args.quiet, env_overrides=env_overrides)
    record["run_dir"] = str(run_dir)
    if args.evaluate:
        from warphop.rl.evaluate import play

        _, metrics = play(f"ppo:{run_dir / 'policy.pt'}", seed=cfg.seed)
        record["play"] = metrics["envs"][0]
        (run_dir / "training_record.json").write_text(json.dumps(record, indent=2))
    print(json.dumps(record, indent=2) if args.json else f"trained {record['iterations']} iterations in "
          f"{record['wall_time_s']:.0f} s -> {run_dir / 'policy.pt'}")
    return 0


def _train_apg(args) -> int:
    from warphop.rl.apg import APGConfig, train_apg

    for flag, dest in (("--preset", "preset"), ("--steps", "steps"), ("--variant", "variant"),
                       ("--action-noise", "action_noise"), ("--noise-beta", "noise_beta"),
                       ("--privileged-critic", "privileged_critic"), ("--curriculum-max", "curriculum_max"),
                       ("--reward-weights", "reward_weights")):
        if getattr(args, dest) not in (None, "cpu"):
            raise SystemExit(f"warphop train: {flag} is a PPO option; --algo apg does not take it")
    cfg = APGConfig()
    for dest, field in (("seed", "seed"), ("iterations", "max_iterations"), ("num_envs", "num_envs"),
                        ("horizon", "horizon"), ("device", "device"), ("threads", "torch_threads"),
                        ("noise_std", "action_noise_std"), ("actor_step", "actor_step"),
                        ("action_step", "action_step"), ("gradient_modes", "gradient_modes"),
                        ("attitude_gradient", "attitude_gradient"), ("save_interval", "save_interval"),
                        ("bootstrap", "bootstrap"), ("critic_warmup", "critic_warmup_iterations"),
                        ("anchor_weight", "anchor_weight")):
        v = getattr(args, dest, None)
        if v is not None:
            setattr(cfg, field, v)
    if args.init_actor is not None:
        cfg.init_actor = "" if args.init_actor in ("", "none") else args.init_actor
    try:
        cfg.validate()
    except ValueError as exc:
        raise SystemExit(f"warphop train --algo apg: {exc}") from None
    run_dir = pathlib.Path(args.run_dir or f"runs/apg_seed{cfg.seed}_{time.strftime('%Y%m%d-%H%M%S')}")
    record = train_apg(cfg, run_dir, resume=args.resume, progress=None if args.quiet else
                       (lambda m: print(m, flush=True)))
    record["run_dir"] = str(run_dir)
    if args.evaluate:
        from warphop.rl.evaluate import play

        _, metrics = play(f"ppo:{run_dir / 'policy.pt'}", seed=cfg.seed)
        record["play"] = metrics["envs"][0]
        (run_dir / "training_record.json").write_text(json.dumps(record, indent=2, default=float))
    print(json.dumps(record, indent=2, default=float) if args.json else f"trained {record['iterations']} APG "
          f"iterations in {record['wall_time_s']:.0f} s -> {run_dir / 'policy.pt'}")
    return 0


def _write_outputs(args, arrays, metrics, label):
    if args.out:
        from warphop.trajectory import save_trajectory

        meta = arrays.pop("meta", {})
        save_trajectory(args.out, arrays, meta)
    if getattr(args, "plot", None):
        from warphop.rl.plots import plot_heights

        plot_heights(arrays, args.plot, title=label)
    if args.json:
        print(json.dumps(metrics, indent=2, default=float))
    else:
        s = metrics["summary"]
        print(f"{label}: sustained {s['sustained_fraction']:.0%} of {s['num_envs']}, apex {s['apex_mean']:.3f} m, "
              f"apex error {s['apex_error_mean']:.3f} m, cycle power {s.get('cycle_power_mean', float('nan')):.2f} W, "
              f"F_z/mg {s['thrust_ratio_mean']:.3f}")


def cmd_play(args) -> int:
    from warphop.rl.evaluate import play

    prog = _progress_printer(args.progress and not args.json, "play")
    arrays, metrics = play(args.controller, seed=args.seed, duration=args.duration, target=args.target,
                           init_pos=args.init_pos, progress=prog)
    _write_outputs(args, arrays, metrics, f"play {args.controller}")
    return 0


def cmd_evaluate(args) -> int:
    from warphop.rl.evaluate import evaluate

    prog = _progress_printer(args.progress and not args.json, "evaluate")
    arrays, metrics = evaluate(args.controller, heights=args.heights, per_height=args.per_height, seed=args.seed,
                               duration=args.duration, randomize=args.randomize, progress=prog)
    _write_outputs(args, arrays, metrics, f"evaluate {args.controller}")
    return 0


def cmd_export(args) -> int:
    from warphop.rl.export import export_onnx

    out = export_onnx(args.checkpoint, args.out)
    print(f"wrote {out} and {out.with_suffix('.json')}")
    return 0


def cmd_compare(args) -> int:
    from warphop.compare import compare

    prog = _progress_printer(args.progress and not args.json, "compare")
    table = compare(args.controllers, heights=args.heights, per_height=args.per_height, seed=args.seed,
                    duration=args.duration, randomize=args.randomize, out_dir=args.out_dir, progress=prog)
    if args.json:
        print(json.dumps(table, indent=2, default=float))
    else:
        for spec, r in table["controllers"].items():
            print(f"{r['label']:22s} sustained {r['sustained_fraction']:.0%}  cycle power {r['cycle_power_mean']:.2f} W  "
                  f"F_z/mg {r['cycle_thrust_ratio_mean']:.3f}  apex error {r['apex_error_mean']:.3f} m  "
                  f"landing {r['landing_error_mean']:.3f} m  touchdown {r['touchdown_speed_mean']:.2f} m/s")
        limit = table.get("model_limit")
        if limit:
            per = ", ".join(f"{v['cycle_power_W']:.2f} W at {h} m" for h, v in sorted(limit["per_target"].items()))
            print(f"{'model limit':22s} open-loop least-energy hop ({limit['source']}): {per}")
        print(f"wrote {args.out_dir}/compare.json, compare.csv, compare.png")
    return 0


def add_subcommands(sub) -> None:
    t = sub.add_parser("train", help="train the hopping policy: PPO with rsl-rl-lib (presets: paper, cpu, finetune) "
                                     "or analytic policy gradients through the simulator (--algo apg)")
    t.add_argument("--algo", default="ppo", choices=["ppo", "apg"],
                   help="ppo: rsl-rl-lib's PPO on the vectorised env (default); apg: short-horizon analytic policy "
                        "gradients through the differentiable closed loop (SHAC-style, docs/apg.md)")
    t.add_argument("--horizon", type=_positive_int("--horizon"), default=None,
                   help="apg: control steps per differentiable window (default 128)")
    t.add_argument("--actor-step", choices=["adam", "trust"], default=None,
                   help="apg: Adam on the actor, or a trust-region step of fixed RMS action change (default trust)")
    t.add_argument("--action-step", type=_finite_floats("--action-step", positive=True), default=None,
                   help="apg: RMS change of the mean action per trust step (default 0.003)")
    t.add_argument("--gradient-modes", choices=["all", "collective"], default=None,
                   help="apg: let the reward's gradient move every motor mode, or the collective only (default collective)")
    t.add_argument("--attitude-gradient", type=_finite_floats("--attitude-gradient"), default=None,
                   help="apg with --gradient-modes collective: factor left on the roll/pitch/yaw gradient in [0, 1] "
                        "(default 0)")
    t.add_argument("--bootstrap", action=argparse.BooleanOptionalAction, default=None,
                   help="apg: add the target critic's value at the window's end to the actor's objective (default off)")
    t.add_argument("--anchor-weight", type=_finite_floats("--anchor-weight"), default=None,
                   help="apg: weight of the mean squared change of the roll/pitch/yaw outputs from the starting actor "
                        "(default 0)")
    t.add_argument("--critic-warmup", type=int, default=None,
                   help="apg: first windows that fit only the critic, the actor held (default 50)")
    t.add_argument("--save-interval", type=_positive_int("--save-interval"), default=None,
                   help="apg: write model_<it>.pt every this many iterations (default 25)")
    t.add_argument("--preset", default="cpu", choices=["paper", "cpu", "finetune"],
                   help="paper: Table II exactly (4096 envs x 256 steps x 250 it); cpu: behaviour cloning of the PID "
                        "then PPO, sized for two cores (default); finetune: PPO from the shipped PID clone with a "
                        "privileged critic, KL 0.003, 300 iterations, checkpoint chosen by power (docs/ppo.md)")
    t.add_argument("--seed", type=int, default=None, help="seed (default 42)")
    t.add_argument("--iterations", type=_positive_int("--iterations"), default=None, help="override max iterations")
    t.add_argument("--num-envs", type=_positive_int("--num-envs"), default=None, help="override environments")
    t.add_argument("--steps", type=_positive_int("--steps"), default=None, help="override rollout steps per env")
    t.add_argument("--variant", choices=["full", "no_energy", "no_efficiency", "power_proxy"], default=None,
                   help="reward ablation (default full)")
    t.add_argument("--curriculum-max", type=_finite_floats("--curriculum-max"), default=None,
                   help="cap on the curriculum difficulty in [0, 1] (paper 1; the cpu preset 0)")
    t.add_argument("--action-noise", choices=["white", "colored", "modes", "collective"], default=None,
                   help="exploration noise: white (i.i.d., the paper), colored (1/f^beta in time, per motor) or "
                        "modes (colored on the collective, white on roll/pitch/yaw)")
    t.add_argument("--noise-beta", type=_finite_floats("--noise-beta"), default=None,
                   help="spectral exponent of colored noise in [0, 2] (default 1, pink)")
    t.add_argument("--noise-std", type=_finite_floats("--noise-std", positive=True), default=None,
                   help="initial action-noise std (the preset's otherwise)")
    t.add_argument("--privileged-critic", action=argparse.BooleanOptionalAction, default=None,
                   help="the critic also reads the env's privileged group (the actor never does)")
    t.add_argument("--init-actor", default=None,
                   help="start the actor from this checkpoint's actor (e.g. assets/policy/pid_clone.pt); "
                        "replaces behaviour cloning")
    t.add_argument("--device", default=None, help="cpu (default) or cuda")
    t.add_argument("--threads", type=_positive_int("--threads"), default=None, help="torch threads")
    t.add_argument("--run-dir", default=None, help="run folder (default runs/<preset>_<variant>_seed<seed>_<time>)")
    t.add_argument("--resume", default=None, help="checkpoint to resume (optimizer, iteration, normaliser, RNG)")
    t.add_argument("--reward-weights", default=None,
                   help="JSON of reward weights (e.g. assets/reward_weights_tuned.json from warphop reward-tune)")
    t.add_argument("--evaluate", action="store_true", help="run the play protocol on the result and record it")
    t.add_argument("--quiet", action="store_true", help="one progress line instead of rsl-rl's iteration blocks")
    t.add_argument("--json", action="store_true", help="print the run record as JSON")
    t.set_defaults(func=cmd_train)

    def common(p, default_duration):
        p.add_argument("--controller", default="ppo",
                       help="ppo[:PATH] (default: the shipped policy), onnx[:PATH], pid[:GAINS], scripted[:APEX], ...")
        p.add_argument("--seed", type=int, default=0, help="seed of noise and starts")
        p.add_argument("--duration", type=_finite_floats("--duration", positive=True), default=default_duration,
                       help=f"simulated seconds (default {default_duration:g})")
        p.add_argument("--out", default=None, help="write the trajectory .npz here")
        p.add_argument("--plot", default=None, help="write a height plot (PNG) here")
        p.add_argument("--json", action="store_true", help="print the metrics as JSON")
        p.add_argument("--no-progress", dest="progress", action="store_false")

    p = sub.add_parser("play", help="the paper's play protocol: target (0,0,1.3), start (0,0,1.0), delay 3, tau 0.125")
    common(p, 15.0)
    p.add_argument("--target", nargs=3, type=_finite_floats("--target"), default=[0.0, 0.0, 1.3], metavar=("X", "Y", "Z"))
    p.add_argument("--init-pos", nargs=3, type=_finite_floats("--init-pos"), default=[0.0, 0.0, 1.0],
                   metavar=("X", "Y", "Z"))
    p.set_defaults(func=cmd_play)

    e = sub.add_parser("evaluate", help="sustained hopping, apex error per height, power, landing (warphop.metrics)")
    common(e, 15.0)
    e.add_argument("--heights", nargs="+", type=_finite_floats("--heights", positive=True),
                   default=[1.0, 1.1, 1.2, 1.3, 1.4, 1.5], help="commanded apex heights [m]")
    e.add_argument("--per-height", type=_positive_int("--per-height"), default=4, help="seeded starts per height")
    e.add_argument("--randomize", action="store_true", help="training's delay / tau / effectiveness randomisation")
    e.set_defaults(func=cmd_evaluate)

    c = sub.add_parser("compare", help="PPO vs hand-tuned vs gradient-tuned PID on identical seeded starts")
    c.add_argument("--controllers", nargs="+", default=None,
                   help="controller specs (default: ppo, pid, pid:assets/pid_tuned.json where present)")
    c.add_argument("--heights", nargs="+", type=_finite_floats("--heights", positive=True),
                   default=[1.0, 1.2, 1.3, 1.4, 1.5])
    c.add_argument("--per-height", type=_positive_int("--per-height"), default=4)
    c.add_argument("--seed", type=int, default=0)
    c.add_argument("--duration", type=_finite_floats("--duration", positive=True), default=15.0)
    c.add_argument("--randomize", action="store_true", help="training's actuation randomisation (paired draws)")
    c.add_argument("--out-dir", default="out/compare")
    c.add_argument("--json", action="store_true")
    c.add_argument("--no-progress", dest="progress", action="store_false")
    c.set_defaults(func=cmd_compare)

    x = sub.add_parser("export-onnx", help="write the actor as ONNX plus a JSON sidecar")
    x.add_argument("checkpoint", nargs="?", default=None, help="checkpoint (default: the shipped policy)")
    x.add_argument("--out", default=None, help="ONNX path (default: next to the checkpoint, .onnx)")
    x.set_defaults(func=_export_defaults)


def _export_defaults(args) -> int:
    from warphop.rl.policy import default_policy_path

    args.checkpoint = args.checkpoint or str(default_policy_path())
    args.out = args.out or str(pathlib.Path(args.checkpoint).with_suffix(".onnx"))
    return cmd_export(args)

