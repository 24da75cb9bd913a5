"""``train``: rsl-rl-lib's OnPolicyRunner on :class:`~warphop.env.HopperEnv`, with warphop's run folder,
atomic checkpoints and resume.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import pathlib
import time

import torch
from rsl_rl.runners import OnPolicyRunner

from warphop.env import EnvConfig, HopperEnv
from warphop.progress import progress_line
from warphop.rl.checkpoint import FORMAT, CheckpointError, load_checkpoint, save_checkpoint
from warphop.rl.config import TrainConfig

__all__ = ["HopperRunner", "make_env_config", "record_segments", "train"]

logger = logging.getLogger(__name__)


def make_env_config(cfg: TrainConfig, **overrides) -> EnvConfig:
    """The env config of a training run: the paper's env, sized and seeded by ``cfg``, with the
    curriculum spanning the run's env steps."""
    env = EnvConfig(
        num_envs=cfg.num_envs,
        variant=cfg.variant,
        seed=cfg.seed,
        device=cfg.device,
        curriculum_steps=cfg.max_iterations * cfg.num_steps_per_env,
        curriculum_max=cfg.curriculum_max,
    )
    for name in ("eff_force_range", "eff_torque_range"):
        if getattr(cfg, name) is not None:
            setattr(env, name, tuple(float(x) for x in getattr(cfg, name)))
    for k, v in overrides.items():
        setattr(env, k, v)
    return env


class HopperRunner(OnPolicyRunner):
    """OnPolicyRunner whose checkpoints are written atomically, load with ``weights_only=True`` and
    carry the configs, the next iteration and the RNG states."""

    def __init__(self, env: HopperEnv, cfg: TrainConfig, log_dir: str | None):
        self.train_config = cfg
        from warphop.rl.noise import motor_modes

        asset = getattr(env, "asset", None)  # None: a stand-in env (warphop bench --train)
        modes = motor_modes(asset) if asset is not None else None
        super().__init__(env, cfg.to_rsl_rl(modes), log_dir=log_dir, device=cfg.device)

    def save(self, path: str, infos: dict | None = None) -> None:
        d = self.alg.save()
        d["iter"] = self.current_learning_iteration
        d["infos"] = infos
        env: HopperEnv = self.env
        d["warphop"] = {
            "format": FORMAT,
            "train_cfg": dataclasses.asdict(self.train_config),
            "env_cfg": dataclasses.asdict(env.cfg),
            "next_iteration": self.current_learning_iteration + 1,
            "torch_rng": torch.get_rng_state(),
            "env_rng": env.gen.get_state(),
            "env_step_counter": env.common_step_counter,
            "env_noise_seed": env._noise_seed,
        }
        save_checkpoint(path, d)
        self.last_checkpoint = path

    def load(self, path: str, load_cfg: dict | None = None, strict: bool = True, map_location=None) -> dict:
        d = load_checkpoint(path, map_location=map_location or self.device)
        self.alg.load(d, load_cfg, strict)
        meta = d["warphop"]
        self.current_learning_iteration = int(meta["next_iteration"])
        if hasattr(self.alg, "updates_done"):  # WarmStartPPO: the critic warm-up is not repeated
            self.alg.updates_done = self.current_learning_iteration
        torch.set_rng_state(meta["torch_rng"].cpu())
        env: HopperEnv = self.env
        env.gen.set_state(meta["env_rng"])
        env.common_step_counter = int(meta["env_step_counter"])
        env._noise_seed = int(meta["env_noise_seed"])
        return d["infos"]


def train(
    cfg: TrainConfig,
    run_dir,
    resume: str | None = None,
    env_overrides: dict | None = None,
    quiet: bool = False,
    command: str | None = None,
) -> dict:
    """Train a policy; returns the run record (also written to ``run_dir/training_record.json``).

    ``run_dir`` receives ``config.json`` (the resolved train and env configs), tensorboard events,
    ``model_<it>.pt`` checkpoints and ``policy.pt`` (the final checkpoint). The record's
    ``segments`` list every call that trained this run (a resume adds one): its iterations, wall
    time and ``command`` (the command line, where the caller gives it); each history row has
    ``wall_s``, the training wall time up to the end of that iteration over all segments.
    """
    cfg.validate()
    if cfg.torch_threads > 0:
        torch.set_num_threads(cfg.torch_threads)
    torch.manual_seed(cfg.seed)
    run_dir = pathlib.Path(run_dir)
    created = not run_dir.exists()
    run_dir.mkdir(parents=True, exist_ok=True)
    try:
        return _train(cfg, run_dir, resume, env_overrides, quiet, command)
    except BaseException:
        if created and not any(run_dir.glob("model_*.pt")):  # nothing worth keeping: leave no partial run
            import shutil

            shutil.rmtree(run_dir, ignore_errors=True)
        raise


