"""Readers of a result file for the experiments' ``explain`` functions (not a result of its own).

Each paper-result script has ``explain(result, verdicts) -> list[str]``: the sentences REPORT.md
prints under that result, computed from the numbers of its ``<name>.json`` (``result``). Rows are
found by the start of their quantity (``prefix``). ``verdicts`` is the report's reading of its
verdict rules (``warphop.report.Verdicts``): ``verdicts.phrase(prefix)`` says in words how a row's
verdict reads with its tolerance ("agrees within 10 %"), ``verdicts.kind(row)`` names the rule's
kind ("rel", "abs", "upper", "equal", "calibrated").
"""

from __future__ import annotations

import json
import math

from _common import ROOT


def first(x):
    """The first value of a (value, SD) pair or list; a scalar as it is."""
    if isinstance(x, (list, tuple)):
        return x[0] if x else None
    return x


def row(res, prefix: str) -> dict | None:
    """The first comparison row whose quantity starts with ``prefix``."""
    for c in (res or {}).get("comparisons", []):
        if c["quantity"].startswith(prefix):
            return c
    return None


def ours(res, prefix: str, i: int = 0):
    """Our value of the row (element ``i`` of a list)."""
    c = row(res, prefix)
    if c is None:
        return None
    o = c["ours"]
    if isinstance(o, (list, tuple)):
        return o[i] if len(o) > i else None
    return o


def paper(res, prefix: str):
    """The paper's (first) value of the row."""
    c = row(res, prefix)
    return first(c["paper"]) if c else None


def ok(*xs) -> bool:
    """Every value is a finite number."""
    return all(isinstance(x, (int, float)) and math.isfinite(x) for x in xs)


def and_(xs) -> str:
    """``a``, ``a and b``, ``a, b and c``."""
    xs = list(xs)
    return " and ".join(xs) if len(xs) <= 2 else ", ".join(xs[:-1]) + " and " + xs[-1]


def less(x: float, what: str) -> str:
    """``x`` [%] as "12.3 % less <what>" (negative: more)."""
    return f"{abs(x):.1f} % {'less' if x >= 0 else 'more'} {what}"


def policy_of(res) -> str:
    """The PPO checkpoint the result ran (its config's first controller labelled PPO)."""
    ctl = (res or {}).get("config", {}).get("controllers", {})
    if isinstance(ctl, dict):
        for k, v in ctl.items():
            if k.startswith("PPO"):
                return v
    return "?"


def shipped_note(res) -> str:
    """What the shipped policy is, from its training record, when the result used it."""
    if "assets/policy/ppo_hopper.pt" not in policy_of(res):
        return ""
    p = ROOT / "assets" / "policy" / "ppo_hopper.training.json"
    try:
        rec = json.loads(p.read_text())
    except (OSError, json.JSONDecodeError):
        return ""
    sel = (rec.get("selected") or {}).get("checkpoint")
    teacher = (rec.get("behaviour_cloning") or {}).get("teacher")
    if sel == "model_0.pt" and teacher:
        return (
            f" The shipped checkpoint is the behaviour-cloned warm start of a {rec.get('preset')}-preset run "
            f"(its training record selected model_0 over the {rec.get('iterations')} PPO iterations' "
            f"checkpoints; teacher: {teacher})."
        )
    return f" The shipped checkpoint is {sel} of a {rec.get('iterations')}-iteration {rec.get('preset')}-preset run."


def iterations(res) -> str:
    """What the ablation runs actually trained: PPO iterations and transitions from their training records."""
    runs = (res.get("data") or {}).get("runs", [])
    its = sorted({x["training_record"].get("iterations") for x in runs if x.get("training_record")} - {None})
    tr = sorted({x["training_record"].get("transitions") for x in runs if x.get("training_record")} - {None})
    if not its:
        return "iterations unknown"
    return (
        f"{'/'.join(str(i) for i in its)} PPO iterations per run ({'/'.join(f'{t:,}' for t in tr)} "
        "transitions after the behaviour-cloning warm start)"
    )
