"""``warphop report``: run every paper-result script in experiments/ (or read their outputs) and write
REPORT.md, every paper number beside ours with the command that produced it.

    warphop report                      # run every experiment at full scale, then write REPORT.md
    warphop report --from-existing      # only read the results already in --results-dir
    warphop report --only fig2_power_cycles,fig4_apex_tracking --policy runs/x/policy.pt
    warphop report --test --results-dir out/report_test --out out/report_test/REPORT.md   # tiny, seconds

Each experiment writes ``<results-dir>/<name>/<name>.json`` with a ``comparisons`` list (quantity,
paper, ours, unit, note), its command and its mode (experiments/_common.py); this module turns
those into tables and judges each row by its rule in :data:`RULES` (a tolerance with its basis, or
"calibrated" for a row whose simulated value is fixed by a calibration target taken from the
paper), and adds, per result, the sentences its script's ``explain(result, verdicts)`` computes
from the same numbers (:class:`Verdicts` phrases the rows' verdicts for them). The deployment experiment
(docs/figures/deployment) and the plant's calibration (docs/figures/power) are read from their
committed outputs. The report names the commit it was generated at (tests/test_report.py checks
that no later commit changed assets/policy/ or experiments/).
"""

from __future__ import annotations

import dataclasses
import datetime
import importlib.util
import json
import logging
import math
import os
import pathlib
import subprocess
import sys
import time

__all__ = [
    "EXPERIMENTS",
    "RULES",
    "Rule",
    "add_subcommands",
    "find_root",
    "rule_for",
    "run_experiments",
    "write_report",
    "verdict",
]

logger = logging.getLogger(__name__)


def find_root() -> pathlib.Path:
    """The checkout holding experiments/: the package's parent (editable install) or the working directory."""
    here = pathlib.Path(__file__).resolve().parents[1]
    for cand in (here, pathlib.Path.cwd()):
        if (cand / "experiments").is_dir():
            return cand
    return pathlib.Path.cwd()


# (name = script = result folder, paper reference, title, figures, sweep?); a name's number is one
# below the paper's figure number (docs/paper_map.md)
EXPERIMENTS = [
    (
        "fig2_power_cycles",
        "Fig. 3",
        "Electrical power and thrust over consecutive 1.2 m cycles",
        ["fig2_power_cycles.png"],
        False,
    ),
    (
        "fig3_descent_velocity",
        "Fig. 4",
        "Descent velocity from apex to maximum compression",
        ["fig3_descent_velocity.png"],
        False,
    ),
    ("fig4_apex_tracking", "Fig. 5", "Commanded apex-height tracking", ["fig4_apex_tracking.png"], False),
    ("fig5_landing", "Figs. 6, 7", "Target-centred landing accuracy", ["fig5_landing.png", "fig6_landing_error.png"], False),
    ("fig7_endurance", "Fig. 8", "Endurance from full battery to physical failure", ["fig7_endurance.png"], False),
    (
        "fig8_reward_ablation",
        "Fig. 9",
        "Reward-module ablation (Full, No Energy, No Efficiency), seeds 42-46",
        ["fig8_reward_ablation.png"],
        True,
    ),
    ("table4_power_proxy", "Table IV", "Estimator-level ablation: Power Proxy, seeds 42-46", ["table4_power_proxy.png"], True),
    (
        "fig9_estimator",
        "Fig. 10",
        "Power-estimator validation",
        ["fig9a_hopping.png", "fig9b_threshold.png", "fig9c_heldout.png"],
        False,
    ),
    ("headline_compare", "(warphop)", "PPO vs hand-tuned, gradient-tuned and burst-shaped PID", ["compare.png"], False),
]
NAMES = [e[0] for e in EXPERIMENTS]


def _first(x):
    if isinstance(x, (list, tuple)):
        return x[0] if x else None
    return x


