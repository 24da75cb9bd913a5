"""Vectorised hopping environment for PPO (paper §II-D to §II-J, §II-L), an rsl-rl-lib ``VecEnv``.

Per control step (10 ms), with everything on the simulator's device:

1. reject non-finite actions (naming the environments), clip a_t to [-1, 1] and map it to
   u_target = 0.5 a_t + 0.5 (eq. 5);
2. the delayed command u_target[t-d] (the PWM the ESCs see, ``power_input``) feeds the frozen
   history-aware power estimator or, for the Power Proxy ablation, P = k sum u_i^2 of the same
   command (k from the estimator's record, computed on that signal: ``warphop power proxy``);
3. one fused physics launch (``Simulator.step``);
4. one reward launch (``kernels/env.py``): every term of eq. 20-21, terminations;
5. resets of terminated / timed-out environments (curriculum of §II-L; actuation randomisation of
   §II-C drawn from the asset's :class:`~warphop.actuation.ActuationDistribution`);
6. one observation launch (``kernels/observation.py``): the 37-d o_t with N(0, 0.01^2) noise.

Observations come back as a ``TensorDict`` with two groups: ``"policy"``, the paper's o_t (the
actor's only input), and ``"privileged"`` (``warphop.observation.privileged_layout``: the noise-free
state, the realized and pending motor commands, the episode's tau_m, delay and effectiveness, and
P_hat), which a training preset may add to the critic's input (asymmetric actor-critic).
``extras["time_outs"]`` flags 15 s time-outs (so PPO bootstraps them), ``extras["log"]`` carries
``Episode_Reward/<term>`` (mean per-second return of each term over the episodes that ended this
step, Isaac Lab's convention), ``Episode_Termination/*`` and ``Curriculum/difficulty``.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Literal

import torch
import warp as wp
from rsl_rl.env import VecEnv
from tensordict import TensorDict

from warphop.asset import HopperAsset, load_asset
from warphop.kernels.env import RewardParams, horizontal_distance, make_hop_reward
from warphop.kernels.plant import delayed_command
from warphop.observation import HISTORY, OBS_DIM, observe, privileged_layout
from warphop.sim import SimConfig, Simulator
from warphop.task import CONFIG_PARAMS, PARAMS, RESET, TASK, TERM_NAMES, Task, control_step

__all__ = [
    "EnvConfig",
    "HopperEnv",
    "VARIANTS",
    "ACTUATION_FIELDS",
    "make_reward_params",
    "curriculum_difficulty",
    "resolve_actuation",
]

VARIANTS = ("full", "no_energy", "no_efficiency", "power_proxy")
"""The paper's ablations (§II-J): Full, No Energy (w_E = w_A = 0), No Efficiency
(lambda_P = lambda_air = lambda_hov = 0), Power Proxy (P_hat = k sum u_i^2)."""


@dataclasses.dataclass
class EnvConfig:
    """Every number of the env; defaults are the paper's (Table II, Table III, §II-F to §II-L)."""

    num_envs: int = 4096
    """Parallel environments (Table II: 4096)."""
    episode_s: float = 15.0
    """Episode length [s] (15 s, §II-B); reaching it is a time-out, not a termination."""
    obs_noise_std: float = 0.01
    """Std of the zero-mean Gaussian noise added to every observation entry (§II-D)."""
    variant: Literal["full", "no_energy", "no_efficiency", "power_proxy"] = "full"
    """Reward ablation (§II-J)."""
    seed: int = 0
    """Seeds resets, randomisation and observation noise (actions are seeded by the trainer)."""
    device: str = "cpu"
    """Warp / torch device."""
    asset: str | None = None
    """USD asset path (default: the shipped assets/usd/hopper.usda)."""
    estimator: str | None = None
    """Power estimator checkpoint (default: the shipped assets/power_estimator.pt)."""
    proxy_k: float | None = None
    """Power Proxy gain k [W]; None = from the estimator's record (the ``power_proxy`` entry of the
    JSON beside ``estimator``, written by ``warphop power proxy --write``). The power_proxy variant's
    ``HopperEnv.cfg`` holds the resolved number."""
    substeps: int = 8
    """Physics substeps per control step."""

    # --- reset distribution and curriculum (§II-L, Table II) ---
    target_z_range: tuple[float, float] = RESET.target_z
    """Commanded apex height z* [m], uniform."""
    init_z_range: tuple[float, float] = RESET.init_z
    """Initial drop height of the COM [m], uniform."""
    reset_xy_radius: float = RESET.xy_radius
    """Largest horizontal start offset from the target at full difficulty [m] (area-uniform disk)."""
    reset_tilt: float = RESET.tilt
    """Largest initial roll/pitch at full difficulty [rad] (uniform in +-)."""
    reset_yaw: float = RESET.yaw
    """Largest initial yaw at full difficulty [rad] (uniform in +-)."""
    curriculum_start: float = 0.4
    """Fraction of training at which the difficulty starts to rise from 0."""
    curriculum_end: float = 0.8
    """Fraction of training at which the difficulty reaches 1 (then stays)."""
    curriculum_steps: int = 0
    """Env steps that make up 100% of training (the trainer sets it); 0 = full difficulty now."""
    curriculum_max: float = 1.0
    """Cap on the difficulty d in [0, 1] (1 = the paper's full reset distribution). The ``cpu``
    training preset sets 0: see docs/ppo.md, "Why the `cpu` preset warm-starts" (curriculum capped at 0)."""

    # --- actuation randomisation (§II-C, Table II); None = the asset's value (asset.actuation) ---
    randomize: bool = True
    """Sample delay, tau_m and effectiveness per episode; False = the play protocol's nominal values."""
    delay_range: tuple[int, int] | None = None
    """Motor command delay d [control steps], uniform integers inclusive; None = the asset's
    ``warphop:motorDelayRange``."""
    motor_tau_range: tuple[float, float] | None = None
    """Motor time constant tau_m [s], uniform; None = the asset's ``warphop:motorTimeConstantRange``."""
    eff_force_range: tuple[float, float] | None = None
    """Thrust effectiveness eta_F (F_z / eta_F applied); None = the asset's
    ``warphop:thrustEffectivenessRange``."""
    eff_torque_range: tuple[float, float] | None = None
    """Torque effectiveness eta_tau,x/y/z, each independent; None = the asset's
    ``warphop:torqueEffectivenessRange``."""
    nominal_delay: int | None = None
    """Delay [steps] when not randomising (play protocol); None = the asset's ``warphop:motorDelaySteps``."""
    nominal_motor_tau: float | None = None
    """tau_m [s] when not randomising (play protocol); None = the asset's ``warphop:motorTimeConstant``.
    ``HopperEnv.cfg`` holds the six resolved numbers, so a checkpoint's ``env_cfg`` records them."""

    # --- Energy-Manifold Shaping (§II-F) ---
    w_E: float = PARAMS["w_E"]
    """Energy-reward weight."""
    sigma_E: float = PARAMS["sigma_E"]
    """Energy-reward scale [m^2/s^2]."""
    w_A: float = PARAMS["w_A"]
    """Apex-anchor weight."""
    sigma_z: float = PARAMS["sigma_z"]
    """Apex-anchor height scale [m]."""
    sigma_v: float = PARAMS["sigma_v"]
    """Apex-anchor vertical-speed scale [m/s]."""

    # --- Efficiency Shaping (§II-H) ---
    lambda_P: float = PARAMS["lambda_P"]
    """Weight of the estimated electrical power [1/W]."""
    lambda_air: float = PARAMS["lambda_air"]
    """Extra weight of airborne estimated power [1/W]."""
    lambda_hov: float = PARAMS["lambda_hov"]
    """Penalty of airborne near-stationarity."""
    z_hov: float = PARAMS["z_hov"]
    """Height above which near-stationarity counts as hovering [m]."""
    v_hov: float = PARAMS["v_hov"]
    """Vertical speed below which the hopper counts as stationary [m/s]."""

    # --- baseline terms, eq. 20-21 (weights as they enter the sum) ---
    w_surv: float = PARAMS["w_surv"]
    """Survival."""
    w_dxy: float = PARAMS["w_dxy"]
    """exp(-d_xy / 0.5)."""
    w_dz: float = PARAMS["w_dz"]
    """exp(-|z* - z| / 0.4)."""
    w_yaw: float = PARAMS["w_yaw"]
    """Squared wrapped yaw error."""
    w_att: float = PARAMS["w_att"]
    """Near-ground attitude term r_att (eq. 19)."""
    w_omega: float = PARAMS["w_omega"]
    """Squared body rate."""
    w_lazy: float = PARAMS["w_lazy"]
    """1[z < 0.30 m]."""
    w_xy_err: float = PARAMS["w_xy_err"]
    """min(d_xy, 1)."""
    w_goal: float = PARAMS["w_goal"]
    """1[d_xy < 0.35 m]."""
    w_lat: float = PARAMS["w_lat"]
    """Squared horizontal speed."""
    w_rate: float = PARAMS["w_rate"]
    """Squared action increment."""
    w_progress: float = PARAMS["w_progress"]
    """clip(d_xy,t-1 - d_xy,t, -1, 1), outside the dt bracket."""
    w_term: float = PARAMS["w_term"]
    """Termination, outside the dt bracket."""
    term_z: float = PARAMS["term_z"]
    """Terminate below this COM height [m]."""
    term_tilt: float = PARAMS["term_tilt"]
    """Terminate above this q_x^2 + q_y^2."""

    def validate(self) -> None:
        """Raise ValueError naming the first bad field."""
        if self.num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {self.num_envs}")
        if self.variant not in VARIANTS:
            raise ValueError(f"variant must be one of {VARIANTS}, got {self.variant!r}")
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            vals = v if isinstance(v, tuple) else (v,)
            if any(isinstance(x, float) and not math.isfinite(x) for x in vals):
                raise ValueError(f"EnvConfig.{f.name} must be finite, got {v}")
        for name in ("target_z_range", "init_z_range", "delay_range", "motor_tau_range", "eff_force_range", "eff_torque_range"):
            if getattr(self, name) is None:
                continue
            lo, hi = getattr(self, name)
            if lo > hi:
                raise ValueError(f"EnvConfig.{name} must be (low, high) with low <= high, got {(lo, hi)}")
        if not 0.0 <= self.curriculum_start <= self.curriculum_end <= 1.0:
            raise ValueError(
                "EnvConfig needs 0 <= curriculum_start <= curriculum_end <= 1, got "
                f"{self.curriculum_start}, {self.curriculum_end}"
            )
        if not 0.0 <= self.curriculum_max <= 1.0:
            raise ValueError(f"EnvConfig.curriculum_max must be in [0, 1], got {self.curriculum_max}")
        if self.episode_s <= 0 or self.obs_noise_std < 0:
            raise ValueError(
                f"EnvConfig.episode_s must be > 0 and obs_noise_std >= 0, got {self.episode_s}, " f"{self.obs_noise_std}"
            )


