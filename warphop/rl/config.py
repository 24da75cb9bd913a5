"""Training configuration: one flat dataclass, two presets (``paper`` = Table II, ``cpu``).

``TrainConfig.to_rsl_rl()`` builds the dict that rsl-rl-lib 5.5's ``OnPolicyRunner`` expects
(its schema changes between releases; pyproject pins 5.5.1).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Literal

__all__ = ["TrainConfig", "PRESETS", "preset"]


@dataclasses.dataclass
class TrainConfig:
    """PPO and run settings. Defaults are the paper's Table II; see ``PRESETS``."""

    preset: str = "paper"
    """Name of the preset these values came from (written into the run record)."""
    num_envs: int = 4096
    """Parallel environments."""
    num_steps_per_env: int = 256
    """Rollout length per iteration [control steps]."""
    max_iterations: int = 250
    """PPO iterations."""
    actor_hidden: tuple[int, ...] = (256, 128)
    """Actor MLP hidden layers (ELU)."""
    critic_hidden: tuple[int, ...] = (256, 256)
    """Critic MLP hidden layers (ELU)."""
    init_noise_std: float = 0.4
    """Initial action-noise standard deviation."""
    action_noise: Literal["white", "colored", "modes", "collective"] = "white"
    """Exploration noise of the rollouts (warphop/rl/noise.py): ``white`` (i.i.d. Gaussian per motor
    and step, the paper); ``colored`` (per motor, correlated in time with spectrum 1 / f^beta);
    ``modes`` (in the motor-mode basis of the asset: coloured noise of std
    ``noise_collective_std`` on the collective, white noise of std ``init_noise_std`` on roll,
    pitch and yaw); ``collective`` (noise of std ``noise_collective_std`` and exponent ``noise_beta``
    on the collective mode only: roll, pitch and yaw follow the policy mean and are left out of
    the likelihood, so PPO's update moves the actor only through its collective output).
    log-probabilities are the Gaussian marginal of the noisy modes in every case."""
    clipped_likelihood: bool = False
    """With ``action_noise = "white"``: PPO's likelihood is that of the executed (clipped to
    [-1, 1]) action, a sample beyond a bound counting as the whole tail beyond it (clipped-action
    policy gradient; ``warphop.rl.noise.ClippedGaussianDistribution``). False = the Gaussian
    density of the unclipped sample (rsl-rl, the paper)."""
    learn_noise_std: bool = True
    """PPO learns the action std (rsl-rl's default); False keeps the initial std all run."""
    noise_collective_std: float = 0.1
    """Initial std of the collective mode with ``action_noise = "modes"`` or ``"collective"``, in
    the orthonormal mode basis (a collective step of s moves every motor's action by s / 2)."""
    noise_beta: float = 1.0
    """Spectral exponent of ``colored`` noise, in [0, 2] (0 white, 1 pink, 2 red)."""
    noise_seq_len: int = 1500
    """Length of each environment's coloured-noise sequence [control steps] (lowest frequency
    1 / noise_seq_len; 1500 = one 15 s episode)."""
    privileged_critic: bool = False
    """The critic also reads the env's ``privileged`` group (noise-free state, realized and pending
    motor commands, tau_m, delay, effectiveness, P_hat); the actor keeps the paper's 37 inputs."""
    anchor_epochs: int = 0
    """Passes of an auxiliary phase after each PPO update that pulls the actor's roll, pitch and yaw
    outputs back to the warm start's on the rollout's observations (``WarmStartPPO.anchor_phase``;
    the collective output stays free). 0 = off (the paper)."""
    anchor_learning_rate: float = 1.0e-4
    """Adam learning rate of the anchor phase."""
    learning_rate: float = 3.0e-4
    """Adam learning rate (initial value of the adaptive schedule)."""
    schedule: Literal["adaptive", "fixed"] = "adaptive"
    """Learning-rate schedule (adaptive: KL-targeted)."""
    desired_kl: float = 0.01
    """KL target of the adaptive schedule (rsl-rl default; the paper does not give it)."""
    num_learning_epochs: int = 5
    """PPO epochs per iteration."""
    num_mini_batches: int = 8
    """Mini-batches per epoch."""
    gamma: float = 0.99
    """Discount."""
    lam: float = 0.95
    """GAE lambda."""
    clip_param: float = 0.2
    """PPO clip range."""
    entropy_coef: float = 0.01
    """Entropy bonus."""
    clipped_value_loss: bool = True
    """rsl-rl's clipped value loss (the critic's change per update is held near ``clip_param``,
    0.2, while the returns are O(10)); False = plain squared error."""
    value_loss_coef: float = 1.0
    """Value-loss weight (rsl-rl default)."""
    max_grad_norm: float = 1.0
    """Gradient-norm clip (rsl-rl default)."""
    obs_normalization: bool = True
    """Empirical observation normalisation inside actor and critic (exported with the actor)."""
    variant: Literal["full", "no_energy", "no_efficiency", "power_proxy"] = "full"
    """Reward ablation of the env."""
    curriculum_max: float = 1.0
    """Cap on the env's curriculum difficulty (``EnvConfig.curriculum_max``; 1 = the paper's §II-L)."""
    seed: int = 42
    """Seeds torch (actions, initialisation) and the env (resets, noise)."""
    device: str = "cpu"
    """Device for the env (Warp) and the networks (torch)."""
    save_interval: int = 50
    """Write a checkpoint every this many iterations (and at the end)."""
    torch_threads: int = 0
    """torch intra-op threads (0 = torch's default, all cores)."""
    bc_teacher: str = ""
    """Behaviour-cloning warm start from this controller (e.g. ``pid``) before PPO; "" = none
    (the paper). See warphop/rl/bc.py."""
    init_actor: str = ""
    """Start the actor from this checkpoint's actor (weights and observation normaliser, e.g.
    ``assets/policy/pid_clone.pt``, the shipped behaviour clone of the PID) instead of cloning
    again; its action std is reset to ``init_noise_std``. "" = no (cloning or random init)."""
    bc_episodes: int = 4
    """Teacher data blocks (each num_envs x bc_episode_s)."""
    bc_episode_s: float = 5.0
    """Length of a teacher data block [s]."""
    bc_epochs: int = 20
    """Behaviour-cloning epochs."""
    bc_dagger_rounds: int = 2
    """DAgger rounds after the first behaviour-cloning fit."""
    critic_warmup_iterations: int = 0
    """First PPO iterations that train only the critic (the warm-started actor stays frozen)."""
    select_by: Literal["apex", "power"] = "apex"
    """How ``select_best`` ranks checkpoints: ``apex`` (most sustained, then the smallest apex
    error) or ``power`` (most sustained, then the least plant cycle power among those whose apex
    error is at most ``select_apex_error``)."""
    select_apex_error: float = 0.06
    """Apex-error bound [m] of ``select_by = "power"``."""
    select_best: bool = False
    """After training, evaluate every saved checkpoint (``warphop evaluate`` at 1.0 / 1.3 / 1.5 m)
    and make the best one ``policy.pt`` (the selection is written to ``selection.json``)."""

    def validate(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, float) and not math.isfinite(v):
                raise ValueError(f"TrainConfig.{f.name} must be finite, got {v}")
        for name in ("num_envs", "num_steps_per_env", "max_iterations", "num_learning_epochs", "num_mini_batches",
                     "save_interval"):
            if getattr(self, name) < 1:
                raise ValueError(f"TrainConfig.{name} must be >= 1, got {getattr(self, name)}")
        if not 0.0 <= self.curriculum_max <= 1.0:
            raise ValueError(f"TrainConfig.curriculum_max must be in [0, 1], got {self.curriculum_max}")
        if self.init_actor and self.bc_teacher:
            raise ValueError("TrainConfig.init_actor and bc_teacher are exclusive warm starts; set one of them to ''")
        if self.critic_warmup_iterations < 0:
            raise ValueError(f"TrainConfig.critic_warmup_iterations must be >= 0, got {self.critic_warmup_iterations}")
        if self.num_envs * self.num_steps_per_env < self.num_mini_batches:
            raise ValueError("TrainConfig: num_envs * num_steps_per_env must be >= num_mini_batches")
        from warphop.rl.noise import BETA_RANGE, DISTRIBUTIONS

        if self.action_noise not in DISTRIBUTIONS:
            raise ValueError(f"TrainConfig.action_noise must be one of {list(DISTRIBUTIONS)}, got {self.action_noise!r}")
        if not BETA_RANGE[0] <= self.noise_beta <= BETA_RANGE[1]:
            raise ValueError(f"TrainConfig.noise_beta must lie in {list(BETA_RANGE)}, got {self.noise_beta}")
        if self.noise_seq_len < 2:
            raise ValueError(f"TrainConfig.noise_seq_len must be >= 2, got {self.noise_seq_len}")
        if self.select_by not in ("apex", "power"):
            raise ValueError(f"TrainConfig.select_by must be 'apex' or 'power', got {self.select_by!r}")
        if self.noise_collective_std <= 0:
            raise ValueError(f"TrainConfig.noise_collective_std must be > 0, got {self.noise_collective_std}")
        if self.clipped_likelihood and self.action_noise != "white":
            raise ValueError(f"TrainConfig.clipped_likelihood needs action_noise = 'white', got {self.action_noise!r}")
        if self.anchor_epochs < 0 or self.anchor_learning_rate <= 0:
            raise ValueError(f"TrainConfig.anchor_epochs must be >= 0 and anchor_learning_rate > 0, got "
                             f"{self.anchor_epochs}, {self.anchor_learning_rate}")
        if self.init_noise_std <= 0 or self.learning_rate <= 0:
            raise ValueError(f"TrainConfig.init_noise_std and learning_rate must be > 0, got {self.init_noise_std}, "
                             f"{self.learning_rate}")

    def _distribution_cfg(self, modes: list[list[float]] | None) -> dict:
        base = {"init_std": self.init_noise_std, "std_type": "scalar", "learn_std": self.learn_noise_std}
        if self.action_noise == "white":
            if self.clipped_likelihood:
                return {"class_name": "warphop.rl.noise:ClippedGaussianDistribution", **base}
            return {"class_name": "GaussianDistribution", **base}
        cfg = {"class_name": "warphop.rl.noise:ColoredGaussianDistribution", **base, "beta": self.noise_beta,
               "seq_len": self.noise_seq_len}
        if self.action_noise in ("modes", "collective"):
            if modes is None:
                raise ValueError(f"TrainConfig.action_noise = {self.action_noise!r} needs the asset's motor modes "
                                 "(to_rsl_rl(modes=warphop.rl.noise.motor_modes(asset)))")
            cfg.update(basis=modes, mode_betas=[self.noise_beta, 0.0, 0.0, 0.0],
                       mode_stds=[self.noise_collective_std] + [self.init_noise_std] * 3)
            if self.action_noise == "collective":
                cfg["active_modes"] = [True, False, False, False]
        return cfg

    def to_rsl_rl(self, modes: list[list[float]] | None = None) -> dict:
        """The ``train_cfg`` dict of rsl-rl-lib 5.5's OnPolicyRunner (``modes``: the motor-mode
        basis of the asset, :func:`warphop.rl.noise.motor_modes`; needed by ``action_noise`` =
        ``"modes"`` or ``"collective"`` and by ``anchor_epochs``, and with it the algorithm logs the
        actor's drift from its warm start per mode)."""
        return {
            "num_steps_per_env": self.num_steps_per_env,
            "save_interval": self.save_interval,
            "obs_groups": {"actor": ["policy"],
                           "critic": ["policy", "privileged"] if self.privileged_critic else ["policy"]},
            "logger": "tensorboard",
            "check_for_nan": True,
            "algorithm": {
                "class_name": "warphop.rl.algorithm:WarmStartPPO",
                "frozen_actor_updates": self.critic_warmup_iterations,
                "mode_basis": modes,
                "anchor_epochs": self.anchor_epochs,
                "anchor_learning_rate": self.anchor_learning_rate,
                "num_learning_epochs": self.num_learning_epochs,
                "num_mini_batches": self.num_mini_batches,
                "clip_param": self.clip_param,
                "gamma": self.gamma,
                "lam": self.lam,
                "value_loss_coef": self.value_loss_coef,
                "entropy_coef": self.entropy_coef,
                "learning_rate": self.learning_rate,
                "max_grad_norm": self.max_grad_norm,
                "schedule": self.schedule,
                "desired_kl": self.desired_kl,
                "use_clipped_value_loss": self.clipped_value_loss,
            },
            "actor": {
                "class_name": "MLPModel" if self.action_noise == "white" else "warphop.rl.noise:NoiseStateMLPModel",
                "hidden_dims": list(self.actor_hidden),
                "activation": "elu",
                "obs_normalization": self.obs_normalization,
                "distribution_cfg": self._distribution_cfg(modes),
            },
            "critic": {
                "class_name": "MLPModel",
                "hidden_dims": list(self.critic_hidden),
                "activation": "elu",
                "obs_normalization": self.obs_normalization,
            },
        }


