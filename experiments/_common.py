"""Shared helpers of the paper-result scripts in experiments/ (not a result of its own).

Every script in experiments/ reproduces one result of the paper's §IV in simulation. They share:

* the command line (:func:`parser`): ``--test`` (seconds, for the test suite), ``--out-dir``
  (default ``out/experiments/<name>``), ``--policy`` (the PPO checkpoint; default the shipped
  ``assets/policy/ppo_hopper.pt``), ``--pid-tuned`` (gradient-tuned gains; default the shipped
  ``assets/pid_tuned.json`` where present), ``--seed``, ``--threads``, ``--json``;
* controller resolution (:func:`resolve_ppo`): the PPO slot falls back to the phase-scripted hopper
  in ``--test`` mode when no policy is shipped, so the tests never depend on files outside the repo;
* the result file (:func:`write_result`): ``<name>.json`` with ``comparisons`` (one row per paper
  number: quantity, paper value, ours, unit) that ``warphop report`` puts into REPORT.md, the
  command that produced it, the mode and the configuration;
* rollouts under the paper's play actuation (the asset's nominal delay and tau_m, 3 steps and
  0.125 s in the shipped asset, unit effectiveness; :func:`play_actuation_label` names it in the
  records) through :func:`warphop.rl.evaluate.play`, with the electrical plant running (``power_plant`` is the
  "measured" P_elec = V_bat I of the paper).

Scripts run from the repository root (``python experiments/<script>.py``); they import this module
as ``_common`` because Python puts the script's folder on ``sys.path``.
"""

from __future__ import annotations

import argparse
import csv
import json
import logging
import math
import os
import pathlib
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]
"""The checkout (experiments/ lives at its top)."""

logger = logging.getLogger("warphop.experiments")  # under warphop: the CLI's log handler applies

SHIPPED_POLICY = pathlib.Path("assets/policy/ppo_hopper.pt")
SHIPPED_PID_TUNED = pathlib.Path("assets/pid_tuned.json")


