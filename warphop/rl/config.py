"""Training configuration: :class:`TrainConfig` (PPO, one flat dataclass) with its presets
(``paper`` = Table II, ``cpu``, ``finetune``), and :class:`APGConfig` (``train --algo apg``).
These modules import neither torch nor Warp: ``warphop train --help`` is generated from them.

``TrainConfig.to_rsl_rl()`` builds the dict that rsl-rl-lib 5.5's ``OnPolicyRunner`` expects
(its schema changes between releases; pyproject pins 5.5.1).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Literal

from warphop.task import RESET

__all__ = ["TrainConfig", "APGConfig", "PRESETS", "preset"]


@dataclasses.dataclass
class TrainConfig:
    """PPO and run settings. Defaults are the paper's Table II; see ``PRESETS``."""

    preset: str = "paper"
    """Name of the preset these values came from (written into the run record): ``paper`` (Table II),
    ``cpu`` or ``finetune`` (``PRESETS``). On the command line the preset's values are the defaults
    of every other option (``warphop train --preset paper --help`` shows them)."""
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
    eff_force_range: tuple[float, float] | None = None
    """Training range of the thrust effectiveness eta_F (F_z / eta_F applied, drawn per episode;
    ``EnvConfig.eff_force_range``); None = the asset's, the paper's U[0.95, 1.05] (§II-C). A wider
    upper bound trains for the battery's sag: Fig. 8's endurance run weakens the thrust to
    eta_F = 1.24 before the PID falls (docs/ppo.md, "Endurance")."""
    eff_torque_range: tuple[float, float] | None = None
    """Training range of each torque effectiveness eta_tau,j (``EnvConfig.eff_torque_range``); None =
    the asset's, the paper's U[0.9, 1.1]."""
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
        for name in (
            "num_envs",
            "num_steps_per_env",
            "max_iterations",
            "num_learning_epochs",
            "num_mini_batches",
            "save_interval",
        ):
            if getattr(self, name) < 1:
                raise ValueError(f"TrainConfig.{name} must be >= 1, got {getattr(self, name)}")
        if not 0.0 <= self.curriculum_max <= 1.0:
            raise ValueError(f"TrainConfig.curriculum_max must be in [0, 1], got {self.curriculum_max}")
        for name in ("eff_force_range", "eff_torque_range"):
            r = getattr(self, name)
            if r is not None and (len(r) != 2 or not all(math.isfinite(x) for x in r) or not 0.0 < r[0] <= r[1]):
                raise ValueError(f"TrainConfig.{name} must be (low, high) with 0 < low <= high, got {r}")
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
            raise ValueError(
                f"TrainConfig.anchor_epochs must be >= 0 and anchor_learning_rate > 0, got "
                f"{self.anchor_epochs}, {self.anchor_learning_rate}"
            )
        if self.init_noise_std <= 0 or self.learning_rate <= 0:
            raise ValueError(
                f"TrainConfig.init_noise_std and learning_rate must be > 0, got {self.init_noise_std}, " f"{self.learning_rate}"
            )

    def _distribution_cfg(self, modes: list[list[float]] | None) -> dict:
        base = {"init_std": self.init_noise_std, "std_type": "scalar", "learn_std": self.learn_noise_std}
        if self.action_noise == "white":
            if self.clipped_likelihood:
                return {"class_name": "warphop.rl.noise:ClippedGaussianDistribution", **base}
            return {"class_name": "GaussianDistribution", **base}
        cfg = {
            "class_name": "warphop.rl.noise:ColoredGaussianDistribution",
            **base,
            "beta": self.noise_beta,
            "seq_len": self.noise_seq_len,
        }
        if self.action_noise in ("modes", "collective"):
            if modes is None:
                raise ValueError(
                    f"TrainConfig.action_noise = {self.action_noise!r} needs the asset's motor modes "
                    "(to_rsl_rl(modes=warphop.rl.noise.motor_modes(asset)))"
                )
            cfg.update(
                basis=modes,
                mode_betas=[self.noise_beta, 0.0, 0.0, 0.0],
                mode_stds=[self.noise_collective_std] + [self.init_noise_std] * 3,
            )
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
            "obs_groups": {"actor": ["policy"], "critic": ["policy", "privileged"] if self.privileged_critic else ["policy"]},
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
    "cpu": {
        "num_envs": 1024,
        "num_steps_per_env": 48,
        "max_iterations": 30,
        "bc_teacher": "pid",
        "bc_dagger_rounds": 0,
        "critic_warmup_iterations": 10,
        "init_noise_std": 0.05,
        "entropy_coef": 0.0,
        "learning_rate": 1.0e-4,
        "curriculum_max": 0.0,
        "save_interval": 5,
        "select_best": True,
    },
    # PPO fine-tuning of the shipped PID clone with the levers that measured best one at a time
    # (docs/ppo.md, "Levers, one at a time"): privileged critic, KL target 0.003, selection by power
    "finetune": {
        "num_envs": 1024,
        "num_steps_per_env": 48,
        "max_iterations": 300,
        "init_actor": "assets/policy/pid_clone.pt",
        "critic_warmup_iterations": 10,
        "init_noise_std": 0.05,
        "entropy_coef": 0.0,
        "learning_rate": 1.0e-4,
        "desired_kl": 0.003,
        "privileged_critic": True,
        "curriculum_max": 0.0,
        "save_interval": 10,
        "select_best": True,
        "select_by": "power",
    },
    # PPO on the collective mode only, the attitude outputs anchored to the clone, Monte Carlo
    # advantages (lambda 1) and four times the finetune batch: the first recipe whose checkpoints
    # keep the fixed-set reward while the power falls (docs/ppo.md, "A fixed evaluation set")
    "collective": {
        "num_envs": 1024,
        "num_steps_per_env": 192,
        "max_iterations": 80,
        "init_actor": "assets/policy/pid_clone.pt",
        "critic_warmup_iterations": 10,
        "init_noise_std": 0.05,
        "entropy_coef": 0.0,
        "learning_rate": 1.0e-4,
        "desired_kl": 0.003,
        "privileged_critic": True,
        "action_noise": "collective",
        "noise_beta": 0.0,
        "noise_collective_std": 0.2,
        "anchor_epochs": 1,
        "lam": 1.0,
        "curriculum_max": 0.0,
        "save_interval": 10,
        "select_best": True,
        "select_by": "power",
    },
}
# the collective recipe from the behaviour clone of a burst-shaped PID (full-duty stance from
# before touchdown, partial-duty tail, low aerial baseline: the minimum-energy hop's shape)
# instead of the paper's PID (docs/ppo.md, "The burst-shaped teacher")
PRESETS["burst"] = {**PRESETS["collective"], "init_actor": "assets/policy/burst_clone.pt"}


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