def _train(cfg: TrainConfig, run_dir: pathlib.Path, resume, env_overrides, quiet, command=None) -> dict:
    env_cfg = make_env_config(cfg, **(env_overrides or {}))
    env = HopperEnv(env_cfg)
    (run_dir / "config.json").write_text(
        json.dumps({"train": dataclasses.asdict(cfg), "env": dataclasses.asdict(env.cfg)}, indent=2)
    )
    t_start = time.perf_counter()
    runner = HopperRunner(env, cfg, str(run_dir))
    history: list[dict] = []
    segments: list[dict] = []
    clock = {"t0": time.perf_counter(), "offset": 0.0}
    runner.logger.log = _history_log(runner.logger.log, runner, history, clock)
    if quiet:
        runner.logger.log = _quiet_log(runner.logger.log)
    bc_stats = None
    if resume:
        runner.load(resume)
        previous = run_dir / "training_record.json"
        if previous.is_file():  # keep the earlier part of the learning curve
            try:
                prev = json.loads(previous.read_text())
                rows, segs = prev.get("history") or [], record_segments(prev)
            except (json.JSONDecodeError, AttributeError):
                rows, segs = [], []
            history.extend(r for r in rows if isinstance(r, dict) and r.get("iteration", 1e9) < runner.current_learning_iteration)
            segments.extend(
                s for s in segs if isinstance(s, dict) and s.get("iterations", [1e9])[0] < runner.current_learning_iteration
            )
            clock["offset"] = float(sum(s.get("wall_s") or 0.0 for s in segments))
        if cfg.bc_teacher or cfg.init_actor:  # the warm-started actor's normaliser stays frozen
            freeze_normaliser(runner.alg.get_policy())
    elif cfg.bc_teacher:
        bc_stats = warm_start(runner, cfg, env_cfg, quiet)
    elif cfg.init_actor:
        init_actor_from(runner.alg.get_policy(), cfg.init_actor)
    start = runner.current_learning_iteration
    remaining = cfg.max_iterations - start
    t0 = clock["t0"] = time.perf_counter()
    if remaining > 0:
        # a resumed run restores the RNGs but not the environments' states: they start from reset,
        # so their episode lengths are spread again, or every episode would time out in the same step
        runner.learn(remaining, init_at_random_ep_len=True)
    wall = time.perf_counter() - t0
    segments.append(
        {
            "iterations": [start, cfg.max_iterations - 1],
            "wall_s": wall,
            "command": command,
            "resumed_from": str(resume) if resume else None,
        }
    )
    final = run_dir / "policy.pt"
    runner.save(str(final))
    selection = (
        select_best(run_dir, seed=cfg.seed, by=cfg.select_by, apex_error=cfg.select_apex_error) if cfg.select_best else None
    )
    record = {
        "preset": cfg.preset,
        "seed": cfg.seed,
        "variant": cfg.variant,
        "iterations": cfg.max_iterations,
        "resumed_from": str(resume) if resume else None,
        "wall_time_s": wall,
        "wall_time_total_s": time.perf_counter() - t_start,
        "transitions": remaining * cfg.num_envs * cfg.num_steps_per_env,
        "checkpoint": final.name,
        "torch_threads": torch.get_num_threads(),
        "behaviour_cloning": bc_stats,
        "selected": selection["best"] if selection else None,
        "selection": selection["candidates"] if selection else None,
        "segments": segments,
        "history": history,
    }
    (run_dir / "training_record.json").write_text(json.dumps(record, indent=2))
    return record


def finished_run(run_dir, cfg: TrainConfig, env_overrides: dict | None = None) -> dict | None:
    """The run record of ``run_dir`` if it holds a finished training of exactly ``cfg`` and
    ``env_overrides`` (torch threads aside: they change speed, not the task), else None. A run
    is finished when its ``training_record.json`` and ``policy.pt`` exist and its ``config.json``
    is not newer than the record (a retrain that was interrupted writes a new config.json beside
    the old run's record). Lets a comparison reuse a run trained elsewhere (e.g. the Full runs of
    the reward ablation as the paper-weights arm of ``warphop reward-tune --eval-weights``)."""
    run_dir = pathlib.Path(run_dir)
    rec, cj = run_dir / "training_record.json", run_dir / "config.json"
    try:
        if not (run_dir / "policy.pt").is_file() or cj.stat().st_mtime > rec.stat().st_mtime:
            return None
        done = json.loads(cj.read_text())
        record = json.loads(rec.read_text())
    except (OSError, json.JSONDecodeError):
        return None
    if not isinstance(done, dict) or not isinstance(done.get("train"), dict):
        return None
    want_env = json.loads(json.dumps(dataclasses.asdict(make_env_config(cfg, **(env_overrides or {})))))
    env_done = done.get("env") if isinstance(done.get("env"), dict) else {}
    # None in the env config means "the asset's value": the run's config.json holds it resolved
    env_same = all(v is None or env_done.get(k) == v for k, v in want_env.items())
    if not same_train_config(done["train"], cfg) or not env_same or record.get("iterations") != cfg.max_iterations:
        return None
    return record


