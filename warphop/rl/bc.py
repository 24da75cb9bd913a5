"""Behaviour-cloning warm start: imitate a teacher controller (the PID baseline by default) in the
env, then let PPO take over with the paper's reward.

Why: on two CPU cores PPO from scratch cannot afford the paper's 262 M transitions, and a hopper
that is not yet hopping falls within about a second (resting on a point foot is unstable), so
random exploration rarely sees the states where hopping pays. Starting PPO from a policy that
already hops (badly and expensively, like the PID) lets the CPU budget go into what the paper's
reward is about: hopping to the commanded apex with little power. The ``paper`` preset does not
use it.

Data: ``episodes`` blocks of ``num_envs`` environments, each ``episode_s`` long, reset with the
env's own reset distribution (half at curriculum difficulty 0, half at 1) and its randomisation.
The teacher acts from simulator truth; the executed action carries extra Gaussian noise
(``action_noise_std``, DART-style) so the data covers the states the student will drift into,
while the label is the teacher's clean action. Samples after an environment terminates are
dropped. Then ``dagger_rounds`` rounds of DAgger: the student acts (with the same noise), the
teacher labels the states the student visits (it runs in shadow on the student's trajectory), the
data set grows and the student is refit. Without them the student drifts sideways where the
teacher does not, and the paper's reward is negative for a drifting hopper.
"""

from __future__ import annotations

import dataclasses
import logging

import torch
import warp as wp
from tensordict import TensorDict

from warphop.env import EnvConfig, HopperEnv

__all__ = ["BCConfig", "collect_teacher_data", "fit_actor"]

logger = logging.getLogger(__name__)


@dataclasses.dataclass
class BCConfig:
    """Behaviour-cloning warm start (used by the ``cpu`` preset)."""

    teacher: str = "pid"
    """``--controller`` spec of the teacher (run at the env's 100 Hz from simulator truth)."""
    num_envs: int = 512
    """Environments per data block."""
    episodes: int = 4
    """Data blocks (each a fresh reset of every environment)."""
    episode_s: float = 5.0
    """Length of a block [s]."""
    action_noise_std: float = 0.15
    """Std of the noise added to the executed action (not the label)."""
    epochs: int = 20
    """Passes over the data."""
    batch_size: int = 2048
    """Samples per gradient step."""
    learning_rate: float = 1e-3
    """Adam step size."""
    dagger_rounds: int = 2
    """DAgger rounds after the first fit (student acts, teacher labels)."""
    dagger_epochs: int = 8
    """Epochs of refitting after each DAgger round."""


class _Ctl:
    """A Control-like target buffer the teacher writes into."""

    def __init__(self, n, device):
        self.u_target = wp.zeros(n, dtype=wp.vec4, device=device)
        self.rotors_on = True


def collect_teacher_data(
    env_cfg: EnvConfig, cfg: BCConfig, seed: int = 0, student=None
) -> tuple[torch.Tensor, torch.Tensor, dict]:
    """(observations (M, 37), teacher actions (M, 4), stats) from the teacher acting in the env, or,
    with ``student`` (a module mapping (N, 37) -> (N, 4)), from the student acting and the teacher
    labelling (DAgger)."""
    from warphop.controllers import parse_controller

    ecfg = dataclasses.replace(env_cfg, num_envs=cfg.num_envs, seed=seed + 7919, episode_s=cfg.episode_s + 1.0)
    env = HopperEnv(ecfg)
    env.auto_reset = False
    g = torch.Generator().manual_seed(seed)
    steps = int(round(cfg.episode_s / env.dt))
    obs_all, act_all, survived = [], [], []
    for ep in range(cfg.episodes):
        env.difficulty_override = 0.0 if ep % 2 == 0 else 1.0
        env.reset()
        teacher = parse_controller(cfg.teacher)
        if hasattr(teacher, "seed"):
            teacher.seed = seed * 1000 + ep
        teacher.set_target(env.target.numpy())
        ctl = _Ctl(env.num_envs, env.sim.device)
        teacher.reset(env.sim, env.state, ctl)
        alive = torch.ones(env.num_envs, dtype=torch.bool)
        u_view = wp.to_torch(ctl.u_target)
        for t in range(steps):
            teacher.compute(env.sim, env.state, t, ctl)
            a = (2.0 * u_view - 1.0).clamp(-1.0, 1.0)
            obs_all.append(env.obs[alive].clone())
            act_all.append(a[alive].clone())
            act = a
            if student is not None:
                with torch.no_grad():
                    act = student(env.obs)
            noisy = (act + cfg.action_noise_std * torch.randn(a.shape, generator=g)).clamp(-1.0, 1.0)
            _, _, dones, _ = env.step(noisy)
            alive &= ~dones.bool()
        survived.append(alive.float().mean().item())
    stats = {"samples": int(sum(len(x) for x in obs_all)), "teacher": cfg.teacher, "survival_per_block": survived}
    return torch.cat(obs_all), torch.cat(act_all), stats


