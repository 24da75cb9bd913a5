"""PPO levers, one at a time: which change makes PPO improve on the PID clone it starts from.

    python experiments/ppo_levers.py                       # every arm, seed 42 (about 4 min per arm on 2 cores)
    python experiments/ppo_levers.py --arms white colored  # a subset
    python experiments/ppo_levers.py --seeds 42 43         # more seeds
    python experiments/ppo_levers.py --test                # 2 arms, 2 iterations on 16 envs (seconds)
    python experiments/ppo_levers.py --threads 2           # torch threads (default 1; 2 only on an idle machine:
                                                           # two threads on a busy 2-core box run ~10x slower)

Not a figure of the paper: the measurement behind the training recipe (paper §II-E trains PPO on
the reward of §II-F to §II-I; Table II's budget needs a GPU). Every arm starts from the same actor,
``assets/policy/pid_clone.pt`` (the behaviour clone of the hand-tuned PID), trains the critic
alone for the first iterations, then runs PPO on the paper's reward with one lever changed
against the ``base`` arm. Per iteration the run record holds the reward per second by term, the
value loss, KL, noise std, P_hat and F_z/(m g) of the rollouts; every checkpoint is evaluated
under the play actuation at 1.0 / 1.3 / 1.5 m (sustained fraction, apex error, plant cycle power).

Writes ppo_levers.json (one row per arm and seed: the selected checkpoint and the final one),
ppo_levers.csv (the per-iteration history of every run) and ppo_levers.png (learning curves).
"""

from __future__ import annotations

import json
import pathlib
import sys

import _common as C

from warphop.rl.evaluate import FIXED_SET

NAME = "ppo_levers"

BASE = {
    "preset": "cpu",
    "init_actor": "assets/policy/pid_clone.pt",
    "bc_teacher": "",
    "max_iterations": 60,
    "save_interval": 10,
    "critic_warmup_iterations": 10,
}
"""What every arm shares (TrainConfig fields)."""

_PRIV = {"privileged_critic": True, "desired_kl": 0.003}
"""The reference lever set: the privileged critic and KL target 0.003."""
_COLL = {"action_noise": "collective", "noise_beta": 0.0, "noise_collective_std": 0.2, **_PRIV}
"""Collective-only white exploration noise of std 0.2 on top of ``_PRIV``."""
_ANCHOR = {"anchor_epochs": 1}
_LAM1 = {"lam": 1.0}
_BATCH4X = {"num_steps_per_env": 192, "max_iterations": 40}

ARMS: dict[str, dict] = {
    "base": {},
    "privileged": {"privileged_critic": True},
    "colored": {"action_noise": "colored", "noise_beta": 1.0},
    "colored_std0.1": {"action_noise": "colored", "noise_beta": 1.0, "init_noise_std": 0.1},
    "colored_std0.1_priv": {"action_noise": "colored", "noise_beta": 1.0, "init_noise_std": 0.1, "privileged_critic": True},
    "white_std0.1": {"init_noise_std": 0.1},
    "modes": {"action_noise": "modes", "noise_beta": 1.0, "noise_collective_std": 0.1},
    "modes_priv": {"action_noise": "modes", "noise_beta": 1.0, "noise_collective_std": 0.1, "privileged_critic": True},
    "modes_priv_fixed_std": {
        "action_noise": "modes",
        "noise_beta": 1.0,
        "noise_collective_std": 0.1,
        "privileged_critic": True,
        "learn_noise_std": False,
    },
    "priv_kl0.003": {"privileged_critic": True, "desired_kl": 0.003},
    "priv_kl0.003_g0.995": {"privileged_critic": True, "desired_kl": 0.003, "gamma": 0.995},
    "priv_kl0.003_fixed_std": {"privileged_critic": True, "desired_kl": 0.003, "learn_noise_std": False},
    "modes0.05_priv_kl0.003": {
        "action_noise": "modes",
        "noise_beta": 1.0,
        "noise_collective_std": 0.05,
        "privileged_critic": True,
        "desired_kl": 0.003,
    },
    "priv_kl0.001": {"privileged_critic": True, "desired_kl": 0.001},
    "priv_batch4x": {"privileged_critic": True, "num_steps_per_env": 192},
    "priv_kl0.003_e2mb2": {"privileged_critic": True, "desired_kl": 0.003, "num_learning_epochs": 2, "num_mini_batches": 2},
    "modes_white": {"action_noise": "modes", "noise_beta": 0.0, "noise_collective_std": 0.1},
    "batch4x": {"num_steps_per_env": 192},
    "coll0.2_priv_kl0.003": {**_COLL},
    "coll0.2_priv_kl0.003_anchor": {**_COLL, **_ANCHOR},
    "priv_kl0.003_anchor": {**_PRIV, **_ANCHOR},
    "priv_kl0.003_capg": {**_PRIV, "clipped_likelihood": True},
    "priv_kl0.003_capg_anchor": {**_PRIV, "clipped_likelihood": True, **_ANCHOR},
    "frozen_priv": {"privileged_critic": True, "critic_warmup_iterations": 60},
    "priv_kl0.003_lam1": {**_PRIV, **_LAM1},
    "coll0.2_priv_kl0.003_anchor_lam1": {**_COLL, **_ANCHOR, **_LAM1},
    "priv_kl0.003_plainv": {**_PRIV, "clipped_value_loss": False},
    "coll0.2_priv_kl0.003_anchor_lam1_plainv": {**_COLL, **_ANCHOR, **_LAM1, "clipped_value_loss": False},
    "priv_kl0.003_batch4x": {**_PRIV, **_BATCH4X},
    "coll0.2_priv_kl0.003_anchor_lam1_batch4x": {**_COLL, **_ANCHOR, **_LAM1, **_BATCH4X},
    "coll0.2_priv_kl0.003_lam1_batch4x": {**_COLL, **_LAM1, **_BATCH4X},
    "coll0.2_priv_kl0.003_anchor_batch4x": {**_COLL, **_ANCHOR, **_BATCH4X},
    "priv_kl0.003_anchor_lam1_batch4x": {**_PRIV, **_ANCHOR, **_LAM1, **_BATCH4X},
    "apg_coll0.2_priv_kl0.003_anchor_lam1": {
        "init_actor": "assets/policy/apg_hopper.pt",
        **_COLL,
        **_ANCHOR,
        **_LAM1,
        "max_iterations": 40,
    },
    "pinkcoll0.1_priv_kl0.003": {
        "action_noise": "collective",
        "noise_beta": 1.0,
        "noise_collective_std": 0.1,
        "privileged_critic": True,
        "desired_kl": 0.003,
    },
}
"""Lever -> TrainConfig overrides on top of ``BASE`` (the cpu preset's PPO settings)."""


