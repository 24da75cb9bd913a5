"""The analytic policy gradient through the hopping simulator: size, spread, accuracy and cost
against the window length.

    python experiments/apg_gradients.py            # 256 hoppers, windows of 8-96 steps, 8 starts each (~2 min)
    python experiments/apg_gradients.py --test     # 16 hoppers, windows of 4 and 8 steps, 2 starts (seconds)

Not a figure of the paper: a diagnostic of ``warphop train --algo apg`` (warphop/rl/apg.py,
docs/apg.md). The actor is the shipped behaviour clone of the hand-tuned PID
(``assets/policy/pid_clone.pt``). For each window length H the gradient of the window's loss (the
discounted return alone, no critic, so that only the simulator's derivative is measured) is taken
from several hopping starts (each after a seeded drop and 1-2 s of hopping, so the windows fall in
every phase, contact included). Per H:

* ``grad_norm``: mean |g| over the starts; ``rel_spread``: mean |g_k - g_mean|^2 / |g_mean|^2 (0 =
  every start asks for the same change; >> 1 = the direction is mostly start-specific);
* ``fd_ratio``: the central finite difference of the loss along a random unit parameter direction
  over the analytic derivative along it (1 = exact), at eps = 1e-3 and 1e-2 (where it drifts from 1,
  the loss is no longer smooth on that scale);
* ``time_*``: one window's graph-free forward, forward on the graph, backward, and the part of the
  latter two spent in the Warp launches (simulator and its adjoint); the rest is torch.

Writes apg_gradients.json and apg_gradients.png (norm, spread and cost against H).
"""

from __future__ import annotations

import sys
import time

import _common as C

NAME = "apg_gradients"


class _Timer:
    """Accumulates the wall time of the simulator's Warp launches (forward and adjoint)."""

    def __init__(self):
        self.t = 0.0

    def wrap(self, fn):
        def inner(*a, **kw):
            t0 = time.perf_counter()
            try:
                return fn(*a, **kw)
            finally:
                self.t += time.perf_counter() - t0

        return inner


def measure(num_envs: int, horizons, starts: int, seed: int) -> list[dict]:
    import torch

    import warphop.tuning.differentiable as D
    import warphop.tuning.closed_loop as R
    from warphop.rl.apg import APGConfig, APGTrainer

    timer = _Timer()
    R.sim_step = timer.wrap(D.sim_step)  # the forward launches of the closed loop
    D.WarpStep.backward = staticmethod(
        timer.wrap(D.WarpStep.backward.__func__ if hasattr(D.WarpStep.backward, "__func__") else D.WarpStep.backward)
    )
    rows = []
    tr = APGTrainer(
        APGConfig(num_envs=num_envs, seed=seed, bootstrap=False, critic_warmup_iterations=0, gradient_modes="all")
    )  # the loss's true gradient, no projection
    params = list(tr.actor.mlp.parameters())
    gen = torch.Generator().manual_seed(seed)
    carries = []
    for k in range(starts):
        carry = tr.loop.reset(seed * 100 + k)
        burn = 100 + int(torch.randint(0, 100, (1,), generator=gen))
        with torch.no_grad():
            for _ in range(burn):
                carry, _ = tr.loop.step(tr._theta(), carry, None, tr.P)
        carries.append(carry.detached())
    direction = [torch.randn(p.shape, generator=gen) for p in params]
    dn = torch.sqrt(sum((d**2).sum() for d in direction))
    direction = [d / dn for d in direction]
    for H in horizons:
        tr.cfg.horizon = H
        grads, times = [], {"nograd": 0.0, "forward": 0.0, "backward": 0.0, "warp_forward": 0.0, "warp_backward": 0.0}
        for carry in carries:
            t0 = time.perf_counter()
            with torch.no_grad():
                tr.window(carry.detached(), None, None)
            times["nograd"] += time.perf_counter() - t0
            timer.t = 0.0
            t0 = time.perf_counter()
            loss, _, _ = tr.window(carry.detached(), None, None)
            times["forward"] += time.perf_counter() - t0
            times["warp_forward"] += timer.t
            timer.t = 0.0
            t0 = time.perf_counter()
            g = torch.autograd.grad(loss, params)
            times["backward"] += time.perf_counter() - t0
            times["warp_backward"] += timer.t
            grads.append(torch.cat([x.flatten() for x in g]).double())
        G = torch.stack(grads)
        mean = G.mean(0)
        spread = float(((G - mean) ** 2).sum(1).mean() / (mean**2).sum().clamp(min=1e-30))
        carry = carries[0]
        analytic = float(
            sum((x * d).sum() for x, d in zip(torch.autograd.grad(tr.window(carry.detached(), None, None)[0], params), direction))
        )
        fd = {}
        for eps in (1e-3, 1e-2):
            vals = []
            for sign in (1, -1):
                with torch.no_grad():
                    for p, d in zip(params, direction):
                        p.add_(d, alpha=sign * eps)
                    vals.append(float(tr.window(carry.detached(), None, None)[0]))
                    for p, d in zip(params, direction):
                        p.add_(d, alpha=-sign * eps)
            fd[f"{eps:g}"] = (vals[0] - vals[1]) / (2 * eps) / analytic if analytic else float("nan")
        n = len(carries)
        row = {
            "horizon": H,
            "grad_norm": float(G.norm(dim=1).mean()),
            "grad_norm_min": float(G.norm(dim=1).min()),
            "grad_norm_max": float(G.norm(dim=1).max()),
            "rel_spread": spread,
            "fd_ratio": fd,
            **{f"time_{k}_s": v / n for k, v in times.items()},
        }
        row["gradient_over_forward"] = (row["time_forward_s"] + row["time_backward_s"]) / row["time_nograd_s"]
        rows.append(row)
        C.log(
            f"H {H:3d}  |g| {row['grad_norm']:.3g}  spread {spread:.3g}  fd {fd}  gradient/forward "
            f"{row['gradient_over_forward']:.2f}"
        )
    return rows


