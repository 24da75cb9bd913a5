"""The differentiable closed loop: N hoppers under a torch actor with the env's reward, the
history-aware power estimator and the electrical plant, on torch's graph through the simulator.

:meth:`ClosedLoop.step` is one control step (o_t, a_t, the delayed ESC command into the estimator,
``Simulator.step`` through ``wp.Tape``, every reward term of eq. 20-21); :meth:`ClosedLoop.rollout`
runs windows of it with the plant and the hop events that ``warphop reward-tune`` scores, and
``warphop train --algo apg`` (warphop/rl/apg.py) differentiates windows of it. The configuration it
reads (``num_envs``, ``device``, target and drop ranges, ``randomize``, ``obs_noise_std``, the
smoothing temperatures and the outer-objective weights) is a
:class:`warphop.tuning.reward.RewardTuneConfig`.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import torch

from warphop.task import control_step, hop_period, is_apex
from warphop.tuning.differentiable import SIM_FIELDS, PowerFeatures, Smoothing, observation, plant_step, reward_terms, sim_step

__all__ = ["Carry", "StepOut", "WindowStats", "ClosedLoop"]


@dataclasses.dataclass
class Carry:
    """Everything a rollout continues from (all tensors (N, ...), torch)."""

    state: dict
    """Simulator state (``SIM_FIELDS``)."""
    contact: torch.Tensor
    """c_t of the last step (N,) (what the policy observes)."""
    rotor_speed: torch.Tensor
    """Plant rotor speeds (N, 4) [rad/s]."""
    soc: torch.Tensor
    """Battery state of charge (N,)."""
    power: PowerFeatures
    """History-aware estimator input history."""
    action_hist: torch.Tensor
    """a_{t-5..t-1} (N, 20), oldest first."""
    d_xy: torch.Tensor
    """Horizontal target distance after the last step (N,) [m]."""
    alive: torch.Tensor
    """Not terminated so far (N,) bool."""

    def detached(self) -> "Carry":
        return Carry(
            {k: v.detach() for k, v in self.state.items()},
            self.contact.detach(),
            self.rotor_speed.detach(),
            self.soc.detach(),
            PowerFeatures(self.power.hist.detach(), self.power.s.detach(), self.power.stride),
            self.action_hist.detach(),
            self.d_xy.detach(),
            self.alive.clone(),
        )


@dataclasses.dataclass
class StepOut:
    """What one closed-loop control step produced besides the new :class:`Carry` (tensors (N, ...))."""

    obs: torch.Tensor
    """o_t the actor saw (N, 37), noise included."""
    action: torch.Tensor
    """a_t in [-1, 1] (N, 4)."""
    pwm: torch.Tensor
    """The ESC command u_target[t-d] (N, 4), what the estimator and the plant read."""
    terms: torch.Tensor
    """Every reward term's contribution (N, len(task.terms)), the task's term order."""
    terminated: torch.Tensor
    """The env's termination of this transition (N,) bool."""
    vz_prev: torch.Tensor
    """Vertical COM speed before the step (N,) [m/s] (apex detection)."""


@dataclasses.dataclass
class WindowStats:
    """What one rollout window returns."""

    J: torch.Tensor
    """Inner return: mean over environments of the summed reward (scalar, on the graph)."""
    O: torch.Tensor | None
    """Outer objective (scalar, on the graph) when the plant ran."""
    parts: dict
    """Floats: energy per hop [J], apex RMSE [m], apex count, soft and hard failure fractions,
    mean plant power [W], per-term returns."""