def verdict(paper, ours, tol: float | None = None, bound: str | None = None, rel: float = 0.10, calibrated: bool = False) -> str:
    """Verdict of one comparison row from the (first) values.

    ``calibrated``: "calibrated" whatever the values (the simulated value restates a calibration
    target, so it is no prediction). Otherwise: the relative difference (<= ``rel``: agrees,
    <= 3 ``rel``: close, else differs); with ``tol`` the absolute difference (<= tol, <= 3 tol); with
    ``bound="upper"`` ours against the paper's bound (<= bound, <= 1.3 bound); strings must be equal."""
    p, o = _first(paper), _first(ours)
    if p is None:
        return "(no paper number)"
    if calibrated:
        return "calibrated"
    if o is None:
        return "missing"
    if isinstance(p, str) or isinstance(o, str):
        return "agrees" if str(p) == str(o) else "differs"
    try:
        p, o = float(p), float(o)
    except (TypeError, ValueError):
        return "?"
    if not math.isfinite(o):
        return "missing"
    if bound == "upper":
        return "agrees" if o <= p else "close" if o <= 1.3 * p else "differs"
    if tol is not None:
        d = abs(o - p)
        return "agrees" if d <= tol else "close" if d <= 3 * tol else "differs"
    r = abs(o - p) / max(abs(p), 1e-9)
    return "agrees" if r <= rel else "close" if r <= 3 * rel else "differs"


@dataclasses.dataclass(frozen=True)
class Rule:
    """How one comparison row is judged: ``kind`` "rel" (relative tolerance ``tol``), "abs" (absolute
    ``tol`` in the row's unit), "upper" (the paper's number is a bound), "equal" (counts such as
    "5/5") or "calibrated" (the simulated value is fixed by a calibration target); ``basis`` says
    why that tolerance, or which calibration fixes the value."""

    kind: str
    tol: float | None = None
    basis: str = ""

    def judge(self, paper, ours) -> str:
        if self.kind == "calibrated":
            return verdict(paper, ours, calibrated=True)
        if self.kind == "abs":
            return verdict(paper, ours, tol=self.tol)
        if self.kind == "upper":
            return verdict(paper, ours, bound="upper")
        if self.kind == "rel":
            return verdict(paper, ours, rel=self.tol)
        return verdict(paper, ours)  # equal: strings compare exactly

    def text(self, unit: str = "") -> str:
        """The tolerance as the tables show it."""
        if self.kind == "calibrated":
            return "calibrated"
        if self.kind == "abs":
            return f"{self.tol:g} {unit}".strip()
        if self.kind == "rel":
            return f"{100 * self.tol:g} %"
        if self.kind == "upper":
            return "<= paper"
        return "equal"


_REL = Rule(
    "rel",
    0.10,
    "default: no finer scale for this quantity (the paper gives single values or a "
    "cycle-to-cycle SD; agrees within 10 %, close within 30 %)",
)
_APEX = Rule(
    "abs",
    0.025,
    "0.025 m: the SD of the paper's apexes at one commanded height (0.021-0.028 m, "
    "Fig. 5); a smaller difference lies inside the scatter of a single apex",
)
PAPER_PID_HOP_W = 16.26  # the paper's PID cycle power at 1.2 m (Fig. 3), which sized the battery
_CAP = (
    "the battery capacity, 3.1 Wh, is the paper's PID-hop cycle power times its endurance "
    "(16.26 W x 11.49 min = 3.11 Wh, Fig. 3 and Fig. 8)"
)
_HOVER = (
    "the plant is calibrated to draw 50 W at hover (u = 0.669) and, with the 3.1 Wh battery, to drain "
    "in a few minutes of PID hover (paper 3.58 min; docs/power.md)"
)