ACTUATION_FIELDS = ("delay_range", "nominal_delay", "motor_tau_range", "nominal_motor_tau", "eff_force_range", "eff_torque_range")
"""EnvConfig fields that override the asset's actuation distribution (None = the asset's)."""


def resolve_actuation(cfg: EnvConfig, asset: HopperAsset):
    """The asset's :class:`~warphop.actuation.ActuationDistribution` with ``cfg``'s explicit overrides."""
    try:
        return asset.actuation.replace(**{k: getattr(cfg, k) for k in ACTUATION_FIELDS})
    except ValueError as exc:
        raise ValueError(f"EnvConfig: {exc}") from None


def make_reward_params(cfg: EnvConfig, dt: float, g: float, task: Task | None = None) -> RewardParams:
    """The reward kernel's parameter struct of ``task`` (default the paper's, ``warphop.task.TASK``)
    with ``cfg``'s reward numbers; the ablation variant zeroes its module's weights."""
    return (task or TASK).configured(cfg).reward_params(dt, g)


def curriculum_difficulty(step: int, total_steps: int, start: float = 0.4, end: float = 0.8) -> float:
    """Difficulty in [0, 1]: 0 through ``start`` of training, linear to 1 at ``end``, then 1 (§II-L).

    ``total_steps`` <= 0 means no schedule (difficulty 1).
    """
    if total_steps <= 0:
        return 1.0
    frac = step / total_steps
    if end <= start:
        return float(frac >= start)
    return float(min(max((frac - start) / (end - start), 0.0), 1.0))


