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
paper), and adds, per result, sentences computed from the same numbers. The deployment experiment
(docs/figures/deployment) and the plant's calibration (docs/figures/power) are read from their
committed outputs. The report names the commit it was generated at (tests/test_report.py checks
that no later commit changed assets/policy/ or experiments/).
"""

from __future__ import annotations

import dataclasses
import datetime
import json
import math
import os
import pathlib
import subprocess
import sys
import time

__all__ = ["EXPERIMENTS", "RULES", "Rule", "add_subcommands", "find_root", "rule_for", "run_experiments",
           "write_report", "verdict"]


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
    ("fig2_power_cycles", "Fig. 3", "Electrical power and thrust over consecutive 1.2 m cycles",
     ["fig2_power_cycles.png"], False),
    ("fig3_descent_velocity", "Fig. 4", "Descent velocity from apex to maximum compression",
     ["fig3_descent_velocity.png"], False),
    ("fig4_apex_tracking", "Fig. 5", "Commanded apex-height tracking", ["fig4_apex_tracking.png"], False),
    ("fig5_landing", "Figs. 6, 7", "Target-centred landing accuracy", ["fig5_landing.png", "fig6_landing_error.png"],
     False),
    ("fig7_endurance", "Fig. 8", "Endurance from full battery to physical failure", ["fig7_endurance.png"], False),
    ("fig8_reward_ablation", "Fig. 9", "Reward-module ablation (Full, No Energy, No Efficiency), seeds 42-46",
     ["fig8_reward_ablation.png"], True),
    ("table4_power_proxy", "Table IV", "Estimator-level ablation: Power Proxy, seeds 42-46",
     ["table4_power_proxy.png"], True),
    ("fig9_estimator", "Fig. 10", "Power-estimator validation", ["fig9a_hopping.png", "fig9b_threshold.png",
                                                                 "fig9c_heldout.png"], False),
    ("headline_compare", "(warphop)", "PPO vs hand-tuned vs gradient-tuned PID", ["compare.png"], False),
]
NAMES = [e[0] for e in EXPERIMENTS]


def _first(x):
    if isinstance(x, (list, tuple)):
        return x[0] if x else None
    return x


def verdict(paper, ours, tol: float | None = None, bound: str | None = None, rel: float = 0.10,
            calibrated: bool = False) -> str:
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


_REL = Rule("rel", 0.10, "default: no finer scale for this quantity (the paper gives single values or a "
                         "cycle-to-cycle SD; agrees within 10 %, close within 30 %)")
_APEX = Rule("abs", 0.025, "0.025 m: the SD of the paper's apexes at one commanded height (0.021-0.028 m, "
                           "Fig. 5); a smaller difference lies inside the scatter of a single apex")
_CAP = ("the battery capacity, 3.1 Wh, is the paper's PID-hop cycle power times its endurance "
        "(16.26 W x 11.49 min = 3.11 Wh, Fig. 3 and Fig. 8)")
_HOVER = ("the plant is calibrated to draw 50 W at hover (u = 0.669) and, with the 3.1 Wh battery, to drain "
          "in a few minutes of PID hover (paper 3.58 min; docs/power.md)")

# (experiment, quantity prefix, rule): the first rule whose prefix starts the row's quantity applies.
# Every row of the shipped results is covered (tests/test_report.py); a row no rule names falls back
# to the tolerance its experiment wrote (``tol``/``bound``), else to the 10 % default.
RULES: list[tuple[str, str, Rule]] = [
    ("fig2_power_cycles", "", _REL),
    ("fig3_descent_velocity", "PPO touchdown v_z", Rule("abs", 0.3, "0.3 m/s: g x 30 ms, the change of v_z over "
     "three 10 ms samples at touchdown, where the simulation (COM velocity at the first contact substep) and "
     "the paper (Vicon-differentiated velocity near contact) read it differently")),
    ("fig3_descent_velocity", "PID touchdown v_z", Rule("abs", 0.3, "as PPO touchdown v_z")),
    ("fig3_descent_velocity", "touchdown kinetic-energy ratio", _REL),
    ("fig4_apex_tracking", "PPO apex at ", _APEX),
    ("fig4_apex_tracking", "PPO max |mean apex error|", Rule("upper", None, "the paper's number is a bound "
     "(every height within 0.055 m): agrees at or below it, close up to 1.3 times it")),
    ("fig5_landing", "PID median landing error", Rule("abs", 0.03, "a choice: 0.03 m; the paper's medians "
     "(Fig. 7) span 0.05-0.25 m over heights and controllers and come without an uncertainty")),
    ("fig5_landing", "PPO median landing error", Rule("abs", 0.03, "as PID median landing error")),
    ("fig5_landing", "PID largest landing error", Rule("abs", 0.1, "a choice: the paper's 'errors up to 0.40 m' "
     "is a rounded phrase")),
    ("fig7_endurance", "pid-hop endurance", Rule("calibrated", None, _CAP + ": with the paper's PID power the "
     "simulated endurance would equal the paper's by construction, so the row restates Fig. 3's PID power")),
    ("fig7_endurance", "pid-hover endurance", Rule("calibrated", None, _HOVER)),
    ("fig7_endurance", "ppo-hop endurance", _REL),
    ("fig7_endurance", "ppo-hop end voltage", Rule("abs", 0.15, "a choice: 0.15 V; the paper's end voltages "
     "come from single hardware runs ended by a fall")),
    ("fig7_endurance", "pid-hop end voltage", Rule("abs", 0.15, "as ppo-hop end voltage")),
    ("fig7_endurance", "pid-hover end voltage", Rule("abs", 0.15, "as ppo-hop end voltage")),
    ("fig7_endurance", "endurance ratio", _REL),
    ("fig8_reward_ablation", "Full median", _REL),
    ("fig8_reward_ablation", "No Energy median", _REL),
    ("fig8_reward_ablation", "No Efficiency median", Rule("abs", 0.01, "0.01 m: the paper's 0.00356 m is a "
     "hover, where a relative tolerance means nothing; 0.01 m still separates a hover from a hop")),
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


def _judged(r, prefix: str):
    """(verdict, tolerance text) of the first row of result ``r`` whose quantity starts with ``prefix``."""
    c = _row(r, prefix) if r else None
    if c is None:
        return None, ""
    rule = _rule(r.get("experiment", ""), c)
    return rule.judge(c["paper"], c["ours"]), rule.text(c.get("unit", ""))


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


def run_experiments(names, root: pathlib.Path, results_dir: pathlib.Path, test: bool, policy: str | None,
                    address: str | None, runs_dir: str | None, extra: dict | None = None, progress: bool = True) -> dict:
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
        print(f"report: {name} ...", file=sys.stderr, flush=True)
        t0 = time.perf_counter()
        rc = subprocess.call(cmd, cwd=str(root))
        status[name] = (rc, time.perf_counter() - t0)
        print(f"report: {name} exit {rc} ({status[name][1]:.0f} s)", file=sys.stderr, flush=True)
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


def _v(res, prefix, i=0):
    c = _row(res, prefix) if res else None
    if c is None:
        return None
    o = c["ours"]
    if isinstance(o, (list, tuple)):
        return o[i] if len(o) > i else None
    return o


def _ok(*xs) -> bool:
    return all(isinstance(x, (int, float)) and math.isfinite(x) for x in xs)


def _policy_of(res) -> str:
    ctl = (res or {}).get("config", {}).get("controllers", {})
    if isinstance(ctl, dict):
        for k, v in ctl.items():
            if k.startswith("PPO"):
                return v
    return "?"


# ---- per-result discussion: sentences computed from the numbers the report prints ---------------

def _p(res, prefix):
    """The paper's (first) value of the first row whose quantity starts with ``prefix``."""
    c = _row(res, prefix) if res else None
    return _first(c["paper"]) if c else None


