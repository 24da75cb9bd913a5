"""The viewer's controller lineup: which hoppers ``warphop view`` shows when no ``--controllers``
are given, and the presets of the GUI's controller dropdowns.

Discovery looks at what is shipped (``assets/policy/``, ``assets/pid_tuned.json``) and which
controller modules are importable, so a newly shipped policy or gains file appears without code
changes. Nothing here imports viser.
"""

from __future__ import annotations

import glob
import importlib.util
import os
from importlib import resources

__all__ = ["default_lineup", "controller_presets"]


def _asset_dir() -> str:
    return str(resources.files("warphop.assets"))


def _display_path(path: str) -> str:
    """``path`` relative to the working directory when it lies below it (shorter specs in the GUI)."""
    rel = os.path.relpath(path)
    return path if rel.startswith("..") else rel


def _shipped_policy() -> str | None:
    """The shipped PPO policy (``assets/policy/*.pt`` first, then ``.onnx``), as a controller spec."""
    root = _asset_dir()
    # the names warphop.rl.policy ships first, then anything else that looks like a policy
    for pattern in ("policy/ppo_hopper.pt", "policy/ppo_hopper.onnx", "policy/*.pt", "policy/*.onnx", "*ppo*.pt", "*ppo*.onnx"):
        for path in sorted(glob.glob(os.path.join(root, pattern))):
            if "estimator" in os.path.basename(path):  # assets/power_estimator.pt is not a policy
                continue
            return ("onnx:" if path.endswith(".onnx") else "ppo:") + _display_path(path)
    return None


def _factory_available(prefix: str) -> bool:
    from warphop.controllers import CONTROLLER_FACTORIES

    entry = CONTROLLER_FACTORIES.get(prefix)
    if not entry:
        return False
    try:
        return importlib.util.find_spec(entry.partition(":")[0]) is not None
    except (ImportError, ValueError):
        return False


def default_lineup() -> tuple[list[str], list[str]]:
    """The default hoppers: PPO (shipped policy), APG (``assets/policy/apg_hopper.pt``, trained by
    ``warphop train --algo apg``), hand-tuned PID, gradient-tuned PID.

    Each one is included only when its pieces exist (the policy files, the PID module, the tuned
    gains ``assets/pid_tuned.json``), so the viewer picks them up as they are shipped without code
    changes. Returns (specs, notes): ``notes`` say what is missing; with nothing available the
    lineup is the scripted hopper.
    """
    specs, notes = [], []
    policy = _shipped_policy()
    if policy and _factory_available(policy.partition(":")[0]):
        specs.append(policy)
    else:
        notes.append("PPO: " + ("no policy shipped in assets/policy/" if not policy else "its loader is not installed"))
    apg = os.path.join(_asset_dir(), "policy", "apg_hopper.pt")
    if os.path.isfile(apg) and _factory_available("ppo"):
        specs.append("ppo:" + _display_path(apg))
    if _factory_available("pid"):
        specs.append("pid")
        tuned = os.path.join(_asset_dir(), "pid_tuned.json")
        if os.path.isfile(tuned):
            specs.append("pid:" + _display_path(tuned))
        else:
            notes.append("gradient-tuned PID: no assets/pid_tuned.json yet")
    else:
        notes.append("PID: warphop.pid is not installed")
    if not specs:
        specs = ["scripted:1.3"]
        notes.append("showing the scripted hopper instead")
    return specs, notes


def controller_presets(lineup: list[str]) -> list[str]:
    """Dropdown choices: the lineup, whatever else is available, and the always-present ones."""
    out = list(dict.fromkeys(lineup))
    policy = _shipped_policy()
    for s in ([policy] if policy else []) + (["pid"] if _factory_available("pid") else []):
        if s not in out:
            out.append(s)
    for s in ("scripted:1.3", "zero", "off"):
        if s not in out:
            out.append(s)
    return out