def figure(rows, path) -> None:
    plt = C.pyplot()
    H = [r["horizon"] for r in rows]
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    axes[0].errorbar(
        H,
        [r["grad_norm"] for r in rows],
        yerr=[[r["grad_norm"] - r["grad_norm_min"] for r in rows], [r["grad_norm_max"] - r["grad_norm"] for r in rows]],
        marker="o",
        capsize=3,
    )
    axes[0].set_yscale("log")
    axes[0].set_ylabel("|dL/dtheta| (mean, min-max over starts)")
    axes[1].plot(H, [r["rel_spread"] for r in rows], "o-")
    axes[1].set_yscale("log")
    axes[1].set_ylabel("relative spread over starts")
    for key, lab in (("nograd", "forward, no graph"), ("forward", "forward on graph"), ("backward", "backward")):
        axes[2].plot(H, [r[f"time_{key}_s"] * 1e3 for r in rows], "o-", label=lab)
    axes[2].plot(
        H, [(r["time_warp_forward_s"] + r["time_warp_backward_s"]) * 1e3 for r in rows], "k:", label="of which Warp launches"
    )
    axes[2].set_ylabel("time per window [ms]")
    axes[2].legend(fontsize=7)
    for ax in axes:
        ax.set_xlabel("window H [control steps]")
        ax.grid(alpha=0.3)
    fig.suptitle("APG gradient through the hopping simulator (PID clone, no critic)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    ap = C.parser(NAME, __doc__)
    args = ap.parse_args(argv)
    out = C.setup(args)
    seed = 7 if args.seed == 0 else args.seed
    if args.test:
        num_envs, horizons, starts = 16, (4, 8), 2
    else:
        num_envs, horizons, starts = 256, (8, 16, 32, 64, 96), 8
    import warphop.tuning.differentiable as D
    import warphop.tuning.closed_loop as R

    saved = (R.sim_step, D.WarpStep.__dict__["backward"])
    try:
        rows = measure(num_envs, horizons, starts, seed)
    finally:
        R.sim_step = saved[0]
        D.WarpStep.backward = saved[1]
    figure(rows, out / f"{NAME}.png")
    C.write_study(
        out, NAME, argv, args, {"num_envs": num_envs, "starts": starts, "seed": seed, "threads": args.threads, "rows": rows}
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