def _phrase(r, prefix: str) -> str:
    """How the row's verdict reads in a sentence, with its tolerance: "agrees within 10 %"."""
    c = _row(r, prefix) if r else None
    if c is None:
        return "has no row"
    rule = _rule(r.get("experiment", ""), c)
    v, tol = rule.judge(c["paper"], c["ours"]), rule.text(c.get("unit", ""))
    if v == "calibrated":
        return "is calibrated (no prediction)"
    if rule.kind == "upper":
        return {"agrees": "is within the paper's bound", "close": "exceeds the paper's bound by at most 30 %",
                "differs": "exceeds the paper's bound by more than 30 %"}.get(v, v)
    if rule.kind == "equal":
        return {"agrees": "equals the paper's", "differs": "differs from the paper's"}.get(v, v)
    return {"agrees": f"agrees within {tol}", "close": f"is close (outside {tol}, within three times it)",
            "differs": f"differs (by more than three times {tol})"}.get(v, v)


def _and(xs) -> str:
    xs = list(xs)
    return " and ".join(xs) if len(xs) <= 2 else ", ".join(xs[:-1]) + " and " + xs[-1]


def _less(x: float, what: str) -> str:
    return f"{abs(x):.1f} % {'less' if x >= 0 else 'more'} {what}"


def _shipped_note(r) -> str:
    """What the shipped policy is, from its training record, when the result used it."""
    if "assets/policy/ppo_hopper.pt" not in _policy_of(r):
        return ""
    p = find_root() / "assets" / "policy" / "ppo_hopper.training.json"
    try:
        rec = json.loads(p.read_text())
    except (OSError, json.JSONDecodeError):
        return ""
    sel = (rec.get("selected") or {}).get("checkpoint")
    teacher = (rec.get("behaviour_cloning") or {}).get("teacher")
    if sel == "model_0.pt" and teacher:
        return (f" The shipped checkpoint is the behaviour-cloned warm start of a {rec.get('preset')}-preset run "
                f"(its training record selected model_0 over the {rec.get('iterations')} PPO iterations' "
                f"checkpoints; teacher: {teacher}).")
    return f" The shipped checkpoint is {sel} of a {rec.get('iterations')}-iteration {rec.get('preset')}-preset run."