# (experiment, quantity prefix, rule): the first rule whose prefix starts the row's quantity applies.
# Every row of the shipped results is covered (tests/test_report.py); a row no rule names falls back
# to the tolerance its experiment wrote (``tol``/``bound``), else to the 10 % default.
RULES: list[tuple[str, str, Rule]] = [
    ("fig2_power_cycles", "", _REL),
    (
        "fig3_descent_velocity",
        "PPO touchdown v_z",
        Rule(
            "abs",
            0.3,
            "0.3 m/s: g x 30 ms, the change of v_z over "
            "three 10 ms samples at touchdown, where the simulation (COM velocity at the first contact substep) and "
            "the paper (Vicon-differentiated velocity near contact) read it differently",
        ),
    ),
    ("fig3_descent_velocity", "PID touchdown v_z", Rule("abs", 0.3, "as PPO touchdown v_z")),
    ("fig3_descent_velocity", "touchdown kinetic-energy ratio", _REL),
    ("fig4_apex_tracking", "PPO apex at ", _APEX),
    (
        "fig4_apex_tracking",
        "PPO max |mean apex error|",
        Rule(
            "upper",
            None,
            "the paper's number is a bound " "(every height within 0.055 m): agrees at or below it, close up to 1.3 times it",
        ),
    ),
    (
        "fig5_landing",
        "PID median landing error",
        Rule(
            "abs",
            0.03,
            "a choice: 0.03 m; the paper's medians "
            "(Fig. 7) span 0.05-0.25 m over heights and controllers and come without an uncertainty",
        ),
    ),
    ("fig5_landing", "PPO median landing error", Rule("abs", 0.03, "as PID median landing error")),
    (
        "fig5_landing",
        "PID largest landing error",
        Rule("abs", 0.1, "a choice: the paper's 'errors up to 0.40 m' " "is a rounded phrase"),
    ),
    (
        "fig7_endurance",
        "pid-hop endurance",
        Rule(
            "calibrated",
            None,
            _CAP + ": with the paper's PID power the "
            "simulated endurance would equal the paper's by construction, so the row restates Fig. 3's PID power",
        ),
    ),
    ("fig7_endurance", "pid-hover endurance", Rule("calibrated", None, _HOVER)),
    ("fig7_endurance", "ppo-hop endurance", _REL),
    (
        "fig7_endurance",
        "ppo-hop end voltage",
        Rule("abs", 0.15, "a choice: 0.15 V; the paper's end voltages " "come from single hardware runs ended by a fall"),
    ),
    ("fig7_endurance", "ppo-hop-adapt endurance", _REL),
    ("fig7_endurance", "ppo-hop-adapt end voltage", Rule("abs", 0.15, "as ppo-hop end voltage")),
    ("fig7_endurance", "pid-hop end voltage", Rule("abs", 0.15, "as ppo-hop end voltage")),
    ("fig7_endurance", "pid-hover end voltage", Rule("abs", 0.15, "as ppo-hop end voltage")),
    ("fig7_endurance", "endurance ratio", _REL),
    ("fig8_reward_ablation", "Full median", _REL),
    ("fig8_reward_ablation", "No Energy median", _REL),
    (
        "fig8_reward_ablation",
        "No Efficiency median",
        Rule(
            "abs",
            0.01,
            "0.01 m: the paper's 0.00356 m is a "
            "hover, where a relative tolerance means nothing; 0.01 m still separates a hover from a hop",
        ),
    ),
    ("table4_power_proxy", "Full: sustained", Rule("equal", None, "counts of seeds: agree only when equal")),
    ("table4_power_proxy", "Power Proxy: sustained", Rule("equal", None, "counts of seeds: agree only when equal")),
    ("table4_power_proxy", "Full: mean seed-level median apex", _APEX),
    ("table4_power_proxy", "Power Proxy: mean seed-level median apex", _APEX),
    ("table4_power_proxy", "Full: estimated energy", _REL),
    ("table4_power_proxy", "Power Proxy: estimated energy", _REL),
    ("fig9_estimator", "", _REL),
    ("headline_compare", "", _REL),
]


def rule_for(experiment: str, c: dict) -> Rule | None:
    """The rule of :data:`RULES` that judges comparison ``c`` of ``experiment`` (None: none names it)."""
    for name, prefix, rule in RULES:
        if name == experiment and c["quantity"].startswith(prefix):
            return rule
    return None


def _rule(experiment: str, c: dict) -> Rule:
    """:func:`rule_for`, else the tolerance the experiment wrote into the row, else the default."""
    r = rule_for(experiment, c)
    if r is not None:
        return r
    if c.get("bound") == "upper":
        return Rule("upper", None, "the experiment's bound")
    if c.get("tol") is not None:
        return Rule("abs", float(c["tol"]), "the experiment's tolerance")
    return _REL


def _cell(s) -> str:
    """Table-cell text: a literal | would end the cell."""
    return str(s).replace("|", "\\|")


def _verdict(experiment: str, c: dict) -> str:
    return _rule(experiment, c).judge(c["paper"], c["ours"])


