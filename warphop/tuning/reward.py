"""``warphop reward-tune``: meta-gradient tuning of the Energy-Manifold and Efficiency-Shaping weights
through differentiable closed-loop rollouts (docs/reward_tuning.md).

One iteration, with policy parameters theta (the deterministic actor of a PPO checkpoint) and
reward parameters phi (w_E, w_A, lambda_P, lambda_air, lambda_hov and optionally the sigmas),
tuned in log space:

1. starts: N hoppers with random targets and drop heights (and the training's actuation
   randomisation) run the current policy for ``burn_in_s`` without a graph; the window starts
   wherever each hop cycle happens to be;
2. inner rollout over ``horizon_s`` from those starts, on torch's graph through the simulator
   (``warphop.tuning.differentiable``): the return J(theta, phi) = mean_i sum_t R_t of the env's
   reward, with the tuned parameters as functions of log phi;
3. Psi_j = dJ/dlog phi_j with the states held (a torch-only derivative: phi does not enter the
   dynamics), then d = grad_theta J and g_j = grad_theta Psi_j (one backward pass through the
   rollout each; the reward is linear in the weights, so g_k of a weight is the gradient of that
   term's own return times the weight);
4. look-ahead step theta' = theta + delta d / r, r = RMS over the window's observations of J_a d
   (J_a the actor's Jacobian): an ascent step that changes the mean actions by an RMS of delta
   (a KL trust region for a Gaussian policy);
5. outer rollout from the same starts with the same noise at theta': the true objective
   O = w_energy E_hop + w_apex MSE_apex + w_fail P_fail (plant electrical energy per hop, squared
   apex-height errors, soft failure probability), and v = grad_theta' O;
6. meta-gradient dO/dlog phi_j = (delta / r) (v.g_j - (v.d) <d, g_j> / r^2), <x, y> the action
   metric (the exact derivative of the normalised step; the observations depend on theta only),
   an Adam step on log phi, clamped to a box of ``max_ratio`` around the initial values;
7. optionally theta <- theta' (the policy keeps learning under the current weights), and the
   objective of the new policy on a fixed validation batch; the kept weights are those of the
   best validation iterate.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import logging
import math
import pathlib
import time

import numpy as np
import torch

from warphop.optim import Adam
from warphop.tuning.closed_loop import Carry, ClosedLoop, StepOut, WindowStats  # noqa: F401  (re-exported)
from warphop.tuning.reward_config import (
    PAPER_WEIGHTS,
    TUNABLE,
    WEIGHTS_FORMAT,
    RewardTuneConfig,
    RewardWeightsError,
    load_reward_weights,
    save_reward_weights,
)

__all__ = [
    "RewardTuneConfig",
    "TUNABLE",
    "PAPER_WEIGHTS",
    "WEIGHTS_FORMAT",
    "RewardWeightsError",
    "load_reward_weights",
    "save_reward_weights",
    "ClosedLoop",
    "Carry",
    "RewardTuner",
    "tune",
    "compare_ppo",
    "plot_history",
]

logger = logging.getLogger(__name__)

# the differentiable closed loop lives in warphop/tuning/closed_loop.py

# -- the tuner ----------------------------------------------------------------------------------


def _flat(gs) -> torch.Tensor:
    return torch.cat([g.reshape(-1) for g in gs])


class RewardTuner:
    """The meta-gradient loop of the module docstring, one :meth:`iteration` at a time.

    The pieces are public for tests and experiments: :meth:`start` (window starts),
    :meth:`inner` (J, Psi, d, G), :meth:`lookahead` (theta'), :meth:`outer` (O, v) and
    :meth:`meta_gradient` (all of it), :meth:`lookahead_objective` (O(theta'(log phi)) alone, for
    finite differences).
    """

    def __init__(self, cfg: RewardTuneConfig, actor: torch.nn.Module, asset=None):
        self.cfg = cfg.validate()
        self.loop = ClosedLoop(cfg, actor, asset)
        self.names = tuple(cfg.params)
        init = cfg.initial_values()
        self.loop.set_values(init)
        self.log0 = np.log([init[k] for k in self.names])
        self.logphi = self.log0.copy()
        self.adam = Adam(len(self.names), cfg.meta_lr)
        self.theta = {k: p.detach().clone() for k, p in actor.named_parameters()}
        self.keys = list(self.theta)
        self.k = 0
        self.burn = int(round(cfg.burn_in_s / self.loop.dt))
        self.steps = max(1, int(round(cfg.horizon_s / self.loop.dt)))

    def values(self) -> dict[str, float]:
        """Current reward parameters (all of ``TUNABLE``)."""
        v = {k: self.loop.base[k] for k in TUNABLE}
        v.update({k: float(math.exp(x)) for k, x in zip(self.names, self.logphi)})
        return v

    def start(self, seed: int, theta: dict | None = None) -> Carry:
        """The window's start: reset plus the graph-free, staggered burn-in under ``theta``
        (default: the current policy)."""
        carry = self.loop.reset(seed)
        spread = int(round(self.cfg.burn_in_spread_s / self.loop.dt))
        steps = self.burn + spread
        if steps > 0:
            g = torch.Generator(device="cpu").manual_seed(int(seed) + 13)
            hold = torch.randint(0, spread + 1, (self.cfg.num_envs,), generator=g).to(self.loop.dev)
            with torch.no_grad():
                carry, _ = self.loop.rollout(
                    self.theta if theta is None else theta, carry, steps, self.loop.noise(seed + 7, steps), plant=True, hold=hold
                )
        return carry.detached()

    def _unflat(self, vec: torch.Tensor) -> dict:
        out, off = {}, 0
        for k in self.keys:
            nk = self.theta[k].numel()
            out[k] = vec[off : off + nk].reshape(self.theta[k].shape)
            off += nk
        return out

    def _action_jvp(self, obs: torch.Tensor, vec: torch.Tensor, theta: dict) -> torch.Tensor:
        """J_a vec: the change of the actor's mean actions (pre-clamp) on ``obs`` (B, 37) per unit
        step along the flat parameter vector ``vec``, at parameters ``theta``."""
        primal = {k: theta[k].detach() for k in self.keys}
        tangent = {k: v.detach() for k, v in self._unflat(vec).items()}
        _, out = torch.func.jvp(lambda p: torch.func.functional_call(self.loop.actor, p, (obs,)), (primal,), (tangent,))
        return out

    def _logphi(self, logphi=None, grad: bool = True) -> torch.Tensor:
        x = self.logphi if logphi is None else logphi
        return torch.tensor(np.asarray(x, np.float64), dtype=torch.float32, device=self.loop.dev, requires_grad=grad)

    def inner(self, theta: dict, carry: Carry, noise: torch.Tensor, logphi: torch.Tensor, per_param: bool = True):
        """Inner rollout at ``theta`` (leaf tensors with requires_grad) and its gradients.

        Returns a dict: ``J`` (float), ``stats`` (:class:`WindowStats`), ``psi`` (P,) dJ/dlog phi,
        ``d`` flat grad_theta J, ``G`` (P, n_theta) rows g_j = grad_theta Psi_j (when
        ``per_param``), ``obs`` (B, 37) the window's observations of alive environments.
        """
        obs_rec: list = []
        _, st = self.loop.rollout(theta, carry, self.steps, noise, logphi, self.names, plant=True, record=obs_rec)
        params = [theta[k] for k in self.keys]
        psi = torch.autograd.grad(st.J, logphi, create_graph=per_param, retain_graph=True)[0]
        d = _flat(torch.autograd.grad(st.J, params, retain_graph=per_param))
        G = None
        if per_param:
            rows = []
            for j in range(len(self.names)):
                gj = torch.autograd.grad(psi[j], params, retain_graph=j + 1 < len(self.names), allow_unused=True)
                rows.append(_flat([torch.zeros_like(q) if g is None else g for g, q in zip(gj, params)]))
            G = torch.stack(rows)
        return {"J": float(st.J.detach()), "stats": st, "psi": psi.detach(), "d": d, "G": G, "obs": torch.cat(obs_rec)}

    def lookahead(self, theta: dict, d: torch.Tensor, obs: torch.Tensor):
        """theta' = theta + delta d / r, r = RMS of J_a d over ``obs`` (the action-space step).
        Returns (theta' as leaf tensors with requires_grad, r, J_a d)."""
        Jd = self._action_jvp(obs, d, theta)
        r = float(Jd.pow(2).mean().sqrt())
        if not math.isfinite(r) or r == 0.0:
            raise FloatingPointError(f"the inner gradient does not move the actions (r = {r})")
        step = self._unflat(d * (self.cfg.inner_step / r))
        return {k: (theta[k].detach() + step[k]).requires_grad_(True) for k in self.keys}, r, Jd

    def outer(self, theta2: dict, carry: Carry, noise: torch.Tensor, logphi: torch.Tensor, grad: bool = True):
        """Outer rollout at theta' from the same starts and noise: (O float, v flat grad or None, stats)."""
        _, st = self.loop.rollout(theta2, carry, self.steps, noise, logphi.detach(), self.names, plant=True)
        v = _flat(torch.autograd.grad(st.O, [theta2[k] for k in self.keys])) if grad else None
        return float(st.O.detach()), v, st

    def lookahead_objective(self, carry: Carry, noise: torch.Tensor, logphi) -> float:
        """O(theta'(log phi)) at the current policy (no meta-gradient): for finite-difference checks."""
        theta = {k: v.detach().clone().requires_grad_(True) for k, v in self.theta.items()}
        lp = self._logphi(logphi)
        res = self.inner(theta, carry, noise, lp, per_param=False)
        theta2, _, _ = self.lookahead(theta, res["d"], res["obs"])
        with torch.no_grad():
            _, st = self.loop.rollout(theta2, carry, self.steps, noise, lp.detach(), self.names, plant=True)
        return float(st.O)

    def meta_gradient(self, carry: Carry, noise: torch.Tensor) -> dict:
        """One look-ahead: inner rollout and gradients, step, outer rollout and gradient, meta-gradient.

        Returns a dict with ``ok``, ``meta_grad`` (dO/dlog phi, numpy), the look-ahead parameters
        ``theta_next``, the inner and outer window stats and diagnostics.
        """
        cfg = self.cfg
        theta = {k: v.detach().clone().requires_grad_(True) for k, v in self.theta.items()}
        logphi = self._logphi()
        t0 = time.perf_counter()
        res = self.inner(theta, carry, noise, logphi)
        d, G, inner = res["d"], res["G"], res["stats"]
        t1 = time.perf_counter()
        if not torch.isfinite(d).all() or not torch.isfinite(G).all() or float(d.norm()) == 0.0:
            return {"ok": False, "reason": f"non-finite or zero inner gradient (|d| = {float(d.norm())})", "inner": inner.parts}
        try:
            theta2, r, Jd = self.lookahead(theta, d, res["obs"])
        except FloatingPointError as exc:
            return {"ok": False, "reason": str(exc), "inner": inner.parts}
        O2, v, outer = self.outer(theta2, carry, noise, logphi)
        t2 = time.perf_counter()
        if not torch.isfinite(v).all():
            return {"ok": False, "reason": "non-finite outer gradient", "inner": inner.parts, "outer": outer.parts}
        # theta' = theta + delta d / r(d), r^2 = <d, d> in the action metric <x, y> = mean (J_a x).(J_a y):
        # dtheta'/dlog phi_j = (delta / r) (g_j - d <d, g_j> / r^2); the observations depend on theta only
        dMg = torch.stack([(Jd * self._action_jvp(res["obs"], G[j], theta)).mean() for j in range(len(self.names))])
        scale = cfg.inner_step / r
        meta = scale * (G @ v - (v @ d) * dMg / (r * r))
        return {
            "ok": True,
            "meta_grad": meta.detach().cpu().double().numpy(),
            "theta_next": theta2,
            "inner": inner.parts,
            "outer": outer.parts,
            "J_inner": res["J"],
            "J_outer": float(outer.J.detach()),
            "O_inner": float(inner.O.detach()),
            "O_outer": O2,
            "grad_norm": float(d.norm()),
            "action_rate": r,
            "param_step": scale * float(d.norm()),
            "outer_grad_norm": float(v.norm()),
            "psi": res["psi"].cpu().double().numpy().tolist(),
            "time_inner_s": t1 - t0,
            "time_outer_s": t2 - t1,
        }

    def validate_policy(self) -> dict:
        """O of the current policy on a fixed batch (seed ``seed * 1000 + 999``, no graph): the
        learner's progress under the co-adapted weights, comparable across iterations."""
        seed = self.cfg.seed * 1000 + 999
        carry = self.start(seed)
        with torch.no_grad():
            _, st = self.loop.rollout(
                self.theta, carry, self.steps, self.loop.noise(seed, self.steps), self._logphi(grad=False), self.names, plant=True
            )
        return st.parts

    def iteration(self) -> dict:
        """One meta-gradient iteration; returns its record (values before the update, objective, ...)."""
        cfg = self.cfg
        seed = cfg.seed * 1000 + self.k
        t0 = time.perf_counter()
        carry = self.start(seed)
        res = self.meta_gradient(carry, self.loop.noise(seed, self.steps))
        rec = {"iteration": self.k, "seed": seed, "values": self.values(), "ok": res["ok"]}
        if res["ok"]:
            g = res["meta_grad"]
            x = self.logphi + self.adam.step(g)
            lim = math.log(cfg.max_ratio)
            self.logphi = np.clip(x, self.log0 - lim, self.log0 + lim)
            if cfg.carry_policy:
                self.theta = {k: v.detach().clone() for k, v in res["theta_next"].items()}
            rec.update(
                {
                    k: res[k]
                    for k in (
                        "O_inner",
                        "O_outer",
                        "J_inner",
                        "J_outer",
                        "grad_norm",
                        "action_rate",
                        "param_step",
                        "outer_grad_norm",
                        "inner",
                        "outer",
                        "time_inner_s",
                        "time_outer_s",
                    )
                }
            )
            rec["meta_grad"] = dict(zip(self.names, g.tolist()))
        else:
            rec["reason"] = res["reason"]
        rec["values_next"] = self.values()
        if cfg.validation:
            rec["validation"] = self.validate_policy()
        rec["wall_s"] = time.perf_counter() - t0
        self.k += 1
        return rec


def _load_policy(path: str):
    from warphop.rl.policy import default_policy_path, load_actor

    p = pathlib.Path(path) if path else default_policy_path()
    actor, meta = load_actor(p)
    for q in actor.parameters():
        q.requires_grad_(False)
    return actor, p


def tune(cfg: RewardTuneConfig, out_dir, progress=True, command: str | None = None) -> dict:
    """Run the tuner; write ``history.json``, ``history.csv``, ``reward_tune.png`` and
    ``reward_weights_tuned.json`` into ``out_dir``. Returns the summary (also in history.json)."""
    cfg.validate()
    if cfg.torch_threads > 0:
        torch.set_num_threads(cfg.torch_threads)
    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    actor, policy_path = _load_policy(cfg.policy)
    tuner = RewardTuner(cfg, actor)
    rows = []
    t0 = time.perf_counter()
    for k in range(cfg.iterations):
        rec = tuner.iteration()
        rows.append(rec)
        if progress:
            _print_progress(rec, k, cfg.iterations, tuner.names, time.perf_counter() - t0)
    best = select_best(rows)
    final = best["values"] if cfg.select == "best" and best else tuner.values()
    summary = {
        "config": _jsonable(dataclasses.asdict(cfg)),
        "policy": str(policy_path),
        "initial": cfg.initial_values(),
        "tuned": final,
        "last": tuner.values(),
        "best": best,
        "iterations": rows,
        "wall_s": time.perf_counter() - t0,
        "command": command,
    }
    (out / "history.json").write_text(json.dumps(summary, indent=2, default=float) + "\n")
    _write_csv(out / "history.csv", rows, tuner.names)
    plot_history(
        rows,
        tuner.names,
        cfg.initial_values(),
        out / "reward_tune.png",
        best["iteration"] if best and cfg.select == "best" else None,
    )
    save_reward_weights(
        out / "reward_weights_tuned.json",
        {k: final[k] for k in tuner.names},
        command=command,
        policy=str(policy_path),
        policy_sha256=_sha256(policy_path),
        iterations=cfg.iterations,
        select=cfg.select,
        selected_iteration=best["iteration"] if best and cfg.select == "best" else cfg.iterations,
        validation_first=_val0(rows),
        validation_selected=best["objective"] if best else None,
        paper={k: PAPER_WEIGHTS[k] for k in tuner.names},
    )
    return summary


def _sha256(path) -> str:
    import hashlib

    return hashlib.sha256(pathlib.Path(path).read_bytes()).hexdigest()


def select_best(rows: list) -> dict | None:
    """The iteration whose validation objective (after its look-ahead step; 3-point centred moving
    average) is lowest: {iteration, values (the weights of that step), objective, objective_raw}.
    None without validation records."""
    idx = [i for i, r in enumerate(rows) if "validation" in r and r.get("ok")]
    if not idx:
        return None
    y = np.asarray([rows[i]["validation"]["objective"] for i in idx], np.float64)
    sm = np.array([y[max(0, j - 1) : j + 2].mean() for j in range(len(y))])
    j = int(np.argmin(sm))
    r = rows[idx[j]]
    return {"iteration": r["iteration"], "values": r["values"], "objective": float(sm[j]), "objective_raw": float(y[j])}


def _val0(rows):
    v = [r["validation"]["objective"] for r in rows if "validation" in r]
    return v[0] if v else None


def _jsonable(d):
    return json.loads(json.dumps(d, default=lambda x: list(x) if isinstance(x, tuple) else str(x)))


def _print_progress(rec, k, n, names, elapsed):
    if rec["ok"]:
        o = rec["outer"]
        msg = (
            f"iter {k + 1}/{n}  O {rec['O_inner']:.3f} -> {rec['O_outer']:.3f}  (E_hop {o['energy_per_hop']:.2f} J, "
            f"apex {o['apex_rmse']:.3f} m, fail {o['failed']:.0%})  "
        )
    else:
        msg = f"iter {k + 1}/{n}  skipped: {rec['reason']}  "
    if "validation" in rec:
        msg += f"val O {rec['validation']['objective']:.3f}  "
    msg += " ".join(f"{nm} {rec['values_next'][nm]:.4g}" for nm in names)
    eta = elapsed / (k + 1) * (n - k - 1)
    logger.info(msg + f"  [{rec['wall_s']:.1f} s/it, eta {eta:.0f} s]")


def _write_csv(path, rows, names):
    cols = (
        [
            "iteration",
            "ok",
            "O_inner",
            "O_outer",
            "J_inner",
            "J_outer",
            "energy_per_hop",
            "apex_rmse",
            "apexes",
            "failed",
            "power_mean",
            "grad_norm",
            "O_validation",
        ]
        + list(names)
        + [f"dO_dlog_{k}" for k in names]
        + ["wall_s"]
    )
    with open(path, "w", newline="") as fh:
        wr = csv.writer(fh)
        wr.writerow(cols)
        for r in rows:
            o = r.get("outer", {})
            wr.writerow(
                [
                    r["iteration"],
                    int(r["ok"]),
                    r.get("O_inner"),
                    r.get("O_outer"),
                    r.get("J_inner"),
                    r.get("J_outer"),
                    o.get("energy_per_hop"),
                    o.get("apex_rmse"),
                    o.get("apexes"),
                    o.get("failed"),
                    o.get("power_mean"),
                    r.get("grad_norm"),
                    r.get("validation", {}).get("objective"),
                ]
                + [r["values"][k] for k in names]
                + [r.get("meta_grad", {}).get(k) for k in names]
                + [r["wall_s"]]
            )


def _pyplot():
    """matplotlib's pyplot on the file-only Agg backend (no display needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path, dpi: int) -> pathlib.Path:
    """Lay out ``fig``, write it to ``path`` (its folder created) and close it."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def plot_history(rows, names, init: dict, path, selected: int | None = None) -> pathlib.Path:
    """Two panels: each tuned value over its initial value (log scale), and the outer objective
    O(theta') per iteration with its moving average and the fixed-batch validation objective;
    ``selected`` marks the iteration whose weights were kept."""
    plt = _pyplot()
    it = [r["iteration"] for r in rows] + [rows[-1]["iteration"] + 1]
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7.5, 6.5), sharex=True)
    for j, k in enumerate(names):
        vals = [r["values"][k] for r in rows] + [rows[-1]["values_next"][k]]
        kept = f"; kept {rows[selected]['values'][k]:.3g}" if selected is not None else ""
        # dashes keep coinciding trajectories visible (weights whose meta-gradients share a sign
        # move at the same Adam rate)
        a1.plot(
            it,
            np.asarray(vals) / init[k],
            ls=("-", "--", "-.", ":")[j % 4],
            lw=1.6,
            label=f"{k} ({init[k]:g} -> {vals[-1]:.3g}{kept})",
        )
    a1.set_yscale("log")
    a1.axhline(1.0, color="k", lw=0.6)
    a1.set_ylabel("value / paper value")
    a1.legend(fontsize=8, ncol=2)
    a1.set_title("reward-weight trajectory (meta-gradient, Adam in log space)")
    ok = [r for r in rows if r.get("ok")]
    if ok:
        x = [r["iteration"] for r in ok]
        y = np.asarray([r["O_outer"] for r in ok])
        a2.plot(x, y, ".", color="C0", alpha=0.5, label="O(theta') on the iteration's own starts")
        if len(y) >= 3:
            w = min(5, len(y))
            ma = np.convolve(y, np.ones(w) / w, mode="valid")
            a2.plot(x[w - 1 :], ma, color="C0", label=f"moving average ({w})")
    val = [r for r in rows if "validation" in r]
    if val:
        a2.plot(
            [r["iteration"] + 1 for r in val],
            [r["validation"]["objective"] for r in val],
            "-",
            color="C3",
            label="O of the carried policy, fixed validation starts",
        )
    if selected is not None:
        for ax in (a1, a2):
            ax.axvline(selected, color="k", ls=":", lw=1)
        a2.text(selected, a2.get_ylim()[1], " selected", va="top", fontsize=8)
    a2.set_xlabel("iteration")
    a2.set_ylabel("outer objective O")
    a2.legend(fontsize=8)
    return _save(fig, path, 120)


# -- evaluation: PPO with tuned vs paper weights ---------------------------------------------


def compare_ppo(
    weights: dict,
    out_dir,
    seeds=(42,),
    iterations: int = 20,
    eval_per_height: int = 2,
    eval_duration: float = 15.0,
    heights=(1.0, 1.1, 1.2, 1.3, 1.4, 1.5),
    eval_seed: int = 2026,
    train_overrides: dict | None = None,
    progress=True,
    eval_checkpoints: bool = False,
    preset_name: str = "cpu",
) -> dict:
    """Train PPO (preset ``preset_name``, ``iterations`` iterations, same seeds) with the paper's reward
    weights and with ``weights``; evaluate both final policies and their common warm start
    (``model_0.pt``, the behaviour-cloned PID: reward weights do not enter it) with
    ``warphop.rl.evaluate.evaluate`` on the same held-out starts. ``select_best`` is off by
    default: picking the best checkpoint would hide what the weights do to training.
    ``eval_checkpoints`` also evaluates every saved ``model_<it>.pt`` of both arms (the training
    curve, key ``curves``). A run folder ``out_dir/ppo_<arm>_seed<seed>`` that already holds a
    finished training of the same config (``warphop.rl.runner.finished_run``) is evaluated, not
    retrained (its row says ``reused``). Writes ``comparison.json`` into ``out_dir`` and returns it."""
    from warphop.rl.checkpoint import load_checkpoint
    from warphop.rl.config import preset
    from warphop.rl.runner import finished_run, train

    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    arms = {"paper": {}, "tuned": dict(weights)}
    over_train = {"select_best": False, **(train_overrides or {})}
    rows = []

    def metrics(ck):
        return _eval_metrics(ck, heights, eval_per_height, eval_seed, eval_duration)

    curves = {}

    for seed in seeds:
        for arm, over in arms.items():
            run = out / f"ppo_{arm}_seed{seed}"
            cfg = preset(preset_name, seed=int(seed), max_iterations=int(iterations), **over_train)
            t0 = time.perf_counter()
            record = finished_run(run, cfg, over)
            reused = record is not None
            if progress:
                logger.info(f"compare: {'reusing the finished' if reused else 'training'} {arm} weights, seed {seed} -> {run}")
            if not reused:
                record = train(cfg, run, env_overrides=over, quiet=True)
            row = {
                "arm": arm,
                "seed": int(seed),
                "weights": {k: over.get(k, PAPER_WEIGHTS[k]) for k in weights},
                **metrics(run / "policy.pt"),
                "train_wall_s": float(record.get("wall_time_s") or 0.0) if reused else time.perf_counter() - t0,
                "reused": reused,
            }
            rows.append(row)
            if eval_checkpoints:
                curves[f"{arm}_seed{seed}"] = evaluate_run_checkpoints(run, heights, eval_per_height, eval_seed, eval_duration)
            if progress:
                logger.info(
                    f"compare: {arm} seed {seed}: sustained {row['sustained_fraction']:.0%}, apex error "
                    f"{row['apex_error_mean']:.3f} m, cycle power {row['cycle_power_mean']:.2f} W"
                )
        init = {arm: load_checkpoint(out / f"ppo_{arm}_seed{seed}" / "model_0.pt")["actor_state_dict"] for arm in arms}
        same = all(torch.equal(init["paper"][k], init["tuned"][k]) for k in init["paper"])
        rows.append(
            {
                "arm": "warm_start",
                "seed": int(seed),
                "same_for_both_arms": same,
                **metrics(out / f"ppo_paper_seed{seed}" / "model_0.pt"),
            }
        )
    agg = {}
    for arm in ("warm_start", *arms):
        rs = [r for r in rows if r["arm"] == arm]
        agg[arm] = {
            k: float(np.nanmean([np.nan if r[k] is None else r[k] for r in rs]))
            for k in ("sustained_fraction", "apex_error_mean", "cycle_power_mean", "thrust_ratio_mean")
        }
    res = {
        "seeds": list(seeds),
        "preset": preset_name,
        "iterations": iterations,
        "heights": list(heights),
        "per_height": eval_per_height,
        "eval_seed": eval_seed,
        "eval_duration_s": eval_duration,
        "train_overrides": over_train,
        "weights": weights,
        "runs": rows,
        "mean": agg,
        "curves": curves,
    }
    (out / "comparison.json").write_text(json.dumps(res, indent=2, default=float) + "\n")
    plot_comparison(res, out / "comparison.png")
    return res


def plot_comparison(res: dict, path) -> pathlib.Path:
    """Bars per seed of a :func:`compare_ppo` result (``comparison.json``): sustained fraction, mean
    apex error and mean cycle power of the warm start and the two arms."""
    plt = _pyplot()
    arms = ("warm_start", "paper", "tuned")
    labels = {"warm_start": "warm start", "paper": "PPO, paper weights", "tuned": "PPO, tuned weights"}
    seeds = list(res["seeds"])
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.6))
    keys = (
        ("sustained_fraction", "sustained fraction"),
        ("apex_error_mean", "apex error [m]"),
        ("cycle_power_mean", "cycle power [W]"),
    )
    w = 0.8 / len(arms)
    for ax, (k, title) in zip(axes, keys):
        for j, arm in enumerate(arms):
            vals = [next((r[k] for r in res["runs"] if r["arm"] == arm and r["seed"] == sd), None) for sd in seeds]
            ax.bar(
                [i + (j - 1) * w for i in range(len(seeds))],
                [np.nan if v is None else v for v in vals],
                w,
                label=labels[arm],
                color=f"C{j}",
            )
        ax.set_xticks(range(len(seeds)), [f"seed {sd}" for sd in seeds])
        ax.set_title(title, fontsize=10)
    axes[0].legend(fontsize=8, loc="lower left")
    fig.suptitle(
        f"PPO with tuned vs paper reward weights ({res.get('preset', 'cpu')} preset, {res['iterations']} iterations; "
        f"{len(res['heights'])} heights x {res['per_height']} starts, {res['eval_duration_s']:g} s)",
        fontsize=10,
    )
    return _save(fig, path, 110)


def _eval_metrics(ck, heights, per_height, seed, duration) -> dict:
    from warphop.rl.evaluate import evaluate

    _, m = evaluate(f"ppo:{ck}", heights=heights, per_height=per_height, seed=seed, duration=duration)
    s = m["summary"]
    return {
        "sustained_fraction": s["sustained_fraction"],
        "apex_error_mean": s["apex_error_mean"],
        "cycle_power_mean": s.get("cycle_power_mean"),
        "thrust_ratio_mean": s.get("thrust_ratio_mean"),
    }


def evaluate_run_checkpoints(
    run_dir, heights=(1.0, 1.1, 1.2, 1.3, 1.4, 1.5), per_height: int = 2, seed: int = 2026, duration: float = 15.0
) -> list[dict]:
    """``warphop evaluate`` metrics of every ``model_<it>.pt`` of a training run, by iteration."""
    run_dir = pathlib.Path(run_dir)
    cks = sorted(run_dir.glob("model_*.pt"), key=lambda p: int(p.stem.split("_")[1]))
    return [{"iteration": int(ck.stem.split("_")[1]), **_eval_metrics(ck, heights, per_height, seed, duration)} for ck in cks]