def _aerial_thrust():
    """(aerial collective u, pulse u, pulse s, 4 F(u) / (m g)) of the PID's defaults and the asset."""
    try:
        from warphop.asset import load_asset
        from warphop.pid.config import PIDConfig

        a, cfg = load_asset(), PIDConfig()
        u = cfg.aerial_u
        f = sum(c2 * u * u + c1 * u + c0 for c2, c1, c0 in (rot.thrust_coeffs for rot in a.rotors))
        return u, cfg.pulse_u, cfg.pulse_s, f / (a.total_mass * a.g)
    except Exception:
        return None


def _why_fig2(r):
    pp, pd_ = _v(r, "PPO cycle power"), _v(r, "PID cycle power")
    fp, fd = _v(r, "PPO F_z/(m g), mean"), _v(r, "PID F_z/(m g), mean")
    out = []
    if _ok(pd_, fd):
        out.append(f"The simulated PID draws {pd_:.2f} W at F_z/(m g) = {fd:.3f} (paper {_p(r, 'PID cycle power'):.2f} W "
                   f"at {_p(r, 'PID F_z/(m g), mean'):.3f}): its cycle power {_phrase(r, 'PID cycle power')}, its "
                   f"normalised thrust {_phrase(r, 'PID F_z/(m g), mean')}.")
        at = _aerial_thrust()
        if at:
            u, pu, ps, x = at
            out.append(f"The PID's aerial collective u = {u:.2f} gives 4 F(u)/(m g) = {x:.3f} through the thrust map; "
                       f"the cycle mean of {fd:.3f} also holds its {ps:.2f} s rebound pulse at u = {pu:.2f} and the "
                       "stance.")
    if _ok(pp, pd_, fp, fd):
        dp, df = 100 * (1 - pp / pd_), 100 * (1 - fp / fd)
        line = (f"PPO draws {_less(dp, 'cycle power')} and {_less(df, 'normalised thrust')} than the PID (paper: "
                f"{_p(r, 'PPO power reduction'):.1f} % and {_p(r, 'PPO F_z/(m g) reduction'):.1f} % less). ")
        if dp > 0 and df > 0:
            line += (f"The direction agrees with the paper; the power reduction {_phrase(r, 'PPO power reduction')}, "
                     f"the thrust reduction {_phrase(r, 'PPO F_z/(m g) reduction')}.")
        else:
            line += "The direction disagrees with the paper."
        out.append(line + f" The PPO policy is {_policy_of(r)}." + _shipped_note(r))
    return out


def _fig3_ballistic(r, lab):
    """The free-fall speed sqrt(2 g dh) from the stack's own apex to its touchdown [m/s] (negative),
    from the result's data: context for the touchdown row, not a row of its own."""
    for name, tab in ((r or {}).get("data") or {}).get("stacks", {}).items():
        if name.startswith("PID") == (lab == "PID"):
            b = tab.get("ballistic_v_mps")
            return _first(b)
    return None


def _why_fig3(r):
    out = []
    vp, vd = _v(r, "PPO touchdown"), _v(r, "PID touchdown")
    bp, bd = _fig3_ballistic(r, "PPO"), _fig3_ballistic(r, "PID")
    b_paper = (((r or {}).get("data") or {}).get("paper") or {}).get("ballistic", -4.20)
    for lab, v, b in (("PID", vd, bd), ("PPO", vp, bp)):
        if _ok(v, b):
            out.append(f"{lab} touches down at {v:.2f} m/s against a ballistic {b:.2f} m/s from its own apex (paper "
                       f"{_p(r, lab + ' touchdown'):.1f} vs {b_paper:.1f} m/s): "
                       + (f"its thrust in flight removes {abs(b) - abs(v):.2f} m/s of the fall; " if abs(v) < abs(b)
                          else "it falls at least as fast as ballistic; ")
                       + f"the touchdown row {_phrase(r, lab + ' touchdown')}.")
    if _ok(vp, vd):
        dv = abs(vp) - abs(vd)
        pdv = abs(_p(r, "PPO touchdown")) - abs(_p(r, "PID touchdown"))
        out.append(f"PPO reaches the ground {abs(dv):.2f} m/s {'faster' if dv >= 0 else 'slower'} than the PID (paper: "
                   f"{pdv:.1f} m/s faster): the direction {'agrees' if dv > 0 else 'disagrees'}; the kinetic-energy "
                   f"ratio {_phrase(r, 'touchdown kinetic-energy ratio')}.")
    reads = {tab.get("touchdown_read") for tab in ((r or {}).get("data") or {}).get("stacks", {}).values()}
    where = ("the COM vertical velocity at the first physics substep in which the foot meets the ground"
             if reads == {"first contact substep"} else
             "read where the foot reaches the ground, extrapolated from the last airborne sample")
    out.append(f"Touchdown velocities are {where}; the paper reads them from Vicon-differentiated velocity near "
               "contact. The ballistic speeds are context, not rows: ours against the paper's would only restate "
               "the apex heights.")
    return out