def _fmt(x, unit: str = "") -> str:
    if x is None:
        return "-"
    if isinstance(x, (list, tuple)):
        if len(x) == 2 and all(isinstance(v, (int, float)) or v is None for v in x) and unit not in ("- / W / m",):
            a, b = x
            return f"{_fmt(a)} ({_fmt(b)})"
        return " / ".join(_fmt(v) for v in x)
    if isinstance(x, bool):
        return str(x)
    if isinstance(x, int):
        return str(x)
    if isinstance(x, float):
        if not math.isfinite(x):
            return "nan"
        a = abs(x)
        return f"{x:.3g}" if a < 0.01 else f"{x:.3f}" if a < 10 else f"{x:.2f}" if a < 1000 else f"{x:.0f}"
    return str(x)


def run_experiments(
    names,
    root: pathlib.Path,
    results_dir: pathlib.Path,
    test: bool,
    policy: str | None,
    address: str | None,
    runs_dir: str | None,
    extra: dict | None = None,
    progress: bool = True,
) -> dict:
    """Run each experiment script as its own process (the command in the report is the one that ran);
    returns {name: (returncode, wall seconds)}."""
    status = {}
    for name in names:
        sweep = dict((e[0], e[4]) for e in EXPERIMENTS)[name]
        cmd = [sys.executable, str(root / "experiments" / f"{name}.py"), "--out-dir", str(results_dir / name)]
        if test:
            cmd.append("--test")
        if policy:
            cmd += ["--policy", policy]
        if not progress:
            cmd.append("--no-progress")
        if sweep:
            if address:
                cmd += ["--address", address]
            if runs_dir:
                cmd += ["--runs-dir", runs_dir]
        cmd += (extra or {}).get(name, [])
        logger.info(f"report: {name} ...")
        t0 = time.perf_counter()
        rc = subprocess.call(cmd, cwd=str(root))
        status[name] = (rc, time.perf_counter() - t0)
        logger.info(f"report: {name} exit {rc} ({status[name][1]:.0f} s)")
    return status


def _load(results_dir: pathlib.Path, name: str):
    p = results_dir / name / f"{name}.json"
    if not p.is_file():
        return None
    try:
        return json.loads(p.read_text())
    except json.JSONDecodeError:
        return None


def _row(res: dict, prefix: str):
    for c in res.get("comparisons", []):
        if c["quantity"].startswith(prefix):
            return c
    return None


class Verdicts:
    """The verdict rules as an experiment's ``explain(result, verdicts)`` reads them, for one result
    (experiments/_explain.py)."""

    def __init__(self, result: dict):
        self.result = result or {}

    def kind(self, c: dict) -> str:
        """The kind of the rule that judges comparison row ``c`` ("rel", "abs", "upper", "equal", "calibrated")."""
        return _rule(self.result.get("experiment", ""), c).kind

    def phrase(self, prefix: str) -> str:
        """How the verdict of the first row whose quantity starts with ``prefix`` reads in a
        sentence, with its tolerance: "agrees within 10 %"."""
        r = self.result
        c = _row(r, prefix) if r else None
        if c is None:
            return "has no row"
        rule = _rule(r.get("experiment", ""), c)
        v, tol = rule.judge(c["paper"], c["ours"]), rule.text(c.get("unit", ""))
        if v == "calibrated":
            return "is calibrated (no prediction)"
        if rule.kind == "upper":
            return {
                "agrees": "is within the paper's bound",
                "close": "exceeds the paper's bound by at most 30 %",
                "differs": "exceeds the paper's bound by more than 30 %",
            }.get(v, v)
        if rule.kind == "equal":
            return {"agrees": "equals the paper's", "differs": "differs from the paper's"}.get(v, v)
        return {
            "agrees": f"agrees within {tol}",
            "close": f"is close (outside {tol}, within three times it)",
            "differs": f"differs (by more than three times {tol})",
        }.get(v, v)


def explain(root: pathlib.Path, name: str, result: dict) -> list[str]:
    """The sentences under a result in REPORT.md: ``explain(result, verdicts)`` of its script,
    experiments/<name>.py, which computes them from the result's numbers."""
    folder = str(root / "experiments")
    added = folder not in sys.path
    if added:  # the scripts import their shared helpers (_common, _explain) by name, as when run
        sys.path.insert(0, folder)
    try:
        spec = importlib.util.spec_from_file_location(f"_experiment_{name}", root / "experiments" / f"{name}.py")
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
    finally:
        if added:
            sys.path.remove(folder)
    return mod.explain(result, Verdicts(result))


