"""The ``warphop`` command line (``warphop --help`` lists the subcommands; README.md has examples).

``simulate``, ``bench`` and ``demo`` are defined here; the other subcommands come from the modules
in ``SUBCOMMAND_MODULES``. Each measuring command has ``--json`` for a machine-readable summary on
stdout. Errors in user input (a bad asset, a bad flag value) exit with status 2 and a message
naming the problem.
"""

from __future__ import annotations

import argparse
import json
import math
import sys



def _finite_floats(name, positive: bool = False):
    """argparse type: a finite float (``positive``: > 0); the error names the flag."""
    def conv(s):
        try:
            x = float(s)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name}: {s!r} is not a number") from None
        if not math.isfinite(x):
            raise argparse.ArgumentTypeError(f"{name}: {s!r} must be finite")
        if positive and x <= 0:
            raise argparse.ArgumentTypeError(f"{name}: must be > 0, got {x}")
        return x
    return conv


def _positive_int(name):
    """argparse type: an integer >= 1; the error names the flag."""
    def conv(s):
        try:
            x = int(s)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name}: {s!r} is not an integer") from None
        if x < 1:
            raise argparse.ArgumentTypeError(f"{name}: must be >= 1, got {x}")
        return x
    return conv


def _progress_printer(enabled: bool, label: str):
    if not enabled:
        return None
    state = {"last": -1}

    def cb(k, n):
        pct = int(100 * k / n)
        if pct // 10 != state["last"] // 10 or k == n:
            state["last"] = pct
            print(f"\r{label}: {k}/{n} steps ({pct}%)", end="" if k < n else "\n", file=sys.stderr, flush=True)
    return cb


def summarize(arrays: dict, g: float) -> dict:
    """Per-environment event summary of a trajectory (first environment and means)."""
    from warphop import metrics

    n = arrays["p"].shape[1]
    out = {"num_envs": n, "duration_s": float(arrays["t"][-1]), "envs": []}
    for i in range(min(n, 8)):
        vz = arrays["v"][:, i, 2]
        fz = arrays["foot"][:, i, 2]
        vc = arrays["vz_contact"][:, i] if "vz_contact" in arrays else None  # read at the first contact substep
        td = metrics.touchdown_speeds(vz, fz, accel=-g, vz_contact=vc)
        st = metrics.stance_intervals(arrays["t"], arrays["qs"][:, i], fz)
        ap = metrics.apexes(arrays["t"], arrays["p"][:, i, 2], arrays["contact"][:, i])
        out["envs"].append({
            "touchdown_speeds": [float(x) for x in td],
            "stance_durations": [b - a for a, b in st],
            "apex_heights": [h for _, h in ap],
            "final_z": float(arrays["p"][-1, i, 2]),
            "max_penetration": float(max(0.0, -fz.min())),
        })
    return out


