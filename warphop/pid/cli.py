"""``warphop pid-tune``: gradient-based tuning of the PID gains (docs/pid.md).

``add_subcommands(subparsers)`` is called by :mod:`warphop.cli` (SUBCOMMAND_MODULES); imports of
the tuner stay inside the handler so ``warphop --help`` stays fast.
"""

from __future__ import annotations


def cmd_pid_tune(args) -> int:
    from warphop.pid.tune import run_cli

    return run_cli(args)


def add_subcommands(sub) -> None:
    from warphop.cli import _finite_floats, _positive_int

    p = sub.add_parser(
        "pid-tune",
        help="tune the PID gains with Adam through differentiable closed-loop rollouts",
        description="Adam on the PID gains over a batch of randomised starts and targets; the loss is plant "
                    "electrical energy per hop + apex-height error + landing error + a failure penalty, "
                    "computed on relaxed (smooth) rollouts on wp.Tape. Writes the tuned gains "
                    "(--controller pid:FILE loads them), the loss curve (PNG, CSV, JSON) and an evaluation "
                    "of hand-tuned vs tuned gains on the exact controller over held-out seeds.")
    p.add_argument("--iters", type=_positive_int("--iters"), default=None, help="Adam iterations (default 100)")
    p.add_argument("--num-envs", type=_positive_int("--num-envs"), default=None,
                   help="rollouts per gradient (default 256)")
    p.add_argument("--horizon", type=_finite_floats("--horizon", positive=True), default=None,
                   help="seconds per training rollout (default 3)")
    p.add_argument("--lr", type=_finite_floats("--lr", positive=True), default=None,
                   help="Adam step on the normalised gains (default 0.03)")
    p.add_argument("--seed", type=int, default=None, help="training seed (evaluation seeds differ)")
    p.add_argument("--seeds", type=int, nargs="+", default=None,
                   help="tune once per training seed and keep the run whose selected gains use the least energy "
                        "per hop on the validation batch (one run's outcome depends on its seed, docs/pid.md)")
    for flag, what in (("--w-energy", "per joule of plant energy per hop (default 1)"),
                       ("--w-apex", "per m^2 of mean squared apex error (default 400)"),
                       ("--w-landing", "per m^2 of mean squared landing error (default 20)"),
                       ("--w-failure", "per failed rollout (default 20)")):
        p.add_argument(flag, type=_finite_floats(flag), default=None, help="loss weight " + what)
    p.add_argument("--init", default=None, help="start from this gains file (default: the paper's gains)")
    p.add_argument("--fixed-batch", action="store_true",
                   help="one fixed batch of starts and targets for every iteration (default: a new batch each)")
    p.add_argument("--out-dir", default="out/pid_tune", help="where the loss curve, gains and report go")
    p.add_argument("--gains-out", default=None, help="tuned gains file (default OUT_DIR/pid_tuned.json)")
    p.add_argument("--eval-envs", type=_positive_int("--eval-envs"), default=None,
                   help="held-out rollouts per controller in the evaluation (default 128)")
    p.add_argument("--eval-duration", type=_finite_floats("--eval-duration", positive=True), default=None,
                   help="seconds per evaluation rollout (default 10)")
    p.add_argument("--select-every", type=int, default=None,
                   help="candidate gains every N iterations, chosen on a validation batch: least energy per hop "
                        "at apex error and failure rate no worse than the initial gains (default 1; 0: final gains)")
    p.add_argument("--val-envs", type=_positive_int("--val-envs"), default=None,
                   help="validation rollouts for the selection (default 64)")
    p.add_argument("--no-eval", action="store_true", help="skip the hand vs tuned evaluation")
    p.add_argument("--bench", action="store_true",
                   help="only time one forward rollout and one gradient (batch --num-envs, --horizon) and exit")
    p.add_argument("--bench-repeats", type=_positive_int("--bench-repeats"), default=3)
    p.add_argument("--device", default="cpu", help="Warp device: cpu (default) or cuda")
    p.add_argument("--json", action="store_true", help="print a JSON summary on stdout")
    p.add_argument("--no-progress", dest="progress", action="store_false", help="no progress display")
    p.set_defaults(func=cmd_pid_tune)
