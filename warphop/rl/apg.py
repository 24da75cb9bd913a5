"""``warphop train --algo apg``: short-horizon analytic policy gradients through the simulator (SHAC).

The actor is the PPO actor (37-d o_t, 256-128 ELU, 4 motor commands, rsl-rl's ``MLPModel``); its
gradient comes from the simulator instead of from sampled returns. One iteration:

1. ``horizon`` control steps of ``num_envs`` hoppers from where the previous window stopped, on
   torch's graph through the closed loop of ``warphop.tuning.closed_loop.ClosedLoop`` (actor ->
   u_target -> delay -> estimator P_hat and ``Simulator.step`` through ``wp.Tape`` -> every reward
   term of eq. 20-21, the env's reward);
2. actor loss L = -1 / (N H) sum_i [ sum_t gamma^t m_it R_it + gamma^H m_iH V'(s_iH) ], m the
   alive mask (a terminating step still earns its reward, nothing after it), V' the target
   critic at the window's end (on the graph: the state's gradient flows through it);
3. one backward pass, a non-finite gradient stops the run (naming the iteration and the control
   steps of the window), gradient-norm clipping, one Adam step;
4. the critic V (noise-free observation plus the realised and pending motor commands) fitted to
   TD(lambda) targets of the window computed with V', then V' <- alpha V' + (1 - alpha) V;
5. environments that terminated or ran past ``episode_s`` restart (new target, drop height and
   actuation draw) before the next window.

Xu et al., "Accelerated Policy Learning with Parallel Differentiable Simulation" (ICLR 2022) is the
method; the numbers here are this task's (docs/apg.md). Checkpoints have the PPO checkpoint's format
(``warphop.rl.checkpoint``), so ``play``, ``evaluate``, ``compare``, ``export-onnx`` and the viewer
take them as ``ppo:PATH``.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import logging
import math
import pathlib
import time

import numpy as np
import torch
from torch import nn

from warphop.rl.checkpoint import FORMAT, CheckpointError, load_checkpoint, save_checkpoint
from warphop.rl.config import APGConfig

__all__ = ["APGConfig", "APGTrainer", "APGError", "train_apg"]

logger = logging.getLogger(__name__)


class APGError(RuntimeError):
    """The run cannot go on (e.g. a non-finite gradient); the message names iteration and window."""


class _Actor(nn.Module):
    """The deterministic actor a = mlp(normalise(o)) sharing its modules with an rsl-rl MLPModel."""

    def __init__(self, model):
        super().__init__()
        self.obs_normalizer = model.obs_normalizer
        self.mlp = model.mlp
        self.project = None  # (4, 4) projector applied to the cotangent of the output, or None

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        out = self.mlp(self.obs_normalizer(obs))
        if self.project is not None and out.requires_grad:
            proj = self.project
            out.register_hook(lambda g: g @ proj)
        return out


def _mlp(n_in: int, hidden, n_out: int) -> nn.Sequential:
    layers, d = [], n_in
    for h in hidden:
        layers += [nn.Linear(d, h), nn.ELU()]
        d = h
    layers.append(nn.Linear(d, n_out))
    return nn.Sequential(*layers)


class _Critic(nn.Module):
    """V(s): an ELU MLP on running-normalised inputs."""

    def __init__(self, n_in: int, hidden):
        super().__init__()
        from rsl_rl.modules import EmpiricalNormalization

        self.norm = EmpiricalNormalization(n_in)
        self.mlp = _mlp(n_in, hidden, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.mlp(self.norm(x)).squeeze(-1)


def _resolve_asset_path(path: str) -> pathlib.Path:
    p = pathlib.Path(path)
    if not p.is_file() and p.parts[:1] == ("assets",):  # a shipped file, also outside the checkout
        from importlib import resources

        p = pathlib.Path(str(resources.files("warphop.assets").joinpath(*p.parts[1:])))
    return p


class APGTrainer:
    """The SHAC-style trainer; :meth:`iteration` runs one window and one update."""

    def __init__(self, cfg: APGConfig):
        from rsl_rl.models import MLPModel
        from tensordict import TensorDict

        from warphop.observation import OBS_DIM
        from warphop.tuning.closed_loop import ClosedLoop
        from warphop.tuning.reward import RewardTuneConfig

        self.cfg = cfg.validate()
        torch.manual_seed(cfg.seed)
        obs = TensorDict({"policy": torch.zeros(1, OBS_DIM)}, batch_size=[1])
        self.model = MLPModel(
            obs,
            {"actor": ["policy"]},
            "actor",
            4,
            hidden_dims=list(cfg.actor_hidden),
            activation="elu",
            obs_normalization=True,
            distribution_cfg={"class_name": "GaussianDistribution", "init_std": cfg.init_noise_std},
        )
        self.fit_normaliser = not cfg.init_actor
        if cfg.init_actor:
            d = load_checkpoint(_resolve_asset_path(cfg.init_actor))
            state = dict(d["actor_state_dict"])
            state.update({f"distribution.{k}": v.clone() for k, v in self.model.distribution.state_dict().items()})
            try:
                self.model.load_state_dict(state)
            except RuntimeError as exc:
                raise CheckpointError(
                    f"{cfg.init_actor}: its actor does not match actor_hidden " f"{cfg.actor_hidden} ({str(exc).splitlines()[0]})"
                ) from None
        self.model.eval()  # the normaliser learns only in the from-scratch fit below
        self.actor = _Actor(self.model)
        tune_cfg = lambda n, rand: RewardTuneConfig(  # noqa: E731
            num_envs=n,
            target_z_range=cfg.target_z_range,
            init_z_range=cfg.init_z_range,
            randomize=rand,
            obs_noise_std=cfg.obs_noise_std,
            device=cfg.device,
            hover_z=cfg.hover_z,
            hover_v=cfg.hover_v,
        )
        self.loop = ClosedLoop(tune_cfg(cfg.num_envs, cfg.randomize), self.actor)
        if cfg.reward_weights:  # cfg.validate() above has checked the file
            from warphop.tuning.reward_config import load_reward_weights

            self.loop.set_values(load_reward_weights(cfg.reward_weights))
        self.dev = self.loop.dev
        self.dt = self.loop.dt
        self.P = self.loop.params(None, ())
        from warphop.rl.noise import motor_modes

        modes = torch.as_tensor(motor_modes(self.loop.asset), dtype=torch.float32)
        self.collective = modes[:1]  # (1, 4)
        self.differential = modes[1:]  # (3, 4)
        if cfg.gradient_modes == "collective":
            c = self.collective.T @ self.collective
            self.actor.project = c + cfg.attitude_gradient * (torch.eye(4) - c)
        self.anchor = copy.deepcopy(self.actor) if cfg.anchor_weight > 0 else None
        if self.anchor is not None:
            self.anchor.project = None
            for q in self.anchor.parameters():
                q.requires_grad_(False)
        self.rng = np.random.default_rng(cfg.seed)
        self.gen = torch.Generator(device="cpu").manual_seed(cfg.seed)
        self.carry = self.loop.reset(int(self.rng.integers(2**31)))
        self.episode_steps = int(round(cfg.episode_s / self.dt))
        # staggered episode clocks, so the restarts spread over time
        self.ep_len = torch.as_tensor(self.rng.integers(0, self.episode_steps, cfg.num_envs), device=self.dev)
        n_in = self._critic_input(self.carry).shape[1]
        self.critic = _Critic(n_in, cfg.critic_hidden).to(self.dev)
        self.target_critic = copy.deepcopy(self.critic)
        for q in self.target_critic.parameters():
            q.requires_grad_(False)
        self.actor_opt = torch.optim.Adam(self.actor.mlp.parameters(), lr=cfg.actor_lr)
        self.critic_opt = torch.optim.Adam(self.critic.mlp.parameters(), lr=cfg.critic_lr)
        self.iteration_k = 0
        self.env_steps = 0
        self._val = None
        if self.fit_normaliser:
            self._fit_actor_normaliser()

    # -- pieces ---------------------------------------------------------------------------------
    def _critic_input(self, carry) -> torch.Tensor:
        """Noise-free o_t, the realised commands u and the pending ESC commands (N, 37 + 4 + 4 H)."""
        from warphop.tuning.differentiable import observation

        st = carry.state
        o = observation(st, carry.contact, self.loop.target, carry.action_hist)
        return torch.cat([o, st["motor_u"], st["motor_hist"].reshape(o.shape[0], -1)], 1)

    def _noise(self, shape, std: float) -> torch.Tensor | None:
        if std <= 0:
            return None
        return (std * torch.randn(*shape, generator=self.gen)).to(self.dev)

    def _theta(self) -> dict:
        return {**dict(self.actor.named_parameters()), **dict(self.actor.named_buffers())}

    def _fit_actor_normaliser(self, steps: int = 100) -> None:
        """From scratch: the actor's normaliser learns the statistics of its own first rollout."""
        norm = self.model.obs_normalizer
        carry = self.carry
        with torch.no_grad():
            for t in range(steps):
                carry, o = self.loop.step(
                    self._theta(), carry, self._noise((self.cfg.num_envs, 37), self.cfg.obs_noise_std), self.P
                )
                norm.train()
                norm.update(o.obs)
                norm.eval()

    def _trust_step(self, obs: torch.Tensor, max_obs: int = 4096) -> float:
        """theta += delta d / r with d the ascent direction (-grad of the loss) and r the RMS of the
        mean-action change J_a d over (up to ``max_obs`` of) the window's observations."""
        names = [k for k, q in self.actor.named_parameters()]
        params = dict(self.actor.named_parameters())
        d = {k: -params[k].grad for k in names}
        if obs.shape[0] > max_obs:
            obs = obs[torch.randperm(obs.shape[0], generator=self.gen)[:max_obs].to(obs.device)]
        buffers = dict(self.actor.named_buffers())

        def f(p):
            return torch.func.functional_call(self.actor, {**p, **buffers}, (obs,))

        _, jd = torch.func.jvp(f, ({k: params[k].detach() for k in names},), (d,))
        r = float(torch.sqrt((jd**2).mean()))
        if r > 0:
            with torch.no_grad():
                for k in names:
                    params[k].add_(d[k], alpha=self.cfg.action_step / r)
        return r

    def _restart(self) -> int:
        """Restart terminated and timed-out environments; returns how many."""
        ids = torch.nonzero(~self.carry.alive | (self.ep_len >= self.episode_steps)).flatten()
        if ids.numel():
            self.carry = self.loop.reset_envs(self.carry, ids, self.rng)
            self.ep_len[ids] = 0
        return int(ids.numel())

    # -- one iteration ----------------------------------------------------------------------------
    def window(self, carry, obs_noise, act_noise) -> tuple[torch.Tensor, object, dict]:
        """The actor's loss over one window from ``carry`` (on torch's graph through the simulator)
        with the given noise ((H + 1, N, 37) observation, (H, N, 4) action, or None). Returns (loss,
        the carry at the window's end, the window's detached data for the critic and the logs)."""
        cfg, n = self.cfg, self.cfg.num_envs
        H = cfg.horizon
        theta = self._theta()
        ret = torch.zeros(n, device=self.dev)
        rewards, masks, terms_done, feats, seen = [], [], [], [], []
        term_sum = torch.zeros(len(self.loop.task.terms), dtype=torch.float64, device=self.dev)
        alive = carry.alive.clone()
        disc = 1.0
        for t in range(H):
            if self.cfg.critic_iterations:
                feats.append(self._critic_input(carry).detach())
            carry, o = self.loop.step(
                theta,
                carry,
                None if obs_noise is None else obs_noise[t],
                self.P,
                action_noise=None if act_noise is None else act_noise[t],
            )
            m = alive.to(o.terms.dtype)
            r = o.terms.sum(1)
            ret = ret + disc * m * r
            disc *= cfg.gamma
            rewards.append(r.detach())
            seen.append(o.obs.detach())
            masks.append(m)
            terms_done.append(o.terminated & alive)
            term_sum += (o.terms.detach() * m[:, None]).sum(0).double()
            alive = alive & ~o.terminated
            carry.alive = alive
        f_end = self._critic_input(carry)
        v_end = self.target_critic(f_end)
        m_end = alive.to(v_end.dtype)
        boot = disc * m_end * v_end if cfg.bootstrap else 0.0 * v_end
        loss = -(ret + boot).sum() / (n * H)
        anchor = torch.zeros(())
        if self.anchor is not None:
            o_all = torch.cat(seen)
            proj, self.actor.project = self.actor.project, None  # the anchor's gradient is not projected
            diff = (self.actor(o_all) - self.anchor(o_all)) @ self.differential.T
            self.actor.project = proj
            anchor = (diff**2).sum(1).mean()
            loss = loss + cfg.anchor_weight * anchor
        data = {
            "rewards": rewards,
            "masks": masks,
            "terms_done": terms_done,
            "feats": feats,
            "seen": seen,
            "f_end": f_end.detach(),
            "term_sum": term_sum,
            "anchor": anchor,
        }
        return loss, carry, data

    def iteration(self) -> dict:
        cfg, n, H = self.cfg, self.cfg.num_envs, self.cfg.horizon
        restarts = self._restart()
        t0 = time.perf_counter()
        obs_noise = self._noise((H + 1, n, 37), cfg.obs_noise_std)
        act_noise = self._noise((H, n, 4), cfg.action_noise_std)
        loss, carry, data = self.window(self.carry.detached(), obs_noise, act_noise)
        masks, terms_done, seen = data["masks"], data["terms_done"], data["seen"]
        term_sum, anchor = data["term_sum"], data["anchor"]
        t1 = time.perf_counter()
        self.actor_opt.zero_grad(set_to_none=True)
        loss.backward()
        t2 = time.perf_counter()
        grads = [q.grad for q in self.actor.mlp.parameters() if q.grad is not None]
        gnorm = float(torch.sqrt(sum((g.double() ** 2).sum() for g in grads)))
        if not math.isfinite(gnorm):
            raise APGError(
                f"non-finite actor gradient at iteration {self.iteration_k} (window of control steps "
                f"{self.env_steps}..{self.env_steps + H - 1} per environment); the last checkpoint is "
                "kept, resume from it with a smaller actor_lr or horizon"
            )
        step_rms = 0.0
        if self.iteration_k >= cfg.critic_warmup_iterations:
            if cfg.actor_step == "trust":
                step_rms = self._trust_step(torch.cat(seen))
            else:
                nn.utils.clip_grad_norm_(self.actor.mlp.parameters(), cfg.max_grad_norm)
                self.actor_opt.step()
        self.carry = carry.detached()
        self.ep_len += H
        self.env_steps += H
        critic = self._fit_critic(data) if cfg.critic_iterations else {}
        t3 = time.perf_counter()
        steps = float(torch.stack(masks).sum())
        rate = (term_sum / max(steps, 1.0) / self.dt).tolist()
        rec = {
            "iteration": self.iteration_k,
            "loss": float(loss.detach()),
            "grad_norm": gnorm,
            **critic,
            "reward_per_s": float(sum(rate)),
            **{f"reward_per_s/{k}": r for k, r in zip(self.loop.task.terms, rate)},
            "falls": int(sum(int(d.sum()) for d in terms_done)),
            "restarts": restarts,
            "jvp_rms": step_rms,
            "anchor": float(anchor.detach()),
            "time_forward_s": t1 - t0,
            "time_backward_s": t2 - t1,
            "time_critic_s": t3 - t2,
        }
        self.iteration_k += 1
        return rec

    def _fit_critic(self, data: dict) -> dict:
        """TD(lambda) targets of the window from the target critic, ``critic_iterations`` epochs of
        mini-batch regression, then the target critic's Polyak update; returns the logs."""
        cfg, n, H = self.cfg, self.cfg.num_envs, self.cfg.horizon
        rewards, masks, terms_done, feats = (data[k] for k in ("rewards", "masks", "terms_done", "feats"))
        f_end = data["f_end"]
        with torch.no_grad():
            f_all = torch.stack(feats + [f_end])  # (H + 1, n, d)
            v_next = self.target_critic(f_all[1:].reshape(-1, f_all.shape[-1])).reshape(H, n)
            target = torch.zeros(H, n, device=self.dev)
            g_next = v_next[-1]
            for t in reversed(range(H)):
                cont = (~terms_done[t]).to(v_next.dtype)
                boot = v_next[t] if t == H - 1 else (1 - cfg.lam) * v_next[t] + cfg.lam * g_next
                g_next = rewards[t] + cfg.gamma * cont * boot
                target[t] = g_next
            mask = torch.stack(masks) > 0.5
            x, y = f_all[:-1][mask], target[mask]
        self.critic.norm.train()
        self.critic.norm.update(x)
        self.critic.norm.eval()
        self.target_critic.norm.load_state_dict(self.critic.norm.state_dict())
        vloss = 0.0
        for _ in range(cfg.critic_iterations):
            perm = torch.randperm(x.shape[0], generator=self.gen).to(self.dev)
            for idx in perm.chunk(cfg.critic_mini_batches):
                l_v = ((self.critic(x[idx]) - y[idx]) ** 2).mean()
                self.critic_opt.zero_grad(set_to_none=True)
                l_v.backward()
                nn.utils.clip_grad_norm_(self.critic.mlp.parameters(), cfg.max_grad_norm)
                self.critic_opt.step()
                vloss = float(l_v.detach())
        with torch.no_grad():
            for p_t, p in zip(self.target_critic.mlp.parameters(), self.critic.mlp.parameters()):
                p_t.mul_(cfg.target_alpha).add_((1.0 - cfg.target_alpha) * p)
        return {"value_loss": vloss, "value_mean": float(y.mean())}

    # -- validation -------------------------------------------------------------------------------
    def validate(self) -> dict:
        """The deterministic actor on 24 fixed hoppers (1.0-1.5 m x 4, nominal actuation, no
        observation noise draw other than the seeded one), plant on: mean power, apex RMSE, falls."""
        from warphop.tuning.closed_loop import ClosedLoop
        from warphop.tuning.reward import RewardTuneConfig

        if self._val is None:
            c = self.cfg
            vcfg = RewardTuneConfig(
                num_envs=24,
                target_z_range=c.target_z_range,
                init_z_range=c.init_z_range,
                randomize=False,
                obs_noise_std=c.obs_noise_std,
                device=c.device,
            )
            loop = ClosedLoop(vcfg, self.actor)
            self._val = (loop, int(round(c.eval_s / loop.dt)))
        loop, steps = self._val
        carry = loop.reset(12345)
        heights = torch.linspace(1.0, 1.5, 6, device=self.dev).repeat_interleave(4)
        loop.target[:, 2] = heights
        with torch.no_grad():
            _, st = loop.rollout(self._theta(), carry, steps, loop.noise(12345, steps), smooth=False)
        p = st.parts
        return {
            "val_power_W": p["power_mean"],
            "val_apex_rmse_m": p["apex_rmse"],
            "val_failed": p["failed"],
            "val_reward_per_s": float(st.J) / (steps * loop.dt),
        }

    # -- checkpoints ------------------------------------------------------------------------------
    def save(self, path, extra: dict | None = None) -> None:
        from warphop.env import EnvConfig

        c = self.cfg
        env_cfg = EnvConfig(
            num_envs=c.num_envs,
            seed=c.seed,
            device=c.device,
            obs_noise_std=c.obs_noise_std,
            target_z_range=c.target_z_range,
            init_z_range=c.init_z_range,
            randomize=c.randomize,
            curriculum_max=0.0,
        )
        d = {
            "actor_state_dict": self.model.state_dict(),
            "critic_state_dict": self.critic.state_dict(),
            "optimizer_state_dict": {
                "actor": self.actor_opt.state_dict(),
                "critic": self.critic_opt.state_dict(),
                "target_critic": self.target_critic.state_dict(),
            },
            "iter": self.iteration_k,
            "infos": extra,
            "warphop": {
                "format": FORMAT,
                "algo": "apg",
                "train_cfg": dataclasses.asdict(c),
                "env_cfg": dataclasses.asdict(env_cfg),
                "next_iteration": self.iteration_k,
                "env_steps": self.env_steps,
                "torch_rng": torch.get_rng_state(),
                "noise_rng": self.gen.get_state(),
                "reset_rng": json.dumps(self.rng.bit_generator.state),
            },
        }
        save_checkpoint(path, d)

    def load(self, path) -> None:
        """Resume: actor, critics, optimisers, iteration and random streams (the hoppers restart)."""
        d = load_checkpoint(path)
        meta = d["warphop"]
        if meta.get("algo") != "apg":
            raise CheckpointError(
                f"{path}: not an APG checkpoint (algo {meta.get('algo', 'ppo')!r}); " "resume it with --algo ppo"
            )
        self.model.load_state_dict(d["actor_state_dict"])
        self.critic.load_state_dict(d["critic_state_dict"])
        opt = d["optimizer_state_dict"]
        self.actor_opt.load_state_dict(opt["actor"])
        self.critic_opt.load_state_dict(opt["critic"])
        self.target_critic.load_state_dict(opt["target_critic"])
        self.iteration_k = int(meta["next_iteration"])
        self.env_steps = int(meta["env_steps"])
        torch.set_rng_state(meta["torch_rng"].cpu())
        self.gen.set_state(meta["noise_rng"])
        self.rng.bit_generator.state = json.loads(meta["reset_rng"])