def cmd_simulate(args) -> int:
    import warphop
    from warphop.controllers import parse_controller
    from warphop.rollout import run_rollout
    from warphop.trajectory import save_trajectory

    controller = parse_controller(args.controller)
    if hasattr(controller, "seed"):  # controllers that observe with noise (PID) take the run's seed
        controller.seed = args.seed
    asset = warphop.load_asset(args.asset)
    if args.backend == "fused":
        # a controller may declare its own rate (the PID runs at 200 Hz); the substep length stays
        sim = warphop.Simulator(num_envs=args.num_envs, asset=asset,
                                config=warphop.SimConfig(substeps=args.substeps or 8,
                                                         control_dt=getattr(controller, "control_dt", None)),
                                device=args.device)
        substeps = sim.substeps
    else:
        from warphop.newton_backend import NewtonSimulator

        if getattr(controller, "control_dt", None) is not None:
            raise ValueError(f"--backend newton steps at the asset's control rate; controller {controller.name!r} "
                             f"needs control_dt = {controller.control_dt} s (use --backend fused)")

        kw = {"substeps": args.substeps} if args.substeps else {}
        sim = NewtonSimulator(num_envs=args.num_envs, asset=asset, device=args.device, **kw)
        substeps = sim.substeps
    if args.estimated:  # sensors -> ESKF / PID estimator -> controller -> safety (docs/deployment.md)
        from warphop.estimation import EstimatedController

        controller = EstimatedController(controller, seed=args.seed)
    arrays = run_rollout(sim, controller, args.duration, init_pos=args.init_pos, target=args.target,
                         progress=_progress_printer(not args.json and args.progress, "simulate"))
    if args.estimated:
        arrays.update(controller.history(len(arrays["t"])))  # est_* beside truth (last sample NaN)
    meta = {"asset": args.asset or "assets/usd/hopper.usda",
            "dt": sim.dt, "substeps": substeps, "seed": args.seed, "controller": controller.name,
            "backend": args.backend, "num_envs": args.num_envs, "device": args.device,
            "init_pos": list(args.init_pos), "target": list(args.target), "estimated": bool(args.estimated)}
    if args.out:
        save_trajectory(args.out, arrays, meta)
    summary = summarize(arrays, asset.g)
    summary["meta"] = meta
    if args.estimated:
        summary["estimation"] = controller.summary(arrays)
    if args.out:
        summary["out"] = args.out
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        e = summary["envs"][0]
        td = ", ".join(f"{x:.3f}" for x in e["touchdown_speeds"][:4]) or "none"
        ap = ", ".join(f"{x:.3f}" for x in e["apex_heights"][:4]) or "none"
        print(f"{controller.name} [{args.backend}], {args.duration:g} s, {args.num_envs} env(s)")
        print(f"  env 0: touchdown speeds [m/s] {td}; apexes [m] {ap}; final z {e['final_z']:.3f} m")
        if args.estimated:
            es = summary["estimation"]
            trips = ", ".join(f"env {x['env']} {x['reason']} at {x['trip_time']:.3f} s" for x in es["safety"]
                              if x["tripped"]) or "none"
            print(f"  {es['estimator']} estimate: position {1e3 * es['pos_rms_m']:.2f} mm RMS, attitude "
                  f"{es['att_rms_deg']:.3f} deg RMS; safety trips: {trips}")
        if args.out:
            print(f"  wrote {args.out}")
    return 0


def cmd_bench(args) -> int:
    if args.apg:
        from warphop.rl.bench import bench_apg_window

        r = bench_apg_window(args.num_envs[0] if args.num_envs != [1024, 4096] else 256, threads=args.threads or 0)
        if args.json:
            print(json.dumps(r, indent=2))
        else:
            print(f"APG window ({r['num_envs']} hoppers x {r['horizon']} steps, {r['torch_threads']} threads): "
                  f"forward {1e3 * r['forward_s']:.0f} ms, gradient (forward on the graph + backward) "
                  f"{1e3 * r['gradient_s']:.0f} ms = {r['gradient_over_forward']:.2f}x the forward")
        return 0
    if args.train:
        from warphop.rl.bench import bench_training

        r = bench_training(args.preset, args.iterations, threads=args.threads or 0)
        if args.json:
            print(json.dumps(r, indent=2))
        else:
            print(f"training ({r['preset']}, {r['num_envs']} envs x {r['num_steps_per_env']} steps, "
                  f"{r['torch_threads']} threads): {r['train_samples_per_s']:.0f} samples/s end to end vs "
                  f"{r['bare_actor_critic_samples_per_s']:.0f} bare actor-critic = {100 * r['ratio']:.1f}%")
        return 0

    from warphop.bench import format_bench, run_bench

    res = run_bench(sizes=tuple(args.num_envs), steps=args.steps, substeps=args.substeps,
                    newton=not args.no_newton, newton_steps=args.newton_steps, device=args.device)
    print(json.dumps(res, indent=2) if args.json else format_bench(res))
    return 0


def cmd_demo(args) -> int:
    from warphop.demo import run_demo

    run_demo(args.out_dir)
    return 0


