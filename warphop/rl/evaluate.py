"""Play protocol and evaluation (paper §II-L, §III): any controller, the shared metrics of warphop.metrics.

``play``: the paper's play protocol (target (0, 0, 1.3), start (0, 0, 1.0), the asset's nominal
actuation, unit effectiveness, 15 s). ``evaluate``: several commanded heights with seeded random
drop heights, optionally with the training randomisation; every rollout runs the electrical
plant, so cycle power is the plant's. The actuation, nominal or drawn, comes from the asset's
:class:`~warphop.actuation.ActuationDistribution` (paper §II-C: delay 3 steps and tau_m 0.125 s
nominal in the shipped asset), the same object training draws from.
"""

from __future__ import annotations

import math

import numpy as np

from warphop.asset import load_asset
from warphop.controllers import parse_controller
from warphop.metrics import SustainedCriterion, summarize_batch
from warphop.power.rollout import run_rollout
from warphop.sim import SimConfig, Simulator

__all__ = [
    "PLAY_PROTOCOL",
    "FIXED_SET",
    "make_controller",
    "play",
    "evaluate",
    "play_actuation",
    "hold_effectiveness",
    "fixed_set_reward",
]

PLAY_PROTOCOL = {"target": (0.0, 0.0, 1.3), "init_pos": (0.0, 0.0, 1.0), "duration": 15.0}
"""Paper §II-L (last paragraph): the default play protocol; its actuation is the asset's nominal one (:func:`play_actuation`)."""


def play_actuation(sim):
    """Set the play protocol's actuation on ``sim``: the asset's nominal delay and tau_m
    (``sim.asset.actuation.nominal``), unit effectiveness. Returns the distribution used."""
    dist = sim.asset.actuation
    dist.apply(sim.actuation, dist.nominal(sim.num_envs))
    return dist


def hold_effectiveness(sim, eta: float, eta_torque: float | None = None) -> None:
    """Hold the thrust effectiveness eta_F of ``sim`` at ``eta`` and every torque effectiveness
    eta_tau at ``eta_torque`` (None: also ``eta``). F / eta applied: above 1 a weaker vehicle, as a
    sagging battery makes it; 1 leaves that channel nominal."""
    import warp as wp

    et = float(eta if eta_torque is None else eta_torque)
    sim.actuation.eff_force.fill_(float(eta))
    sim.actuation.eff_torque.fill_(wp.vec3(et, et, et))


def make_controller(spec: str, seed: int = 0, obs_noise_std: float | None = None):
    """``parse_controller`` plus the evaluation seed (and noise) for controllers that observe."""
    c = parse_controller(spec)
    if hasattr(c, "seed"):
        c.seed = int(seed)
    if obs_noise_std is not None and hasattr(c, "obs_noise_std"):
        c.obs_noise_std = float(obs_noise_std)
    return c


def _sim_for(controller, num_envs: int, asset=None, device="cpu") -> Simulator:
    cdt = getattr(controller, "control_dt", None)
    cfg = SimConfig()
    if cdt is not None and hasattr(cfg, "control_dt"):
        cfg.control_dt = cdt
    return Simulator(num_envs, asset, cfg, device=device)


MAX_TARGET_Z = 3.0
"""Highest commanded apex accepted by ``play`` [m] (the asset and the controllers are built for 1-1.5 m)."""


def play(
    spec: str = "ppo",
    seed: int = 0,
    duration: float = PLAY_PROTOCOL["duration"],
    num_envs: int = 1,
    target=PLAY_PROTOCOL["target"],
    init_pos=PLAY_PROTOCOL["init_pos"],
    asset=None,
    progress=None,
    device="cpu",
) -> tuple[dict, dict]:
    """(trajectory arrays, metrics) of the play protocol.

    Raises ValueError naming ``--target`` / ``--init-pos`` for a commanded apex at or below the
    touchdown height (the foot's offset below the COM) or above ``MAX_TARGET_Z``, or a start whose
    foot would be below the ground."""
    asset = load_asset(asset) if not hasattr(asset, "body_mass") else asset
    tz = np.asarray(target, np.float64).reshape(-1, 3)[:, 2]
    z0 = float(np.asarray(init_pos, np.float64).reshape(-1, 3)[:, 2].min())
    bad = tz[(tz <= asset.foot_offset) | (tz > MAX_TARGET_Z)]
    if bad.size:
        raise ValueError(
            f"--target: the commanded apex z must lie in ({asset.foot_offset:.3f}, {MAX_TARGET_Z:g}] m "
            f"(above the touchdown height, the foot below the COM), got {float(bad[0])}"
        )
    if z0 < asset.foot_offset:
        raise ValueError(
            f"--init-pos: the start height z must be >= {asset.foot_offset:.3f} m (the foot would start "
            f"below the ground), got {z0}"
        )
    ctrl = make_controller(spec, seed)
    sim = _sim_for(ctrl, num_envs, asset, device)
    play_actuation(sim)
    arrays = run_rollout(sim, ctrl, duration, init_pos=init_pos, target=target, progress=progress)
    arrays["meta"] = {"controller": spec, "seed": seed, "protocol": "play"}
    return arrays, summarize_batch(arrays, asset.body_mass + asset.leg_mass, asset.g)


