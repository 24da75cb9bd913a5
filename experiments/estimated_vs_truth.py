"""Deployment in simulation (paper §II-M): the same controllers on simulator truth and on estimated state.

    python experiments/estimated_vs_truth.py            # full: 15 s, 8 environments, every available controller
    python experiments/estimated_vs_truth.py --test     # 3 s, 1 environment, scripted only (smoke test)
    python experiments/estimated_vs_truth.py --controller pid --estimators auto,eskf

For each controller (``--controller``, comma-separated ``--controller`` specs; default: scripted,
pid, onnx, those that exist) one rollout runs on truth and one per estimator on the deployment
loop of warphop.estimation (motion capture 200 Hz with latency, noise and dropouts; IMU with noise,
bias, drift and 16 g saturation; ESKF with delayed-update replay or the PID stack's own estimator;
spring state from geometry; safety supervisor). Truth runs see the exact state: a controller's
synthetic observation noise (obs_noise_std) is off in both runs, so the difference is the
deployment loop's. Play protocol: start (0, 0, 1.0) m at rest, target
(0, 0, 1.3) m, delay 3, tau_m 0.125 s. Metrics (warphop.metrics.summarize_batch):
sustained-hopping fraction, mean apex and apex error after 2 s, plant power; for estimated runs the
estimator's RMS errors against truth and the safety trips.

Writes estimated_vs_truth.json (the table) and estimated_vs_truth.png (height, estimate error)
into --out-dir.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import sys
import time

logger = logging.getLogger("warphop.experiments")  # under warphop: the CLI's log handler applies


def _available(spec: str):
    """(controller, None) or (None, why not)."""
    from warphop.controllers import parse_controller

    try:
        return parse_controller(spec), None
    except Exception as exc:  # e.g. a policy whose checkpoint is not in this checkout
        root = os.path.dirname(os.path.dirname(os.path.abspath(__file__))) + os.sep
        return None, f"{type(exc).__name__}: {exc}".replace(root, "")  # no machine paths in the table


def _sim(controller, num_envs: int):
    import warphop

    dt = getattr(controller, "control_dt", None)
    if dt is None:
        return warphop.Simulator(num_envs=num_envs)
    return warphop.Simulator(num_envs=num_envs, config=warphop.SimConfig(control_dt=dt))


def run(controllers, estimators, duration: float, num_envs: int, seed: int, out_dir: str) -> dict:
    import numpy as np

    from warphop import metrics
    from warphop.estimation import EstimatedController
    from warphop.power.rollout import run_rollout

    rows, skipped, traces = [], {}, {}
    for spec in controllers:
        probe, why = _available(spec)
        if probe is None:
            skipped[spec] = why
            continue
        done = set()
        for est in ["truth"] + list(estimators):
            ctrl, _ = _available(spec)
            if hasattr(ctrl, "seed"):
                ctrl.seed = seed
            if getattr(ctrl, "obs_noise_std", 0.0):  # truth means exact state: no synthetic noise either
                ctrl.obs_noise_std = 0.0
            sim = _sim(ctrl, num_envs)
            if est != "truth":
                ctrl = EstimatedController(ctrl, seed=seed, estimator=est)
                if ctrl.source in done:  # "auto" resolved to an estimator already run
                    continue
                done.add(ctrl.source)
            t0 = time.perf_counter()
            arrays = run_rollout(sim, ctrl, duration, init_pos=(0.0, 0.0, 1.0), target=(0.0, 0.0, 1.3))
            wall = time.perf_counter() - t0
            m = sim.asset.body_mass + sim.asset.leg_mass
            summ = metrics.summarize_batch(arrays, m, sim.asset.g)["summary"]
            row = {
                "controller": spec,
                "state": "truth" if est == "truth" else "estimated",
                "estimator": None if est == "truth" else ctrl.source,
                "dt": sim.dt,
                "num_envs": num_envs,
                "duration_s": duration,
                "wall_s": round(wall, 2),
                "sustained_fraction": summ["sustained_fraction"],
                "apex_mean_m": summ.get("apex_mean"),
                "apex_error_mean_m": summ.get("apex_error_mean"),
                "power_mean_W": summ.get("power_mean"),
                "cycle_power_mean_W": summ.get("cycle_power_mean"),
            }
            if est != "truth":
                s = ctrl.summary(arrays)
                row.update(
                    {
                        k: s[k]
                        for k in (
                            "pos_rms_m",
                            "vel_rms_mps",
                            "att_rms_deg",
                            "omega_rms_radps",
                            "qs_rms_m",
                            "qsd_rms_mps",
                            "contact_agreement",
                            "protocol",
                        )
                    }
                )
                row["safety_trips"] = int(ctrl.stack.safety.tripped.sum())
                hist = ctrl.history()
                T = len(hist["est_p"])
                traces[(spec, row["estimator"])] = (
                    arrays["t"][:T],
                    arrays["p"][:T, 0, 2],
                    1e3 * np.linalg.norm(hist["est_p"][:, 0] - arrays["p"][:T, 0], axis=-1),
                )
            else:
                traces[(spec, "truth")] = (arrays["t"], arrays["p"][:, 0, 2], None)
            rows.append(row)
            logger.info(
                f"{spec:10s} {row['state']:9s} {str(row['estimator'] or ''):5s} sustained "
                f"{row['sustained_fraction']:.2f}  apex {row['apex_mean_m']:.3f} m  err "
                f"{row['apex_error_mean_m']:.3f} m  power {row['power_mean_W']:.1f} W"
                + (
                    f"  pos {1e3 * row['pos_rms_m']:.2f} mm RMS  att {row['att_rms_deg']:.3f} deg RMS  trips "
                    f"{row['safety_trips']}"
                    if est != "truth"
                    else ""
                )
                + f"  ({wall:.1f} s)"
            )
    os.makedirs(out_dir, exist_ok=True)
    res = {
        "protocol": {
            "init_pos": [0, 0, 1.0],
            "target": [0, 0, 1.3],
            "duration_s": duration,
            "num_envs": num_envs,
            "seed": seed,
            "metrics": "warphop.metrics.summarize_batch (t >= 2 s)",
        },
        "rows": rows,
        "skipped": skipped,
    }
    with open(os.path.join(out_dir, "estimated_vs_truth.json"), "w") as f:
        json.dump(res, f, indent=2)
    _figure(traces, [c for c in controllers if c not in skipped], os.path.join(out_dir, "estimated_vs_truth.png"))
    return res


def _figure(traces, controllers, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = max(len(controllers), 1)
    fig, axes = plt.subplots(n, 2, figsize=(11, 2.8 * n), squeeze=False)
    for r, spec in enumerate(controllers):
        ax, ax2 = axes[r]
        for (s, est), (t, z, err) in traces.items():
            if s != spec:
                continue
            ax.plot(t, z, lw=1.0, label="run on truth" if est == "truth" else f"run on estimates ({est})")
            if err is not None:
                ax2.plot(t, err, lw=0.8, label=est)
        ax.axhline(1.3, color="k", ls=":", lw=0.8)
        ax.set_ylabel(f"{spec}\nz [m] (env 0)")
        ax.legend(fontsize=7, loc="upper right")
        ax2.set_ylabel("|p_hat - p| [mm]")
        ax2.legend(fontsize=7, loc="upper right")
    axes[-1, 0].set_xlabel("t [s]")
    axes[-1, 1].set_xlabel("t [s]")
    fig.suptitle("Controllers on simulator truth vs the deployment loop's estimates")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _ok(*xs) -> bool:
    return all(isinstance(x, (int, float)) and math.isfinite(x) for x in xs)


def explain(result: dict, verdicts=None) -> list[str]:
    """The sentences REPORT.md prints under this result (``result``: estimated_vs_truth.json; its rows
    have no paper number, so ``verdicts`` goes unused): per controller, the largest change of each
    metric from its truth run to its estimated runs."""
    rows = result.get("rows", [])
    out = []
    for ctl in dict.fromkeys(r["controller"] for r in rows):
        truth = next((r for r in rows if r["controller"] == ctl and r["state"] == "truth"), None)
        est = [r for r in rows if r["controller"] == ctl and r["state"] != "truth"]
        keys = ("sustained_fraction", "apex_mean_m", "apex_error_mean_m", "power_mean_W")
        if truth is None or not est or not all(_ok(truth.get(k)) for k in keys):
            continue
        est = [r for r in est if all(_ok(r.get(k)) for k in keys)]
        if not est:
            continue
        dmax = {k: max(abs(r[k] - truth[k]) for r in est) for k in keys}
        pw = 100 * dmax["power_mean_W"] / truth["power_mean_W"]
        trips = sum(int(r.get("safety_trips") or 0) for r in est)
        out.append(
            f"{ctl} on estimated state ({', '.join(str(r.get('estimator')) for r in est)}) against truth: the "
            f"sustained fraction changes by at most {dmax['sustained_fraction']:.3f}, the mean apex by "
            f"{dmax['apex_mean_m']:.3f} m, the apex error by {dmax['apex_error_mean_m']:.3f} m and the power "
            f"by {pw:.1f} %; {trips} safety trips."
        )
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--controller", default=None, help="comma-separated --controller specs (default: scripted,pid,onnx; --test: scripted)"
    )
    ap.add_argument(
        "--estimators",
        default="auto",
        help="comma-separated estimators for the estimated runs: auto (PID: its own; others: ESKF), " "eskf, pid (default auto)",
    )
    ap.add_argument("--duration", type=float, default=None, help="seconds (default 15; --test 3)")
    ap.add_argument("--num-envs", type=int, default=None, help="environments (default 8; --test 1)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out-dir", default="out/experiments/estimated_vs_truth")
    ap.add_argument("--test", action="store_true", help="tiny run (smoke test)")
    ap.add_argument("--json", action="store_true", help="print the table as JSON")
    args = ap.parse_args(argv)
    from warphop.progress import configure_logging

    configure_logging()
    ctrls = (args.controller or ("scripted" if args.test else "scripted,pid,onnx")).split(",")
    ests = [e.strip() for e in args.estimators.split(",") if e.strip()]
    for e in ests:
        if e not in ("auto", "eskf", "pid"):
            ap.error(f"--estimators: {e!r} is not one of auto, eskf, pid")
    dur = args.duration or (3.0 if args.test else 15.0)
    n = args.num_envs or (1 if args.test else 8)
    if not dur > 0 or n < 1:
        ap.error("--duration must be > 0 and --num-envs >= 1")
    res = run([c.strip() for c in ctrls], ests, dur, n, args.seed, args.out_dir)
    if args.json:
        print(json.dumps(res, indent=2))
    else:
        for spec, why in res["skipped"].items():
            print(f"skipped {spec}: {why}")
        print(f"wrote {args.out_dir}/estimated_vs_truth.json and .png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
