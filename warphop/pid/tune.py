"""``warphop pid-tune``: Adam on the PID gains through differentiable closed-loop rollouts.

Each iteration draws a batch of randomised starts and targets (:class:`TuneConfig`), runs the
relaxed controller on ``wp.Tape`` (:class:`warphop.pid.diff.PIDClosedLoop`) for ``horizon`` seconds
with the electrical plant, and takes one Adam step on the tuned gains in log coordinates
(``g = g0 exp(theta)``: steps are relative, gains keep their sign), clipped to per-gain bounds.
The temperature of the relaxation anneals geometrically toward the exact controller. Rollouts that
fail (terminate or complete no hop) add the failure penalty to the loss and contribute no
gradient. Each iteration also evaluates the exact controller on the same batch (the curve's
``loss_exact``).

After training, hand-tuned (the paper's) and gradient-tuned gains are evaluated with the exact
controller on seeds the training never drew. docs/pid.md has the method and the results.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import os
import platform
import sys
import time

import numpy as np

from warphop.optim import Adam
from warphop.pid.config import TUNED_KEYS, PIDConfig, RelaxConfig, TuneConfig, load_gains, save_gains
from warphop.pid.diff import PIDClosedLoop, make_pid_simulator
from warphop.progress import progress_line

__all__ = ["TuneConfig", "TUNED_KEYS", "sample_batch", "tune", "select_gains", "pick_seed", "evaluate", "bench", "run_cli"]

logger = logging.getLogger(__name__)

BOUNDS: dict[str, tuple[float, float]] = {
    "pulse_u": (0.3, 1.0),
    "aerial_u": (0.0, 0.6),
    "pulse_s": (0.03, 0.4),
    "rebound_vz": (-0.5, 1.5),
}
"""Absolute bounds of gains with a physical range; every other tuned gain stays in [g0 / 8, 8 g0]."""

LINEAR: dict[str, float] = {"rebound_vz": 0.5}
"""Gains tuned additively, g = g0 + scale theta (their paper value is 0): key -> scale."""


# ------------------------------------------------------------------------------------------------
# batches


def sample_batch(n: int, cfg: TuneConfig, rng: np.random.Generator) -> dict:
    """Randomised starts and targets: ``set_batch`` keyword arguments (arrays over n rollouts)."""
    r = cfg.init_xy_radius * np.sqrt(rng.uniform(0, 1, n))
    a = rng.uniform(-np.pi, np.pi, n)
    tz = rng.uniform(*cfg.target_z, n)
    pos = np.stack([r * np.cos(a), r * np.sin(a), rng.uniform(*cfg.init_z, n)], 1)
    roll, pitch = rng.uniform(-cfg.init_tilt, cfg.init_tilt, (2, n))
    yaw = rng.uniform(-np.pi, np.pi, n)
    cr, sr, cp, sp, cy, sy = (
        np.cos(roll / 2),
        np.sin(roll / 2),
        np.cos(pitch / 2),
        np.sin(pitch / 2),
        np.cos(yaw / 2),
        np.sin(yaw / 2),
    )
    quat = np.stack(
        [cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy], 1
    )  # ZYX (w, x, y, z)
    return dict(init_pos=pos, target=np.stack([np.zeros(n), np.zeros(n), tz], 1), init_quat_wxyz=quat)


def _train_rng(cfg: TuneConfig, k: int) -> np.random.Generator:
    return np.random.default_rng([int(cfg.seed) * 100_003 + (k if cfg.resample else 0), 7])


# ------------------------------------------------------------------------------------------------
# parametrisation


class LogGains:
    """g = g0 exp(theta) for the tuned keys (g0 + scale theta for :data:`LINEAR` keys), clipped to
    :data:`BOUNDS` or [g0 / 8, 8 g0]. theta is the optimised vector: a step of 0.01 is about 1 %."""

    def __init__(self, base: PIDConfig, keys):
        self.base = base
        self.keys = tuple(keys)
        self.lin = np.array([k in LINEAR for k in self.keys])
        self.scale = np.array([LINEAR.get(k, 1.0) for k in self.keys])
        for k, lin in zip(self.keys, self.lin):
            if not lin and getattr(base, k) <= 0:
                raise ValueError(f"cannot tune gain {k!r} in log coordinates from {getattr(base, k)} (must be > 0)")
        self.g0 = np.array([getattr(base, k) for k in self.keys], np.float64)
        lo = np.array([BOUNDS.get(k, (g / 8, 8 * g))[0] for k, g in zip(self.keys, self.g0)])
        hi = np.array([BOUNDS.get(k, (g / 8, 8 * g))[1] for k, g in zip(self.keys, self.g0)])
        with np.errstate(divide="ignore", invalid="ignore"):
            self.lo_t = np.where(self.lin, (lo - self.g0) / self.scale, np.log(np.maximum(lo, 1e-12) / self.g0))
            self.hi_t = np.where(self.lin, (hi - self.g0) / self.scale, np.log(hi / np.where(self.lin, 1.0, self.g0)))
        self.theta = np.zeros(len(self.keys))

    def values(self) -> np.ndarray:
        t = np.clip(self.theta, self.lo_t, self.hi_t)
        return np.where(self.lin, self.g0 + self.scale * t, self.g0 * np.exp(t))

    def jacobian(self) -> np.ndarray:
        """dg/dtheta (diagonal)."""
        return np.where(self.lin, self.scale, self.values())

    def config(self) -> PIDConfig:
        cfg = self.base.replace(**{k: float(v) for k, v in zip(self.keys, self.values())})
        # keep the config valid (e.g. the final phase must stay inside the landing window)
        if cfg.landing_ttc <= cfg.final_ttc:
            cfg = cfg.replace(landing_ttc=cfg.final_ttc * 1.5)
        return cfg.validate()

    def grad_theta_log(self, g: np.ndarray) -> np.ndarray:
        """A gradient already in theta coordinates (dL/dg dg/dtheta), zeroed where a bound is
        active and the step would push outward."""
        t = self.theta
        g = np.where((t <= self.lo_t) & (g > 0), 0.0, g)
        g = np.where((t >= self.hi_t) & (g < 0), 0.0, g)
        return g


# ------------------------------------------------------------------------------------------------
# training


def _summary(res: dict) -> dict:
    ok = ~res["failed"]
    return {
        "loss": float(np.mean(res["loss"])),
        "energy_per_hop_J": float(np.mean(res["energy_per_hop"][ok])) if ok.any() else float("nan"),
        "apex_rmse_m": float(np.sqrt(np.mean(res["apex_mse"][ok]))) if ok.any() else float("nan"),
        "landing_rmse_m": float(np.sqrt(np.mean(res["landing_mse"][ok]))) if ok.any() else float("nan"),
        "fail_rate": float(np.mean(res["failed"])),
    }


def tune(cfg: TuneConfig, init: PIDConfig | None = None, device="cpu", progress=None, select_progress=None) -> dict:
    """Run the optimisation; returns the tuned config, the per-iteration history and timings.

    ``progress(k, n, row)`` after each iteration; ``select_progress(j, n, name)`` after each
    validation rollout batch of the selection."""
    cfg.validate()
    base = (init or PIDConfig()).validate()
    sim = make_pid_simulator(cfg.num_envs, device=device)
    steps = int(round(cfg.horizon / sim.dt))
    t_build = time.perf_counter()
    cl = PIDClosedLoop(
        sim,
        steps,
        loss=cfg.loss_config(),
        relax=RelaxConfig(temperature=cfg.temperature_start),
        obs_noise_std=cfg.obs_noise_std,
        requires_grad=True,
    )
    build_s = time.perf_counter() - t_build
    params = LogGains(base, cfg.tuned_keys)
    opt = Adam(len(params.keys), cfg.lr, cfg.beta1, cfg.beta2)
    history = []
    t0 = time.perf_counter()
    best = (math.inf, params.config(), -1)
    candidates = []
    for k in range(cfg.iters):
        frac = k / max(cfg.iters - 1, 1)
        temp = cfg.temperature_start * (cfg.temperature_end / cfg.temperature_start) ** frac
        rng = _train_rng(cfg, k)
        cl.set_batch(**sample_batch(cfg.num_envs, cfg, rng))
        cl.set_seed(int(rng.integers(0, 2**31 - 1)))
        gcfg = params.config()
        if cfg.select_every and k % cfg.select_every == 0:
            candidates.append((k, gcfg))
        cl.set_gains(gcfg)
        # exact controller on this batch: what the tuning is for (and the curve's honest loss)
        cl.set_temperature(0.0)
        cl.forward(tape=False)
        exact = _summary(cl.results())
        if exact["loss"] < best[0]:
            best = (exact["loss"], gcfg, k)
        cl.set_temperature(temp)
        ti = time.perf_counter()
        cl.forward(tape=True)
        cl.backward()
        res = cl.results()
        grad = cl.gains_grad()
        ok = ~res["failed"]
        # per-rollout gradients in log coordinates; failures carry no usable gradient, and a
        # rollout's gradient is clipped to clip_factor x the batch median norm (gradients through
        # several hops have rare huge outliers, docs/pid.md)
        G = np.stack([grad[key].astype(np.float64) for key in params.keys], 1) * params.jacobian()
        G = np.where(np.isfinite(G), G, 0.0)[ok]
        if len(G):
            norms = np.linalg.norm(G, axis=1)
            cap = cfg.clip_factor * np.median(norms)
            G = G * np.minimum(1.0, cap / np.maximum(norms, 1e-30))[:, None]
        gt = params.grad_theta_log(G.sum(0) * (len(ok) / max(len(G), 1)) if len(G) else np.zeros(len(params.keys)))
        params.theta = np.clip(params.theta + opt.step(gt), params.lo_t, params.hi_t)
        relaxed = _summary(res)
        row = {
            "iter": k,
            "temperature": temp,
            "loss_relaxed": relaxed["loss"],
            "loss_exact": exact["loss"],
            **{f"exact_{a}": b for a, b in exact.items() if a != "loss"},
            "grad_norm": float(np.linalg.norm(gt)),
            "grad_s": time.perf_counter() - ti,
            "wall_s": time.perf_counter() - t0,
        }
        history.append(row)
        if progress is not None:
            progress(k + 1, cfg.iters, row)
    final = params.config()
    chosen, selection = final, None
    if cfg.select_every:
        candidates.append((cfg.iters, final))
        chosen, selection = select_gains(candidates, base, cfg, device=device, progress=select_progress)
    return {
        "config": chosen,
        "final_config": final,
        "selection": selection,
        "best_exact": {"iter": best[2], "loss": best[0]},
        "history": history,
        "wall_s": time.perf_counter() - t0,
        "build_s": build_s,
        "steps": steps,
        "dt": sim.dt,
        "theta": dict(zip(params.keys, params.theta.tolist())),
    }


def pick_seed(runs: list[tuple[int, dict]]) -> tuple[int, dict, list[dict]]:
    """Of ``(seed, tune() result)`` runs, the one whose selected gains meet the constraint and use
    the least energy per hop on the (shared) validation batch; the first run when none has a
    selection. Returns (seed, result, one summary row per seed)."""
    rows = []
    for sd, r in runs:
        sel = r["selection"]
        if sel is None:
            rows.append(
                {"seed": sd, "chosen_iter": None, "constraint_met": None, "val_energy_per_hop_J": None, "val_apex_mae_m": None}
            )
            continue
        c = next(c for c in sel["candidates"] if c["iter"] == sel["chosen_iter"])
        rows.append(
            {
                "seed": sd,
                "chosen_iter": sel["chosen_iter"],
                "constraint_met": sel["constraint_met"],
                "val_energy_per_hop_J": c["energy_per_hop_J"],
                "val_apex_mae_m": c["apex_mae_m"],
            }
        )
    ok = [i for i, r in enumerate(rows) if r["constraint_met"]]
    best = min(ok, key=lambda i: rows[i]["val_energy_per_hop_J"]) if ok else 0
    for i, r in enumerate(rows):
        r["chosen"] = i == best
    return runs[best][0], runs[best][1], rows


def select_gains(
    candidates: list[tuple[int, PIDConfig]], init: PIDConfig, cfg: TuneConfig, device="cpu", progress=None
) -> tuple[PIDConfig, dict]:
    """Pick from ``(iteration, gains)`` candidates on a validation batch (seed ``cfg.val_seed``,
    ``cfg.val_envs`` rollouts of ``cfg.eval_duration`` s, exact controller): the least plant energy
    per hop among candidates whose apex MAE and failure rate are no worse than ``init``'s; the last
    candidate when none qualifies. Returns (gains, record of every candidate's metrics)."""
    vcfg = dataclasses.replace(cfg, eval_seed=cfg.val_seed, eval_envs=cfg.val_envs)
    names = {"init": init} | {f"iter_{k}": c for k, c in candidates}
    ev = evaluate(names, vcfg, device=device, progress=progress)["controllers"]
    ref = ev["init"]
    rows = []
    for k, _c in candidates:
        m = ev[f"iter_{k}"]
        ok = m["apex_mae_m"] <= ref["apex_mae_m"] and m["fail_rate"] <= ref["fail_rate"] and math.isfinite(m["energy_per_hop_J"])
        rows.append(
            {
                "iter": k,
                "feasible": bool(ok),
                **{a: m[a] for a in ("energy_per_hop_J", "apex_mae_m", "landing_mean_m", "fail_rate")},
            }
        )
    feasible = [r for r in rows if r["feasible"]]
    pick = min(feasible, key=lambda r: r["energy_per_hop_J"]) if feasible else rows[-1]
    chosen = dict(candidates)[pick["iter"]]
    return chosen, {
        "val_seed": cfg.val_seed,
        "val_envs": cfg.val_envs,
        "duration_s": cfg.eval_duration,
        "chosen_iter": pick["iter"],
        "constraint_met": bool(feasible),
        "init": {a: ref[a] for a in ("energy_per_hop_J", "apex_mae_m", "landing_mean_m", "fail_rate")},
        "candidates": rows,
    }


# ------------------------------------------------------------------------------------------------
# evaluation on the exact controller


def evaluate(configs: dict[str, PIDConfig], cfg: TuneConfig, device="cpu", progress=None) -> dict:
    """Exact-controller metrics of each named config over the same held-out starts, targets and
    noise (seed ``cfg.eval_seed``): per-rollout arrays and summaries."""
    n = cfg.eval_envs
    rng = np.random.default_rng([int(cfg.eval_seed), 11])
    batch = sample_batch(n, cfg, rng)
    noise_seed = int(rng.integers(0, 2**31 - 1))
    sim = make_pid_simulator(n, device=device)
    cl = PIDClosedLoop(
        sim,
        int(round(cfg.eval_duration / sim.dt)),
        loss=cfg.loss_config(),
        relax=None,
        obs_noise_std=cfg.obs_noise_std,
        seed=noise_seed,
        requires_grad=False,
    )
    cl.set_batch(**batch)
    out = {
        "eval_seed": cfg.eval_seed,
        "num_envs": n,
        "duration_s": cfg.eval_duration,
        "target_z": cfg.target_z,
        "init_z": cfg.init_z,
        "controllers": {},
    }
    for j, (name, c) in enumerate(configs.items()):
        cl.set_gains(c)
        cl.forward(tape=False)
        r = cl.results()
        ok = ~r["failed"]
        e = r["energy_per_hop"][ok]
        out["controllers"][name] = {
            "energy_per_hop_J": float(np.mean(e)) if len(e) else float("nan"),
            "energy_per_hop_J_median": float(np.median(e)) if len(e) else float("nan"),
            "mean_power_W": float(np.mean(r["mean_power"][ok])) if ok.any() else float("nan"),
            "apex_mae_m": float(np.nanmean(r["apex_mae"][ok])) if ok.any() else float("nan"),
            "apex_rmse_m": float(np.sqrt(np.mean(r["apex_mse"][ok]))) if ok.any() else float("nan"),
            "landing_mean_m": float(np.nanmean(r["landing_mean"][ok])) if ok.any() else float("nan"),
            "landing_rmse_m": float(np.sqrt(np.mean(r["landing_mse"][ok]))) if ok.any() else float("nan"),
            "fail_rate": float(np.mean(r["failed"])),
            "hops_per_rollout": float(np.mean(r["hops"])),
            "loss": float(np.mean(r["loss"])),
        }
        if progress is not None:
            progress(j + 1, len(configs), name)
    c = out["controllers"]
    if "hand" in c and "tuned" in c:
        h, t = c["hand"], c["tuned"]
        out["energy_per_hop_change"] = t["energy_per_hop_J"] / h["energy_per_hop_J"] - 1.0
        out["apex_mae_change_m"] = t["apex_mae_m"] - h["apex_mae_m"]
        out["landing_mean_change_m"] = t["landing_mean_m"] - h["landing_mean_m"]
    return out


# ------------------------------------------------------------------------------------------------
# benchmark: one gradient vs one forward rollout


def _machine() -> str:
    """CPU model and architecture (for benchmark records)."""
    model = platform.processor()
    try:
        with open("/proc/cpuinfo") as f:
            model = next((ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name")), model)
    except OSError:
        pass
    return f"{platform.machine()} {model or platform.platform()}"


def bench(num_envs: int = 256, horizon: float = 3.0, repeats: int = 3, device="cpu", seed: int = 0) -> dict:
    """Wall time of the forward rollout (exact and relaxed controller, no tape) and of one gradient
    (taped relaxed forward + backward) of the tuning loss, same batch, same process."""
    import warp as wp

    cfg = TuneConfig(num_envs=num_envs, horizon=horizon, seed=seed)
    sim = make_pid_simulator(num_envs, device=device)
    steps = int(round(horizon / sim.dt))
    t0 = time.perf_counter()
    cl = PIDClosedLoop(
        sim,
        steps,
        loss=cfg.loss_config(),
        relax=RelaxConfig(temperature=0.5),
        obs_noise_std=cfg.obs_noise_std,
        requires_grad=True,
    )
    alloc_s = time.perf_counter() - t0
    cl.set_batch(**sample_batch(num_envs, cfg, np.random.default_rng(seed)))
    fwd_exact, fwd_relaxed, grad, bwd = [], [], [], []
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    # warm-up: loads (or compiles) every kernel
    cl.set_temperature(0.0)
    cl.forward(tape=False)
    cl.set_temperature(0.5)
    cl.forward(tape=True)
    cl.backward()
    for _ in range(repeats):
        for temp, acc in ((0.0, fwd_exact), (0.5, fwd_relaxed)):
            cl.set_temperature(temp)
            wp.synchronize_device(cl.device)
            t = time.perf_counter()
            cl.forward(tape=False)
            wp.synchronize_device(cl.device)
            acc.append(time.perf_counter() - t)
        r = cl.forward_backward()
        grad.append(r["forward_s"] + r["backward_s"])
        bwd.append(r["backward_s"])
    med = lambda x: float(np.median(x))  # noqa: E731
    packed = _packed_kernel_times(cl, repeats)
    return {
        "num_envs": num_envs,
        "horizon_s": horizon,
        "control_steps": steps,
        "repeats": repeats,
        "device": str(cl.device),
        "machine": _machine(),
        "cpu_count": os.cpu_count(),
        "load_average_1min": load,
        "warp": wp.__version__,
        "alloc_s": alloc_s,
        "forward_exact_s": med(fwd_exact),
        "forward_relaxed_s": med(fwd_relaxed),
        "gradient_s": med(grad),
        "backward_s": med(bwd),
        "gradient_over_forward_exact": med(grad) / med(fwd_exact),
        "gradient_over_forward_relaxed": med(grad) / med(fwd_relaxed),
        "runs": {"forward_exact_s": fwd_exact, "forward_relaxed_s": fwd_relaxed, "gradient_s": grad},
        "kernel_only": packed,
    }


def _packed_kernel_times(cl, repeats: int) -> dict:
    """Kernel time alone: every launch of the last taped rollout packed once
    (``wp.launch(..., record_cmd=True)``, forward and adjoint) and replayed, so Python's per-launch
    cost drops out; per kernel and summed (median over ``repeats``). The replayed adjoint gives the
    same gains gradient as ``wp.Tape.backward`` (checked in ``gradient_matches_tape``)."""
    import warp as wp

    cl.forward(tape=True)
    cl.backward()
    ref = cl.gains_grad().copy()
    tape = cl.tape
    fwd, adj = [], []
    for k, dim, _mb, ins, outs, dev, *_ in tape.launches:
        fwd.append(wp.launch(k, dim, inputs=ins, outputs=outs, device=dev, record_cmd=True))
        adj.append(
            wp.launch(
                k,
                dim,
                inputs=ins,
                outputs=outs,
                adj_inputs=[tape.get_adjoint(a) for a in ins],
                adj_outputs=[tape.get_adjoint(a) for a in outs],
                adjoint=True,
                device=dev,
                record_cmd=True,
            )
        )
    runs = []
    for _ in range(repeats):
        per_f, per_a = {}, {}
        cl._reset()
        cl.loss.zero_()
        for c in fwd:
            t = time.perf_counter()
            c.launch()
            per_f[c.kernel.key] = per_f.get(c.kernel.key, 0.0) + time.perf_counter() - t
        cl.arena.zero()
        cl.gains.grad.zero_()
        cl.loss.grad.fill_(1.0)
        for c in reversed(adj):
            t = time.perf_counter()
            c.launch()
            per_a[c.kernel.key] = per_a.get(c.kernel.key, 0.0) + time.perf_counter() - t
        runs.append((per_f, per_a))
    got = cl.gains_grad()
    same = all(np.array_equal(got[k], ref[k]) for k in got.dtype.names)
    keys = list(runs[0][0])
    per = {
        k: {"forward_s": float(np.median([r[0][k] for r in runs])), "adjoint_s": float(np.median([r[1][k] for r in runs]))}
        for k in keys
    }
    f = float(np.median([sum(r[0].values()) for r in runs]))
    a = float(np.median([sum(r[1].values()) for r in runs]))
    return {
        "forward_s": f,
        "adjoint_s": a,
        "adjoint_over_forward": a / f,
        "gradient_over_forward": (f + a) / f,
        "per_kernel": per,
        "gradient_matches_tape": bool(same),
    }


# ------------------------------------------------------------------------------------------------
# command line


def _plot(history: list[dict], path: str, selection: dict | None = None) -> None:
    """Loss curve and exact-controller terms per training batch; with a selection record, a third
    panel of every candidate on the validation batch (the constraint and the chosen one marked)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    it = [h["iter"] for h in history]
    fig, ax = plt.subplots(1, 3 if selection else 2, figsize=(15 if selection else 10, 3.6))
    ax[0].plot(it, [h["loss_relaxed"] for h in history], label="relaxed (optimised, on the tape)")
    ax[0].plot(it, [h["loss_exact"] for h in history], label="exact controller, same batch")
    ax[0].set_xlabel("Adam iteration")
    ax[0].set_ylabel("loss (batch mean)")
    ax[0].legend()
    ax[0].grid(alpha=0.3)
    ax[1].plot(it, [h["exact_energy_per_hop_J"] for h in history], label="energy per hop [J]")
    ax2 = ax[1].twinx()
    ax2.plot(it, [100 * h["exact_apex_rmse_m"] for h in history], color="C1", label="apex RMSE [cm]")
    ax2.plot(it, [100 * h["exact_landing_rmse_m"] for h in history], color="C2", label="landing RMSE [cm]")
    ax[1].set_xlabel("Adam iteration")
    ax[1].set_ylabel("energy per hop [J]")
    ax2.set_ylabel("[cm]")
    lines = ax[1].get_lines() + ax2.get_lines()
    ax[1].legend(lines, [ln.get_label() for ln in lines], fontsize=8)
    ax[1].grid(alpha=0.3)
    ax[1].set_title("exact controller on each training batch", fontsize=9)
    if selection:
        c = selection["candidates"]
        ref = selection["init"]
        ok = [r for r in c if r["feasible"]]
        bad = [r for r in c if not r["feasible"]]
        a = ax[2]
        a.scatter(
            [100 * r["apex_mae_m"] for r in bad],
            [r["energy_per_hop_J"] for r in bad],
            s=12,
            color="0.6",
            label="candidate, apex or failures worse",
        )
        a.scatter(
            [100 * r["apex_mae_m"] for r in ok],
            [r["energy_per_hop_J"] for r in ok],
            s=12,
            color="C0",
            label="candidate meeting the constraint",
        )
        pick = next(r for r in c if r["iter"] == selection["chosen_iter"])
        a.scatter(
            [100 * pick["apex_mae_m"]],
            [pick["energy_per_hop_J"]],
            marker="*",
            s=160,
            color="C3",
            label=f"chosen (iteration {pick['iter']})",
            zorder=3,
        )
        a.axvline(100 * ref["apex_mae_m"], color="k", lw=0.8, ls="--", label="initial gains")
        a.axhline(ref["energy_per_hop_J"], color="k", lw=0.8, ls="--")
        a.set_xlabel("apex error, mean absolute [cm]")
        a.set_ylabel("energy per hop [J]")
        a.set_title(f"validation batch ({selection['val_envs']} rollouts, seed {selection['val_seed']})", fontsize=9)
        a.legend(fontsize=7)
        a.grid(alpha=0.3)
    fig.suptitle("warphop pid-tune")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _write_history(history: list[dict], out_dir: str) -> tuple[str, str]:
    csv_path = os.path.join(out_dir, "loss_curve.csv")
    keys = list(history[0].keys()) if history else []
    with open(csv_path, "w") as f:
        f.write(",".join(keys) + "\n")
        for h in history:
            f.write(",".join(f"{h[k]:.6g}" for k in keys) + "\n")
    json_path = os.path.join(out_dir, "loss_curve.json")
    with open(json_path, "w") as f:
        json.dump(history, f, indent=1)
    return csv_path, json_path


def run_cli(cfg: TuneConfig, args, argv=None) -> int:
    """``warphop pid-tune``: ``cfg`` the tuning settings, ``args`` the run's options
    (:class:`warphop.pid.cli.PidTuneRun`), ``argv`` the command line (recorded in the gains file)."""
    import warp as wp

    if args.bench:
        r = bench(num_envs=cfg.num_envs, horizon=cfg.horizon, repeats=args.bench_repeats, device=args.device, seed=cfg.seed)
        if args.json:
            print(json.dumps(r, indent=2))
        else:
            print(
                f"pid-tune bench, {r['num_envs']} rollouts x {r['horizon_s']:g} s ({r['control_steps']} steps) "
                f"on {r['device']} ({r['machine']}):"
            )
            print(f"  forward, exact controller   {r['forward_exact_s']:.3f} s")
            print(f"  forward, relaxed controller {r['forward_relaxed_s']:.3f} s")
            print(
                f"  one gradient (taped forward + backward) {r['gradient_s']:.3f} s = "
                f"{r['gradient_over_forward_exact']:.2f}x the exact forward, "
                f"{r['gradient_over_forward_relaxed']:.2f}x the relaxed forward"
            )
        return 0
    cfg.validate()
    init = load_gains(args.init) if args.init else PIDConfig()
    os.makedirs(args.out_dir, exist_ok=True)
    gains_out = args.gains_out or os.path.join(args.out_dir, "pid_tuned.json")
    show = args.progress and not args.json

    bar = progress_line(show, "pid-tune", unit="iterations")
    sel_bar = progress_line(show, "pid-tune selection: validation rollouts", unit="candidates")

    def prog(k, n, row):
        if bar:
            bar(
                k,
                n,
                f"T={row['temperature']:.3f}  loss relaxed {row['loss_relaxed']:.3f} "
                f"exact {row['loss_exact']:.3f}  (E/hop {row['exact_energy_per_hop_J']:.2f} J, apex "
                f"{100 * row['exact_apex_rmse_m']:.1f} cm, landing {100 * row['exact_landing_rmse_m']:.1f} cm, "
                f"fail {100 * row['exact_fail_rate']:.0f}%)  {row['grad_s']:.1f} s/grad",
            )

    def sel_prog(j, n, name):
        if sel_bar:
            sel_bar(j, n)

    wp.init()
    seeds = list(args.seeds) if args.seeds else [cfg.seed]
    if len(seeds) > 1 and not cfg.select_every:
        print(
            "warphop pid-tune: error: --seeds needs the validation selection (--select-every >= 1) to compare " "the runs",
            file=sys.stderr,
        )
        return 2
    runs = []
    for sd in seeds:
        if show and len(seeds) > 1:
            logger.info(f"pid-tune: training seed {sd} ({len(runs) + 1}/{len(seeds)})")
        cfg.seed = int(sd)
        runs.append((int(sd), tune(cfg, init, device=args.device, progress=prog, select_progress=sel_prog)))
    cfg.seed, res, per_seed = pick_seed(runs)
    tuned = res["config"]
    csv_path, json_path = _write_history(res["history"], args.out_dir)
    png = os.path.join(args.out_dir, "loss_curve.png")
    _plot(res["history"], png, res["selection"])
    command = "warphop " + " ".join(argv or ["pid-tune"])
    meta = {
        "made_by": command,
        "iterations": cfg.iters,
        "num_envs": cfg.num_envs,
        "horizon_s": cfg.horizon,
        "seed": cfg.seed,
        "wall_s": round(res["wall_s"], 1),
        "tuned_keys": list(cfg.tuned_keys),
        "loss_weights": dataclasses.asdict(cfg.loss_config()),
        "init": args.init or "paper gains",
        "selection": None if res["selection"] is None else {k: v for k, v in res["selection"].items() if k != "candidates"},
        "seeds": per_seed,
    }
    summary = {
        "gains_file": gains_out,
        "loss_curve": {"png": png, "csv": csv_path, "json": json_path},
        "wall_s": res["wall_s"],
        "iterations": cfg.iters,
        "num_envs": cfg.num_envs,
        "horizon_s": cfg.horizon,
        "first": res["history"][0],
        "last": res["history"][-1],
        "selection": res["selection"],
        "seeds": per_seed,
        "gains": {k: getattr(tuned, k) for k in cfg.tuned_keys},
        "gains_initial": {k: getattr(init, k) for k in cfg.tuned_keys},
    }
    if args.evaluate:
        if show:
            logger.info(
                f"evaluating hand-tuned vs gradient-tuned on {cfg.eval_envs} held-out rollouts x "
                f"{cfg.eval_duration:g} s (exact controller)..."
            )
        ev = evaluate({"hand": init, "tuned": tuned}, cfg, device=args.device)
        summary["evaluation"] = ev
        meta["evaluation"] = {k: ev[k] for k in ("eval_seed", "num_envs", "duration_s")} | {
            "energy_per_hop_change": ev.get("energy_per_hop_change"),
            "apex_mae_change_m": ev.get("apex_mae_change_m"),
            "controllers": ev["controllers"],
        }
        with open(os.path.join(args.out_dir, "evaluation.json"), "w") as f:
            json.dump(ev, f, indent=2)
    if res["selection"] is not None:
        with open(os.path.join(args.out_dir, "selection.json"), "w") as f:
            json.dump(res["selection"] | {"seed": cfg.seed, "seeds": per_seed}, f, indent=1)
    save_gains(gains_out, tuned, meta=meta)
    if args.json:
        print(json.dumps(summary, indent=2, default=float))
    else:
        print(f"tuned gains -> {gains_out} (load with --controller pid:{gains_out})")
        sel = res["selection"]
        if sel is not None:
            what = (
                "the initial gains (no candidate that tracks the apex as well, at no more failures, uses " "less energy per hop)"
                if sel["chosen_iter"] == 0
                else f"iteration {sel['chosen_iter']}"
            )
            print(
                f"selection on {sel['val_envs']} validation rollouts (seed {sel['val_seed']}): {what}"
                + (f"; training seed {cfg.seed} of {[r['seed'] for r in per_seed]}" if len(per_seed) > 1 else "")
            )
        print(f"loss curve -> {png}, {csv_path}")
        if "evaluation" in summary:
            ev = summary["evaluation"]
            for name, c in ev["controllers"].items():
                print(
                    f"  {name:5s}: energy/hop {c['energy_per_hop_J']:.2f} J, apex MAE {100 * c['apex_mae_m']:.1f} cm, "
                    f"landing {100 * c['landing_mean_m']:.1f} cm, fail {100 * c['fail_rate']:.0f}%, "
                    f"mean power {c['mean_power_W']:.2f} W"
                )
            print(
                f"  energy per hop {100 * ev['energy_per_hop_change']:+.1f}%, apex MAE "
                f"{100 * ev['apex_mae_change_m']:+.1f} cm (tuned vs hand)"
            )
    return 0