def train_apg(cfg: APGConfig, run_dir, resume: str | None = None, progress=logger.info, command: str | None = None) -> dict:
    """Train; write ``config.json``, tensorboard events, ``model_<it>.pt``, ``policy.pt`` and
    ``training_record.json`` (with the per-iteration history and, as PPO's, one segment per
    invocation with its ``command`` line, where the caller gives it) into ``run_dir``. Returns the
    record."""
    cfg.validate()
    if cfg.torch_threads > 0:
        torch.set_num_threads(cfg.torch_threads)
    run_dir = pathlib.Path(run_dir)
    created = not run_dir.exists()
    run_dir.mkdir(parents=True, exist_ok=True)
    try:
        return _train(cfg, run_dir, resume, progress, command)
    except BaseException:
        if created and not any(run_dir.glob("model_*.pt")):
            import shutil

            shutil.rmtree(run_dir, ignore_errors=True)
        raise


def _train(cfg: APGConfig, run_dir: pathlib.Path, resume, progress, command=None) -> dict:
    from torch.utils.tensorboard import SummaryWriter

    t_start = time.perf_counter()
    trainer = APGTrainer(cfg)
    history: list[dict] = []
    segments: list[dict] = []
    if resume:
        trainer.load(resume)
        prev = run_dir / "training_record.json"
        if prev.is_file():
            try:
                old = json.loads(prev.read_text())
                rows, segs = old.get("history") or [], old.get("segments") or []
            except (json.JSONDecodeError, AttributeError):
                rows, segs = [], []
            history.extend(r for r in rows if isinstance(r, dict) and r.get("iteration", 1e9) < trainer.iteration_k)
            segments.extend(g for g in segs if isinstance(g, dict) and g.get("iterations", [1e9])[0] < trainer.iteration_k)
    (run_dir / "config.json").write_text(json.dumps({"algo": "apg", "train": dataclasses.asdict(cfg)}, indent=2))
    writer = SummaryWriter(str(run_dir))
    wall_prev = history[-1]["wall_s"] if history else 0.0
    t0 = time.perf_counter()
    start = trainer.iteration_k
    if start == 0:
        trainer.save(run_dir / "model_0.pt")
    segment = {"iterations": [start, start - 1], "wall_s": 0.0, "command": command, "resumed_from": resume}
    segments.append(segment)
    error = None
    try:
        for k in range(start, cfg.max_iterations):
            rec = trainer.iteration()
            if (k + 1) % cfg.eval_interval == 0 or k == start:
                rec.update(trainer.validate())
            rec["wall_s"] = wall_prev + time.perf_counter() - t0
            rec["transitions"] = (k + 1) * cfg.num_envs * cfg.horizon
            history.append(rec)
            segment["iterations"][1], segment["wall_s"] = k, rec["wall_s"] - wall_prev
            for key, v in rec.items():
                if key != "iteration" and isinstance(v, (int, float)):
                    tag = key if "/" in key else f"APG/{key}"
                    writer.add_scalar(tag, v, k)
            if (k + 1) % cfg.save_interval == 0:
                trainer.save(run_dir / f"model_{k + 1}.pt")
                _write_record(run_dir, cfg, history, resume, t_start, None, segments=segments)
            if progress and ((k + 1) % cfg.eval_interval == 0 or k == start):
                progress(
                    f"apg {k + 1}/{cfg.max_iterations}  reward/s {rec['reward_per_s']:+.2f}  |g| "
                    f"{rec['grad_norm']:.3g}  value loss {rec.get('value_loss', float('nan')):.3g}  val power "
                    f"{rec.get('val_power_W', float('nan')):.2f} W  apex rmse "
                    f"{rec.get('val_apex_rmse_m', float('nan')):.3f} m  fell {rec.get('val_failed', 0):.0%}  "
                    f"{rec['wall_s']:.0f} s"
                )
    except APGError as exc:
        error = str(exc)
        _write_record(run_dir, cfg, history, resume, t_start, error, segments=segments)
        writer.close()
        raise
    writer.close()
    trainer.save(run_dir / f"model_{cfg.max_iterations}.pt")
    final = run_dir / "policy.pt"
    trainer.save(final)
    selection = None
    if cfg.select_best:
        from warphop.rl.runner import select_best

        selection = select_best(run_dir, seed=cfg.seed, by=cfg.select_by, apex_error=cfg.select_apex_error)
    return _write_record(run_dir, cfg, history, resume, t_start, None, selection, segments)


def _write_record(run_dir, cfg, history, resume, t_start, error, selection=None, segments=None) -> dict:
    record = {
        "algo": "apg",
        "preset": cfg.preset,
        "seed": cfg.seed,
        "iterations": cfg.max_iterations,
        "resumed_from": str(resume) if resume else None,
        "wall_time_s": history[-1]["wall_s"] if history else 0.0,
        "wall_time_total_s": time.perf_counter() - t_start,
        "transitions": history[-1]["transitions"] if history else 0,
        "checkpoint": "policy.pt",
        "torch_threads": torch.get_num_threads(),
        "error": error,
        "selected": selection["best"] if selection else None,
        "selection": selection["candidates"] if selection else None,
        "segments": segments or [],
        "history": history,
    }
    (pathlib.Path(run_dir) / "training_record.json").write_text(json.dumps(record, indent=2, default=float))
    return record
