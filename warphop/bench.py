"""``warphop bench``: throughput of the fused kernels next to Newton on the same USD, same process.

Workload (both engines): N hoppers dropped from heights spread evenly over 0.8-1.5 m with open-loop
thrust pulses (u = 0.9 for 12 of every 60 control steps, 0.15 otherwise, each environment at its
own phase), so flight, touchdown, stance and lift-off all occur. Figures are control steps per
second summed over environments (N x steps / wall seconds), measured warm: kernels are compiled
(or loaded from the cache) and a few steps run before the clock starts; load/compile time is
reported apart. Speed is never asserted by tests; docs/benchmarks.md records the numbers.
"""

from __future__ import annotations

import json
import platform
import time

import numpy as np
import warp as wp

from warphop.kernels.record import pulse_command
from warphop.sim import SimConfig, Simulator

__all__ = ["bench_fused", "bench_phases", "bench_backward", "run_bench", "FLOPS_PER_SUBSTEP"]

# Floating-point operations of one substep of kernels/dynamics.py, counted by hand from the kernel
# source (docs/benchmarks.md lists the count term by term). Airborne substeps skip the contact PGS.
FLOPS_PER_SUBSTEP = {"airborne": 300, "contact": 580}


def _workload(sim: Simulator, seed: int):
    n = sim.num_envs
    rng = np.random.default_rng(seed)
    s0, s1 = sim.state(), sim.state()
    z0 = np.linspace(0.8, 1.5, n, dtype=np.float32)
    pos = np.stack([np.zeros(n, np.float32), np.zeros(n, np.float32), z0], axis=1)
    sim.reset(s0, pos=pos)
    phase = wp.array(rng.integers(0, 60, n).astype(np.int32), dtype=wp.int32, device=sim.device)
    control = sim.control()
    return s0, s1, control, phase


def bench_fused(num_envs: int, steps: int = 200, substeps: int = 8, device: str = "cpu", seed: int = 0) -> dict:
    """Control steps per second of ``Simulator.step`` (the fused kernel) on the pulse workload."""
    t0 = time.perf_counter()
    sim = Simulator(num_envs=num_envs, config=SimConfig(substeps=substeps), device=device)
    s0, s1, control, phase = _workload(sim, seed)

    def one(t):
        nonlocal s0, s1
        wp.launch(
            pulse_command, dim=num_envs, inputs=[t, phase, 60, 12, 0.9, 0.15], outputs=[control.u_target], device=sim.device
        )
        sim.step(s0, s1, control)
        s0, s1 = s1, s0

    one(0)
    wp.synchronize_device(sim.device)
    load_s = time.perf_counter() - t0
    for t in range(1, 11):
        one(t)
    wp.synchronize_device(sim.device)
    t0 = time.perf_counter()
    for t in range(11, 11 + steps):
        one(t)
    wp.synchronize_device(sim.device)
    wall = time.perf_counter() - t0
    z = s0.body_p.numpy()[:, 2]
    if not np.all(np.isfinite(z)):
        raise RuntimeError("benchmark state became non-finite")
    return {"steps_per_s": num_envs * steps / wall, "load_s": load_s, "wall_s": wall}


def bench_phases(num_envs: int = 4096, steps: int = 50, substeps: int = 8, device: str = "cpu") -> dict:
    """Nanoseconds per substep with every hopper airborne (z = 100 m) or resting on its foot.

    Separates the two code paths of the kernel (airborne substeps skip the contact solve), for the
    flop-count comparison in docs/benchmarks.md. Best of three timed runs.
    """
    out = {}
    for label, z, u in (("airborne", 100.0, 0.5), ("contact", 0.3, 0.3)):
        sim = Simulator(num_envs=num_envs, config=SimConfig(substeps=substeps), device=device)
        s0, s1 = sim.state(), sim.state()
        sim.reset(s0, pos=(0.0, 0.0, z))
        control = sim.control()
        control.u_target.fill_(wp.vec4(u, u, u, u))
        for _ in range(30):  # settle onto the foot; warm the kernel
            sim.step(s0, s1, control)
            s0, s1 = s1, s0
        best = float("inf")
        for _ in range(3):
            wp.synchronize_device(sim.device)
            t0 = time.perf_counter()
            for _ in range(steps):
                sim.step(s0, s1, control)
                s0, s1 = s1, s0
            wp.synchronize_device(sim.device)
            best = min(best, time.perf_counter() - t0)
        ground = float(s0.ground.numpy().mean())
        if (label == "contact") != (ground == 1.0):
            raise RuntimeError(f"phase benchmark '{label}': ground contact fraction {ground}")
        out[label] = best / (steps * num_envs * substeps) * 1e9
    return out


