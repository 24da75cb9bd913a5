"""Does one PPO update improve the policy it starts from? Each update measured on common random numbers.

    python experiments/ppo_update_check.py              # 20 updates from the PID clone, seed 42 (about 10 min)
    python experiments/ppo_update_check.py --test       # 2 updates on 16 envs (seconds)

Not a figure of the paper: a check of the learner behind docs/ppo.md ("Levers, one at a time").
PPO (the ``finetune`` preset: the PID clone, privileged critic, KL 0.003) first trains its critic
alone for ``--warmup`` iterations. Then, for each of ``--updates`` iterations, the stochastic policy
before and after the update is scored on the same evaluation batch: the same resets (env seed),
the same observation noise and the same action-noise draws (a fixed torch generator), so the
difference of the two scores is the update's effect, not sampling noise. The score is the
reward per second alive over ``--eval-envs`` environments for ``--eval-s`` seconds, summed by term.
If PPO's update direction were right on average, the mean difference would be positive.

Writes ppo_update_check.json (per update: the score before and after, by term) and
ppo_update_check.png. ``--gamma`` and ``--lam`` override the preset's discount and GAE lambda.
"""

from __future__ import annotations

import contextlib
import io
import pathlib
import sys

import _common as C

NAME = "ppo_update_check"


def score(actor, std: float, env_seed: int, num_envs: int, steps: int, noise_seed: int) -> dict:
    """Reward per second alive (total and by term) of ``actor`` + N(0, std^2) action noise over
    ``steps`` control steps (``warphop.rl.evaluate.fixed_set_reward``)."""
    from warphop.rl.evaluate import fixed_set_reward

    return fixed_set_reward(actor, env_seed, num_envs, std=std, noise_seed=noise_seed, steps=steps)


def main(argv=None) -> int:
    ap = C.parser(NAME, __doc__)
    ap.add_argument("--updates", type=int, default=20, help="PPO updates measured (default 20)")
    ap.add_argument("--warmup", type=int, default=10, help="critic-only iterations first (default 10)")
    ap.add_argument("--eval-envs", type=int, default=512, help="evaluation environments (default 512)")
    ap.add_argument("--eval-s", type=float, default=3.0, help="evaluation length [s] (default 3)")
    ap.add_argument("--train-seed", type=int, default=42, help="training seed (default 42)")
    ap.add_argument("--gamma", type=float, default=None, help="discount (default: the preset's, 0.99)")
    ap.add_argument("--lam", type=float, default=None, help="GAE lambda (default: the preset's, 0.95)")
    args = ap.parse_args(argv)
    import copy

    import torch

    from warphop.env import HopperEnv
    from warphop.rl.config import preset
    from warphop.rl.runner import HopperRunner, init_actor_from, make_env_config

    torch.set_num_threads(args.threads)
    out = pathlib.Path(args.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    over = dict(seed=args.train_seed, select_best=False, critic_warmup_iterations=args.warmup)
    over.update({k: v for k, v in (("gamma", args.gamma), ("lam", args.lam)) if v is not None})
    if args.test:
        over.update(num_envs=16, num_steps_per_env=8)
        args.updates, args.warmup, args.eval_envs, args.eval_s = 2, 1, 16, 0.3
        over["critic_warmup_iterations"] = 1
    cfg = preset("finetune", **over)
    torch.manual_seed(cfg.seed)
    env = HopperEnv(make_env_config(cfg))
    with contextlib.redirect_stdout(io.StringIO()):
        runner = HopperRunner(env, cfg, None)
    init_actor_from(runner.alg.get_policy(), cfg.init_actor)
    with contextlib.redirect_stdout(io.StringIO()):
        runner.learn(args.warmup)
    steps = int(round(args.eval_s / env.dt))
    rows = []
    for k in range(args.updates):
        actor = runner.alg.get_policy()
        std = float(actor.distribution.std_param.detach().mean())
        before_actor = copy.deepcopy(actor).eval()
        with contextlib.redirect_stdout(io.StringIO()):
            runner.learn(1)
        after_actor = copy.deepcopy(runner.alg.get_policy()).eval()
        # the same resets, observation noise and action-noise draws for both
        seed_k = 10_000 + k
        b = score(before_actor, std, seed_k, args.eval_envs, steps, seed_k)
        a = score(after_actor, std, seed_k, args.eval_envs, steps, seed_k)
        rows.append({"update": k, "before": b, "after": a, "delta": a["reward_per_s"] - b["reward_per_s"], "noise_std": std})
        C.log(f"update {k}: {b['reward_per_s']:+.2f} -> {a['reward_per_s']:+.2f} per s " f"(delta {rows[-1]['delta']:+.3f})")
    import numpy as np

    d = np.array([r["delta"] for r in rows])
    summary = {
        "mean_delta": float(d.mean()),
        "std_delta": float(d.std(ddof=1)) if len(d) > 1 else float("nan"),
        "positive_fraction": float((d > 0).mean()),
        "updates": len(d),
    }
    terms = list(rows[0]["before"]["terms"])
    summary["mean_delta_by_term"] = {
        t: float(np.mean([r["after"]["terms"][t] - r["before"]["terms"][t] for r in rows])) for t in terms
    }
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(12, 4))
    ax[0].bar(range(len(d)), d, color=["C2" if x > 0 else "C3" for x in d])
    ax[0].axhline(0, color="k", lw=0.8)
    ax[0].set_xlabel("PPO update after the critic warm-up")
    ax[0].set_ylabel("score after - before [reward per s]")
    ax[0].set_title(f"one update on common random numbers: mean {d.mean():+.3f}/s")
    md = summary["mean_delta_by_term"]
    ax[1].barh(list(md), list(md.values()))
    ax[1].axvline(0, color="k", lw=0.8)
    ax[1].set_title("mean change by term [per s]")
    fig.tight_layout()
    fig.savefig(out / f"{NAME}.png", dpi=110)
    plt.close(fig)
    C.write_study(
        out,
        NAME,
        argv,
        args,
        {
            "preset": "finetune",
            "gamma": cfg.gamma,
            "lam": cfg.lam,
            "train_seed": cfg.seed,
            "eval_envs": args.eval_envs,
            "eval_s": args.eval_s,
            "summary": summary,
            "rows": rows,
        },
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