class ClosedLoop:
    """N hoppers under a torch actor, with the env's reward, the estimator and the plant, differentiable.

    ``actor``: a module mapping (B, 37) -> (B, 4) (``warphop.rl.policy.load_actor``). The
    policy is evaluated with ``torch.func.functional_call`` on a parameter dict, so the same module
    serves theta and theta'.
    """

    def __init__(self, cfg, actor: torch.nn.Module, asset=None, task=None):
        from warphop.asset import load_asset
        from warphop.task import TASK
        from warphop.power.estimator import TIME_BASE, load_estimator
        from warphop.power.plant import PowerPlant
        from warphop.sim import SimConfig, Simulator

        self.cfg = cfg
        self.actor = actor
        self.asset = asset if hasattr(asset, "body_mass") else load_asset(asset)
        n = cfg.num_envs
        self.sim = Simulator(n, self.asset, SimConfig(), device=cfg.device)
        self.dev = torch.device("cpu") if str(self.sim.device) == "cpu" else torch.device("cuda")
        self.dt = float(self.sim.dt)
        self.plant = PowerPlant(None, n, self.sim.device)
        self.estimator = load_estimator(None).to(self.dev)
        self.stride = int(round(TIME_BASE / self.dt))
        self.task = task or TASK
        """The reward terms and numbers (``warphop.task.Task``; default the paper's, as the env's)."""
        self.base = self.task.param_dict(self.dt, float(self.asset.g))
        self.smooth = Smoothing(cfg.hover_z, cfg.hover_v, cfg.contact_smooth)
        self.smooth.validate()
        self.target = torch.zeros(n, 3, device=self.dev)
        self.delay = torch.zeros(n, dtype=torch.long, device=self.dev)
        self.contact_threshold = float(self.asset.contact_threshold)

    # -- starts -----------------------------------------------------------------------------
    def reset(self, seed: int) -> Carry:
        """New targets, drop heights and actuation (seeded); hoppers level and at rest."""
        c, n = self.cfg, self.cfg.num_envs
        rng = np.random.default_rng(seed)
        tz = rng.uniform(*c.target_z_range, n)
        z0 = rng.uniform(*c.init_z_range, n)
        self.target = torch.as_tensor(np.stack([np.zeros(n), np.zeros(n), tz], 1), dtype=torch.float32, device=self.dev)
        # actuation of paper §II-C from the asset's distribution (training draws, or nominal)
        draw = self.asset.actuation.draw(c.randomize, rng, n)
        d = self.sim.actuation.delay_steps(draw.delay)
        self.asset.actuation.apply(self.sim.actuation, draw)
        self.delay = torch.as_tensor(d, dtype=torch.long, device=self.dev)
        s = self.sim.state()
        self.sim.reset(s, pos=np.stack([np.zeros(n), np.zeros(n), z0], 1))
        state = {f: _torch(getattr(s, f)).clone() for f in SIM_FIELDS}
        L = PowerFeatures.length(self.stride)
        z = lambda *shape: torch.zeros(*shape, device=self.dev)  # noqa: E731
        return Carry(
            state,
            z(n),
            z(n, 4),
            torch.ones(n, device=self.dev),
            PowerFeatures(z(n, L, 4), z(n), self.stride),
            z(n, 20),
            torch.sqrt((self.target[:, :2] ** 2).sum(1)),
            torch.ones(n, dtype=torch.bool, device=self.dev),
        )

    def reset_envs(self, carry: Carry, ids: torch.Tensor, rng: np.random.Generator) -> Carry:
        """A new episode for environments ``ids`` (1-d long tensor): new target and drop height, new
        actuation draw (as :meth:`reset`), level and at rest. Returns a new carry (graph-free)."""
        c, k = self.cfg, int(ids.numel())
        if k == 0:
            return carry
        tz = torch.as_tensor(rng.uniform(*c.target_z_range, k), dtype=torch.float32, device=self.dev)
        z0 = torch.as_tensor(rng.uniform(*c.init_z_range, k), dtype=torch.float32, device=self.dev)
        self.target[ids] = torch.stack([torch.zeros_like(tz), torch.zeros_like(tz), tz], 1)
        act = self.sim.actuation
        f32 = lambda x: torch.as_tensor(np.asarray(x, np.float32), device=self.dev)  # noqa: E731
        draw = self.asset.actuation.draw(c.randomize, rng, k)
        d = act.delay_steps(draw.delay)
        _torch(act.motor_tau)[ids] = f32(draw.motor_tau)
        _torch(act.eff_force)[ids] = f32(draw.eff_force)
        _torch(act.eff_torque)[ids] = f32(draw.eff_torque)
        delay = self.delay.clone()
        delay[ids] = torch.as_tensor(d, dtype=torch.long, device=self.dev)
        act.set_motor_delay(delay.cpu().numpy())
        self.delay = delay
        st = {f: v.detach().clone() for f, v in carry.state.items()}
        for f in SIM_FIELDS:
            st[f][ids] = 0.0
        st["body_p"][ids, 2] = z0
        st["body_q"][ids, 3] = 1.0
        rows = lambda t, v=0.0: t.detach().clone().index_fill_(0, ids, v)  # noqa: E731
        alive = carry.alive.clone()
        alive[ids] = True
        return Carry(
            st,
            rows(carry.contact),
            rows(carry.rotor_speed),
            rows(carry.soc, 1.0),
            PowerFeatures(rows(carry.power.hist), rows(carry.power.s), carry.power.stride),
            rows(carry.action_hist),
            rows(carry.d_xy),
            alive,
        )

    def noise(self, seed: int, steps: int) -> torch.Tensor:
        """Observation noise (steps, N, 37), seeded."""
        g = torch.Generator(device="cpu").manual_seed(int(seed))
        return (self.cfg.obs_noise_std * torch.randn(steps, self.cfg.num_envs, 37, generator=g)).to(self.dev)

    def params(self, logphi: torch.Tensor | None, names) -> dict:
        """Reward parameters: the fixed ones and exp(log phi) for ``names``."""
        P = dict(self.base)
        if logphi is not None:
            for j, k in enumerate(names):
                P[k] = torch.exp(logphi[j])
        return P

    def set_values(self, values: dict) -> None:
        for k, v in values.items():
            self.base[k] = float(v)

    # -- one control step --------------------------------------------------------------------
    def step(
        self,
        theta: dict,
        carry: Carry,
        noise_t: torch.Tensor,
        P: dict,
        smooth: bool = True,
        action_noise: torch.Tensor | None = None,
    ) -> tuple[Carry, StepOut]:
        """One closed-loop control step from ``carry`` (on torch's graph unless under ``no_grad``):
        o_t, a_t = clip(actor(o_t) (+ ``action_noise``), -1, 1), the ESC command u_target[t-d] into
        the estimator's history, the simulator step and every reward term of the env. The plant and
        the ``alive`` mask are left to the caller (``alive`` is carried unchanged). The stages from
        the action to the reward are ``warphop.task.control_step``'s (shared with ``HopperEnv.step``)."""
        st, hist = carry.state, carry.action_hist
        obs = observation(st, carry.contact, self.target, hist, noise_t)
        mean = torch.func.functional_call(self.actor, theta, (obs,))
        stages = _TapedStages(self, carry, P, smooth)
        r = control_step(stages, mean if action_noise is None else mean + action_noise)
        new = Carry(
            stages.state,
            stages.contact,
            carry.rotor_speed,
            carry.soc,
            stages.power,
            torch.cat([hist[:, 4:], r.action], 1),
            stages.d_xy,
            carry.alive,
        )
        return new, StepOut(obs, r.action, r.pwm, r.terms, r.terminated, st["body_v"][:, 2])

    # -- rollout ----------------------------------------------------------------------------
    def rollout(
        self,
        theta: dict,
        carry: Carry,
        steps: int,
        noise: torch.Tensor,
        logphi=None,
        names=(),
        plant: bool = True,
        smooth: bool = True,
        record: list | None = None,
        hold: torch.Tensor | None = None,
    ) -> tuple[Carry, WindowStats]:
        """``steps`` closed-loop control steps from ``carry``; on torch's graph unless called
        under ``torch.no_grad()``. Environments that terminate stop contributing (their later
        steps are masked; the terminating step still earns its reward, as in the env).
        ``record``: a list that receives the observations of alive environments, detached.
        ``hold`` (N,) int: environment i stays at ``carry`` for its first hold[i] steps (staggered
        drops of the burn-in; graph-free use only)."""
        P = self.params(logphi, names)
        n = self.cfg.num_envs
        cur = carry
        w_r, soc, alive = carry.rotor_speed, carry.soc, carry.alive.clone()
        J = torch.zeros((), device=self.dev)
        terms_sum = torch.zeros(n, len(self.task.terms), device=self.dev)
        energy = torch.zeros(n, device=self.dev)
        apex_sq = torch.zeros(n, device=self.dev)
        apex_n = torch.zeros(n, device=self.dev)
        log_survive = torch.zeros(n, device=self.dev)
        alive_steps = torch.zeros(n, device=self.dev)
        tz = self.target[:, 2]
        for t in range(steps):
            cur, o = self.step(theta, cur, noise[t], P, smooth)
            if record is not None:
                record.append(o.obs.detach()[alive])
            st, c, terms, term = cur.state, cur.contact, o.terms, o.terminated
            m = alive.to(terms.dtype)
            R = terms.sum(1) * m
            J = J + R.sum() / n
            terms_sum = terms_sum + terms.detach() * m[:, None]
            alive_steps = alive_steps + m
            if plant:
                w_r, soc, p_el = plant_step(self.plant, w_r, soc, o.pwm, self.dt)
                energy = energy + p_el * self.dt * m
                z, vz = st["body_p"][:, 2], st["body_v"][:, 2]
                apex = is_apex(o.vz_prev, vz, c).to(z.dtype) * m
                apex_sq = apex_sq + apex * (z - tz) ** 2
                apex_n = apex_n + apex
                q = st["body_q"]
                p_z = torch.sigmoid((self.base["term_z"] - z) / self.cfg.fail_scale_z)
                p_t = torch.sigmoid((q[:, 0] ** 2 + q[:, 1] ** 2 - self.base["term_tilt"]) / self.cfg.fail_scale_tilt)
                log_survive = log_survive + (torch.log1p(-p_z.clamp(max=1 - 1e-6)) + torch.log1p(-p_t.clamp(max=1 - 1e-6))) * m
            alive = alive & ~term
            if hold is not None:
                keep = t < hold
                k1 = keep[:, None]
                st = {f: torch.where(keep.view(-1, *([1] * (v.dim() - 1))), carry.state[f], v) for f, v in st.items()}
                c, soc = torch.where(keep, carry.contact, c), torch.where(keep, carry.soc, soc)
                w_r = torch.where(k1, carry.rotor_speed, w_r)
                hist = torch.where(k1, carry.action_hist, cur.action_hist)
                dxy, alive = torch.where(keep, carry.d_xy, cur.d_xy), torch.where(keep, carry.alive, alive)
                pf = PowerFeatures(
                    torch.where(keep[:, None, None], carry.power.hist, cur.power.hist),
                    torch.where(keep, carry.power.s, cur.power.s),
                    cur.power.stride,
                )
                cur = Carry(st, c, w_r, soc, pf, hist, dxy, alive)
        new = Carry(cur.state, cur.contact, w_r, soc, cur.power, cur.action_hist, cur.d_xy, alive)
        parts = {"returns": (terms_sum.sum(0) / n).tolist(), "failed": float((~alive).float().mean())}
        O = None
        if plant:
            cfg = self.cfg
            # the task's energy per hop (warphop.task.cycle_energy) estimated for a window shorter
            # than a cycle: each hopper's mean plant power times the period of its commanded hop
            t_hop = hop_period(tz, self.asset.foot_offset, self.base["g"])
            p_mean = energy / (alive_steps.clamp(min=1.0) * self.dt)
            e_hop = (p_mean * t_hop).mean()
            apex_mse = apex_sq.sum() / apex_n.sum().clamp(min=1.0)
            fail = (1.0 - torch.exp(log_survive)).mean()
            O = cfg.w_energy * e_hop + cfg.w_apex * apex_mse + cfg.w_fail * fail
            parts.update(
                energy_per_hop=float(e_hop.detach()),
                apex_rmse=float(torch.sqrt(apex_mse.detach())),
                apexes=float(apex_n.sum()),
                fail_soft=float(fail.detach()),
                power_mean=float(p_mean.detach().mean()),
                objective=float(O.detach()),
            )
        return new, WindowStats(J, O, parts)


