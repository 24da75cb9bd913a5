"""Train-and-evaluate jobs of the reward and estimator ablations (Fig. 9, Table IV), shared by
fig8_reward_ablation.py and table4_power_proxy.py and dispatched by _sweep.run_jobs.

One job = one (variant, seed): train with warphop.rl.runner.train (a preset plus overrides) into
``<runs_dir>/<variant>_s<seed>/``, then evaluate the final policy under the ablation protocol of
paper §II-L: start level and motionless at (0, 0, 1.0) m, command (0, 0, 1.0) m, play actuation
(delay 3 steps, tau_m 0.125 s, unit effectiveness), 15 s, observation noise 0.01 (seeded).

A finished run is reused when its resolved training config (config.json) is the one this job would
train with, so Fig. 9 and Table IV share the Full runs, a changed preset is retrained and a rerun only
trains what is missing (``retrain`` forces it).
A job holds a lock on its run folder while it trains and evaluates, so two jobs of one folder on
one machine (the same variant and seed twice, or Fig. 9 and Table IV sweeping the shared Full runs
at once) run one after the other: the second finds the first's finished run. ``run_dir`` is
absolute (``make_jobs`` resolves it where the script runs): a Ray worker runs in its own copy of
experiments/, where a relative path would name another folder.
The job returns everything the tables and figures need (by value: it may run on another machine).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import pathlib

__all__ = ["TEST_OVERRIDES", "ABLATION_PROTOCOL", "train_and_evaluate", "evaluate_policy", "make_jobs", "clear_run", "run_lock"]

ABLATION_PROTOCOL = {"init_pos": (0.0, 0.0, 1.0), "target": (0.0, 0.0, 1.0), "duration": 15.0}

TEST_OVERRIDES = {
    "num_envs": 8,
    "num_steps_per_env": 8,
    "max_iterations": 1,
    "save_interval": 1,
    "select_best": False,
    "bc_episodes": 1,
    "bc_episode_s": 0.5,
    "bc_epochs": 1,
    "critic_warmup_iterations": 0,
}
"""--test: one PPO iteration on 8 environments after a token behaviour-cloning pass (seconds)."""


def evaluate_policy(policy: str, seed: int, duration: float = 15.0, t0: float = 2.0) -> dict:
    """The ablation protocol's metrics for a checkpoint: Delta z_steady = P95 - P5 of z over
    t0 <= t <= duration [m]; the sustained-hopping classification (thresholds of
    ``warphop.metrics.SustainedCriterion``); median apex height and median |apex - z*| after t0
    [m]; estimated energy over 0 < t <= 2.5 s from the frozen history-aware estimator [J] (and the
    plant's, for reference); the height trace."""
    import numpy as np

    from warphop import metrics
    from warphop.metrics import SustainedCriterion
    from warphop.rl.evaluate import play

    p = ABLATION_PROTOCOL
    a, m = play(f"ppo:{policy}", seed=seed, duration=duration, target=p["target"], init_pos=p["init_pos"])
    t, z, c, q = a["t"], a["p"][:, 0, 2], a["contact"][:, 0], a["q"][:, 0]
    zc = p["target"][2]
    crit = SustainedCriterion(t_start=t0)
    ok, why = metrics.sustained_hopping(t, z, c, q, zc, crit)
    ap = np.asarray([za for ta, za in metrics.apexes(t, z, c) if ta >= t0])
    dt = float(t[1] - t[0])
    w = (t > 0) & (t <= 2.5 + 1e-9)
    kf = metrics.fell(z, q)
    return {
        "dz_steady_m": metrics.steady_excursion(t, z, t0, duration),
        "sustained": bool(ok),
        "reason": why,
        "apex_count": int(len(ap)),
        "apex_median_m": float(np.median(ap)) if len(ap) else float("nan"),
        "apex_error_median_m": float(np.median(np.abs(ap - zc))) if len(ap) else float("nan"),
        "energy_est_0_2p5_j": float(a["power_est"][w, 0].sum() * dt),
        "energy_plant_0_2p5_j": float(a["power_plant"][w, 0].sum() * dt),
        "power_plant_mean_w": float(a["power_plant"][t >= t0, 0].mean()) if (t >= t0).any() else float("nan"),
        "fell_at_s": None if kf is None else float(t[kf]),
        "t": t[::2].astype(float).tolist(),
        "z": z[::2].astype(float).tolist(),
    }


def train_and_evaluate(
    variant: str,
    seed: int,
    run_dir: str,
    preset_name: str = "cpu",
    overrides: dict | None = None,
    eval_seed: int = 0,
    eval_duration: float = 15.0,
    threads: int = 1,
    retrain: bool = False,
    checkpoints=(),
) -> dict:
    """Train (or reuse) one ablation run and evaluate its final policy (and the intermediate
    checkpoints ``model_<it>.pt`` of the iterations in ``checkpoints``, where saved: how the
    variant's reward moves the policy during training); returns a JSON-able dict."""
    run = pathlib.Path(run_dir)
    if not run.is_absolute():
        raise ValueError(
            f"run_dir must be an absolute path (make_jobs resolves it), got {run_dir!r}: the job "
            "may run in a Ray worker, whose working directory is its own copy of experiments/"
        )
    import time

    import torch

    import warphop  # noqa: F401  (Warp set-up, kernel cache)
    from _common import quiet_metrics

    quiet_metrics()  # the job may run in a Ray worker, where the driver's filters do not apply
    from warphop.rl.config import preset
    from warphop.rl.runner import train

    if threads > 0:
        torch.set_num_threads(int(threads))
    job = {"preset": preset_name, "variant": variant, "seed": int(seed), "overrides": dict(overrides or {})}
    cfg = preset(preset_name, seed=int(seed), variant=variant, torch_threads=int(threads), **job["overrides"])
    marker = run / "sweep_job.json"
    policy = run / "policy.pt"
    with run_lock(run):
        reused = not retrain and marker.is_file() and policy.is_file() and _same_config(run, cfg)
        t0 = time.perf_counter()
        if not reused:
            clear_run(run)
            # rsl-rl prints the networks and per-iteration blocks: keep them in the run folder
            with open(run / "train.log", "w") as f, contextlib.redirect_stdout(f):
                record = train(cfg, run, quiet=True)
            marker.write_text(json.dumps({"job": job, "record": record, "train": dataclasses.asdict(cfg)}, indent=2, default=str))
        else:
            record = json.loads(marker.read_text())["record"]
        train_s = time.perf_counter() - t0
        ev = evaluate_policy(str(policy), eval_seed, eval_duration)
        drift = []
        for it in checkpoints or ():
            ck = run / f"model_{int(it)}.pt"
            if ck.is_file():
                e = evaluate_policy(str(ck), eval_seed, eval_duration)
                drift.append(
                    {
                        "iteration": int(it),
                        **{k: e[k] for k in ("dz_steady_m", "sustained", "fell_at_s", "apex_median_m", "power_plant_mean_w")},
                    }
                )
    return {
        **job,
        "run_dir": str(run),
        "reused": bool(reused),
        "train_wall_s": train_s,
        "training_record": {k: record.get(k) for k in ("iterations", "transitions", "wall_time_s", "selected")},
        "eval": ev,
        "checkpoints": drift,
    }


RUN_OUTPUTS = (
    "model_*.pt",
    "policy.pt",
    "selection.json",
    "training_record.json",
    "sweep_job.json",
    "config.json",
    "train.log",
    "history.jsonl",
    "events.out.tfevents.*",
)
"""What a training run writes into its folder (removed before a run is retrained; history.jsonl is
appended to, so a retrained run would otherwise carry the old run's rows)."""


@contextlib.contextmanager
def run_lock(run: pathlib.Path):
    """Hold an exclusive lock on the run folder ``run`` (created if missing; the lock file is
    ``run/.sweep.lock``) for the duration of the block. Jobs on one machine that share a folder wait
    for each other instead of emptying and training it at the same time. The lock is per machine:
    on a cluster, two nodes see each other's runs only through a shared file system whose locks
    work across nodes."""
    import fcntl

    run.mkdir(parents=True, exist_ok=True)
    with open(run / ".sweep.lock", "a") as f:
        fcntl.flock(f.fileno(), fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f.fileno(), fcntl.LOCK_UN)


def clear_run(run: pathlib.Path) -> None:
    """Create ``run`` or empty it of a previous training's outputs, so that a retrained run (a
    changed preset, ``--retrain``) keeps no checkpoint of the old one: the checkpoint evaluation
    would otherwise pick up, say, ``model_50.pt`` of a longer earlier run."""
    run.mkdir(parents=True, exist_ok=True)
    for pattern in RUN_OUTPUTS:
        for f in run.glob(pattern):
            f.unlink()


def _same_config(run: pathlib.Path, cfg) -> bool:
    """Whether the finished run in ``run`` was trained with ``cfg`` (threads aside), so that a preset
    changed since is retrained, not reused. The finished run's config is the one its completion
    marker (sweep_job.json, written after training) recorded; markers of older versions carry none,
    and then config.json counts only if it is not newer than the marker (a retrain that was
    interrupted writes a new config.json beside the old run's marker and policy)."""
    marker = run / "sweep_job.json"
    try:
        done = json.loads(marker.read_text()).get("train")
        if done is None:
            cj = run / "config.json"
            if cj.stat().st_mtime > marker.stat().st_mtime:
                return False
            done = json.loads(cj.read_text())["train"]
    except (OSError, KeyError, json.JSONDecodeError):
        return False
    from warphop.rl.runner import same_train_config

    return isinstance(done, dict) and same_train_config(done, cfg)


def make_jobs(
    variants,
    seeds,
    runs_dir,
    preset_name: str,
    overrides: dict,
    eval_seed: int,
    eval_duration: float,
    threads: int,
    retrain: bool,
    checkpoints=(),
) -> list[dict]:
    runs = pathlib.Path(runs_dir).resolve()
    return [
        {
            "variant": v,
            "seed": int(s),
            "run_dir": str(runs / f"{v}_s{s}"),
            "preset_name": preset_name,
            "overrides": overrides,
            "eval_seed": eval_seed,
            "eval_duration": eval_duration,
            "threads": threads,
            "retrain": retrain,
            "checkpoints": list(checkpoints),
        }
        for v in variants
        for s in seeds
    ]


def add_sweep_options(ap, default_runs: str) -> None:
    ap.add_argument("--seeds", default=None, help="comma-separated training seeds (default 42,43,44,45,46; --test 42,43)")
    ap.add_argument(
        "--preset",
        default="cpu",
        choices=["cpu", "collective", "burst", "paper"],
        help="training preset (default cpu: BC warm start + short PPO; collective: PPO on the collective mode from "
        "the paper's PID clone, about 15 min per 40 iterations on one core; burst: the same from the burst-shaped "
        "PID's clone, the shipped policy's recipe; paper: Table II, GPU-sized)",
    )
    ap.add_argument("--iterations", type=int, default=None, help="override the preset's PPO iterations")
    ap.add_argument(
        "--select-best",
        action="store_true",
        help="keep the preset's checkpoint selection (off by default: it picks by sustained hopping at "
        "1.0-1.5 m, which would select hopping checkpoints for every variant and blur the ablation)",
    )
    ap.add_argument("--runs-dir", default=default_runs, help="training run folders (default %(default)s)")
    ap.add_argument("--retrain", action="store_true", help="train even where a finished run of the same job exists")
    ap.add_argument(
        "--backend",
        default="auto",
        choices=["auto", "ray", "sequential"],
        help="auto: Ray if installed, else sequential (default)",
    )
    ap.add_argument("--address", default=None, help="Ray cluster address (ray://host:10001 or auto); implies Ray")
    ap.add_argument("--cpus-per-job", type=float, default=1.0, help="Ray CPUs per training job (default 1)")


def sweep_settings(args) -> tuple[list[int], dict]:
    seeds = [int(s) for s in (args.seeds or ("42,43" if args.test else "42,43,44,45,46")).split(",") if s.strip()]
    overrides = dict(TEST_OVERRIDES) if args.test else {}
    if not args.select_best and not args.test:
        overrides["select_best"] = False
    if args.iterations:
        overrides["max_iterations"] = int(args.iterations)
    return seeds, overrides