class HopperEnv(VecEnv):
    """N hoppers, each commanded to hop at its apex target; an rsl-rl-lib ``VecEnv``.

    Attributes used by rsl-rl: ``num_envs``, ``num_actions`` (4), ``max_episode_length`` (1500
    steps), ``episode_length_buf`` (N,) int64, ``device``, ``cfg``.
    Useful to researchers: ``sim`` (the :class:`Simulator`), ``state`` (the current
    :class:`State`), ``target`` (N, 3) [m] torch view, ``power_hat`` (N,) [W] of the last step,
    ``terms`` (N, len(task.terms)) last step's reward contributions (columns ``term_names``).

    ``task``: the reward terms and numbers (``warphop.task.Task``; default the paper's,
    ``warphop.task.TASK``); ``cfg``'s reward fields that differ from the paper's values and its
    ablation variant apply on top, and ``self.cfg`` records the numbers in use.
    """

    num_actions = 4
    term_names = TERM_NAMES
    """Column names of ``terms`` (the task's terms; the paper's by default)."""
    auto_reset = True
    """Reset terminated and timed-out environments inside ``step`` (rsl-rl's contract); teacher
    data collection turns it off and masks finished environments itself."""
    difficulty_override: float | None = None
    """Fix the curriculum difficulty (evaluation, teacher data); None follows the schedule."""

    def __init__(self, cfg: EnvConfig | None = None, asset: HopperAsset | None = None, task: Task | None = None):
        cfg = cfg or EnvConfig()
        cfg.validate()
        base = task or TASK
        self.task = base.configured(cfg)
        """The reward terms and numbers of this env (``warphop.task.Task``, the ablation applied)."""
        self.term_names = self.task.terms
        self.asset = asset or load_asset(cfg.asset)
        self.actuation_dist = resolve_actuation(cfg, self.asset)
        """Per-episode actuation distribution (asset's, with the config's overrides)."""
        resolved = self.actuation_dist.as_dict()
        numbers = base.configured(dataclasses.replace(cfg, variant="full")).params  # before the ablation's zeros
        resolved.update({k: numbers[k] for k in CONFIG_PARAMS})
        if cfg.variant == "power_proxy" and cfg.proxy_k is None:
            from warphop.power.proxy import recorded_k

            resolved["proxy_k"] = recorded_k(cfg.estimator)
        self.cfg = cfg = dataclasses.replace(cfg, **resolved)
        self.sim = Simulator(cfg.num_envs, self.asset, SimConfig(substeps=cfg.substeps), device=cfg.device)
        self.num_envs = n = cfg.num_envs
        self.dt = self.sim.dt
        self.device = wp.device_to_torch(self.sim.device)
        dev = self.device
        lo, hi = cfg.delay_range
        if lo < 0 or hi > self.sim.actuation.max_delay or cfg.nominal_delay > self.sim.actuation.max_delay:
            raise ValueError(
                f"EnvConfig.delay_range {cfg.delay_range} / nominal_delay {cfg.nominal_delay} outside "
                f"the asset's warphop:motorDelayRange [0, {self.sim.actuation.max_delay}]"
            )
        self.max_episode_length = int(round(cfg.episode_s / self.dt))
        self.episode_length_buf = torch.zeros(n, dtype=torch.long, device=dev)
        self.common_step_counter = 0
        self.gen = torch.Generator(device=dev)
        self.gen.manual_seed(int(cfg.seed))
        self._noise_seed = int(cfg.seed) * 1_000_003

        # simulator state (double buffered) and control; torch views are zero-copy
        self._states = [self.sim.state(), self.sim.state()]
        self._views = [s.torch() for s in self._states]
        self._cur = 0
        self.control = self.sim.control()
        self._u_target = wp.to_torch(self.control.u_target)  # (N, 4)
        act = self.sim.actuation
        self._act = {
            "tau": wp.to_torch(act.motor_tau),
            "delay": wp.to_torch(act.motor_delay),
            "eta_f": wp.to_torch(act.eff_force),
            "eta_t": wp.to_torch(act.eff_torque),
        }

        # env buffers (torch, shared with Warp without copies)
        self.target = torch.zeros(n, 3, device=dev)
        self.action_hist = torch.zeros(n, 4 * HISTORY, device=dev)  # a_{t-5..t-1}, oldest first
        self.action = torch.zeros(n, 4, device=dev)
        self.power_hat = torch.zeros(n, device=dev)
        self.d_xy_prev = torch.zeros(n, device=dev)
        n_terms = len(self.term_names)
        self.terms = torch.zeros(n, n_terms, device=dev)
        self.reward = torch.zeros(n, device=dev)
        self.terminated = torch.zeros(n, dtype=torch.bool, device=dev)
        self.obs = torch.zeros(n, OBS_DIM, device=dev)
        self.episode_sums = torch.zeros(n, n_terms, device=dev)
        self._pwm = wp.zeros(n, dtype=wp.vec4, device=self.sim.device)
        self.power_input = wp.to_torch(self._pwm).view(n, 4)
        """(N, 4) the delayed command u_target[t-d] both power arms read at the last step (a view)."""
        self._wp = {
            k: wp.from_torch(getattr(self, k), dtype=dt)
            for k, dt in (
                ("target", wp.vec3),
                ("action_hist", wp.float32),
                ("action", wp.float32),
                ("power_hat", wp.float32),
                ("d_xy_prev", wp.float32),
                ("terms", wp.float32),
                ("reward", wp.float32),
                ("terminated", wp.bool),
                ("obs", wp.float32),
            )
        }
        self._params = self.task.reward_params(self.dt, self.asset.g)
        self._hop_reward = make_hop_reward(self.task.terms, self.task.formulas)
        self.privileged_layout = privileged_layout(self.sim.model.history_len)
        self.privileged_dim = max(stop for _, stop, _ in self.privileged_layout.values())
        self.rollout_stats = RolloutStats(dev, self.term_names)

        if cfg.variant == "power_proxy":
            self.estimator = None
        else:
            from warphop.power.estimator import BatchedPowerEstimator

            self.estimator = BatchedPowerEstimator(cfg.estimator, n, dt=self.dt, device=str(dev))

        self.reset()

    # -- VecEnv API -------------------------------------------------------------------------------
    @property
    def state(self):
        return self._states[self._cur]

    @property
    def difficulty(self) -> float:
        if self.difficulty_override is not None:
            return float(self.difficulty_override)
        c = self.cfg
        return c.curriculum_max * curriculum_difficulty(
            self.common_step_counter, c.curriculum_steps, c.curriculum_start, c.curriculum_end
        )

    def get_observations(self) -> TensorDict:
        """o_t as a fresh tensor. A copy, not a view of the env's buffer: rsl-rl's ``PPO.act``
        keeps a reference to the observations it acted on and stores them only after
        ``step`` returns, so a view would be overwritten with o_{t+1} by then and PPO would fit
        a_t to the wrong observation (docs/ppo.md, "Why `get_observations()` returns a copy")."""
        return TensorDict({"policy": self.obs.clone(), "privileged": self.privileged()}, batch_size=[self.num_envs])

    def privileged(self) -> torch.Tensor:
        """The critic-only group (num_envs, ``privileged_dim``), laid out as ``privileged_layout``."""
        v, a, g = self._views[self._cur], self._act, self.asset.g
        z, vz = v["body_p"][:, 2], v["body_v"][:, 2]
        eps = g * z.clamp(min=0.0) + 0.5 * vz * vz - g * self.target[:, 2]
        return torch.cat(
            [
                v["body_p"] - self.target,
                v["body_v"],
                v["body_q"],
                v["body_w"],
                v["leg_q"][:, None],
                v["leg_qd"][:, None],
                v["contact"][:, None],
                eps[:, None],
                self.target[:, 2:3],
                v["motor_u"],
                v["motor_hist"].reshape(self.num_envs, -1),
                v["rotor_thrust"],
                a["tau"][:, None],
                a["delay"].float()[:, None],
                a["eta_f"][:, None],
                a["eta_t"],
                self.power_hat[:, None],
            ],
            1,
        )

    def reset(self) -> TensorDict:
        """Reset every environment (new targets, starts and randomisation); returns o_0."""
        self._reset_envs(torch.arange(self.num_envs, device=self.device))
        self._observe()
        return self.get_observations()

    def step(self, actions: torch.Tensor) -> tuple[TensorDict, torch.Tensor, torch.Tensor, dict]:
        """Apply a_t (num_envs, 4); return (o_{t+1}, R_t, done, extras). See the module docstring.
        The step's stages up to the reward are ``warphop.task.control_step``'s (shared with the
        differentiable ``ClosedLoop.step``)."""
        a = self._check_actions(actions)
        control_step(_BatchedStages(self), a)
        s_out = self.state
        self.action_hist[:, :-4] = self.action_hist[:, 4:].clone()
        self.action_hist[:, -4:] = self.action

        self.episode_length_buf += 1
        self.common_step_counter += 1
        self.episode_sums += self.terms
        time_outs = self.episode_length_buf >= self.max_episode_length
        dones = self.terminated | time_outs
        self.rollout_stats.add(
            self.terms, self.power_hat, s_out, self.terminated, time_outs & ~self.terminated, self.asset.total_mass * self.asset.g
        )
        extras: dict = {"time_outs": time_outs.clone(), "log": {}}
        rewards = self.reward.clone()
        if not torch.isfinite(rewards).all():
            bad = torch.nonzero(~torch.isfinite(rewards)).flatten()[:8].tolist()
            raise FloatingPointError(
                f"non-finite reward in environments {bad} (state diverged); " f"terms {self.terms[bad[0]].tolist()}"
            )
        ids = torch.nonzero(dones).flatten()
        if ids.numel() > 0 and self.auto_reset:
            self._log_episodes(ids, extras["log"], time_outs)
            self._reset_envs(ids)
        extras["log"]["Curriculum/difficulty"] = self.difficulty
        self._observe()
        return self.get_observations(), rewards, dones.long(), extras

    # -- internals --------------------------------------------------------------------------------
    def compute_reward(self, state) -> None:
        """Reward terms, R_t and terminations for the transition into ``state`` (one launch), from
        ``self.action`` (a_t), ``self.action_hist`` (a_{t-5..t-1}), ``self.power_hat`` and
        ``self.d_xy_prev`` (updated in place)."""
        w = self._wp
        wp.launch(
            self._hop_reward,
            dim=self.num_envs,
            inputs=[
                self._params,
                state.body_p,
                state.body_v,
                state.body_q,
                state.body_w,
                state.contact,
                w["target"],
                w["action"],
                w["action_hist"],
                w["power_hat"],
                w["d_xy_prev"],
            ],
            outputs=[w["terms"], w["reward"], w["terminated"]],
            device=self.sim.device,
        )

    def _check_actions(self, actions: torch.Tensor) -> torch.Tensor:
        if actions.shape != (self.num_envs, 4):
            raise ValueError(f"actions must have shape ({self.num_envs}, 4), got {tuple(actions.shape)}")
        a = actions.to(self.device, torch.float32)
        ok = torch.isfinite(a).all(1)
        if not bool(ok.all()):
            bad = torch.nonzero(~ok).flatten()
            raise ValueError(
                f"non-finite actions (NaN or inf) in {bad.numel()} environment(s): "
                f"{bad[:10].tolist()}{' ...' if bad.numel() > 10 else ''}; first: {a[bad[0]].tolist()}"
            )
        return a

    def _observe(self) -> None:
        s = self.state
        self._noise_seed += 1
        observe(
            s.body_p,
            s.body_v,
            s.body_q,
            s.body_w,
            s.leg_q,
            s.leg_qd,
            s.contact,
            self._wp["target"],
            self._wp["action_hist"],
            self._wp["obs"],
            self.cfg.obs_noise_std,
            self._noise_seed & 0x7FFFFFFF,
        )
        if not torch.isfinite(self.obs).all():
            bad = torch.nonzero(~torch.isfinite(self.obs).all(1)).flatten()[:8].tolist()
            raise FloatingPointError(f"non-finite observation in environments {bad}")

    def _log_episodes(self, ids: torch.Tensor, log: dict, time_outs: torch.Tensor) -> None:
        sums = self.episode_sums[ids].mean(0) / self.cfg.episode_s
        for k, name in enumerate(self.term_names):
            log[f"Episode_Reward/{name}"] = sums[k]
        log["Episode_Termination/fall"] = self.terminated[ids].float().sum()
        log["Episode_Termination/time_out"] = time_outs[ids].float().sum()
        log["Episode/length_s"] = self.episode_length_buf[ids].float().mean() * self.dt

    def _uniform(self, k: int, lo: float, hi: float, shape=()) -> torch.Tensor:
        return lo + (hi - lo) * torch.rand((k, *shape), generator=self.gen, device=self.device)

    def _reset_envs(self, ids: torch.Tensor) -> None:
        """New episode for ``ids``: target, start, attitude, randomisation, buffers (§II-L)."""
        c, k, dev = self.cfg, ids.numel(), self.device
        diff = self.difficulty
        z_t = self._uniform(k, *c.target_z_range)
        z0 = self._uniform(k, *c.init_z_range)
        r = c.reset_xy_radius * diff * torch.sqrt(self._uniform(k, 0.0, 1.0))  # area-uniform disk
        th = self._uniform(k, -math.pi, math.pi)
        roll = self._uniform(k, -1.0, 1.0) * c.reset_tilt * diff
        pitch = self._uniform(k, -1.0, 1.0) * c.reset_tilt * diff
        yaw = self._uniform(k, -1.0, 1.0) * c.reset_yaw * diff
        # the target sits at the env origin; the start is offset from it
        self.target[ids] = torch.stack([torch.zeros_like(z_t), torch.zeros_like(z_t), z_t], 1)
        pos = torch.stack([r * torch.cos(th), r * torch.sin(th), z0], 1)
        quat = _quat_from_euler_xyzw(roll, pitch, yaw)
        dist = self.actuation_dist
        a = dist.sample_torch(self.gen, k, dev) if c.randomize else dist.nominal_torch(k, dev)
        # the env's simulator steps at the asset's control interval: asset delay steps are its steps
        self._act["delay"][ids] = a.delay.to(torch.int32)
        self._act["tau"][ids] = a.motor_tau
        self._act["eta_f"][ids] = a.eff_force
        self._act["eta_t"][ids] = a.eff_torque
        self.set_state(ids, pos, quat)

    def set_state(self, ids: torch.Tensor, pos: torch.Tensor, quat_xyzw: torch.Tensor, vel=None, omega=None) -> None:
        """Place environments ``ids`` at rest-leg states (pos (k, 3) [m], quat (k, 4) x,y,z,w), motors off,
        and clear their episode buffers. Used by resets, play and the tests."""
        v = self._views[self._cur]
        k = ids.numel()
        z3 = torch.zeros(k, 3, device=self.device)
        v["body_p"][ids] = pos
        v["body_v"][ids] = z3 if vel is None else vel
        v["body_q"][ids] = quat_xyzw
        v["body_w"][ids] = z3 if omega is None else omega
        for f in ("leg_q", "leg_qd", "contact", "ground"):
            v[f][ids] = 0.0
        for f in ("motor_u", "motor_hist", "rotor_thrust"):
            v[f][ids] = 0.0
        foot = pos.clone()
        foot[:, 2] -= self.asset.foot_offset
        v["foot_p"][ids] = foot
        self.action_hist[ids] = 0.0
        self.episode_length_buf[ids] = 0
        self.episode_sums[ids] = 0.0
        if self.estimator is not None:
            self.estimator.reset(ids, 0.0)
        wp.launch(
            horizontal_distance,
            dim=self.num_envs,
            inputs=[self.state.body_p, self._wp["target"]],
            outputs=[self._wp["d_xy_prev"]],
            device=self.sim.device,
        )

    def set_targets(self, target) -> None:
        """Overwrite every environment's target (N, 3) or (3,) [m] (play, evaluation)."""
        self.target[:] = torch.as_tensor(target, dtype=torch.float32, device=self.device)
        wp.launch(
            horizontal_distance,
            dim=self.num_envs,
            inputs=[self.state.body_p, self._wp["target"]],
            outputs=[self._wp["d_xy_prev"]],
            device=self.sim.device,
        )


