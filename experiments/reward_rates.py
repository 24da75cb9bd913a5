"""Reward per second by term of fixed controllers in the training env: does the paper's reward prefer
the energy-efficient hop?

    python experiments/reward_rates.py             # 256 envs x 5 s per controller, seed 3 (about a minute)
    python experiments/reward_rates.py --test      # 16 envs x 0.5 s (seconds)

Not a figure of the paper: a check of its reward (eq. 20-21, Table III, §II-F to §II-I) on this
model. Each controller acts in ``HopperEnv`` (the PPO env: the training reset distribution at
curriculum difficulty 0, the actuation randomisation of §II-L, estimated power) without extra
noise; the PIDs act from simulator truth. The reward of every step is summed by term over the
environments that have not fallen, divided by their time alive. Controllers: the hand-tuned PID,
the gradient-tuned PID (``assets/pid_tuned.json``), two PIDs whose pulse is timed for efficiency
(the pulse starts at touchdown, ``rebound_vz = -3``; a lower aerial command; one also holds
u = 0.5 in stance before the pulse), and the behaviour clone of the hand-tuned PID
(``assets/policy/pid_clone.pt``) and the shipped policy.

Writes reward_rates.json (per controller: reward per second by term, P_hat, alive fraction) and
reward_rates.png (stacked per-term rates).
"""

from __future__ import annotations

import json
import pathlib
import sys
import tempfile

import _common as C

NAME = "reward_rates"

EFFICIENT_TIMING = {"pulse_u": 0.9, "aerial_u": 0.05, "rebound_vz": -3.0}
"""PID gains whose pulse starts at touchdown (the rest: the hand-tuned values)."""


def reward_rate(spec: str, num_envs: int, steps: int, seed: int) -> dict:
    """Reward per second by term of controller ``spec`` on ``num_envs`` training resets of env seed
    ``seed`` (``warphop.rl.evaluate.fixed_set_reward``)."""
    from warphop.controllers import parse_controller
    from warphop.rl.evaluate import fixed_set_reward

    if spec.startswith("ppo:"):
        from warphop.rl.policy import load_actor_model

        actor, _ = load_actor_model(spec.split(":", 1)[1])
    else:
        actor = parse_controller(spec)
    return {"controller": spec, **fixed_set_reward(actor, seed, num_envs, steps=steps)}


def figure(rows: list[dict], path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    names = list(rows[0]["terms"])
    labels = [r["label"] for r in rows]
    fig, ax = plt.subplots(figsize=(11, 5))
    pos, neg = np.zeros(len(rows)), np.zeros(len(rows))
    cmap = plt.get_cmap("tab20")
    for k, name in enumerate(names):
        v = np.array([r["terms"][name] for r in rows])
        base = np.where(v >= 0, pos, neg)
        ax.bar(labels, v, bottom=base, color=cmap(k % 20), label=name)
        pos += np.where(v >= 0, v, 0)
        neg += np.where(v < 0, v, 0)
    ax.plot(labels, [r["reward_per_s"] for r in rows], "k*", ms=12, label="total")
    for i, r in enumerate(rows):
        ax.annotate(f"{r['reward_per_s']:+.1f}/s\n{r['power_hat_W']:.1f} W", (i, pos[i] + 0.5), ha="center", fontsize=8)
    ax.set_ylabel("reward per second alive")
    ax.set_title("The paper's reward by term, per controller (training resets, difficulty 0)")
    ax.legend(fontsize=7, ncol=2, bbox_to_anchor=(1.01, 1), loc="upper left")
    plt.setp(ax.get_xticklabels(), rotation=15, fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    ap = C.parser(NAME, __doc__)
    args = ap.parse_args(argv)
    import torch

    torch.set_num_threads(args.threads)
    out = pathlib.Path(args.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    num_envs, steps, seed = (16, 50, args.seed) if args.test else (256, 500, 3 if args.seed == 0 else args.seed)
    with tempfile.TemporaryDirectory() as tmp:
        timing = pathlib.Path(tmp) / "timing.json"
        timing.write_text(json.dumps({"format": "warphop-pid-gains", "version": 1, "gains": EFFICIENT_TIMING}))
        stance = pathlib.Path(tmp) / "timing_stance.json"
        stance.write_text(
            json.dumps({"format": "warphop-pid-gains", "version": 1, "gains": {**EFFICIENT_TIMING, "stance_u": 0.5}})
        )
        specs = [
            ("PID (hand-tuned)", "pid", None),
            ("PID (pulse at touchdown)", f"pid:{timing}", EFFICIENT_TIMING),
            ("PID (touchdown, stance 0.5)", f"pid:{stance}", {**EFFICIENT_TIMING, "stance_u": 0.5}),
            ("PID clone", "ppo:assets/policy/pid_clone.pt", None),
            ("shipped PPO", f"ppo:{args.policy}", None),
        ]
        if pathlib.Path(args.pid_tuned).is_file():
            specs.insert(1, ("PID (gradient-tuned)", f"pid:{args.pid_tuned}", None))
        rows = []
        for label, spec, gains in specs:
            r = reward_rate(spec, num_envs, steps, seed)
            r["label"] = label
            if gains is not None:  # the gains file was temporary: record its content instead
                r["controller"], r["gains"] = "pid", gains
            rows.append(r)
            C.log(f"{label:30s} {r['reward_per_s']:+7.2f}/s  P_hat {r['power_hat_W']:.2f} W  alive " f"{r['alive_fraction']:.0%}")
    figure(rows, out / f"{NAME}.png")
    C.write_study(out, NAME, argv, args, {"num_envs": num_envs, "duration_s": steps / 100, "seed": seed, "rows": rows})
    return 0


if __name__ == "__main__":
    sys.exit(main())