def evaluate(
    spec: str = "ppo",
    heights=(1.0, 1.1, 1.2, 1.3, 1.4, 1.5),
    per_height: int = 4,
    seed: int = 0,
    duration: float = 15.0,
    init_z_range=(0.8, 1.5),
    randomize: bool = False,
    asset=None,
    crit: SustainedCriterion | None = None,
    progress=None,
    device="cpu",
    effectiveness: float | None = None,
) -> tuple[dict, dict]:
    """(trajectory arrays, metrics) over ``per_height`` seeded starts at each commanded height.

    Starts: COM at (0, 0, z0), z0 uniform in ``init_z_range`` (seeded), level and at rest.
    ``randomize``: sample delay, tau_m and effectiveness as in training; otherwise the play
    protocol's nominal actuation. ``effectiveness``: then hold eta_F and every eta_tau at this
    value (F / eta applied; the battery's sag of Fig. 8 reaches about 1.24).
    """
    if effectiveness is not None and not (math.isfinite(effectiveness) and effectiveness > 0):
        raise ValueError(f"effectiveness must be a finite number > 0, got {effectiveness}")
    rng = np.random.default_rng(seed)
    heights = np.asarray(heights, np.float64)
    if heights.ndim != 1 or len(heights) == 0 or not np.all(np.isfinite(heights)) or np.any(heights <= 0.3):
        raise ValueError(f"heights must be finite commanded apex heights > 0.3 m, got {heights.tolist()}")
    n = len(heights) * int(per_height)
    tz = np.repeat(heights, per_height)
    target = np.stack([np.zeros(n), np.zeros(n), tz], 1).astype(np.float32)
    init = np.stack([np.zeros(n), np.zeros(n), rng.uniform(*init_z_range, n)], 1).astype(np.float32)
    ctrl = make_controller(spec, seed)
    asset = load_asset(asset) if not hasattr(asset, "body_mass") else asset
    sim = _sim_for(ctrl, n, asset, device)
    dist = asset.actuation
    dist.apply(sim.actuation, dist.draw(randomize, rng, n))
    if effectiveness is not None:
        hold_effectiveness(sim, effectiveness)
    arrays = run_rollout(sim, ctrl, duration, init_pos=init, target=target, progress=progress)
    arrays["meta"] = {
        "controller": spec,
        "seed": seed,
        "protocol": "evaluate",
        "randomize": randomize,
        "effectiveness": effectiveness,
    }
    return arrays, summarize_batch(arrays, asset.body_mass + asset.leg_mass, asset.g, crit)


FIXED_SET = {"env_seed": 1234, "num_envs": 256, "seconds": 8.0}
"""The fixed evaluation set of PPO checkpoints (docs/ppo.md, "A fixed evaluation set"): the env's
training reset distribution at curriculum difficulty 0 with this env seed, so every checkpoint
meets the same resets and the same observation noise."""


def fixed_set_reward(
    actor,
    env_seed: int = FIXED_SET["env_seed"],
    num_envs: int = FIXED_SET["num_envs"],
    seconds: float = FIXED_SET["seconds"],
    std: float = 0.0,
    noise_seed: int = 0,
    env_cfg=None,
    steps: int | None = None,
) -> dict:
    """Reward per second alive of ``actor`` on a fixed evaluation set: the paper's env
    (``warphop.env.HopperEnv``, or ``env_cfg``'s) seeded with ``env_seed``, no automatic resets,
    curriculum difficulty 0, ``seconds`` of control steps (``steps`` instead where given). An env
    stops counting after its first termination.

    ``actor`` is a torch module (observation -> action in [-1, 1]^4), to whose actions N(0,
    ``std``^2) noise drawn from a generator seeded with ``noise_seed`` is added (``std`` 0: the
    deterministic actor), or a controller of ``warphop.controllers`` (a PID: it acts from the
    simulator's true state, its motor commands u mapped to a = 2u - 1).

    Returns ``{"reward_per_s": total [1/s], "alive_fraction": envs never terminated,
    "power_hat_W": the estimated power P_hat per env-second alive [W], "terms": {term: reward per
    second}}``: the rollout reward of a training history is no learning curve while the
    population's episode ages settle, this is."""
    import dataclasses

    import torch

    from warphop.env import TERM_NAMES, EnvConfig, HopperEnv

    base = env_cfg if env_cfg is not None else EnvConfig()
    env = HopperEnv(dataclasses.replace(base, num_envs=num_envs, seed=env_seed))
    env.difficulty_override, env.auto_reset = 0.0, False
    env.reset()
    act = _teacher_actions(actor, env) if hasattr(actor, "compute") else None
    g = torch.Generator().manual_seed(noise_seed)
    alive = torch.ones(num_envs, dtype=torch.bool)
    total = torch.zeros(len(TERM_NAMES), dtype=torch.float64)
    life, power = 0.0, 0.0
    for t in range(int(steps) if steps is not None else int(round(seconds / env.dt))):
        if act is not None:
            a = act(t)
        else:
            with torch.inference_mode():
                a = actor(env.get_observations())
        if std > 0.0:
            a = a + std * torch.randn(a.shape, generator=g)
        _, _, done, _ = env.step(a)
        total += (env.terms * alive[:, None]).sum(0).double()
        life += float(alive.sum())
        power += float((env.power_hat * alive).sum())
        alive &= ~done.bool()
    rate = (total / (life * env.dt)).tolist()
    return {
        "reward_per_s": float(sum(rate)),
        "alive_fraction": float(alive.float().mean()),
        "power_hat_W": power / life,
        "terms": dict(zip(TERM_NAMES, rate)),
    }


def _teacher_actions(controller, env):
    """t -> the env action of ``controller`` (a PID of ``warphop.controllers``) at control step t:
    its motor commands u computed from the simulator's state, as a = 2u - 1."""
    import warp as wp

    from warphop.rl.bc import _Ctl

    controller.set_target(env.target.numpy())
    ctl = _Ctl(env.num_envs, env.sim.device)
    controller.reset(env.sim, env.state, ctl)
    u = wp.to_torch(ctl.u_target)

    def act(t: int):
        controller.compute(env.sim, env.state, t, ctl)
        return (2.0 * u - 1.0).clamp(-1.0, 1.0)

    return act