class _BatchedStages:
    """The env's stages of ``warphop.task.control_step``: in place on the env's buffers, one launch
    each, no tape."""

    def __init__(self, env: HopperEnv):
        self.env = env

    def delayed_command(self, u_target):
        e = self.env
        e._u_target.copy_(u_target)
        wp.launch(
            delayed_command,
            dim=e.num_envs,
            inputs=[e.state.motor_hist, e.sim.actuation.motor_delay, e.control.u_target],
            outputs=[e._pwm],
            device=e.sim.device,
        )
        return e.power_input

    def estimate_power(self, pwm):
        # power seen by the reward, from the ESC command u_target[t-d] in both arms: the estimator,
        # or the Power Proxy k sum_i u_i^2 (k fitted on this signal, warphop.power.proxy)
        e = self.env
        if e.estimator is not None:
            e.power_hat.copy_(e.estimator.update(pwm))
        else:
            e.power_hat.copy_(e.cfg.proxy_k * (pwm * pwm).sum(1))
        return e.power_hat

    def simulate(self, u_target):
        e = self.env
        s_in, s_out = e._states[e._cur], e._states[1 - e._cur]
        e.sim.step(s_in, s_out, e.control)
        e._cur = 1 - e._cur
        return s_out

    def reward(self, state, action, power_hat):
        e = self.env
        e.action.copy_(action)
        e.compute_reward(state)
        return e.terms, e.terminated