def fit_actor(
    actor,
    obs: torch.Tensor,
    act: torch.Tensor,
    cfg: BCConfig,
    seed: int = 0,
    progress=None,
    epochs: int | None = None,
    update_normaliser: bool = True,
) -> list[float]:
    """Fit an rsl-rl ``MLPModel`` actor's mean (and its observation normaliser) to (obs, act) by MSE.

    Returns the per-epoch mean loss.
    """
    epochs = cfg.epochs if epochs is None else epochs
    if not (torch.isfinite(obs).all() and torch.isfinite(act).all()):
        raise ValueError("teacher data contains non-finite observations or actions")
    n = len(obs)
    actor.train()  # the normaliser only learns in train mode
    for k in range(0, n if update_normaliser else 0, 8192):  # normaliser statistics over the data first
        actor.update_normalization(TensorDict({"policy": obs[k : k + 8192]}, batch_size=[min(8192, n - k)]))
    opt = torch.optim.Adam(actor.mlp.parameters(), lr=cfg.learning_rate)
    g = torch.Generator().manual_seed(seed)
    losses = []
    for ep in range(epochs):
        perm = torch.randperm(n, generator=g)
        tot = 0.0
        for k in range(0, n, cfg.batch_size):
            idx = perm[k : k + cfg.batch_size]
            o = TensorDict({"policy": obs[idx]}, batch_size=[len(idx)])
            pred = actor.mlp(actor.get_latent(o))
            loss = torch.mean((pred - act[idx]) ** 2)
            opt.zero_grad()
            loss.backward()
            opt.step()
            tot += loss.item() * len(idx)
        losses.append(tot / n)
        if progress:
            progress(ep + 1, epochs, losses[-1])
    return losses


def behaviour_clone(actor, env_cfg: EnvConfig, cfg: BCConfig, seed: int = 0, log=logger.info) -> dict:
    """Teacher data, fit, then ``cfg.dagger_rounds`` DAgger rounds; returns statistics."""
    import time

    t0 = time.perf_counter()
    obs, act, st = collect_teacher_data(env_cfg, cfg, seed)
    stats = {"teacher": cfg.teacher, "rounds": [{"samples": st["samples"], "alive": st["survival_per_block"]}]}
    losses = fit_actor(actor, obs, act, cfg, seed)
    log(
        f"behaviour cloning {cfg.teacher}: {st['samples']} teacher samples, teacher alive at the end of the "
        f"blocks {st['survival_per_block']}, loss {losses[0]:.4f} -> {losses[-1]:.4f}"
    )
    student = actor.as_jit().eval()
    for r in range(cfg.dagger_rounds):
        student = actor.as_jit().eval()
        o2, a2, st = collect_teacher_data(env_cfg, cfg, seed + 101 * (r + 1), student=student)
        obs, act = torch.cat([obs, o2]), torch.cat([act, a2])
        losses = fit_actor(actor, obs, act, cfg, seed + r + 1, epochs=cfg.dagger_epochs, update_normaliser=False)
        stats["rounds"].append({"samples": st["samples"], "alive": st["survival_per_block"]})
        log(
            f"DAgger round {r + 1}: student alive at the end of the blocks {st['survival_per_block']}, "
            f"{len(obs)} samples, loss {losses[-1]:.4f}"
        )
    stats.update({"samples": int(len(obs)), "loss_last": losses[-1], "wall_s": time.perf_counter() - t0})
    return stats
