"""``warphop min-energy-hop``: the least plant energy per hop of a periodic vertical hop
(docs/min_energy.md).

``add_subcommands(subparsers)`` registers the argparse parser (:data:`warphop.cli.COMMANDS`). The optimiser
is imported inside the handler, so ``warphop --help`` stays fast.
"""

from __future__ import annotations

import json
import shlex
import sys

from warphop._cli_common import finite_float, positive_int

__all__ = ["add_subcommands", "cmd_min_energy_hop"]


def cmd_min_energy_hop(args) -> int:
    import torch

    from warphop.asset import load_asset
    from warphop.tuning.min_energy import MinEnergyConfig, run_min_energy, write_outputs

    over = {k: v for k, v in {
        "height": args.height, "heights": tuple(args.heights) if args.heights else None, "hops": args.hops,
        "lead_in": args.lead_in, "iters": args.iters, "starts": args.starts, "lr": args.lr,
        "lr_final": args.lr_final, "rho": args.rho,
        "al_every": args.al_every, "apex_tol": args.apex_tol, "periodic_tol": args.periodic_tol,
        "margin_s": args.margin, "ref_trigger_z": args.ref_trigger_z, "ref_u": args.ref_u,
        "log_every": args.log_every, "seed": args.seed, "device": args.device, "asset": args.asset}.items()
        if v is not None}
    cfg = MinEnergyConfig(**over)
    cfg.validate(load_asset(cfg.asset).foot_offset)  # before any work or file: bad input names its flag
    torch.set_num_threads(1)  # the optimiser's torch work is a few small tensors per iteration
    progress = (lambda s: print(s, file=sys.stderr, flush=True)) if args.progress and not args.json else None
    summary = run_min_energy(cfg, progress=progress)
    argv = getattr(args, "argv", None)
    command = "warphop " + " ".join(shlex.quote(a) for a in argv) if argv else None
    if args.out_dir:
        summary["written"] = write_outputs(summary, args.out_dir, command)
    if args.json:
        slim = dict(summary, results=[{k: v for k, v in r.items() if k != "history"} for r in summary["results"]])
        print(json.dumps(slim, indent=1, default=float))
    else:
        for r in summary["results"]:
            ref = r["reference_pulse"]
            nan = float("nan")
            print(f"z* {r['target_m']:.2f} m: {r.get('energy_per_hop_J', nan):.3f} J/hop, "
                  f"cycle power {r.get('cycle_power_W', nan):.3f} W, "
                  f"max |apex error| {100 * r.get('apex_error_max_m', nan):.2f} cm, "
                  f"period {r.get('hop_period_s', nan):.3f} s, F_z/(m g) {r.get('thrust_ratio_mean', nan):.3f}, "
                  f"{'feasible' if r['feasible'] else 'NOT feasible'}; reference pulse "
                  f"{ref.get('energy_per_hop_J', nan):.3f} J/hop, {ref.get('cycle_power_W', nan):.3f} W")
        m = summary["minimum"]
        if m and len(summary["results"]) > 1:
            print(f"minimum: {m['energy_per_hop_J']:.3f} J/hop at {m['at_height_m']:.2f} m; "
                  f"{m['cycle_power_W']:.3f} W at {m['cycle_power_at_height_m']:.2f} m")
        for p in summary.get("written", []):
            print(f"wrote {p}")
    return 0


def add_subcommands(sub) -> None:
    p = sub.add_parser(
        "min-energy-hop",
        help="least plant energy per hop of a periodic vertical hop (open-loop command optimised through wp.Tape)",
        description="Optimise an open-loop collective motor-command sequence (one value per control step, all four "
                    "motors equal) over lead-in + measured hop cycles from rest at the commanded apex, with Adam "
                    "through the differentiable simulator and electrical plant. Every apex must be at the "
                    "commanded height and the motor state must repeat (augmented Lagrangian). The "
                    "actuation is the play protocol's nominal one, with no noise. The best feasible sequence "
                    "is re-run forward and measured: plant energy per hop, cycle-averaged plant power, "
                    "apexes, period, F_z/(m g).")
    p.add_argument("--height", type=finite_float("--height"), default=None,
                   help="commanded apex z* [m] (default 1.2)")
    p.add_argument("--heights", type=finite_float("--heights"), nargs="+", default=None,
                   help="several commanded apexes, each optimised; the minimum over them is reported")
    p.add_argument("--hops", type=positive_int("--hops"), default=None, help="measured hop cycles (default 2)")
    p.add_argument("--lead-in", type=int, default=None, help="hop cycles before the measured window (default 1)")
    p.add_argument("--iterations", "--iters", dest="iters", type=positive_int("--iters"), default=None,
                   help="Adam iterations (default 1000)")
    p.add_argument("--starts", type=positive_int("--starts"), default=None,
                   help="starting sequences; start 0 is the reference pulse (default 8)")
    p.add_argument("--lr", type=finite_float("--lr", positive=True), default=None,
                   help="initial Adam step on the command logits (default 0.1)")
    p.add_argument("--lr-final", type=finite_float("--lr-final", positive=True), default=None,
                   help="the step decays along a cosine to LR * this at the last iteration (default 0.1)")
    p.add_argument("--rho", type=finite_float("--rho", positive=True), default=None,
                   help="augmented-Lagrangian penalty [J per squared residual] (default 2000)")
    p.add_argument("--al-every", type=int, default=None, help="multiplier update period (default 25; 0: none)")
    p.add_argument("--apex-tol", type=finite_float("--apex-tol", positive=True), default=None,
                   help="feasible: every apex within this of z* [m] (default 0.01)")
    p.add_argument("--periodic-tol", type=finite_float("--periodic-tol", positive=True), default=None,
                   help="feasible: motor-state periodicity residuals at most this (default 0.02)")
    p.add_argument("--margin", type=finite_float("--margin", positive=True), default=None,
                   help="horizon beyond the starts' last needed apex [s] (default 0.3)")
    p.add_argument("--ref-trigger-z", type=finite_float("--ref-trigger-z"), default=None,
                   help="reference pulse trigger height in descent [m] (default 0.35)")
    p.add_argument("--ref-u", type=finite_float("--ref-u"), default=None,
                   help="reference pulse amplitude (default 0.9)")
    p.add_argument("--log-every", type=positive_int("--log-every"), default=None,
                   help="progress line every N iterations (default 25)")
    p.add_argument("--seed", type=int, default=None, help="seed of the random starts (default 0)")
    p.add_argument("--asset", default=None, help="USD file of the robot (default: the shipped asset)")
    p.add_argument("--device", default=None, help="Warp device (default cpu)")
    p.add_argument("--out-dir", default=None,
                   help="write min_energy.json, min_energy_history.csv and one PNG per height here")
    p.add_argument("--json", action="store_true", help="print the result as JSON on stdout")
    p.add_argument("--no-progress", dest="progress", action="store_false", help="no progress lines")
    p.set_defaults(func=cmd_min_energy_hop)