@dataclasses.dataclass
class APGConfig:
    """Settings of ``warphop train --algo apg``. The defaults are the collective recipe of
    docs/apg.md: 128-step windows, the trust-region step on the collective mode, no critic in the
    actor's objective; it fits two CPU cores. The shipped ``assets/policy/apg_hopper.pt`` is these
    defaults with ``gradient_modes = "all"``, ``action_step = 0.0045``, ``critic_iterations = 0``
    and ``critic_warmup_iterations = 0`` from ``assets/policy/burst_clone.pt`` (docs/apg.md)."""

    preset: str = "apg"
    """Name written into the run record and the checkpoint (``train_cfg.preset``)."""
    num_envs: int = 256
    """Hoppers rolled out in parallel."""
    horizon: int = 128
    """Control steps per differentiable window (1.28 s at 100 Hz: longer than a hop cycle at 1.5 m,
    so every window holds a touchdown, a stance and an apex)."""
    max_iterations: int = 150
    """Windows (actor updates)."""
    gamma: float = 0.99
    """Discount per control step."""
    lam: float = 0.95
    """TD(lambda) of the critic targets."""
    actor_lr: float = 1.0e-4
    """Adam learning rate of the actor."""
    critic_lr: float = 1.0e-3
    """Adam learning rate of the critic."""
    critic_iterations: int = 8
    """Critic mini-batch steps per window; 0 = no critic (only without ``bootstrap``, whose objective
    is the window's return alone: the critic is then a diagnostic, and fitting it takes about half of
    each window's time on a CPU core)."""
    critic_mini_batches: int = 4
    """Mini-batches the window's samples are split into for each critic step."""
    target_alpha: float = 0.2
    """Target critic update V' <- alpha V' + (1 - alpha) V after each window."""
    max_grad_norm: float = 1.0
    """Clip of the actor's gradient norm."""
    actor_step: Literal["adam", "trust"] = "trust"
    """How the actor moves along its gradient: ``adam`` (Adam with ``actor_lr``, SHAC's choice) or
    ``trust`` (a step that changes the actor's mean actions on the window's own observations by an
    RMS of ``action_step``: a KL trust region, as the reward tuner's look-ahead step)."""
    action_step: float = 0.003
    """RMS change of the mean action per ``trust`` step (actions in [-1, 1])."""
    bootstrap: bool = False
    """Add the target critic's value at the window's end to the actor's objective (SHAC); False =
    the window's discounted return alone."""
    gradient_modes: Literal["all", "collective"] = "collective"
    """Which motor modes the reward's gradient may move: ``all``, or ``collective`` (the cotangent of
    the actions is projected on the collective mode of the asset's rotor layout, so the window's
    gradient asks only for changes of total thrust; the roll / pitch / yaw loop stays the starting
    actor's, up to the side effects of shared weights, which ``anchor_weight`` holds back)."""
    attitude_gradient: float = 0.0
    """With ``gradient_modes = "collective"``: the factor left on the roll / pitch / yaw components
    of the action cotangent (0 = the collective alone, 1 = the full gradient)."""
    anchor_weight: float = 0.0
    """Weight of the mean squared change of the roll / pitch / yaw mode outputs from the starting
    actor on the window's observations, added to the actor's loss (0 = none)."""
    critic_warmup_iterations: int = 50
    """First windows that fit only the critic (the actor stays as it started): with ``bootstrap`` the
    window-end value V' enters the actor's loss with its gradient, and an untrained critic's
    gradient is noise. Without it the warm-up only delays the first actor step; the default keeps it
    because the shipped policy was trained with it."""
    actor_hidden: tuple[int, ...] = (256, 128)
    """Actor MLP hidden layers (ELU), as PPO's."""
    critic_hidden: tuple[int, ...] = (256, 128)
    """Critic MLP hidden layers (ELU)."""
    init_actor: str = "assets/policy/pid_clone.pt"
    """Start the actor (weights and frozen observation normaliser) from this checkpoint; "" = a
    random actor whose normaliser is fitted on its own first rollout."""
    episode_s: float = 15.0
    """Episodes restart after this long (checked between windows) [s]."""
    target_z_range: tuple[float, float] = RESET.target_z
    """Commanded apex heights [m] (§II-L)."""
    init_z_range: tuple[float, float] = RESET.init_z
    """Drop heights [m] (§II-L)."""
    randomize: bool = True
    """Delay, tau_m and effectiveness drawn per episode from the asset's actuation distribution
    (``asset.actuation``, §II-C), as in training; False = its nominal values."""
    obs_noise_std: float = 0.01
    """Observation noise of the actor's input (§II-D)."""
    action_noise_std: float = 0.0
    """Std of Gaussian noise added to the actor's mean action in the rollouts (reparameterised:
    the gradient passes through it); 0 = deterministic rollouts."""
    reward_weights: str = ""
    """JSON of reward weights for the actor's objective (the format of ``warphop train
    --reward-weights``: ``assets/reward_weights_tuned.json`` or a flat ``{"w_A": 16.0}``); "" = the
    paper's (Table III, eq. 10-18). The validation batch and every evaluation keep the paper's."""
    hover_z: float = 0.05
    """Smooth surrogate temperature of 1[z > z_hov] in the hover penalty [m] (0 = the env's hard
    indicator)."""
    hover_v: float = 0.05
    """Smooth surrogate temperature of 1[|v_z| < v_hov] [m/s]."""
    eval_interval: int = 25
    """Evaluate the deterministic actor on a fixed validation batch every this many iterations."""
    eval_s: float = 8.0
    """Length of the validation rollout [s] (24 hoppers, 1.0-1.5 m, nominal actuation, plant on)."""
    save_interval: int = 25
    """Write ``model_<it>.pt`` every this many iterations (and at the end)."""
    select_best: bool = True
    """After training, evaluate the saved checkpoints (``warphop evaluate`` at 1.0 / 1.3 / 1.5 m)
    and make the best by ``select_by`` ``policy.pt``."""
    select_by: Literal["apex", "power"] = "power"
    """``apex`` or ``power`` (see ``TrainConfig.select_by``)."""
    select_apex_error: float = 0.06
    """Apex-error bound [m] of ``select_by = "power"``."""
    seed: int = 42
    """Seeds the actor/critic initialisation, resets, actuation draws and noise."""
    device: str = "cpu"
    """Warp / torch device."""
    torch_threads: int = 0
    """torch intra-op threads (0 = torch's default)."""
    # fields the shared checkpoint format reads (``warphop.rl.policy.load_actor_model``, export)
    obs_normalization: bool = True
    """The actor normalises its input (always, as PPO's)."""
    init_noise_std: float = 0.05
    """Std stored in the checkpoint's Gaussian head (unused by APG, read by PPO fine-tuning)."""
    variant: str = "full"
    """Reward variant (APG trains on the full reward)."""

    def validate(self) -> "APGConfig":
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            vals = v if isinstance(v, tuple) else (v,)
            if any(isinstance(x, float) and not math.isfinite(x) for x in vals):
                raise ValueError(f"APGConfig.{f.name} must be finite, got {v}")
        if self.critic_warmup_iterations < 0:
            raise ValueError(f"APGConfig.critic_warmup_iterations must be >= 0, got {self.critic_warmup_iterations}")
        for name in (
            "num_envs",
            "horizon",
            "max_iterations",
            "critic_mini_batches",
            "eval_interval",
            "save_interval",
        ):
            if getattr(self, name) < 1:
                raise ValueError(f"APGConfig.{name} must be >= 1, got {getattr(self, name)}")
        if self.critic_iterations < 0:
            raise ValueError(f"APGConfig.critic_iterations must be >= 0, got {self.critic_iterations}")
        if self.critic_iterations == 0 and self.bootstrap:
            raise ValueError(
                "APGConfig.critic_iterations = 0 (no critic) cannot go with bootstrap = True: the actor's "
                "objective would add an untrained critic's value"
            )
        for name in ("gamma", "lam", "target_alpha"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"APGConfig.{name} must lie in [0, 1], got {getattr(self, name)}")
        for name in ("actor_lr", "critic_lr", "max_grad_norm", "episode_s", "eval_s"):
            if getattr(self, name) <= 0:
                raise ValueError(f"APGConfig.{name} must be > 0, got {getattr(self, name)}")
        if self.action_noise_std < 0 or self.obs_noise_std < 0:
            raise ValueError("APGConfig.action_noise_std and obs_noise_std must be >= 0")
        if self.actor_step not in ("adam", "trust"):
            raise ValueError(f"APGConfig.actor_step must be 'adam' or 'trust', got {self.actor_step!r}")
        if self.action_step <= 0:
            raise ValueError(f"APGConfig.action_step must be > 0, got {self.action_step}")
        if self.gradient_modes not in ("all", "collective"):
            raise ValueError(f"APGConfig.gradient_modes must be 'all' or 'collective', got {self.gradient_modes!r}")
        if not 0.0 <= self.attitude_gradient <= 1.0:
            raise ValueError(f"APGConfig.attitude_gradient must lie in [0, 1], got {self.attitude_gradient}")
        if self.anchor_weight < 0:
            raise ValueError(f"APGConfig.anchor_weight must be >= 0, got {self.anchor_weight}")
        if self.select_by not in ("apex", "power"):
            raise ValueError(f"APGConfig.select_by must be 'apex' or 'power', got {self.select_by!r}")
        if self.variant != "full":
            raise ValueError(f"APGConfig.variant: APG trains on the full reward only, got {self.variant!r}")
        if self.reward_weights:
            from warphop.tuning.reward_config import RewardWeightsError, load_reward_weights

            try:
                load_reward_weights(self.reward_weights)
            except RewardWeightsError as exc:
                raise ValueError(f"APGConfig.reward_weights: {exc}") from None
        return self