def same_train_config(done: dict, cfg) -> bool:
    """Whether ``done`` (the ``train`` part of a run's config.json) is the training config ``cfg``,
    torch threads aside: they change the speed, not the run."""
    want = json.loads(json.dumps(dataclasses.asdict(cfg)))
    done = dict(done)
    for d in (done, want):
        d.pop("torch_threads", None)
    return done == want


def record_segments(record: dict) -> list[dict]:
    """The ``segments`` of a run record; a record written before runs kept their segments and never
    resumed has one, from iteration 0 (its command unknown)."""
    segs = record.get("segments")
    if segs is None and record.get("resumed_from") is None and record.get("iterations"):
        segs = [{"iterations": [0, int(record["iterations"]) - 1], "wall_s": record.get("wall_time_s"), "command": None}]
    return segs or []


def select_best(
    run_dir, seed: int = 0, heights=(1.0, 1.3, 1.5), duration: float = 10.0, by: str = "apex", apex_error: float = 0.06
) -> dict:
    """Evaluate every ``model_*.pt`` and ``policy.pt`` of a run (exact play-protocol actuation, two
    seeded starts per height) and copy the best to ``policy.pt``. Best (``by="apex"``): most
    sustained environments, then the smallest mean apex error; (``by="power"``): most sustained,
    then the least cycle power among those with apex error <= ``apex_error`` (the smallest apex
    error if none qualifies). Writes ``selection.json``."""
    import shutil

    from warphop.rl.evaluate import evaluate

    run_dir = pathlib.Path(run_dir)
    rows = []
    for ck in sorted(run_dir.glob("model_*.pt"), key=lambda p: int(p.stem.split("_")[1])) + [run_dir / "policy.pt"]:
        _, m = evaluate(f"ppo:{ck}", heights=heights, per_height=2, seed=seed + 1000, duration=duration)
        s = m["summary"]
        rows.append(
            {
                "checkpoint": ck.name,
                "sustained_fraction": s["sustained_fraction"],
                "apex_error_mean": s["apex_error_mean"],
                "cycle_power_mean": s.get("cycle_power_mean"),
            }
        )
        logger.info(f"selection: {ck.name} sustained {s['sustained_fraction']:.0%}, apex error " f"{s['apex_error_mean']:.3f} m")

    best = pick_checkpoint(rows, by, apex_error)
    if best["checkpoint"] != "policy.pt":
        shutil.copyfile(run_dir / best["checkpoint"], run_dir / "policy.pt.tmp")
        (run_dir / "policy.pt.tmp").replace(run_dir / "policy.pt")
    out = {
        "best": best,
        "candidates": rows,
        "heights": list(heights),
        "duration_s": duration,
        "by": by,
        "apex_error_bound": apex_error,
    }
    (run_dir / "selection.json").write_text(json.dumps(out, indent=2))
    return out


def pick_checkpoint(rows: list[dict], by: str = "apex", apex_error: float = 0.06) -> dict:
    """The best of ``rows`` (each with ``sustained_fraction``, ``apex_error_mean``,
    ``cycle_power_mean``) by the rule of :func:`select_best`; NaN errors or powers rank last."""

    def err(r):
        e = r["apex_error_mean"]
        return e if e == e else 1e9

    def power(r):
        p = r.get("cycle_power_mean")
        return p if p is not None and p == p else 1e9

    if by == "power" and any(err(r) <= apex_error for r in rows):
        ok = [r for r in rows if err(r) <= apex_error]
        top = max(r["sustained_fraction"] for r in ok)
        return min((r for r in ok if r["sustained_fraction"] == top), key=power)
    return min(rows, key=lambda r: (-r["sustained_fraction"], err(r)))