def _why_fig4(r):
    out = []
    e = _v(r, "PPO max |mean apex error|")
    bound = _p(r, "PPO max |mean apex error|")
    rows = next((rows for lab, rows in (r.get("data") or {}).get("stacks", {}).items() if lab != "PID"), [])
    if _ok(e, bound) and rows:
        errs = ", ".join(f"{x['signed_error_m']:+.3f} m at {x['height_m']:.1f} m" for x in rows)
        within = [x for x in rows if _ok(x["signed_error_m"]) and abs(x["signed_error_m"]) <= bound]
        worst = max(rows, key=lambda x: abs(x["signed_error_m"]) if _ok(x["signed_error_m"]) else -1)
        out.append(f"PPO's mean apex errors are {errs} (paper: every height within {bound:.3f} m); "
                   f"{len(within)} of {len(rows)} heights are within {bound:.3f} m here"
                   + ("." if len(within) == len(rows) else f", the worst at {worst['height_m']:.1f} m."))
    pe = _v(r, "PID max |mean apex error|")
    if _ok(pe):
        fell = [f"{x['height_m']:.1f} m" for x in (r.get("data") or {}).get("stacks", {}).get("PID", []) if x.get("fell")]
        out.append(f"For reference, the simulated PID's largest mean apex error is {pe:.3f} m"
                   + (f"; it falls at {', '.join(fell)} (fewer than 20 apexes there)." if fell else "."))
    ppo_fell = [f"{x['height_m']:.1f} m" for lab, rows in (r.get("data") or {}).get("stacks", {}).items()
                if lab != "PID" for x in rows if x.get("fell")]
    if ppo_fell:
        out.append(f"PPO falls during the 30 s record at {', '.join(ppo_fell)}: fewer than 20 apexes there.")
    return out


def _why_fig5(r):
    out = []
    rows = [c for c in r.get("comparisons", []) if "median landing error" in c["quantity"]]
    ppo = [c for c in rows if c["quantity"].startswith("PPO")]
    pid = [c for c in rows if c["quantity"].startswith("PID")]
    if ppo and pid and len(ppo) == len(pid) and all(_ok(c["ours"]) for c in ppo + pid):
        better = sum(a["ours"] < b["ours"] for a, b in zip(ppo, pid))
        paper_better = sum(_first(a["paper"]) < _first(b["paper"]) for a, b in zip(ppo, pid))
        lo = lambda cs: min(c["ours"] for c in cs)  # noqa: E731
        hi = lambda cs: max(c["ours"] for c in cs)  # noqa: E731
        out.append(f"PPO's median landing error is below the PID's at {better} of {len(ppo)} heights (paper: "
                   f"{paper_better} of {len(ppo)}); here PPO's medians are {lo(ppo):.3f}-{hi(ppo):.3f} m and the PID's "
                   f"{lo(pid):.3f}-{hi(pid):.3f} m. "
                   + ("The ordering agrees with the paper." if better == paper_better else
                      "The ordering disagrees with the paper."))
    out.append("Trial-to-trial spread comes from the training's actuation randomisation and observation noise, a "
               "stand-in for the hardware's; both stacks see identical draws (paired boxes).")
    return out


def _ocv_range():
    try:
        from warphop.power.plant import load_plant_spec

        s = load_plant_spec()
        return min(s.ocv_voltage), max(s.ocv_voltage)
    except Exception:
        return None


PAPER_PID_HOP_W = 16.26  # the paper's PID cycle power at 1.2 m (Fig. 3), which sized the battery


def _calibration(root: pathlib.Path) -> dict:
    try:
        return json.loads((root / "docs" / "figures" / "power" / "calibration.json").read_text())
    except (OSError, json.JSONDecodeError):
        return {}


