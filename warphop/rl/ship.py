"""``warphop ship``: make a training run's checkpoint a shipped policy.

A shipped policy is four files beside each other (``assets/policy/ppo_hopper.*`` is the one every
command and the viewer load by default):

* ``<name>.pt``: the checkpoint, byte for byte (it loads with ``weights_only=True``);
* ``<name>.onnx`` and ``<name>.json``: the actor as ONNX and its sidecar (``warphop export-onnx``);
* ``<name>.training.json``: how it was trained, from the run folder's ``training_record.json`` and
  ``config.json``: the command of every segment (a ``--resume`` adds one), the checkpoint's iteration,
  the transitions and the training wall time up to it, the checkpoint selection, the resolved configs,
  the per-iteration history up to it and, where the run started from another shipped policy
  (``init_actor``), that policy's own record, so the lineage back to the first warm start stays in
  the file even when the new policy replaces the old one.
"""

from __future__ import annotations

import json
import os
import pathlib
import platform
import shutil

from warphop.rl.checkpoint import CheckpointError, load_checkpoint
from warphop.rl.runner import record_segments

__all__ = ["ship", "training_summary"]


def _read_json(path: pathlib.Path, what: str) -> dict:
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise ValueError(f"{path}: no {what} (is this a `warphop train` run folder?)") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: {what} is not valid JSON ({exc})") from None
    if not isinstance(data, dict):
        raise ValueError(f"{path}: {what} must be a JSON object")
    return data


def _parent_record(init_actor: str, root: pathlib.Path) -> dict | None:
    """The training record shipped beside ``init_actor`` (``X.pt`` -> ``X.training.json``), if any."""
    if not init_actor:
        return None
    p = pathlib.Path(init_actor)
    for base in (p, root / p):
        side = base.with_suffix(".training.json")
        if side.is_file():
            try:
                rec = json.loads(side.read_text())
            except json.JSONDecodeError:
                return None
            rec.pop("history", None)  # the parent's learning curve stays in its own run record
            return rec
    return None


def training_summary(run_dir, checkpoint: str | None = None, machine: str | None = None, root=None) -> dict:
    """The ``<name>.training.json`` of ``run_dir``'s ``checkpoint`` (default: the selected one,
    else ``policy.pt``). ``machine`` describes where it trained (default: cores, architecture and
    torch threads of this machine). Raises ValueError naming the file for a run folder without a
    readable record or config, or a checkpoint that is not there."""
    run_dir = pathlib.Path(run_dir)
    root = pathlib.Path(root or os.getcwd())
    rec = _read_json(run_dir / "training_record.json", "training_record.json")
    cfg = _read_json(run_dir / "config.json", "config.json")
    name = checkpoint or (rec.get("selected") or {}).get("checkpoint") or "policy.pt"
    ck_path = run_dir / name
    if not ck_path.is_file():
        raise ValueError(f"{ck_path}: no such checkpoint in the run folder")
    try:
        ck = load_checkpoint(ck_path)
    except CheckpointError as exc:
        raise ValueError(str(exc)) from None
    it = int(ck["warphop"]["next_iteration"]) - 1
    train_cfg = cfg.get("train") or {}
    per_it = int(train_cfg.get("num_envs", 0)) * int(train_cfg.get("num_steps_per_env", 0))
    history = [r for r in rec.get("history") or [] if isinstance(r, dict) and r.get("iteration", 1e9) <= it]
    walls = [r["wall_s"] for r in history if r.get("wall_s") is not None]
    segments = record_segments(rec)
    wall_note = None
    if not walls and segments and len(segments) == 1 and segments[0].get("wall_s"):
        n = segments[0]["iterations"][1] - segments[0]["iterations"][0] + 1
        walls = [segments[0]["wall_s"] * (it + 1) / n]
        wall_note = "pro rata of the segment's wall time (its history has no per-iteration wall_s)"
    parent = _parent_record(train_cfg.get("init_actor", ""), root)
    # APG rows carry their cumulative transitions (a window is num_envs x horizon steps); PPO's
    # iterations are num_envs x num_steps_per_env each
    counted = [r["transitions"] for r in history if isinstance(r.get("transitions"), int)]
    transitions = counted[-1] if counted else (it + 1) * per_it
    out = {
        "preset": rec.get("preset"),
        "seed": rec.get("seed"),
        "variant": rec.get("variant"),
        "checkpoint": name,
        "checkpoint_iteration": it,
        "transitions_to_checkpoint": transitions,
        "wall_time_to_checkpoint_s": round(walls[-1], 1) if walls else None,
        "segments": segments,
        "torch_threads": rec.get("torch_threads"),
        "behaviour_cloning": rec.get("behaviour_cloning"),
        "init_actor": train_cfg.get("init_actor") or None,
        "selected": rec.get("selected"),
        "selection": rec.get("selection"),
        "machine": machine or f"{os.cpu_count()}-core {platform.machine()} CPU, {rec.get('torch_threads')} torch thread(s)",
        "config": cfg,
        "history": history,
    }
    if wall_note:
        out["wall_time_note"] = wall_note
    sel = run_dir / "selection.json"
    if sel.is_file():
        try:
            s = json.loads(sel.read_text())
            out["selection_protocol"] = {
                "heights": s.get("heights"),
                "duration_s": s.get("duration_s"),
                "by": s.get("by"),
                "apex_error_bound": s.get("apex_error_bound"),
            }
        except json.JSONDecodeError:
            pass
    if parent is not None:
        out["warm_start"] = parent
        pt, pw = parent.get("transitions_to_checkpoint"), parent.get("wall_time_to_checkpoint_s")
        if pt is not None:
            out["transitions_total"] = pt + out["transitions_to_checkpoint"]
        if pw is not None and out["wall_time_to_checkpoint_s"] is not None:
            out["wall_time_total_s"] = round(pw + out["wall_time_to_checkpoint_s"], 1)
    return out


def ship(run_dir, name: str = "ppo_hopper", out_dir="assets/policy", checkpoint: str | None = None, machine=None) -> dict:
    """Write ``out_dir/<name>.{pt,onnx,json,training.json}`` from ``run_dir``'s ``checkpoint``;
    returns the training summary. The summary is built (and the parent's record read) before
    anything is written, so a failure leaves the shipped files as they were."""
    from warphop.rl.export import export_onnx

    if not name or "/" in name or name.startswith("."):
        raise ValueError(f"--name: a file stem without folders, got {name!r}")
    summary = training_summary(run_dir, checkpoint, machine)
    src = pathlib.Path(run_dir) / summary["checkpoint"]
    out_dir = pathlib.Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    dst = out_dir / f"{name}.pt"
    tmp = dst.with_name(dst.name + ".tmp")
    shutil.copyfile(src, tmp)
    tmp.replace(dst)
    export_onnx(dst, out_dir / f"{name}.onnx")
    side = out_dir / f"{name}.training.json"
    tmp = side.with_name(side.name + ".tmp")
    tmp.write_text(json.dumps(summary, indent=1))
    tmp.replace(side)
    return summary