def _deployment_section(root: pathlib.Path, rel) -> list[str]:
    p = root / "docs" / "figures" / "deployment" / "estimated_vs_truth.json"
    if not p.is_file():
        return []
    d = json.loads(p.read_text())
    lines = [
        "## Deployment in simulation (paper §II-M): controllers on truth vs on estimated state",
        "",
        "Command: `python experiments/estimated_vs_truth.py --controller scripted,pid,onnx --estimators auto,eskf "
        f"--out-dir docs/figures/deployment` (docs/deployment.md, §7; its committed output `{rel(p)}`). "
        f"Protocol: {json.dumps(d.get('protocol', {}))}.",
        "",
        "| controller | state | estimator | sustained | apex mean [m] | apex error [m] | power [W] | "
        "position RMS [mm] | attitude RMS [deg] | safety trips |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in d.get("rows", []):
        pos = r.get("pos_rms_m")
        lines.append(
            f"| {r['controller']} | {r['state']} | {r.get('estimator') or '-'} | {_fmt(r['sustained_fraction'])} | "
            f"{_fmt(r.get('apex_mean_m'))} | {_fmt(r.get('apex_error_mean_m'))} | {_fmt(r.get('power_mean_W'))} | "
            f"{_fmt(None if pos is None else 1e3 * pos)} | {_fmt(r.get('att_rms_deg'))} | "
            f"{r.get('safety_trips', '-')} |"
        )
    lines.append("")
    for k, v in d.get("skipped", {}).items():
        lines.append(f"* Skipped {k}: {v}")
    lines += [f"* {x}" for x in explain(root, "estimated_vs_truth", d)]
    lines += [
        "* The paper gives no numbers for this (it describes the deployment stack), so these rows have no " "verdict.",
        "",
        f"![]({rel(p.with_suffix('.png'))})",
        "",
    ]
    return lines


def _calibration_lines(root: pathlib.Path) -> list[str]:
    p = root / "docs" / "figures" / "power" / "calibration.json"
    if not p.is_file():
        return []
    c = json.loads(p.read_text())
    e = c.get("endurance", {})
    h = c.get("hover_u0.669", {})
    return [
        f"Plant calibration (docs/figures/power/calibration.json, `warphop power calibrate`): hover at u = 0.669 "
        f"draws {_fmt(h.get('power_w'))} W; the plant alone reaches the 3.0 V reference after "
        f"{_fmt(e.get('thrust_holding_min'))} min of thrust-holding hover ({_fmt(e.get('fixed_u_min'))} min at fixed "
        "duty); paper PID hover 3.58 min.",
        "",
    ]


def _git_state(root: pathlib.Path, inputs) -> tuple[str, list[str]]:
    """(full commit hash of HEAD, or "?" outside a git checkout; those of ``inputs``, paths relative to
    ``root`` that the report read or ran, with uncommitted changes)."""
    try:
        sha = (
            subprocess.run(["git", "rev-parse", "HEAD"], cwd=str(root), capture_output=True, text=True, timeout=10).stdout.strip()
            or "?"
        )
        st = (
            subprocess.run(
                ["git", "status", "--porcelain", "--", *inputs], cwd=str(root), capture_output=True, text=True, timeout=30
            ).stdout
            if sha != "?"
            else ""
        )
    except Exception:  # no git
        return "?", []
    return sha, sorted({ln[3:].strip() for ln in st.splitlines() if ln.strip()})


def _inputs(root: pathlib.Path, results_dir: pathlib.Path, names, ran: bool) -> list[str]:
    """What the report reads, relative to ``root``: the experiment scripts always (their ``explain``
    writes each result's sentences, and they ran when ``ran``), the results and the shipped policy."""
    paths = ["warphop/report.py", "assets/policy", "docs/figures/deployment", "docs/figures/power", "experiments"]
    for n in names:
        try:
            paths.append(str((pathlib.Path(results_dir) / n).resolve().relative_to(root.resolve())))
        except ValueError:  # results outside the checkout
            pass
    return paths


def _rules_section(loaded: dict) -> list[str]:
    """Every rule that judged a row of the report, with the rows it judged and its basis."""
    meta = {e[0]: e[1] for e in EXPERIMENTS}
    groups: dict = {}
    for n, r in loaded.items():
        for c in (r or {}).get("comparisons", []):
            if c["paper"] is None:
                continue
            rule = _rule(n, c)
            key = (meta[n], rule.text(c["unit"]), rule.basis)
            groups.setdefault(key, []).append(c["quantity"])
    if not groups:
        return []
    L = [
        "## Verdict rules",
        "",
        "Tolerances are those of `warphop/report.py` (`RULES`), one per row.",
        "",
        "| result | rows | tolerance | basis |",
        "| --- | --- | --- | --- |",
    ]
    per_ref: dict = {}
    for ref, _, _ in groups:
        per_ref[ref] = per_ref.get(ref, 0) + 1
    for (ref, tol, basis), qs in groups.items():
        rows = "every row" if per_ref[ref] == 1 else "; ".join(qs)
        L.append(f"| {ref} | {_cell(rows)} | {_cell(tol)} | {_cell(basis)} |")
    return L + [""]


def write_report(
    results_dir: pathlib.Path,
    out_path: pathlib.Path,
    root: pathlib.Path,
    names=None,
    status: dict | None = None,
    command: str = "warphop report",
) -> dict:
    """Write REPORT.md from the results in ``results_dir``; returns {name: result or None}."""
    out_path = pathlib.Path(out_path)
    base = out_path.resolve().parent

    def rel(p):
        try:
            return os.path.relpath(pathlib.Path(p).resolve(), base)
        except ValueError:
            return str(p)

    names = names or NAMES
    loaded = {n: _load(results_dir, n) for n in names}
    sha, dirty = _git_state(root, _inputs(root, results_dir, names, status is not None))
    modes = sorted({r["mode"] for r in loaded.values() if r})
    L = [
        "# warphop: the paper's results reproduced in simulation",
        "",
        f"Generated by `{command}` on {datetime.date.today().isoformat()} at commit {sha}"
        + (f" with uncommitted changes in {', '.join(dirty)}" if dirty else "")
        + f"; results from `{rel(results_dir)}` (mode: {', '.join(modes) or 'none'}).",
        "",
        "Everything here is simulation: the paper's hardware (INA260, Vicon, the real battery) is replaced by the "
        "simulator, the electrical plant model (docs/power.md) and the deployment models (docs/deployment.md). "
        "Each section gives the paper's number, ours, the command that produced ours, the row's tolerance and "
        "verdict, and sentences computed from the same numbers. A row agrees when the difference is within its "
        "tolerance and is close within three times it (a bound: at or below it, close up to 1.3 times it). A row "
        'reads "calibrated" when the simulated value is fixed by a calibration target taken from the paper: it '
        'restates the calibration and is no prediction. "Verdict rules" below gives each tolerance\'s basis.',
        "",
        "## Summary",
        "",
        "| result | quantity | paper | ours | tolerance | verdict |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    meta = {e[0]: e for e in EXPERIMENTS}
    for n in names:
        r = loaded[n]
        ref = meta[n][1]
        if r is None:
            L.append(f"| {ref} | (not run) | | | | missing |")
            continue
        for c in r["comparisons"]:
            if c["paper"] is None:
                continue
            rule = _rule(n, c)
            L.append(
                f"| {ref} | {_cell(c['quantity'])} | {_fmt(c['paper'], c['unit'])} {c['unit']} | "
                f"{_fmt(c['ours'], c['unit'])} {c['unit']} | {_cell(rule.text(c['unit']))} | "
                f"{rule.judge(c['paper'], c['ours'])} |"
            )
    L.append("")
    L += _rules_section(loaded)
    for n in names:
        _, ref, title, figs, sweep = meta[n]
        r = loaded[n]
        L += [f"## {ref}: {title}", ""]
        if r is None:
            st = (status or {}).get(n)
            L += [
                f"Not available{f' (exit {st[0]})' if st else ''}: run `python experiments/{n}.py` " "(see docs/experiments.md).",
                "",
            ]
            continue
        wall = (status or {}).get(n)
        L += [f"Command: `{r['command']}`" + (f" ({wall[1]:.0f} s wall)" if wall else "") + f"; mode **{r['mode']}**.", ""]
        L += ["| quantity | paper | ours | unit | tolerance | verdict | note |", "| --- | --- | --- | --- | --- | --- | --- |"]
        for c in r["comparisons"]:
            tol = _rule(n, c).text(c["unit"]) if c["paper"] is not None else "-"
            L.append(
                f"| {_cell(c['quantity'])} | {_fmt(c['paper'], c['unit'])} | {_fmt(c['ours'], c['unit'])} | "
                f"{c['unit']} | {_cell(tol)} | {_verdict(n, c)} | {_cell(c.get('note') or '')} |"
            )
        L.append("")
        for line in explain(root, n, r):
            L.append(f"* {line}")
        for note in r.get("notes", []):
            L.append(f"* Note: {note}")
        if n == "fig7_endurance":
            L.append("")
            L += _calibration_lines(root)
        L.append("")
        for f in figs:
            p = results_dir / n / f
            if p.is_file():
                L.append(f"![{f}]({rel(p)})")
        L.append("")
    L += _deployment_section(root, rel)
    L += [
        "## How to reproduce",
        "",
        "```bash",
        "warphop report                      # every experiment at full scale (the ablations train 15-20 "
        "policies: hours on 2 CPU cores)",
        "warphop report --from-existing      # rewrite this file from the results",
        "python experiments/<name>.py --test   # any one experiment in seconds",
        "```",
        "",
        "Scripts, options, scale and the Ray sweeps: docs/experiments.md.",
        "",
    ]
    out_path.parent.mkdir(parents=True, exist_ok=True)
    out_path.write_text("\n".join(L))
    return loaded


def cmd_report(args) -> int:
    root = find_root()
    if not (root / "experiments").is_dir():
        raise ValueError(f"no experiments/ folder under {root} (run from the warphop checkout)")
    results = pathlib.Path(args.results_dir) if args.results_dir else root / "docs" / "figures" / "experiments"
    out = pathlib.Path(args.out) if args.out else root / "REPORT.md"
    names = [n.strip() for n in args.only.split(",")] if args.only else list(NAMES)
    bad = [n for n in names if n not in NAMES]
    if bad:
        raise ValueError(f"--only: unknown experiment(s) {bad}; choose from {NAMES}")
    status = None
    if not args.from_existing:
        status = run_experiments(
            names, root, results, args.test, args.policy, args.address, args.runs_dir, progress=args.progress
        )
    cmdline = "warphop report " + " ".join(a for a in getattr(args, "argv", [])[1:])
    loaded = write_report(results, out, root, names if args.only else None, status, cmdline.strip())
    missing = [n for n, r in loaded.items() if r is None]
    print(f"wrote {out} ({len(loaded) - len(missing)} results" + (f"; missing: {', '.join(missing)}" if missing else "") + ")")
    failed = [n for n, (rc, _) in (status or {}).items() if rc != 0]
    return 1 if failed else 0


def add_subcommands(sub) -> None:
    p = sub.add_parser(
        "report",
        help="run the paper-result experiments (or read their outputs) and write REPORT.md",
        description="Run every paper-result script in experiments/ (or read their outputs) and "
        "write REPORT.md: every paper number beside ours, with the command that produced it "
        "(docs/experiments.md).",
    )
    p.add_argument("--from-existing", action="store_true", help="do not run anything; read the results in --results-dir")
    p.add_argument("--test", action="store_true", help="run every experiment in its tiny --test mode")
    p.add_argument("--results-dir", default=None, help="experiment outputs (default docs/figures/experiments)")
    p.add_argument("--out", default=None, help="the report (default REPORT.md at the checkout's top)")
    p.add_argument("--only", default=None, help=f"comma-separated subset of: {','.join(NAMES)}")
    p.add_argument("--policy", default=None, help="PPO checkpoint for every experiment (default: the shipped policy)")
    p.add_argument("--address", default=None, help="Ray cluster address for the ablation sweeps")
    p.add_argument("--runs-dir", default=None, help="training runs of the ablations (default out/experiments/ablation_runs)")
    p.add_argument("--no-progress", dest="progress", action="store_false")
    p.set_defaults(func=cmd_report)