PRESETS: dict[str, dict] = {
    # Table II exactly: 4096 x 256 x 250 = 262,144,000 transitions
    "paper": {},
    # two CPU cores: fewer environments and shorter rollouts, same networks and PPO constants
    # (docs/ppo.md, "Why the `cpu` preset warm-starts" and "Levers, one at a time")
    "cpu": {"num_envs": 1024, "num_steps_per_env": 48, "max_iterations": 30, "bc_teacher": "pid",
            "bc_dagger_rounds": 0, "critic_warmup_iterations": 10, "init_noise_std": 0.05,
            "entropy_coef": 0.0, "learning_rate": 1.0e-4, "curriculum_max": 0.0, "save_interval": 5,
            "select_best": True},
    # PPO fine-tuning of the shipped PID clone with the levers that measured best one at a time
    # (docs/ppo.md, "Levers, one at a time"): privileged critic, KL target 0.003, selection by power
    "finetune": {"num_envs": 1024, "num_steps_per_env": 48, "max_iterations": 300,
                 "init_actor": "assets/policy/pid_clone.pt", "critic_warmup_iterations": 10,
                 "init_noise_std": 0.05, "entropy_coef": 0.0, "learning_rate": 1.0e-4, "desired_kl": 0.003,
                 "privileged_critic": True, "curriculum_max": 0.0, "save_interval": 10, "select_best": True,
                 "select_by": "power"},
}


def preset(name: str, **overrides) -> TrainConfig:
    """A :class:`TrainConfig` from a preset name plus field overrides."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; choose one of {sorted(PRESETS)}")
    cfg = TrainConfig(preset=name, **PRESETS[name])
    for k, v in overrides.items():
        if not hasattr(cfg, k):
            raise ValueError(f"TrainConfig has no field {k!r}")
        setattr(cfg, k, v)
    cfg.validate()
    return cfg