SUBCOMMAND_MODULES: list[str] = [
    # each module defines add_subcommands(subparsers); keep imports inside the handlers so
    # `warphop --help` stays fast
    "warphop.rl.cli",
    "warphop.viewer.cli",
    "warphop.pid.cli",
    "warphop.tuning.cli",
    "warphop.tuning.min_energy_cli",
    "warphop.report",
]


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="warphop", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser("simulate", help="simulate hoppers under a controller and save the trajectory")
    s.add_argument("--controller", default="off",
                   help="off | zero | constant:U | constant:U1,U2,U3,U4 (u in [0, 1]) | scripted[:APEX] | "
                        "pid | pid:GAINS.json (200 Hz) | ppo:PATH | onnx:PATH; default off")
    s.add_argument("--asset", default=None, help="USD file of the robot (default: the shipped assets/usd/hopper.usda)")
    s.add_argument("--init-pos", nargs=3, type=_finite_floats("--init-pos"), default=[0.0, 0.0, 1.0],
                   metavar=("X", "Y", "Z"), help="initial body COM position [m] (default 0 0 1)")
    s.add_argument("--target", nargs=3, type=_finite_floats("--target"), default=[0.0, 0.0, 1.3],
                   metavar=("X", "Y", "Z"), help="commanded (x*, y*, apex z*) [m] (default 0 0 1.3)")
    s.add_argument("--duration", type=_finite_floats("--duration"), default=2.0, help="simulated seconds (default 2)")
    s.add_argument("--num-envs", type=_positive_int("--num-envs"), default=1, help="environments (default 1)")
    s.add_argument("--backend", choices=["fused", "newton"], default="fused", help="fused Warp kernels or Newton")
    s.add_argument("--substeps", type=_positive_int("--substeps"), default=None,
                   help="physics substeps per control step (default: 8 fused, the Newton backend's own default)")
    s.add_argument("--estimated", action="store_true",
                   help="run the controller on estimated state: motion capture + IMU models, ESKF (PID: its own "
                        "estimator), safety supervisor (docs/deployment.md)")
    s.add_argument("--seed", type=int, default=0, help="random seed (noise, randomisation)")
    s.add_argument("--device", default="cpu", help="Warp device: cpu (default) or cuda")
    s.add_argument("--out", default=None, help="write the trajectory .npz here")
    s.add_argument("--json", action="store_true", help="print a JSON summary")
    s.add_argument("--no-progress", dest="progress", action="store_false", help="no progress display")
    s.set_defaults(func=cmd_simulate)

    b = sub.add_parser("bench", help="control steps/s of the fused kernels vs Newton, same USD, same process")
    b.add_argument("--num-envs", nargs="+", type=_positive_int("--num-envs"), default=[1024, 4096])
    b.add_argument("--steps", type=_positive_int("--steps"), default=200, help="timed control steps (fused)")
    b.add_argument("--newton-steps", type=_positive_int("--newton-steps"), default=20, help="timed control steps (Newton)")
    b.add_argument("--substeps", type=_positive_int("--substeps"), default=8)
    b.add_argument("--no-newton", action="store_true", help="skip the Newton comparison")
    b.add_argument("--device", default="cpu")
    b.add_argument("--train", action="store_true",
                   help="instead: PPO training throughput vs the bare actor-critic cost (same networks, same process)")
    b.add_argument("--apg", action="store_true",
                   help="instead: one APG gradient of a 32-step closed-loop window vs its forward (256 hoppers, "
                        "or the first --num-envs)")
    b.add_argument("--preset", default="cpu", choices=["cpu", "paper"], help="with --train: the training preset")
    b.add_argument("--iterations", type=_positive_int("--iterations"), default=5, help="with --train: timed iterations")
    b.add_argument("--threads", type=_positive_int("--threads"), default=None, help="with --train / --apg: torch threads")
    b.add_argument("--json", action="store_true")
    b.set_defaults(func=cmd_bench)

    from warphop.power.cli import add_power_subcommands

    add_power_subcommands(sub)
    import importlib

    for module in SUBCOMMAND_MODULES:  # each defines add_subcommands(subparsers)
        importlib.import_module(module).add_subcommands(sub)

    d = sub.add_parser("demo", help="what `make demo` runs")
    d.add_argument("--out-dir", default="out/demo")
    d.set_defaults(func=cmd_demo)
    return p


def main(argv=None) -> int:
    from warphop.asset import AssetError
    from warphop.controllers import ControllerSpecError
    from warphop.trajectory import TrajectoryError

    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    args.argv = argv  # the command line as given (run records write it down)
    try:
        return args.func(args)
    except (AssetError, ControllerSpecError, TrajectoryError, ValueError) as exc:
        sub = getattr(args, "power_command", None) if args.command == "power" else None
        print(f"warphop {args.command}{' ' + sub if sub else ''}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