def parser(name: str, doc: str) -> argparse.ArgumentParser:
    """The options every experiment has; scripts add their own. Sets up logging to stderr."""
    from warphop.progress import configure_logging

    configure_logging()
    ap = argparse.ArgumentParser(
        prog=f"experiments/{name}.py",
        description=doc.strip().splitlines()[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="\n".join(doc.strip().splitlines()[1:]),
    )
    ap.add_argument("--test", action="store_true", help="tiny mode (seconds): structure and sanity, not the paper's scale")
    ap.add_argument(
        "--out-dir", default=f"out/experiments/{name}", help="where the figure and tables go " "(default %(default)s)"
    )
    ap.add_argument(
        "--policy", default=str(SHIPPED_POLICY), help="PPO checkpoint for the PPO stack (default %(default)s, the shipped policy)"
    )
    ap.add_argument(
        "--pid-tuned",
        default=str(SHIPPED_PID_TUNED),
        help="gradient-tuned PID gains, used where the file exists (default %(default)s)",
    )
    ap.add_argument("--seed", type=int, default=0, help="seed of noise, starts and randomisation (default 0)")
    ap.add_argument(
        "--threads",
        type=int,
        default=1,
        help="torch threads for policy inference (default 1: faster than 2 for one small MLP "
        "per 10 ms step, and it leaves the other core to a concurrent job)",
    )
    ap.add_argument("--json", action="store_true", help="print the result JSON on stdout")
    ap.add_argument("--no-progress", dest="progress", action="store_false", help="no progress display on stderr")
    return ap


def setup(args) -> pathlib.Path:
    """Torch threads, Warp set-up (importing warphop), the output folder; returns it."""
    import torch

    if args.threads and args.threads > 0:
        torch.set_num_threads(int(args.threads))
    import warphop  # noqa: F401  (kernel cache inside the checkout)

    quiet_metrics()

    out = pathlib.Path(args.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    return out


def quiet_metrics() -> None:
    """Silence numpy's 'Mean of empty slice' from metric aggregates of records without apexes
    (a NaN in the table says the same thing)."""
    import warnings

    warnings.filterwarnings("ignore", message="Mean of empty slice", category=RuntimeWarning)
    warnings.filterwarnings("ignore", message="invalid value encountered", category=RuntimeWarning)


def rel(path) -> str:
    """A path as written into results: relative to the checkout where it lies inside it."""
    p = pathlib.Path(path)
    try:
        return str(p.resolve().relative_to(ROOT))
    except ValueError:
        return str(p)


def resolve_ppo(args) -> tuple[str | None, str, str | None]:
    """(controller spec or None, label, note) of the PPO stack.

    A missing policy file gives ``None`` in full mode (the script skips PPO and says why) and the
    phase-scripted hopper in ``--test`` mode (the tests must run on a bare checkout). The spec for
    a given commanded height comes from :func:`spec_at`.
    """
    p = pathlib.Path(args.policy)
    if not p.is_absolute() and not p.is_file():
        p = ROOT / p
    if p.is_file():
        return f"ppo:{p}", "PPO", None
    if args.test:
        return (
            "scripted",
            "PPO slot: scripted stand-in",
            f"no policy at {rel(args.policy)}: the scripted hopper stands in (--test)",
        )
    return None, "PPO", f"no policy at {rel(args.policy)}: PPO skipped (train one or pass --policy)"


def resolve_pid_tuned(args) -> str | None:
    p = pathlib.Path(args.pid_tuned)
    if not p.is_absolute() and not p.is_file():
        p = ROOT / p
    return f"pid:{p}" if p.is_file() else None


def spec_at(spec: str, height: float) -> str:
    """The spec for a commanded apex ``height``: the scripted hopper takes its apex in the spec (it does
    not read the rollout's target); every other controller reads the target."""
    if spec == "scripted" or spec.startswith("scripted:"):
        return f"scripted:{height:g}"
    return spec


def spec_label(spec: str) -> str:
    """A spec without machine paths (for tables): ppo:/x/y/policy.pt -> ppo:policy.pt."""
    prefix, _, rest = spec.partition(":")
    if prefix == "adapt":  # a wrapper: the spec inside it carries the path
        return f"adapt:{spec_label(rest)}"
    if rest and ("/" in rest or os.sep in rest):
        return f"{prefix}:{rel(rest)}"
    return spec


def command_line(script: str, argv) -> str:
    """The command that produced a result, as a user types it at the checkout's top."""
    parts = [f"python experiments/{script}.py"]
    for a in argv:
        parts.append(rel(a) if os.path.isabs(a) else a)
    return " ".join(parts)


def progress(enabled: bool, label: str, unit: str = "steps"):
    """A ``progress(k, n)`` callback drawing one stderr line (:func:`warphop.progress.progress_line`), or None."""
    from warphop.progress import progress_line

    return progress_line(enabled, label, unit)


def log(msg: str) -> None:
    """A line on stderr, through the ``warphop.experiments`` logger (:func:`parser` configures it)."""
    logger.info(msg)


def _clean(x):
    """JSON-safe: NaN/inf -> None, numpy scalars and arrays -> Python."""
    import numpy as np

    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, np.ndarray):
        return _clean(x.tolist())
    if isinstance(x, (np.floating, float)):
        x = float(x)
        return x if math.isfinite(x) else None
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


def comparison(
    quantity: str, paper, ours, unit: str = "", note: str = "", tol: float | None = None, bound: str | None = None
) -> dict:
    """One row of a result's ``comparisons``: a paper number beside ours.

    How ``warphop report`` judges it: by default the relative difference of the (first) values;
    ``tol`` an absolute tolerance in ``unit`` instead (agrees within tol, close within 3 tol), for
    quantities whose relative difference means little (an apex height, a landing error);
    ``bound="upper"`` for a paper number that is a bound ("within 0.055 m": agrees at or below it).
    """
    row = {"quantity": quantity, "paper": paper, "ours": ours, "unit": unit, "note": note}
    if tol is not None:
        row["tol"] = float(tol)
    if bound is not None:
        row["bound"] = bound
    return row


def write_result(
    out: pathlib.Path,
    name: str,
    script: str,
    argv,
    args,
    comparisons: list[dict],
    data: dict,
    config: dict,
    notes: list[str] | None = None,
    figures: list[str] | None = None,
    tables: list[str] | None = None,
) -> dict:
    """Write ``<out>/<name>.json``: the comparisons with the paper, the data behind the figure, the
    configuration, the command and mode; returns the dict."""
    res = {
        "experiment": name,
        "mode": "test" if args.test else "full",
        "command": command_line(script, argv),
        "comparisons": comparisons,
        "config": config,
        "notes": [n for n in (notes or []) if n],
        "figures": figures or [],
        "tables": tables or [],
        "data": data,
    }
    res = _clean(res)
    (out / f"{name}.json").write_text(json.dumps(res, indent=2))
    if getattr(args, "json", False):
        print(json.dumps(res, indent=2))
    return res


def write_study(out: pathlib.Path, name: str, argv, args, payload: dict) -> dict:
    """Write ``<out>/<name>.json`` for a study that is not a result of the paper (no comparisons):
    the payload plus the name, the mode and the command; print it with ``--json``; return it."""
    res = {
        "name": name,
        "mode": "test" if args.test else "full",
        "command": command_line(name, sys.argv[1:] if argv is None else argv),
        **payload,
    }
    (out / f"{name}.json").write_text(json.dumps(res, indent=2))
    if getattr(args, "json", False):
        print(json.dumps(res, indent=2))
    return res


def write_csv(path: pathlib.Path, header: list[str], rows: list[list]) -> None:
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        for r in rows:
            w.writerow([f"{v:.6g}" if isinstance(v, float) else v for v in r])


def pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def play_actuation_label(effectiveness: bool = True) -> str:
    """``play: delay 3, tau_m 0.125 s, unit effectiveness`` for the shipped asset, read from it."""
    from warphop.asset import load_asset

    return "play: " + load_asset().actuation.describe_nominal(effectiveness)


def mass_g():
    """(total mass [kg], g [m/s^2]) from the shipped asset."""
    from warphop.asset import load_asset

    a = load_asset()
    return a.body_mass + a.leg_mass, a.g


def play_record(
    spec: str,
    target,
    init_pos=(0.0, 0.0, 1.0),
    duration: float = 15.0,
    seed: int = 0,
    show_progress: bool = False,
    label: str = "",
) -> dict:
    """Trajectory arrays (warphop.trajectory keys, plant power included) of one or more hoppers
    under the paper's play actuation. ``target``/``init_pos``: (3,) or (N, 3) [m]."""
    import numpy as np

    from warphop.rl.evaluate import play

    target = np.asarray(target, np.float32)
    init = np.asarray(init_pos, np.float32)
    n = max(target.reshape(-1, 3).shape[0], init.reshape(-1, 3).shape[0])
    target = np.broadcast_to(target.reshape(-1, 3), (n, 3)).copy()
    init = np.broadcast_to(init.reshape(-1, 3), (n, 3)).copy()
    arrays, _ = play(
        spec,
        seed=seed,
        duration=duration,
        num_envs=n,
        target=target,
        init_pos=init,
        progress=progress(show_progress, label or spec_label(spec)),
    )
    return arrays


def mean_sd(x) -> tuple[float, float]:
    import numpy as np

    x = np.asarray(x, np.float64)
    if len(x) == 0:
        return float("nan"), float("nan")
    return float(x.mean()), float(x.std(ddof=1)) if len(x) > 1 else 0.0
