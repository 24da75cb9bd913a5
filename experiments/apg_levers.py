"""Analytic policy gradients from the PID clone: the levers one at a time, on one seed.

    python experiments/apg_levers.py             # 6 arms x 200 windows of 256 hoppers x 32 steps (~20 min, 2 cores)
    python experiments/apg_levers.py --test      # 2 arms x 3 windows of 16 hoppers x 8 steps (seconds)

Not a figure of the paper: a study of ``warphop train --algo apg`` (warphop/rl/apg.py, docs/apg.md)
on this model. Every arm starts from the shipped behaviour clone of the hand-tuned PID
(``assets/policy/pid_clone.pt``) with the same seed, so the arms share their starts, actuation
draws and noise until their actors differ. One lever changes per arm from the base (Adam, lr 1e-4,
SHAC's critic bootstrap, gradient through every motor mode, 50 critic-only windows):

* ``adam_lr1e-5``: a 10x smaller Adam step;
* ``trust``: a trust-region step of 0.005 RMS mean-action change per window instead of Adam;
* ``trust_no_bootstrap``: the same without the critic's value at the window's end;
* ``trust_collective``: the trust step with the action gradient projected on the collective mode;
* ``trust_collective_h64``: the same with 64-step windows;
* ``trust_collective_h128_no_bootstrap``: 128-step windows (longer than a hop), step 0.003, no
  critic in the actor's objective (run with ``--arms`` on its own: it takes ~4x an arm of 32 steps).

Every 25 windows the deterministic actor runs a fixed validation batch (24 hoppers, 1.0-1.5 m,
nominal actuation, 8 s, plant on). Writes apg_levers.json (each arm's history: reward per second by
term, gradient norm, value loss, validation power, apex RMSE and fall fraction, wall time),
apg_levers.csv (the validation rows) and apg_levers.png (validation power, apex RMSE and falls
against windows).
"""

from __future__ import annotations

import pathlib
import sys
import tempfile

import _common as C

NAME = "apg_levers"

BASE = {
    "actor_step": "adam",
    "actor_lr": 1.0e-4,
    "bootstrap": True,
    "gradient_modes": "all",
    "critic_warmup_iterations": 50,
    "horizon": 32,
    "action_step": 0.005,
}
ARMS = {
    "adam_lr1e-4": {},
    "adam_lr1e-5": {"actor_lr": 1.0e-5},
    "trust": {"actor_step": "trust", "action_step": 0.005},
    "trust_no_bootstrap": {"actor_step": "trust", "action_step": 0.005, "bootstrap": False},
    "trust_collective": {"actor_step": "trust", "action_step": 0.005, "gradient_modes": "collective"},
    "trust_collective_h64": {"actor_step": "trust", "action_step": 0.005, "gradient_modes": "collective", "horizon": 64},
    "trust_collective_h128_no_bootstrap": {
        "actor_step": "trust",
        "action_step": 0.003,
        "gradient_modes": "collective",
        "horizon": 128,
        "bootstrap": False,
    },
}
VAL_KEYS = ("val_power_W", "val_apex_rmse_m", "val_failed", "val_reward_per_s")


def run_arm(name: str, test: bool, seed: int, tmp: pathlib.Path, progress) -> dict:
    from warphop.rl.apg import APGConfig, train_apg

    kw = {**BASE, **ARMS[name]}
    if test:
        kw.update(num_envs=16, horizon=8, max_iterations=3, critic_warmup_iterations=1, eval_interval=1, eval_s=0.5)
    else:
        kw.update(max_iterations=200, eval_interval=25)
    cfg = APGConfig(seed=seed, save_interval=10**6, select_best=False, **kw)
    rec = train_apg(cfg, tmp / name, progress=progress)
    return {"arm": name, "config": kw, "history": rec["history"], "wall_s": rec["wall_time_s"]}


def figure(arms: list[dict], path) -> None:
    plt = C.pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(14, 4))
    for a in arms:
        rows = [r for r in a["history"] if "val_power_W" in r]
        it = [r["iteration"] + 1 for r in rows]
        for ax, key in zip(axes, ("val_power_W", "val_apex_rmse_m", "val_failed")):
            ax.plot(it, [r[key] for r in rows], marker=".", label=a["arm"])
    for ax, lab in zip(axes, ("validation cycle power [W] (plant)", "validation apex RMSE [m]", "validation fall fraction")):
        ax.set_xlabel("window (actor update)")
        ax.set_ylabel(lab)
        ax.grid(alpha=0.3)
    axes[1].axhline(0.06, color="k", ls=":", lw=1)
    axes[0].legend(fontsize=7)
    fig.suptitle("APG from the PID clone: one lever at a time (same seed, starts and noise)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    ap = C.parser(NAME, __doc__)
    ap.add_argument("--arms", nargs="+", default=None, choices=sorted(ARMS), help="arms to run (default: all)")
    args = ap.parse_args(argv)
    out = C.setup(args)
    names = args.arms or (["adam_lr1e-4", "trust_collective"] if args.test else list(ARMS)[:6])
    seed = 42 if args.seed == 0 else args.seed
    arms = []
    with tempfile.TemporaryDirectory() as tmp:
        for name in names:
            prog = (lambda m, n=name: C.log(f"[{n}] {m}")) if args.progress else None
            arms.append(run_arm(name, args.test, seed, pathlib.Path(tmp), prog))
    rows = []
    for a in arms:
        for r in a["history"]:
            if "val_power_W" in r:
                rows.append([a["arm"], r["iteration"] + 1, *(float(r[k]) for k in VAL_KEYS), float(r["wall_s"])])
    C.write_csv(out / f"{NAME}.csv", ["arm", "windows", *VAL_KEYS, "wall_s"], rows)
    figure(arms, out / f"{NAME}.png")
    C.write_study(out, NAME, argv, args, {"seed": seed, "base": BASE, "arms": arms})
    return 0


if __name__ == "__main__":
    sys.exit(main())