def bench_backward(num_envs: int = 1024, steps: int = 100, substeps: int = 8, device: str = "cpu") -> dict:
    """Cost of one backward pass through a K-step taped rollout relative to its forward pass."""
    from warphop.diff import DiffRollout

    sim = Simulator(num_envs=num_envs, config=SimConfig(substeps=substeps, requires_grad=True), device=device)
    ro = DiffRollout(sim, steps)
    z0 = np.linspace(0.8, 1.5, num_envs, dtype=np.float32)
    ro.reset(pos=np.stack([np.zeros_like(z0), np.zeros_like(z0), z0], axis=1))
    ro.set_commands(np.full((steps, num_envs, 4), 0.3, np.float32))
    ro.forward_backward()  # compile and warm up
    fwd, bwd = [], []
    for _ in range(3):
        r = ro.forward_backward()
        fwd.append(r["forward_s"])
        bwd.append(r["backward_s"])
    f, b = float(np.median(fwd)), float(np.median(bwd))
    return {"forward_s": f, "backward_s": b, "backward_over_forward": b / f, "num_envs": num_envs, "steps": steps}


def run_bench(
    sizes=(1024, 4096), steps: int = 200, substeps: int = 8, newton: bool = True, newton_steps: int = 20, device: str = "cpu"
) -> dict:
    """Everything ``warphop bench`` reports, as one dict (the ``--json`` output)."""
    out = {
        "machine": {
            "platform": platform.platform(),
            "processor": platform.processor() or platform.machine(),
            "device": str(wp.get_device(device)),
            "warp": wp.config.version,
        },
        "substeps": substeps,
        "workload": "drops from 0.8-1.5 m with open-loop thrust pulses (0.9 for 12/60 steps, else 0.15)",
        "fused_steps_per_s": {},
        "fused_load_s": {},
        "flops_per_substep": FLOPS_PER_SUBSTEP,
    }
    for n in sizes:
        r = bench_fused(n, steps, substeps, device)
        out["fused_steps_per_s"][str(n)] = r["steps_per_s"]
        out["fused_load_s"][str(n)] = r["load_s"]
    if newton:
        try:
            from warphop.newton_backend import bench_newton
        except ImportError as exc:
            out["newton_error"] = f"newton backend unavailable: {exc}"
        else:
            for key, solver in (("newton_steps_per_s", "featherstone"), ("newton_semi_implicit_steps_per_s", "semi_implicit")):
                out[key] = {}
                out[key.replace("steps_per_s", "compile_s")] = {}
                for n in sizes:
                    r = bench_newton(num_envs=n, control_steps=newton_steps, substeps=substeps, solver=solver)
                    out[key][str(n)] = r["steps_per_s"]
                    out[key.replace("steps_per_s", "compile_s")][str(n)] = r["compile_s"]
                    # Newton's explicit penalty contact needs ~0.1 ms substeps; at ours it may diverge
                    out.setdefault(key.replace("steps_per_s", "finite"), {})[str(n)] = bool(r.get("finite", True))
            out["fused_over_featherstone"] = {
                str(n): out["fused_steps_per_s"][str(n)] / out["newton_steps_per_s"][str(n)] for n in sizes
            }
    ph = bench_phases(num_envs=max(sizes), substeps=substeps, device=device)
    out["fused_ns_per_substep"] = ph
    out["fused_gflops"] = {k: FLOPS_PER_SUBSTEP[k] / v for k, v in ph.items()}
    bb = bench_backward(num_envs=min(sizes), steps=100, substeps=substeps, device=device)
    out["backward_over_forward"] = bb["backward_over_forward"]
    out["backward"] = bb
    return out


def format_bench(res: dict) -> str:
    lines = [f"substeps per control step: {res['substeps']}  ({res['workload']})"]
    for n, v in res["fused_steps_per_s"].items():
        line = f"N={n:>5}: fused {v:,.0f} steps/s"
        if "newton_steps_per_s" in res:
            f = res["newton_steps_per_s"][n]
            si = res["newton_semi_implicit_steps_per_s"][n]
            line += f" | Newton Featherstone {f:,.0f} ({v / f:.1f}x) | Newton SemiImplicit {si:,.0f} ({v / si:.1f}x)"
        lines.append(line)
    if "newton_error" in res:
        lines.append(res["newton_error"])
    ph = res["fused_ns_per_substep"]
    lines.append(
        f"ns per substep: airborne {ph['airborne']:.1f} ({res['fused_gflops']['airborne']:.2f} GFLOP/s), "
        f"contact {ph['contact']:.1f} ({res['fused_gflops']['contact']:.2f} GFLOP/s)"
    )
    lines.append(
        f"backward / forward (taped rollout, N={res['backward']['num_envs']}, "
        f"{res['backward']['steps']} steps): {res['backward_over_forward']:.2f}"
    )
    return "\n".join(lines)


if __name__ == "__main__":  # pragma: no cover
    print(json.dumps(run_bench(), indent=2))