def _why_fig7(r):
    out = []
    d = (r.get("data") or {}).get("conditions", {})
    for c, lab in (("pid-hover", "PID hovering"), ("pid-hop", "PID hopping"), ("ppo-hop", "PPO hopping")):
        if c in d:
            x = d[c]
            out.append(f"{lab}: {x['endurance_min']:.2f} min, {x['reason']}, {x['mean_power_w']:.1f} W mean, "
                       f"{x['energy_wh']:.2f} Wh delivered, final soc {x['final_soc']:.3f}.")
    if "ppo-hop" in d and "pid-hop" in d and not d["ppo-hop"]["reason"].startswith("battery"):
        e, pw = d["pid-hop"]["energy_wh"], d["ppo-hop"]["mean_power_w"]
        if _ok(e, pw) and pw > 0:
            out.append(f"PPO's run ended with soc {d['ppo-hop']['final_soc']:.3f} left, not by the battery (reason: "
                       f"{d['ppo-hop']['reason']}): the {e:.2f} Wh the PID-hop run delivered would carry PPO's "
                       f"{pw:.1f} W for {60 * e / pw:.1f} min.")
    cap = (r.get("config") or {}).get("battery_wh")
    ph = _p(r, "pid-hop endurance")
    if _ok(cap) and _ok(ph):
        th = PAPER_PID_HOP_W * ph / 60
        if abs(cap - th) <= 0.02 * th:
            hover = _calibration(find_root()).get("hover_u0.669", {}).get("power_w")
            pred = [c["quantity"] for c in r.get("comparisons", [])
                    if c["paper"] is not None and _rule("fig7_endurance", c).kind != "calibrated"]
            calib = [c["quantity"] for c in r.get("comparisons", [])
                     if c["paper"] is not None and _rule("fig7_endurance", c).kind == "calibrated"]
            out.append(f"The battery's {cap:g} Wh is the paper's PID-hop cycle power times its endurance "
                       f"({PAPER_PID_HOP_W} W x {ph:g} min = {th:.2f} Wh)"
                       + (f", and the plant draws {hover:.1f} W at hover by calibration (docs/power.md)" if _ok(hover)
                          else "")
                       + f", so the rows {_and(calib)} restate the calibration and read \"calibrated\"; the rows "
                         f"that test the model are {_and(pred)}.")
    x = d.get("pid-hop", {})
    if _ok(cap, x.get("mean_power_w"), x.get("endurance_min")) and x["mean_power_w"] > 0:
        out.append(f"The battery's {cap:g} Wh would carry the simulated PID's {x['mean_power_w']:.1f} W for "
                   f"{60 * cap / x['mean_power_w']:.1f} min; its run ended after {x['endurance_min']:.2f} min at soc "
                   f"{x['final_soc']:.3f} (reason: {x['reason']}).")
    ocv = _ocv_range()
    if ocv:
        out.append(f"The plant's open-circuit voltage table spans {ocv[0]:.2f}-{ocv[1]:.2f} V; a terminal voltage below "
                   f"{ocv[0]:.2f} V is the internal-resistance sag under load. The paper's end voltages come from single "
                   "hardware runs.")
    return out


def _iterations(r) -> str:
    """What the runs actually trained: PPO iterations and transitions from their training records."""
    runs = (r.get("data") or {}).get("runs", [])
    its = sorted({x["training_record"].get("iterations") for x in runs if x.get("training_record")} - {None})
    tr = sorted({x["training_record"].get("transitions") for x in runs if x.get("training_record")} - {None})
    if not its:
        return "iterations unknown"
    return (f"{'/'.join(str(i) for i in its)} PPO iterations per run ({'/'.join(f'{t:,}' for t in tr)} "
            "transitions after the behaviour-cloning warm start)")


def _all_fell(data: dict) -> bool:
    falls, runs = data.get("falls", {}), data.get("runs", [])
    return bool(falls) and all(falls[v] == sum(x["variant"] == v for x in runs) for v in falls)


def _seed_spread(data: dict) -> dict:
    """{variant: (min, max) of the per-seed Delta z_steady}."""
    by: dict = {}
    for x in data.get("runs", []):
        dz = (x.get("eval") or {}).get("dz_steady_m")
        if _ok(dz):
            by.setdefault(x["variant"], []).append(dz)
    return {v: (min(z), max(z)) for v, z in by.items() if len(z) >= 2}


def _why_fig8(r):
    out = []
    data = r.get("data") or {}
    m = data.get("medians_m", {})
    if m:
        s = ", ".join(f"{k} {v:.3g} m" for k, v in m.items())
        out.append(f"Median Delta z_steady: {s} (paper: full {_p(r, 'Full'):.3g}, no_energy {_p(r, 'No Energy'):.3g}, "
                   f"no_efficiency {_p(r, 'No Efficiency'):.3g} m).")
    vals = [v for v in m.values() if _ok(v)]
    start = (data.get("medians_by_iteration_m", {}).get("full") or {}).get("0")
    spread = _seed_spread(data)
    if len(vals) == len(m) >= 2 and spread:
        between = max(vals) - min(vals)
        within = max(hi - lo for lo, hi in spread.values())
        out.append(f"The variants' medians span {between:.3f} m; the seeds of one variant span up to {within:.3f} m. "
                   + ("The variants do not differ beyond the spread over seeds, so these runs show no effect of the "
                      "reward modules." if between <= within else
                      "The variants differ by more than the spread over seeds."))
    if len(vals) == len(m) >= 2 and _ok(start) and max(vals + [start]) <= 1.1 * min(vals + [start]):
        out.append(f"Every variant's median is within 10 % of the behaviour-cloned start ({start:.3g} m at iteration 0): "
                   f"the Full row, which {_phrase(r, 'Full median')}, measures the cloned PID's hop.")
    falls, runs = data.get("falls", {}), data.get("runs", [])
    n = {v: sum(x["variant"] == v for x in runs) for v in falls} if falls and runs else {}
    if n:
        out.append("Final policies that fall within the 15 s evaluation: "
                   + ", ".join(f"{v} {k}/{n[v]}" for v, k in falls.items()) + "."
                   + (" Every final policy falls, so these excursions measure crashes, not gaits." if _all_fell(data)
                      else ""))
    by_it = data.get("medians_by_iteration_m", {})
    if any(by_it.values()):
        parts = []
        for v, d in by_it.items():
            if d:
                fi = data.get("falls_by_iteration", {}).get(v, {})
                parts.append(f"{v}: " + ", ".join(f"it {k}: {x:.3g} m" + (f" ({fi[k]} fell)" if k in fi else "")
                                                  for k, x in d.items()))
        out.append("Median Delta z_steady of the intermediate checkpoints (iteration 0 is the behaviour-cloned start): "
                   + "; ".join(parts) + ".")
        first = {}
        for v, fi in data.get("falls_by_iteration", {}).items():
            bad = [int(k) for k, c in fi.items() if c > n.get(v, 1) / 2] if n else []
            first[v] = min(bad) if bad else None
        if first and len(set(first.values())) == 1 and None not in first.values():
            out.append(f"Most seeds of every variant crash from iteration {next(iter(first.values()))} on, under all "
                       "three rewards alike.")
    cfg = r.get("config", {})
    out.append(f"Scale: preset `{cfg.get('preset')}` with overrides {json.dumps(cfg.get('overrides', {}))}, "
               f"{_iterations(r)}, seeds {cfg.get('seeds')}, backend {cfg.get('backend')}. Every variant starts from "
               "the same behaviour-cloned PID hopper; the paper trains each variant from scratch (262 M transitions), "
               "so these runs do not test the paper's contrast between the variants.")
    return out