class RolloutStats:
    """Running sums over the env steps since the last :meth:`pop` (the trainer pops once per PPO
    iteration): each reward term's contribution, P_hat, thrust, contact, falls and time-outs."""

    def __init__(self, device, term_names: tuple[str, ...] = TERM_NAMES):
        self.device = device
        self.term_names = tuple(term_names)
        self.clear()

    def clear(self) -> None:
        d = self.device
        self.terms = torch.zeros(len(self.term_names), dtype=torch.float64, device=d)
        self.steps = 0
        self.power = torch.zeros((), dtype=torch.float64, device=d)
        self.thrust = torch.zeros((), dtype=torch.float64, device=d)
        self.contact = torch.zeros((), dtype=torch.float64, device=d)
        self.falls = torch.zeros((), dtype=torch.float64, device=d)
        self.time_outs = torch.zeros((), dtype=torch.float64, device=d)

    def add(self, terms, power_hat, state, terminated, time_outs, weight: float) -> None:
        self.terms += terms.sum(0).double()
        self.steps += terms.shape[0]
        self.power += power_hat.sum().double()
        self.thrust += (wp.to_torch(state.rotor_thrust).sum() / weight).double()
        self.contact += wp.to_torch(state.contact).sum().double()
        self.falls += terminated.sum().double()
        self.time_outs += time_outs.sum().double()

    def pop(self, dt: float) -> dict[str, float]:
        """Per-second reward by term (``reward_per_s/<term>``, and their sum ``reward_per_s``), mean
        P_hat [W], mean F_z/(m g), stance fraction, falls per env-second and the fraction of
        finished episodes that ran to the time-out; then clear."""
        n = max(self.steps, 1)
        rate = (self.terms / (n * dt)).tolist()
        out = {f"reward_per_s/{k}": r for k, r in zip(self.term_names, rate)}
        ended = float(self.falls + self.time_outs)
        out.update(
            {
                "reward_per_s": float(sum(rate)),
                "power_hat_W": float(self.power / n),
                "thrust_ratio": float(self.thrust / n),
                "stance_fraction": float(self.contact / n),
                "falls_per_s": float(self.falls / (n * dt)),
                "time_out_fraction": float(self.time_outs) / ended if ended else float("nan"),
            }
        )
        self.clear()
        return out


def _quat_from_euler_xyzw(roll: torch.Tensor, pitch: torch.Tensor, yaw: torch.Tensor) -> torch.Tensor:
    """Quaternion (x, y, z, w) of R = Rz(yaw) Ry(pitch) Rx(roll)."""
    cr, sr = torch.cos(roll / 2), torch.sin(roll / 2)
    cp, sp = torch.cos(pitch / 2), torch.sin(pitch / 2)
    cy, sy = torch.cos(yaw / 2), torch.sin(yaw / 2)
    return torch.stack(
        [sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy, cr * cp * cy + sr * sp * sy], 1
    )