def run_arm(arm: str, seed: int, runs_dir, test: bool, threads: int = 0) -> dict:
    from warphop.rl.config import preset
    from warphop.rl.runner import train

    over = {**BASE, **ARMS[arm], "seed": seed, "torch_threads": threads}
    name = over.pop("preset")
    if test:
        over.update(num_envs=16, num_steps_per_env=8, max_iterations=2, save_interval=1, critic_warmup_iterations=1)
    run_dir = runs_dir / f"{arm}_s{seed}"
    rec_path = run_dir / "training_record.json"
    if rec_path.is_file() and not test:
        rec = json.loads(rec_path.read_text())
        if rec.get("iterations") == over["max_iterations"] and rec.get("history"):
            C.log(f"{arm} seed {seed}: reusing {run_dir}")
            return rec
    cfg = preset(name, **over)
    return train(cfg, run_dir, quiet=True)


EVAL = FIXED_SET
"""The fixed evaluation set of every checkpoint (``warphop.rl.evaluate.FIXED_SET``): the same resets
and observation noise for every arm and checkpoint, the deterministic actor (its mean)."""


def fixed_eval(run_dir, test: bool = False) -> list[dict]:
    """Reward per second alive (total and by term) of every ``model_<it>.pt`` of a run on the fixed
    evaluation set ``EVAL``. The rollout reward of the training history is no learning curve for
    the first 1500 / num_steps_per_env iterations: every env starts at rest and the population's
    episode ages settle only after one 15 s episode, so the rollouts' reward falls even with a
    frozen actor. Cached in ``fixed_eval.json`` of the run folder."""
    import pathlib as _p

    from warphop.rl.evaluate import fixed_set_reward
    from warphop.rl.policy import load_actor_model

    run_dir = _p.Path(run_dir)
    cache = run_dir / "fixed_eval.json"
    cks = sorted(run_dir.glob("model_*.pt"), key=lambda p: int(p.stem.split("_")[1]))
    if cache.is_file():
        rows = json.loads(cache.read_text())
        if [r["checkpoint"] for r in rows] == [c.name for c in cks]:
            return rows
    n, secs = (16, 0.5) if test else (EVAL["num_envs"], EVAL["seconds"])
    rows = []
    for ck in cks:
        actor, _ = load_actor_model(ck)
        sc = fixed_set_reward(actor, EVAL["env_seed"], n, secs)
        rows.append({"checkpoint": ck.name, "iteration": int(ck.stem.split("_")[1]), **sc})
    cache.write_text(json.dumps(rows, indent=1))
    return rows