def _why_table4(r):
    out = []
    t = (r.get("data") or {}).get("table", {})
    if "full" in t and "power_proxy" in t:
        f, p = t["full"], t["power_proxy"]
        out.append(f"Full sustains target hopping in {f['sustained']}/{f['n']} seeds, Power Proxy in "
                   f"{p['sustained']}/{p['n']} (paper {_p(r, 'Full: sustained')} vs {_p(r, 'Power Proxy: sustained')}); "
                   f"estimated energy over 0-2.5 s {f['energy_est_j']:.2f} vs {p['energy_est_j']:.2f} J (paper "
                   f"{_p(r, 'Full: estimated energy'):.2f} vs {_p(r, 'Power Proxy: estimated energy'):.2f} J). Full's "
                   f"apex error {_phrase(r, 'Full: mean seed-level median apex error')}; the Power Proxy's "
                   f"{_phrase(r, 'Power Proxy: mean seed-level median apex error')}.")
    cfg = r.get("config", {})
    out.append(f"Scale: preset `{cfg.get('preset')}` with overrides {json.dumps(cfg.get('overrides', {}))}, "
               f"{_iterations(r)}, seeds {cfg.get('seeds')}. Both variants start from the same behaviour-cloned PID "
               "hopper; the paper's are trained from scratch, so a Power Proxy that hops here does not test the "
               "paper's 0/5.")
    if "full" in t and "power_proxy" in t and t["full"]["sustained"] == 0:
        out.append("Full fails as well, so the Power Proxy's failure here says nothing about the history-aware "
                   "estimator.")
    return out


def _why_fig9(r):
    out = []
    ha, d4 = _v(r, "(C) held-out MAE, history-aware"), _v(r, "(C) held-out MAE, static D = 4")
    if _ok(ha, d4):
        pha, pd4 = _p(r, "(C) held-out MAE, history-aware"), _p(r, "(C) held-out MAE, static D = 4")
        out.append(f"Held-out MAE: history-aware {ha:.2f} W vs static quartic {d4:.2f} W (paper {pha:.2f} vs {pd4:.2f} W): "
                   f"the ordering {'agrees' if (ha < d4) == (pha < pd4) else 'disagrees'}.")
    sa, ha_a = _v(r, "(A) hopping MAE, static"), _v(r, "(A) hopping MAE, history-aware")
    if _ok(sa, ha_a):
        psa, pha_a = _p(r, "(A) hopping MAE, static"), _p(r, "(A) hopping MAE, history-aware")
        out.append(f"On the hopping record the history-aware estimator's MAE is {abs(sa - ha_a):.2f} W "
                   f"{'below' if sa >= ha_a else 'above'} the scaled static quartic's (paper {psa - pha_a:.2f} W "
                   "below). That record's scripted pulses (u = 0.9) lie above "
                   "the bench's 0-0.85 range, so both estimators extrapolate there.")
    b = _v(r, "(A) beta_oracle")
    if _ok(b):
        out.append(f"beta_oracle is {b:.3f} (paper {_p(r, '(A) beta_oracle'):.2f}); here the static fit and the records "
                   "it is scored on come from the same plant. All numbers are on the plant model, not INA260 logs.")
    return out


def _why_headline(r):
    out = []
    p = _v(r, "PPO cycle-power reduction")
    if _ok(p):
        out.append(f"Over 1.0-1.5 m, PPO's cycle power is {abs(p):.1f} % {'below' if p >= 0 else 'above'} the "
                   f"hand-tuned PID's (paper, 1.2 m: {_p(r, 'PPO cycle-power reduction'):.1f} % below): the row "
                   f"{_phrase(r, 'PPO cycle-power reduction')}.")
    t = _v(r, "gradient-tuned PID cycle-power reduction")
    tuned, hand = _row(r, "PID (gradient-tuned)"), _row(r, "PID (hand-tuned)")
    if _ok(t):
        line = (f"The gradient-tuned PID (gains tuned through the differentiable simulator) draws {abs(t):.1f} % "
                f"{'less' if t >= 0 else 'more'} cycle power than the hand-tuned one")
        if tuned and hand and len(tuned["ours"]) == 3 and len(hand["ours"]) == 3 and _ok(*tuned["ours"], *hand["ours"]):
            (st, _, et), (sh, _, eh) = tuned["ours"], hand["ours"]
            line += (f", with a sustained fraction of {st:.2f} against {sh:.2f} and an apex error of {et:.3f} against "
                     f"{eh:.3f} m")
        out.append(line + ".")
    elif _row(r, "gradient-tuned") is None:
        out.append("No gradient-tuned gains were present (assets/pid_tuned.json), so that row is missing.")
    return out


