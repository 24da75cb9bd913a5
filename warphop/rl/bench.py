"""Training throughput: end-to-end PPO (env + networks) against the bare actor-critic cost.

Both runs use the same rsl-rl runner, networks, rollout length and PPO update, in one process.
The bare run replaces the env by a stand-in that returns pre-generated observations and zero
rewards (no simulation, no reward, no estimator), so the ratio of the two throughputs is the share
of training time the networks get: the env's overhead is 1 - ratio.
"""

from __future__ import annotations

import contextlib
import io
import time

import torch
from tensordict import TensorDict

from warphop.env import HopperEnv
from warphop.observation import OBS_DIM
from warphop.rl.config import preset
from warphop.rl.runner import HopperRunner, make_env_config

__all__ = ["bench_training"]


class _BareEnv:
    """Observations from a fixed pool, zero rewards, no dones: the networks' cost alone."""

    num_actions = 4

    def __init__(self, num_envs: int, seed: int = 0, like: HopperEnv | None = None):
        g = torch.Generator().manual_seed(seed)
        self.num_envs = num_envs
        self.pool = torch.randn(16, num_envs, OBS_DIM, generator=g)
        self.asset = like.asset if like is not None else None
        self.priv = torch.randn(16, num_envs, like.privileged_dim if like is not None else 1, generator=g)
        self.k = 0
        self.max_episode_length = 1500
        self.episode_length_buf = torch.zeros(num_envs, dtype=torch.long)
        self.device = "cpu"
        self.cfg = {}
        self._zeros = torch.zeros(num_envs)
        self._dones = torch.zeros(num_envs, dtype=torch.long)

    def get_observations(self):
        return TensorDict({"policy": self.pool[self.k % 16], "privileged": self.priv[self.k % 16]}, batch_size=[self.num_envs])

    def step(self, actions):
        self.k += 1
        return self.get_observations(), self._zeros, self._dones, {"time_outs": self._dones.bool(), "log": {}}


def _time_learn(runner, iterations: int) -> float:
    with contextlib.redirect_stdout(io.StringIO()):
        runner.learn(1)  # warm-up (allocations, first kernels)
        t0 = time.perf_counter()
        runner.learn(iterations)
    return time.perf_counter() - t0


def bench_training(
    preset_name: str = "cpu",
    iterations: int = 5,
    num_envs: int | None = None,
    steps: int | None = None,
    threads: int = 0,
    repeats: int = 4,
) -> dict:
    """Samples/s of training with the env and with the bare stand-in, and their ratio."""
    over = {k: v for k, v in {"num_envs": num_envs, "num_steps_per_env": steps}.items() if v}
    cfg = preset(preset_name, max_iterations=iterations + 1, bc_teacher="", critic_warmup_iterations=0, select_best=False, **over)
    if threads:
        torch.set_num_threads(threads)
    torch.manual_seed(0)
    env = HopperEnv(make_env_config(cfg))
    samples = iterations * cfg.num_envs * cfg.num_steps_per_env
    with contextlib.redirect_stdout(io.StringIO()):  # rsl-rl prints the networks: keep --json clean
        full_runner = HopperRunner(env, cfg, None)
        torch.manual_seed(0)
        bare_runner = HopperRunner(_BareEnv(cfg.num_envs, like=env), cfg, None)
    # alternate the two, best of `repeats` each: on a shared machine the load changes minute to minute
    full, bare = float("inf"), float("inf")
    for _ in range(repeats):
        full = min(full, _time_learn(full_runner, iterations))
        bare = min(bare, _time_learn(bare_runner, iterations))
    # the env alone, for the record: steps of the real env under random actions
    a = torch.zeros(cfg.num_envs, 4)
    t0 = time.perf_counter()
    for _ in range(cfg.num_steps_per_env):
        env.step(a)
    env_s = time.perf_counter() - t0
    return {
        "preset": cfg.preset,
        "num_envs": cfg.num_envs,
        "num_steps_per_env": cfg.num_steps_per_env,
        "iterations": iterations,
        "repeats": repeats,
        "torch_threads": torch.get_num_threads(),
        "train_samples_per_s": samples / full,
        "bare_actor_critic_samples_per_s": samples / bare,
        "ratio": bare / full,
        "env_steps_per_s": cfg.num_envs * cfg.num_steps_per_env / env_s,
    }


def bench_apg_window(num_envs: int = 256, horizon: int = 32, repeats: int = 5, threads: int = 0) -> dict:
    """Cost of one APG gradient (the window's loss on torch's graph through the closed loop, then
    its backward pass) against the same window's graph-free forward; medians of ``repeats``."""
    import statistics
    import time

    import torch

    from warphop.rl.apg import APGConfig, APGTrainer

    if threads > 0:
        torch.set_num_threads(threads)
    tr = APGTrainer(APGConfig(num_envs=num_envs, horizon=horizon, critic_warmup_iterations=0, gradient_modes="all"))
    with torch.no_grad():
        carry = tr.carry
        for _ in range(60):  # into the first contact, so the window mixes flight and stance
            carry, _ = tr.loop.step(tr._theta(), carry, None, tr.P)
    carry = carry.detached()
    params = list(tr.actor.mlp.parameters())
    fwd, grad = [], []
    for k in range(repeats + 1):
        t0 = time.perf_counter()
        with torch.no_grad():
            tr.window(carry.detached(), None, None)
        t1 = time.perf_counter()
        loss, _, _ = tr.window(carry.detached(), None, None)
        torch.autograd.grad(loss, params)
        t2 = time.perf_counter()
        if k:  # the first pass compiles and warms up
            fwd.append(t1 - t0)
            grad.append(t2 - t1)
    f, g = statistics.median(fwd), statistics.median(grad)
    return {
        "num_envs": num_envs,
        "horizon": horizon,
        "torch_threads": torch.get_num_threads(),
        "forward_s": f,
        "gradient_s": g,
        "gradient_over_forward": g / f,
    }