def summarize(arm: str, seed: int, rec: dict) -> dict:
    sel = rec.get("selected") or {}
    cands = {c["checkpoint"]: c for c in (rec.get("selection") or [])}
    hist = rec["history"]
    last = hist[-10:] if len(hist) >= 10 else hist
    mean = lambda k: sum(r[k] for r in last) / len(last)  # noqa: E731
    return {
        "arm": arm,
        "seed": seed,
        "selected": sel.get("checkpoint"),
        "sustained_fraction": sel.get("sustained_fraction"),
        "apex_error_m": sel.get("apex_error_mean"),
        "cycle_power_W": sel.get("cycle_power_mean"),
        "final_sustained_fraction": cands.get("policy.pt", {}).get("sustained_fraction"),
        "final_cycle_power_W": cands.get("policy.pt", {}).get("cycle_power_mean"),
        "reward_per_s_first": hist[0]["reward_per_s"],
        "reward_per_s_last10": mean("reward_per_s"),
        "power_hat_W_last10": mean("power_hat_W"),
        "value_loss_last10": mean("loss/value"),
        "kl_last10": mean("loss/kl"),
        "noise_std_last": hist[-1]["noise_std"],
        "wall_time_s": rec.get("wall_time_total_s"),
        "fixed_eval_reward_per_s": [[r["iteration"], round(r["reward_per_s"], 3)] for r in rec.get("fixed_eval", [])],
        "fixed_eval_alive": [[r["iteration"], round(r["alive_fraction"], 3)] for r in rec.get("fixed_eval", [])],
    }


def figure(records: dict, path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = [
        ("reward_per_s", "reward per second"),
        ("power_hat_W", "P_hat of the rollouts [W]"),
        ("loss/value", "value loss"),
        ("loss/kl", "KL after update"),
        ("time_out_fraction", "episodes to time-out"),
        ("noise_std", "noise std"),
    ]
    from cycler import cycler

    plt.rcParams["axes.prop_cycle"] = cycler(color=plt.cm.tab20.colors)  # one colour per arm beyond ten
    fig, axes = plt.subplots(3, 3, figsize=(15, 11))
    for (key, label), ax in zip(keys, axes.flat):
        for (arm, seed), rec in records.items():
            h = rec["history"]
            ax.plot([r["iteration"] for r in h], [r.get(key) for r in h], label=f"{arm} s{seed}", lw=1)
        ax.set_title(label, fontsize=9)
        ax.set_xlabel("iteration")
    for ax, (key, label) in zip(
        axes.flat[6:],
        [("cycle_power_mean", "checkpoint cycle power (plant) [W]"), ("sustained_fraction", "checkpoint sustained fraction")],
    ):
        for (arm, seed), rec in records.items():
            cands = [c for c in (rec.get("selection") or []) if c["checkpoint"] != "policy.pt"]
            its = [int(c["checkpoint"].split("_")[1].split(".")[0]) for c in cands]
            ax.plot(its, [c.get(key) for c in cands], "o-", label=f"{arm} s{seed}", ms=3, lw=1)
        ax.set_title(label, fontsize=9)
        ax.set_xlabel("iteration")
    ax = axes.flat[8]
    for (arm, seed), rec in records.items():
        ev = rec.get("fixed_eval") or []
        ax.plot([r["iteration"] for r in ev], [r["reward_per_s"] for r in ev], "o-", label=f"{arm} s{seed}", ms=3, lw=1)
    ax.set_title("checkpoint reward per second on the fixed evaluation set (deterministic)", fontsize=9)
    ax.set_xlabel("iteration")
    axes.flat[0].legend(fontsize=7)
    fig.suptitle("PPO from the PID clone on the paper's reward: one lever per arm (cpu preset sizes)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    ap = C.parser(NAME, __doc__)
    ap.add_argument("--arms", nargs="+", default=list(ARMS), choices=list(ARMS), help="arms to run (default all)")
    ap.add_argument("--seeds", nargs="+", type=int, default=[42], help="training seeds (default 42)")
    ap.add_argument(
        "--finished-only", action="store_true", help="tabulate the finished runs of --arms x --seeds in --out-dir, train nothing"
    )
    args = ap.parse_args(argv)
    out = pathlib.Path(args.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    runs_dir = out / "runs"
    arms = args.arms[:2] if args.test else args.arms
    records, rows = {}, []
    for seed in args.seeds[:1] if args.test else args.seeds:
        for arm in arms:
            done = runs_dir / f"{arm}_s{seed}" / "training_record.json"
            if args.finished_only and not done.is_file():
                continue
            rec = run_arm(arm, seed, runs_dir, args.test, args.threads)
            rec["fixed_eval"] = fixed_eval(runs_dir / f"{arm}_s{seed}", args.test)
            records[(arm, seed)] = rec
            rows.append(summarize(arm, seed, rec))
            C.log(json.dumps(rows[-1]))
    figure(records, out / f"{NAME}.png")
    with open(out / f"{NAME}.csv", "w") as f:
        keys = sorted({k for rec in records.values() for r in rec["history"] for k in r})
        f.write(",".join(["arm", "seed"] + keys) + "\n")
        for (arm, seed), rec in records.items():
            for r in rec["history"]:
                f.write(",".join([arm, str(seed)] + [str(r.get(k, "")) for k in keys]) + "\n")
    C.write_study(out, NAME, argv, args, {"base": BASE, "arms": {a: ARMS[a] for a in arms}, "rows": rows})
    return 0


if __name__ == "__main__":
    sys.exit(main())
