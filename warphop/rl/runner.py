"""``train``: rsl-rl-lib's OnPolicyRunner on :class:`~warphop.env.HopperEnv`, with warphop's run folder,
atomic checkpoints and resume.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
import time

import torch
from rsl_rl.runners import OnPolicyRunner

from warphop.env import EnvConfig, HopperEnv
from warphop.rl.checkpoint import FORMAT, load_checkpoint, save_checkpoint
from warphop.rl.config import TrainConfig

__all__ = ["HopperRunner", "make_env_config", "train"]


def make_env_config(cfg: TrainConfig, **overrides) -> EnvConfig:
    """The env config of a training run: the paper's env, sized and seeded by ``cfg``, with the
    curriculum spanning the run's env steps."""
    env = EnvConfig(num_envs=cfg.num_envs, variant=cfg.variant, seed=cfg.seed, device=cfg.device,
                    curriculum_steps=cfg.max_iterations * cfg.num_steps_per_env)
    for k, v in overrides.items():
        setattr(env, k, v)
    return env


class HopperRunner(OnPolicyRunner):
    """OnPolicyRunner whose checkpoints are written atomically, load with ``weights_only=True`` and
    carry the configs, the next iteration and the RNG states."""

    def __init__(self, env: HopperEnv, cfg: TrainConfig, log_dir: str | None):
        self.train_config = cfg
        super().__init__(env, cfg.to_rsl_rl(), log_dir=log_dir, device=cfg.device)

    def save(self, path: str, infos: dict | None = None) -> None:
        d = self.alg.save()
        d["iter"] = self.current_learning_iteration
        d["infos"] = infos
        env: HopperEnv = self.env
        d["warphop"] = {
            "format": FORMAT,
            "train_cfg": dataclasses.asdict(self.train_config),
            "env_cfg": dataclasses.asdict(env.cfg),
            "next_iteration": self.current_learning_iteration + 1,
            "torch_rng": torch.get_rng_state(),
            "env_rng": env.gen.get_state(),
            "env_step_counter": env.common_step_counter,
            "env_noise_seed": env._noise_seed,
        }
        save_checkpoint(path, d)
        self.last_checkpoint = path

    def load(self, path: str, load_cfg: dict | None = None, strict: bool = True, map_location=None) -> dict:
        d = load_checkpoint(path, map_location=map_location or self.device)
        self.alg.load(d, load_cfg, strict)
        meta = d["warphop"]
        self.current_learning_iteration = int(meta["next_iteration"])
        torch.set_rng_state(meta["torch_rng"].cpu())
        env: HopperEnv = self.env
        env.gen.set_state(meta["env_rng"])
        env.common_step_counter = int(meta["env_step_counter"])
        env._noise_seed = int(meta["env_noise_seed"])
        return d["infos"]


def train(cfg: TrainConfig, run_dir, resume: str | None = None, env_overrides: dict | None = None,
          quiet: bool = False) -> dict:
    """Train a policy; returns the run record (also written to ``run_dir/training_record.json``).

    ``run_dir`` receives ``config.json`` (the resolved train and env configs), tensorboard events,
    ``model_<it>.pt`` checkpoints and ``policy.pt`` (the final checkpoint).
    """
    cfg.validate()
    if cfg.torch_threads > 0:
        torch.set_num_threads(cfg.torch_threads)
    torch.manual_seed(cfg.seed)
    run_dir = pathlib.Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    env_cfg = make_env_config(cfg, **(env_overrides or {}))
    env = HopperEnv(env_cfg)
    (run_dir / "config.json").write_text(json.dumps({"train": dataclasses.asdict(cfg),
                                                     "env": dataclasses.asdict(env_cfg)}, indent=2))
    runner = HopperRunner(env, cfg, str(run_dir))
    if quiet:
        runner.logger.log = _quiet_log(runner.logger.log)
    bc_stats = None
    if resume:
        runner.load(resume)
    elif cfg.bc_teacher:
        bc_stats = warm_start(runner, cfg, env_cfg, quiet)
    if cfg.critic_warmup_iterations > 0:
        _freeze_actor_for(runner, cfg.critic_warmup_iterations)
    start = runner.current_learning_iteration
    remaining = cfg.max_iterations - start
    t0 = time.perf_counter()
    if remaining > 0:
        runner.learn(remaining, init_at_random_ep_len=start == 0)
    wall = time.perf_counter() - t0
    final = run_dir / "policy.pt"
    runner.save(str(final))
    record = {"preset": cfg.preset, "seed": cfg.seed, "variant": cfg.variant, "iterations": cfg.max_iterations,
              "resumed_from": str(resume) if resume else None, "wall_time_s": wall,
              "transitions": remaining * cfg.num_envs * cfg.num_steps_per_env, "checkpoint": final.name,
              "torch_threads": torch.get_num_threads(), "behaviour_cloning": bc_stats}
    (run_dir / "training_record.json").write_text(json.dumps(record, indent=2))
    return record


def warm_start(runner: HopperRunner, cfg: TrainConfig, env_cfg: EnvConfig, quiet: bool = False) -> dict:
    """Behaviour-clone ``cfg.bc_teacher`` into the runner's actor (warphop/rl/bc.py)."""
    from warphop.rl.bc import BCConfig, collect_teacher_data, fit_actor

    bc = BCConfig(teacher=cfg.bc_teacher, num_envs=min(cfg.num_envs, 512), episodes=cfg.bc_episodes,
                  episode_s=cfg.bc_episode_s, epochs=cfg.bc_epochs)
    t0 = time.perf_counter()
    obs, act, stats = collect_teacher_data(env_cfg, bc, seed=cfg.seed)
    t1 = time.perf_counter()

    def prog(k, n, loss):
        if not quiet or k == n:
            print(f"behaviour cloning {cfg.bc_teacher}: epoch {k}/{n}, loss {loss:.4f}", flush=True)
    losses = fit_actor(runner.alg.get_policy(), obs, act, bc, seed=cfg.seed, progress=prog)
    stats.update({"collect_s": t1 - t0, "fit_s": time.perf_counter() - t1, "loss_first": losses[0],
                  "loss_last": losses[-1], "epochs": bc.epochs})
    return stats


def _freeze_actor_for(runner: HopperRunner, iterations: int) -> None:
    """Train only the critic for the first ``iterations`` PPO updates (the actor and its std frozen),
    so a warm-started actor is not pushed around by a value function that knows nothing yet."""
    alg = runner.alg
    update = alg.update
    count = {"n": 0}

    def wrapped(*a, **kw):
        frozen = count["n"] < iterations
        params = list(alg.get_policy().parameters())
        if frozen:
            for p in params:
                p.requires_grad_(False)
        try:
            return update(*a, **kw)
        finally:
            count["n"] += 1
            if frozen:
                for p in params:
                    p.requires_grad_(True)
    alg.update = wrapped


def _quiet_log(log):
    """Wrap rsl-rl's per-iteration console block with a one-line progress display."""
    def wrapper(*args, it, start_it, total_it, **kw):
        import contextlib
        import io

        with contextlib.redirect_stdout(io.StringIO()):
            log(*args, it=it, start_it=start_it, total_it=total_it, **kw)
        print(f"\riteration {it + 1}/{total_it}", end="\n" if it + 1 == total_it else "", flush=True)
    return wrapper