def warm_start(runner: HopperRunner, cfg: TrainConfig, env_cfg: EnvConfig, quiet: bool = False) -> dict:
    """Behaviour-clone ``cfg.bc_teacher`` (plus DAgger) into the runner's actor (warphop/rl/bc.py)."""
    from warphop.rl.bc import BCConfig, behaviour_clone

    bc = BCConfig(
        teacher=cfg.bc_teacher,
        num_envs=min(cfg.num_envs, 512),
        episodes=cfg.bc_episodes,
        episode_s=cfg.bc_episode_s,
        epochs=cfg.bc_epochs,
        dagger_rounds=cfg.bc_dagger_rounds,
    )
    actor = runner.alg.get_policy()
    stats = behaviour_clone(actor, env_cfg, bc, seed=cfg.seed, log=logger.info)
    freeze_normaliser(actor)
    return stats


def init_actor_from(actor, path) -> None:
    """Load the actor weights and normaliser of checkpoint ``path`` into ``actor``, keep the action
    std this run's config gave it, and freeze the normaliser (as after behaviour cloning)."""
    p = pathlib.Path(path)
    if not p.is_file() and p.parts[:1] == ("assets",):  # a shipped file, also when run outside the checkout
        from importlib import resources

        p = pathlib.Path(str(resources.files("warphop.assets").joinpath(*p.parts[1:])))
    d = load_checkpoint(p)
    state = dict(d["actor_state_dict"])
    fresh = {k: v.clone() for k, v in actor.distribution.state_dict().items()}
    state.update({f"distribution.{k}": v for k, v in fresh.items()})
    try:
        actor.load_state_dict(state)
    except RuntimeError as exc:
        raise CheckpointError(
            f"{path}: its actor does not match this run's actor architecture " f"({str(exc).splitlines()[0]})"
        ) from None
    freeze_normaliser(actor)


def freeze_normaliser(actor) -> None:
    """Stop the actor's observation normaliser from learning further.

    rsl-rl updates it from every rollout; after a warm start its statistics come from the teacher's
    data, and letting the fine-tuning rollouts (more falls, more tilt) shift them changes the
    cloned controller's effective gains even with frozen weights: that alone collapsed the warm
    start within a few iterations. The critic's normaliser keeps learning.
    """
    norm = getattr(actor, "obs_normalizer", None)
    if norm is not None and hasattr(norm, "count"):
        norm.until = int(norm.count)


def _history_log(log, runner: HopperRunner, history: list, clock: dict | None = None):
    """Wrap rsl-rl's per-iteration log: also pop the env's rollout statistics (reward per second by
    term, P_hat, thrust, falls; ``RolloutStats.pop``), write them to tensorboard under ``Rollout/``
    and append one row per iteration (with the losses, KL, learning rate and noise std) to
    ``history``, which becomes the run record's ``history`` (and a line of ``history.jsonl`` in the
    run folder, written as the run goes)."""

    def wrapper(*args, it, loss_dict=None, learning_rate=None, action_std=None, **kw):
        log(*args, it=it, loss_dict=loss_dict, learning_rate=learning_rate, action_std=action_std, **kw)
        env: HopperEnv = runner.env
        stats = getattr(env, "rollout_stats", None)  # None: a stand-in env (warphop bench --train)
        row = {"iteration": it, **(stats.pop(env.dt) if stats is not None else {})}
        row.update({f"loss/{k}": float(v) for k, v in (loss_dict or {}).items()})
        row["learning_rate"] = float(learning_rate) if learning_rate is not None else None
        row["noise_std"] = float(action_std.mean()) if action_std is not None else None
        if clock is not None:  # training wall time to the end of this iteration, earlier segments included
            row["wall_s"] = clock["offset"] + time.perf_counter() - clock["t0"]
        writer = runner.logger.writer
        if writer is not None:
            for k, v in row.items():
                if k != "iteration" and not k.startswith("loss/") and v is not None and v == v:
                    writer.add_scalar(f"Rollout/{k}", v, it)
        history.append(row)
        log_dir = runner.logger.log_dir
        if log_dir is not None:  # one JSON line per iteration, readable while a long run goes on
            with open(pathlib.Path(log_dir) / "history.jsonl", "a") as f:
                f.write(json.dumps(row) + "\n")

    return wrapper


def _quiet_log(log):
    """Wrap rsl-rl's per-iteration console block with a one-line progress display."""
    line = progress_line(True, "training", unit="iterations")

    def wrapper(*args, it, start_it, total_it, **kw):
        import contextlib
        import io

        with contextlib.redirect_stdout(io.StringIO()):
            log(*args, it=it, start_it=start_it, total_it=total_it, **kw)
        line(it + 1, total_it)

    return wrapper