class _TapedStages:
    """The closed loop's stages of ``warphop.task.control_step``: torch ops on the carry's tensors,
    the simulator through ``wp.Tape`` (``sim_step``), so the whole step is on torch's graph."""

    def __init__(self, loop: ClosedLoop, carry: Carry, P: dict, smooth: bool):
        self.loop, self.carry, self.P, self.smooth = loop, carry, P, smooth

    def delayed_command(self, u_target):
        loop, mh = self.loop, self.carry.state["motor_hist"]
        ar = torch.arange(u_target.shape[0], device=loop.dev)
        return torch.where((loop.delay > 0)[:, None], mh[ar, (loop.delay - 1).clamp(min=0)], u_target)

    def estimate_power(self, pwm):
        self.power = self.carry.power.push(pwm)
        return self.loop.estimator(self.power.features())

    def simulate(self, u_target):
        out = sim_step(self.loop.sim, self.carry.state, u_target)
        self.state, self.contact = {f: out[f] for f in SIM_FIELDS}, out["contact"]
        return self.state

    def reward(self, state, action, power_hat):
        loop, c = self.loop, self.carry
        terms, term, self.d_xy = reward_terms(
            self.P,
            state,
            self.contact,
            loop.target,
            action,
            c.action_hist[:, -4:],
            power_hat,
            c.d_xy,
            loop.smooth if self.smooth else None,
            loop.contact_threshold,
            loop.task.terms,
            loop.task.formulas,
        )
        return terms, term


def _torch(a):
    import warp as wp

    return wp.to_torch(a)