WHY = {"fig2_power_cycles": _why_fig2, "fig3_descent_velocity": _why_fig3, "fig4_apex_tracking": _why_fig4,
       "fig5_landing": _why_fig5, "fig7_endurance": _why_fig7, "fig8_reward_ablation": _why_fig8,
       "table4_power_proxy": _why_table4, "fig9_estimator": _why_fig9, "headline_compare": _why_headline}


def _deployment_section(root: pathlib.Path, rel) -> list[str]:
    p = root / "docs" / "figures" / "deployment" / "estimated_vs_truth.json"
    if not p.is_file():
        return []
    d = json.loads(p.read_text())
    lines = ["## Deployment in simulation (paper §II-M): controllers on truth vs on estimated state", "",
             "Command: `python experiments/estimated_vs_truth.py --controller scripted,pid,onnx --estimators auto,eskf "
             f"--out-dir docs/figures/deployment` (docs/deployment.md, §7; its committed output `{rel(p)}`). "
             f"Protocol: {json.dumps(d.get('protocol', {}))}.", "",
             "| controller | state | estimator | sustained | apex mean [m] | apex error [m] | power [W] | "
             "position RMS [mm] | attitude RMS [deg] | safety trips |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in d.get("rows", []):
        pos = r.get("pos_rms_m")
        lines.append(f"| {r['controller']} | {r['state']} | {r.get('estimator') or '-'} | {_fmt(r['sustained_fraction'])} | "
                     f"{_fmt(r.get('apex_mean_m'))} | {_fmt(r.get('apex_error_mean_m'))} | {_fmt(r.get('power_mean_W'))} | "
                     f"{_fmt(None if pos is None else 1e3 * pos)} | {_fmt(r.get('att_rms_deg'))} | "
                     f"{r.get('safety_trips', '-')} |")
    lines.append("")
    for k, v in d.get("skipped", {}).items():
        lines.append(f"* Skipped {k}: {v}")
    lines += [f"* {x}" for x in _deployment_deltas(d.get("rows", []))]
    lines += ["* The paper gives no numbers for this (it describes the deployment stack), so these rows have no "
              "verdict.", "", f"![]({rel(p.with_suffix('.png'))})", ""]
    return lines


def _deployment_deltas(rows: list[dict]) -> list[str]:
    """Per controller: the largest change of each metric from its truth run to its estimated runs."""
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
        out.append(f"{ctl} on estimated state ({', '.join(str(r.get('estimator')) for r in est)}) against truth: the "
                   f"sustained fraction changes by at most {dmax['sustained_fraction']:.3f}, the mean apex by "
                   f"{dmax['apex_mean_m']:.3f} m, the apex error by {dmax['apex_error_mean_m']:.3f} m and the power "
                   f"by {pw:.1f} %; {trips} safety trips.")
    return out


def _calibration_lines(root: pathlib.Path) -> list[str]:
    p = root / "docs" / "figures" / "power" / "calibration.json"
    if not p.is_file():
        return []
    c = json.loads(p.read_text())
    e = c.get("endurance", {})
    h = c.get("hover_u0.669", {})
    return [f"Plant calibration (docs/figures/power/calibration.json, `warphop power calibrate`): hover at u = 0.669 "
            f"draws {_fmt(h.get('power_w'))} W; the plant alone reaches the 3.0 V reference after "
            f"{_fmt(e.get('thrust_holding_min'))} min of thrust-holding hover ({_fmt(e.get('fixed_u_min'))} min at fixed "
            "duty); paper PID hover 3.58 min.", ""]


def _git_state(root: pathlib.Path, inputs) -> tuple[str, list[str]]:
    """(full commit hash of HEAD, or "?" outside a git checkout; those of ``inputs``, paths relative to
    ``root`` that the report read or ran, with uncommitted changes)."""
    try:
        sha = subprocess.run(["git", "rev-parse", "HEAD"], cwd=str(root), capture_output=True, text=True,
                             timeout=10).stdout.strip() or "?"
        st = subprocess.run(["git", "status", "--porcelain", "--", *inputs], cwd=str(root),
                            capture_output=True, text=True, timeout=30).stdout if sha != "?" else ""
    except Exception:  # no git
        return "?", []
    return sha, sorted({ln[3:].strip() for ln in st.splitlines() if ln.strip()})


def _inputs(root: pathlib.Path, results_dir: pathlib.Path, names, ran: bool) -> list[str]:
    """What the report reads (and, when it ran them, the experiment scripts), relative to ``root``."""
    paths = ["warphop/report.py", "assets/policy", "docs/figures/deployment",
             "docs/figures/power"] + (["experiments"] if ran else [])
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
    L = ["## Verdict rules", "", "Tolerances are those of `warphop/report.py` (`RULES`), one per row.", "",
         "| result | rows | tolerance | basis |", "| --- | --- | --- | --- |"]
    per_ref: dict = {}
    for (ref, _, _) in groups:
        per_ref[ref] = per_ref.get(ref, 0) + 1
    for (ref, tol, basis), qs in groups.items():
        rows = "every row" if per_ref[ref] == 1 else "; ".join(qs)
        L.append(f"| {ref} | {_cell(rows)} | {_cell(tol)} | {_cell(basis)} |")
    return L + [""]


def write_report(results_dir: pathlib.Path, out_path: pathlib.Path, root: pathlib.Path, names=None,
                 status: dict | None = None, command: str = "warphop report") -> dict:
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
    L = ["# warphop: the paper's results reproduced in simulation", "",
         f"Generated by `{command}` on {datetime.date.today().isoformat()} at commit {sha}"
         + (f" with uncommitted changes in {', '.join(dirty)}" if dirty else "")
         + f"; results from `{rel(results_dir)}` (mode: {', '.join(modes) or 'none'}).", "",
         "Everything here is simulation: the paper's hardware (INA260, Vicon, the real battery) is replaced by the "
         "simulator, the electrical plant model (docs/power.md) and the deployment models (docs/deployment.md). "
         "Each section gives the paper's number, ours, the command that produced ours, the row's tolerance and "
         "verdict, and sentences computed from the same numbers. A row agrees when the difference is within its "
         "tolerance and is close within three times it (a bound: at or below it, close up to 1.3 times it). A row "
         "reads \"calibrated\" when the simulated value is fixed by a calibration target taken from the paper: it "
         "restates the calibration and is no prediction. \"Verdict rules\" below gives each tolerance's basis.",
         "", "## Summary", "", "| result | quantity | paper | ours | tolerance | verdict |",
         "| --- | --- | --- | --- | --- | --- |"]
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
            L.append(f"| {ref} | {_cell(c['quantity'])} | {_fmt(c['paper'], c['unit'])} {c['unit']} | "
                     f"{_fmt(c['ours'], c['unit'])} {c['unit']} | {_cell(rule.text(c['unit']))} | "
                     f"{rule.judge(c['paper'], c['ours'])} |")
    L.append("")
    L += _rules_section(loaded)
    for n in names:
        _, ref, title, figs, sweep = meta[n]
        r = loaded[n]
        L += [f"## {ref}: {title}", ""]
        if r is None:
            st = (status or {}).get(n)
            L += [f"Not available{f' (exit {st[0]})' if st else ''}: run `python experiments/{n}.py` "
                  "(see docs/experiments.md).", ""]
            continue
        wall = (status or {}).get(n)
        L += [f"Command: `{r['command']}`" + (f" ({wall[1]:.0f} s wall)" if wall else "") + f"; mode **{r['mode']}**.",
              ""]
        L += ["| quantity | paper | ours | unit | tolerance | verdict | note |",
              "| --- | --- | --- | --- | --- | --- | --- |"]
        for c in r["comparisons"]:
            tol = _rule(n, c).text(c["unit"]) if c["paper"] is not None else "-"
            L.append(f"| {_cell(c['quantity'])} | {_fmt(c['paper'], c['unit'])} | {_fmt(c['ours'], c['unit'])} | "
                     f"{c['unit']} | {_cell(tol)} | {_verdict(n, c)} | {_cell(c.get('note') or '')} |")
        L.append("")
        for line in WHY[n](r):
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
    L += ["## How to reproduce", "",
          "```bash", "warphop report                      # every experiment at full scale (the ablations train 15-20 "
          "policies: hours on 2 CPU cores)", "warphop report --from-existing      # rewrite this file from the results",
          "python experiments/<name>.py --test   # any one experiment in seconds", "```", "",
          "Scripts, options, scale and the Ray sweeps: docs/experiments.md.", ""]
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
        status = run_experiments(names, root, results, args.test, args.policy, args.address, args.runs_dir,
                                 progress=args.progress)
    cmdline = "warphop report " + " ".join(a for a in getattr(args, "argv", [])[1:])
    loaded = write_report(results, out, root, names if args.only else None, status, cmdline.strip())
    missing = [n for n, r in loaded.items() if r is None]
    print(f"wrote {out} ({len(loaded) - len(missing)} results" + (f"; missing: {', '.join(missing)}" if missing else "")
          + ")")
    failed = [n for n, (rc, _) in (status or {}).items() if rc != 0]
    return 1 if failed else 0


def add_subcommands(sub) -> None:
    p = sub.add_parser("report", help="run the paper-result experiments (or read their outputs) and write REPORT.md",
                       description="Run every paper-result script in experiments/ (or read their outputs) and "
                                   "write REPORT.md: every paper number beside ours, with the command that produced it "
                                   "(docs/experiments.md).")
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
