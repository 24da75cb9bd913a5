"""``warphop report``: run every paper-result script in experiments/ (or read their outputs) and write
REPORT.md, every paper number beside ours with the command that produced it.

    warphop report                      # run every experiment at full scale, then write REPORT.md
    warphop report --from-existing      # only read the results already in --results-dir
    warphop report --only fig2_power_cycles,fig4_apex_tracking --policy runs/x/policy.pt
    warphop report --test --results-dir out/report_test --out out/report_test/REPORT.md   # tiny, seconds

Each experiment writes ``<results-dir>/<name>/<name>.json`` with a ``comparisons`` list (quantity,
paper, ours, unit, note), its command and its mode (experiments/_common.py); this module turns
those into tables, gives each row an automatic verdict (relative difference: <= 10 % agrees,
<= 30 % close, otherwise differs) and adds, per result, what the difference means and why it
arises, computed from the same numbers. The deployment experiment (docs/figures/deployment) and
the plant's calibration (docs/figures/power) are read from their committed outputs.
"""

from __future__ import annotations

import datetime
import json
import math
import os
import pathlib
import subprocess
import sys
import time

__all__ = ["EXPERIMENTS", "add_subcommands", "find_root", "run_experiments", "write_report", "verdict"]


def find_root() -> pathlib.Path:
    """The checkout holding experiments/: the package's parent (editable install) or the working directory."""
    here = pathlib.Path(__file__).resolve().parents[1]
    for cand in (here, pathlib.Path.cwd()):
        if (cand / "experiments").is_dir():
            return cand
    return pathlib.Path.cwd()


# (name = script = result folder, paper reference, title, figures, sweep?)
EXPERIMENTS = [
    ("fig2_power_cycles", "Fig. 2", "Electrical power and thrust over consecutive 1.2 m cycles",
     ["fig2_power_cycles.png"], False),
    ("fig3_descent_velocity", "Fig. 3", "Descent velocity from apex to maximum compression",
     ["fig3_descent_velocity.png"], False),
    ("fig4_apex_tracking", "Fig. 4", "Commanded apex-height tracking", ["fig4_apex_tracking.png"], False),
    ("fig5_landing", "Figs. 5, 6", "Target-centred landing accuracy", ["fig5_landing.png", "fig6_landing_error.png"],
     False),
    ("fig7_endurance", "Fig. 7", "Endurance from full battery to physical failure", ["fig7_endurance.png"], False),
    ("fig8_reward_ablation", "Fig. 8", "Reward-module ablation (Full, No Energy, No Efficiency), seeds 42-46",
     ["fig8_reward_ablation.png"], True),
    ("table4_power_proxy", "Table IV", "Estimator-level ablation: Power Proxy, seeds 42-46",
     ["table4_power_proxy.png"], True),
    ("fig9_estimator", "Fig. 9", "Power-estimator validation", ["fig9a_hopping.png", "fig9b_threshold.png",
                                                                 "fig9c_heldout.png"], False),
    ("headline_compare", "(warphop)", "PPO vs hand-tuned vs gradient-tuned PID", ["compare.png"], False),
]
NAMES = [e[0] for e in EXPERIMENTS]


def _first(x):
    if isinstance(x, (list, tuple)):
        return x[0] if x else None
    return x


def verdict(paper, ours, tol: float | None = None, bound: str | None = None) -> str:
    """Automatic verdict of one comparison row: the relative difference of the (first) values
    (<= 10 %: agrees, <= 30 %: close), or with ``tol`` the absolute difference (<= tol, <= 3 tol),
    or with ``bound="upper"`` ours against the paper's bound (<= bound, <= 1.3 bound)."""
    p, o = _first(paper), _first(ours)
    if p is None:
        return "(no paper number)"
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
    rel = abs(o - p) / max(abs(p), 1e-9)
    return "agrees" if rel <= 0.10 else "close" if rel <= 0.30 else "differs"


def _cell(s) -> str:
    """Table-cell text: a literal | would end the cell."""
    return str(s).replace("|", "\\|")


def _verdict(c: dict) -> str:
    return verdict(c["paper"], c["ours"], c.get("tol"), c.get("bound"))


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


# ---- per-result discussion: what agrees, what does not, and why (from the numbers) --------------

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
    if sel == "model_0.pt":
        return (" The shipped checkpoint is in fact the behaviour-cloned warm start itself (its training record "
                "selected model_0 over the fine-tuned checkpoints), so it is the PID's gait learned by imitation.")
    return f" The shipped checkpoint is {sel} of a {rec.get('iterations')}-iteration {rec.get('preset')} run."


def _why_fig2(r):
    pp, pd_ = _v(r, "PPO cycle power"), _v(r, "PID cycle power")
    fp, fd = _v(r, "PPO F_z"), _v(r, "PID F_z")
    out = []
    if _ok(pd_, fd):
        out.append(f"The simulated PID draws {pd_:.2f} W at F_z/(m g) = {fd:.3f} against the paper's 16.26 W at 0.572. "
                   "Its aerial baseline is the paper's normalised collective 0.15, which through the thrust map is "
                   "4 F(0.15) / (m g) = 0.29 for most of each cycle, and its 0.15 s rebound pulse at 0.90 adds the "
                   "rest. The hardware PID's larger mean thrust most likely comes from what the simulation leaves out "
                   "(attitude and landing corrections against real disturbances and estimation noise, motor and "
                   "propeller behaviour beyond the thrust map and the plant), so the simulated PID is cheaper than "
                   "the real one.")
    if _ok(pp, pd_, fp, fd):
        dp, df = 100 * (1 - pp / pd_), 100 * (1 - fp / fd)
        if dp > 5 and df > 5:
            out.append(f"PPO needs {dp:.1f} % less power and {df:.1f} % less normalised thrust than the PID "
                       "(paper 30.7 % and 49.8 %): the direction agrees; the size differs with the policy's training scale.")
        else:
            out.append(f"PPO and PID differ by only {dp:+.1f} % in power and {df:+.1f} % in thrust (paper: PPO 30.7 % and "
                       "49.8 % lower). This disagrees with the paper, and the reason is known: the CPU-trained policy "
                       f"({_policy_of(r)}) starts as a behaviour clone of this PID (the cpu preset) and at most a few "
                       "minutes of PPO on two cores follow, so it still flies the PID's pulse pattern; the paper's "
                       "policy is trained from scratch for 262 M transitions on 4096 environments and finds a "
                       "lower-thrust gait." + _shipped_note(r))
    return out


def _why_fig3(r):
    out = []
    vp, vd = _v(r, "PPO touchdown"), _v(r, "PID touchdown")
    bp, bd = _v(r, "PPO ballistic"), _v(r, "PID ballistic")
    if _ok(vd, bd):
        out.append(f"PID touches down at {vd:.2f} m/s against a ballistic {bd:.2f} m/s from its own apex (paper "
                   "-3.0 vs -4.2 m/s): in both, the PID's aerial thrust brakes the fall.")
    if _ok(vp, bp):
        line = f"PPO touches down at {vp:.2f} m/s against a ballistic {bp:.2f} m/s (paper -4.0 vs -4.2)."
        if _ok(vd):
            dv = vd - vp
            line += (f" It reaches the ground {dv:.2f} m/s faster than the PID (paper: 1.0 m/s faster, a 1.78 "
                     "kinetic-energy ratio). " + ("The direction agrees, the size does not: " if dv > 0.05 else
                                                   "That disagrees: ")
                     + "the CPU-trained policy keeps most of its PID teacher's aerial collective (Fig. 2), so it brakes "
                       "the fall nearly as much.")
        out.append(line)
    out.append("Touchdown velocities are read where the foot reaches the ground (extrapolated from the last airborne "
               "sample); the paper reads them from Vicon-differentiated velocity near contact.")
    return out


def _why_fig4(r):
    out = []
    e = _v(r, "PPO max |mean apex error|")
    rows = next((rows for lab, rows in (r.get("data") or {}).get("stacks", {}).items() if lab != "PID"), [])
    if _ok(e) and rows:
        errs = ", ".join(f"{x['signed_error_m']:+.3f} m at {x['height_m']:.1f} m" for x in rows)
        within = [x for x in rows if _ok(x["signed_error_m"]) and abs(x["signed_error_m"]) <= 0.055]
        worst = max(rows, key=lambda x: abs(x["signed_error_m"]) if _ok(x["signed_error_m"]) else -1)
        out.append(f"PPO's mean apex errors are {errs} (paper: +0.052, -0.002, -0.036, -0.055 m, all within 0.055 m); "
                   f"{len(within)} of {len(rows)} heights are within 0.055 m here"
                   + ("." if len(within) == len(rows) else
                      f", the worst at {worst['height_m']:.1f} m"
                      + (", below the policy's 1.0-1.5 m training range (also the paper's)"
                         if worst["height_m"] < 1.0 else "") + "."))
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
    ppo = [c["ours"] for c in rows if c["quantity"].startswith("PPO")]
    pid = [c["ours"] for c in rows if c["quantity"].startswith("PID")]
    if ppo and pid and all(_ok(x) for x in ppo + pid):
        better = sum(a < b for a, b in zip(ppo, pid))
        out.append(f"PPO's median landing error is below the PID's at {better} of {len(ppo)} heights (paper: all four, "
                   "PPO 0.05-0.10 m, PID 0.11-0.25 m). "
                   + ("The direction agrees." if better >= 3 else
                      "This disagrees: the simulated PID lands tightly because its landing feedback sees exact state "
                      "with small noise and no wind, ground effect or frame flex (the paper's hardware PID suffered "
                      "from estimation and actuation errors the simulation does not have), while the CPU-trained "
                      "policy, cloned from that PID (and at most briefly fine-tuned), reproduces its teacher's horizontal "
                      "feedback only approximately and lands wider than it."))
    out.append("Trial-to-trial spread comes from the training's actuation randomisation and observation noise, a "
               "stand-in for the hardware's; both stacks see identical draws (paired boxes).")
    return out


def _why_fig7(r):
    out = []
    d = (r.get("data") or {}).get("conditions", {})
    for c, lab in (("pid-hover", "PID hovering"), ("pid-hop", "PID hopping"), ("ppo-hop", "PPO hopping")):
        if c in d:
            x = d[c]
            out.append(f"{lab}: {x['endurance_min']:.2f} min, {x['reason']}, {x['mean_power_w']:.1f} W mean, "
                       f"{x['energy_wh']:.2f} Wh delivered, final soc {x['final_soc']:.3f}.")
    if "ppo-hop" in d and "pid-hop" in d and d["ppo-hop"]["reason"].startswith(("loss", "fall")):
        e, pw = d["pid-hop"]["energy_wh"], d["ppo-hop"]["mean_power_w"]
        if _ok(e, pw) and pw > 0:
            out.append(f"Energy alone would carry PPO for about {60 * e / pw:.1f} min: the {e:.2f} Wh the PID-hop run drew "
                       f"before failing, at PPO's {pw:.1f} W. PPO stopped earlier by losing its gait, a robustness limit "
                       "of the policy (trained on 15 s episodes), not an energy one.")
    out.append("Simulated endurance is the battery model's energy divided by the plant's power (3.1 Wh, SPEC §5 choice; "
               "the paper does not give the capacity), with the sag fed back as thrust derating. Hover lasting a few "
               "minutes was a calibration target of the plant (docs/power.md), so the hover row agrees by "
               "construction, not by prediction. Hopping endurance scales with cycle power, so the PPO/PID ratio "
               "follows Fig. 2's power ratio; where PPO ends early by a fall rather than by the battery, that is the "
               "CPU-trained policy's long-horizon robustness (it is trained on 15 s episodes), not energy. End "
               "voltages differ from the paper's because the model's OCV table ends at 3.27 V and a real cell's "
               "voltage collapses in ways the table does not model.")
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


def _why_fig8(r):
    out = []
    data = r.get("data") or {}
    m = data.get("medians_m", {})
    if m:
        s = ", ".join(f"{k} {v:.3g} m" for k, v in m.items())
        out.append(f"Median Delta z_steady: {s} (paper: full 0.781, no_energy 0.122, no_efficiency 0.00356 m).")
    vals = [v for v in m.values() if _ok(v)]
    start = (data.get("medians_by_iteration_m", {}).get("full") or {}).get("0")
    if len(vals) == len(m) >= 2 and max(vals) <= 1.1 * min(vals):
        out.append("All variants stay within 10 % of one another"
                   + (f" and of the behaviour-cloned start ({start:.3g} m at iteration 0)"
                      if _ok(start) and max(vals + [start]) <= 1.1 * min(vals + [start]) else "")
                   + ": a Full row that agrees with the paper is the cloned PID's hop, not an effect of the Full "
                   "reward, and the paper's contrast (No Energy 0.122 m, No Efficiency 0.00356 m) is not reproduced.")
    falls, runs = data.get("falls", {}), data.get("runs", [])
    if falls and runs:
        n = {v: sum(x["variant"] == v for x in runs) for v in falls}
        out.append("Final policies that fall within the 15 s evaluation: "
                   + ", ".join(f"{v} {k}/{n[v]}" for v, k in falls.items()) + "."
                   + (" Every final policy falls, so these excursions measure crashes, not gaits: at this scale the "
                      "PPO fine-tune destroys the behaviour-cloned hopper under every reward variant, and the "
                      "ablation cannot confirm or refute the paper's claim." if all(falls[v] == n[v] for v in falls)
                      else ""))
    by_it = data.get("medians_by_iteration_m", {})
    if any(by_it.values()):
        parts = []
        for v, d in by_it.items():
            if d:
                fi = data.get("falls_by_iteration", {}).get(v, {})
                parts.append(f"{v}: " + ", ".join(f"it {k}: {x:.3g} m" + (f" ({fi[k]} fell)" if k in fi else "")
                                                  for k, x in d.items()))
        out.append("Median Delta z_steady of the intermediate checkpoints (iteration 0 is the behaviour-cloned start, "
                   "the actor is frozen for the first 10 critic warm-up iterations): " + "; ".join(parts) + ".")
        fi_all = data.get("falls_by_iteration", {})
        first = {}
        for v, fi in fi_all.items():
            bad = [int(k) for k, c in fi.items() if c > n.get(v, 1) / 2] if falls and runs else []
            first[v] = min(bad) if bad else None
        if first and len(set(first.values())) == 1 and None not in first.values():
            it0 = next(iter(first.values()))
            start = {v: d.get("0") for v, d in by_it.items()}
            out.append(f"Every variant starts from the same hopper (Delta z_steady {_fmt(next(iter(start.values())))} m at "
                       f"iteration 0, close to the paper's Full 0.781 m) and most seeds of every variant crash from "
                       f"iteration {it0} on: the collapse is the short CPU fine-tune's instability, identical under "
                       "all three rewards, not an effect of the reward modules. The paper's contrast (hopping vs "
                       "no hop vs hover) needs policies trained to convergence.")
    cfg = r.get("config", {})
    ov = cfg.get("overrides", {})
    out.append(f"Scale: preset `{cfg.get('preset')}` with overrides {json.dumps(ov)}, {_iterations(r)}, seeds "
               f"{cfg.get('seeds')}, backend {cfg.get('backend')}. The cpu preset starts every variant from the same behaviour-cloned PID "
               "hopper and fine-tunes it briefly, so what the ablation measures here is how far a few minutes of PPO "
               "on each reward move that hopper; the paper trains each variant from scratch at 262 M transitions, "
               "where the No Efficiency policy settles into a rotor-supported hover and the No Energy policy never "
               "learns the hop. "
               + ("At this budget the fine-tune moves the warm start about as a random walk does (docs/ppo.md, "
                  "\"Levers, one at a time\"), so differences between the variants that are not "
                  "larger than the spread over seeds say nothing about the reward modules; the test of the paper's "
                  "claim is the paper preset on a GPU (--preset paper)." if not _all_fell(data) else
                  "Testing the claim needs training that converges without crashing: the paper preset on a GPU "
                  "(--preset paper), or a CPU fine-tune that keeps the warm start stable."))
    return out


def _why_table4(r):
    out = []
    t = (r.get("data") or {}).get("table", {})
    if "full" in t and "power_proxy" in t:
        f, p = t["full"], t["power_proxy"]
        out.append(f"Full sustains target hopping in {f['sustained']}/{f['n']} seeds, Power Proxy in "
                   f"{p['sustained']}/{p['n']} (paper 5/5 vs 0/5); estimated energy over 0-2.5 s "
                   f"{f['energy_est_j']:.2f} vs {p['energy_est_j']:.2f} J (paper 24.78 vs 19.37 J).")
    cfg = r.get("config", {})
    out.append(f"Scale: preset `{cfg.get('preset')}` with overrides {json.dumps(cfg.get('overrides', {}))}, "
               f"{_iterations(r)}, seeds {cfg.get('seeds')}.")
    if "full" in t and "power_proxy" in t and t["full"]["sustained"] == 0:
        out.append("Full fails as well (its final policies crash like Fig. 8's), so the Power Proxy's failure here is "
                   "no evidence for or against the history-aware estimator; the energy gap reflects how the crashes "
                   "differ, not economy.")
    crashed = "full" in t and t["full"]["sustained"] == 0
    out.append("The Power Proxy's k = 22.67 W comes from the shipped estimator by the paper's recipe (paper 24.76 W). "
               + ("The paper-scale run is the test of the claim." if crashed else
                  "The same caveat as Fig. 8 applies: the cpu preset's BC warm start gives both variants a hopping "
                  "start, so a proxy that fails from scratch in the paper may still hop here after a short fine-tune; "
                  "the paper-scale run is the test of the claim."))
    return out


def _why_fig9(r):
    out = []
    ha, d4 = _v(r, "(C) held-out MAE, history-aware"), _v(r, "(C) held-out MAE, static D = 4")
    if _ok(ha, d4):
        out.append(f"Held-out MAE: history-aware {ha:.2f} W vs static quartic {d4:.2f} W (paper 1.61 vs 3.71 W): the "
                   "ordering agrees; all numbers are on the plant model, not INA260 logs.")
    out.append("The history-aware margin on the hopping record is smaller than in the paper: the scripted record's "
               "0.9 pulses lie above the bench's 0-0.85 range, so both estimators extrapolate, and the plant's inrush "
               "transient is shorter than a real brushed motor's (docs/power.md §4). beta_oracle is smaller (1.1 vs "
               "1.35) because the static fit was made on the same plant it is scored on.")
    return out


def _why_headline(r):
    out = []
    p = _v(r, "PPO cycle-power reduction")
    if _ok(p):
        out.append(f"Over 1.0-1.5 m, PPO's cycle power is {abs(p):.1f} % {'below' if p >= 0 else 'above'} the "
                   "hand-tuned PID's (paper, 1.2 m: 30.7 % below).")
    t = _v(r, "gradient-tuned PID cycle-power reduction")
    if _ok(t):
        out.append(f"The gradient-tuned PID (gains tuned through the differentiable simulator) draws {abs(t):.1f} % "
                   f"{'less' if t >= 0 else 'more'} cycle power than the hand-tuned one; its apex-error and "
                   "sustained rows show what the tuning traded.")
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
    lines = ["## Deployment in simulation (paper §II-P): controllers on truth vs on estimated state", "",
             "Command: `python experiments/estimated_vs_truth.py` (the deployment issue's experiment; its committed "
             f"output `{rel(p)}`). Protocol: {json.dumps(d.get('protocol', {}))}.", "",
             "| controller | state | estimator | sustained | apex mean [m] | apex error [m] | power [W] | "
             "position RMS [mm] | attitude RMS [deg] | safety trips |", "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in d.get("rows", []):
        pos = r.get("pos_rms_m")
        lines.append(f"| {r['controller']} | {r['state']} | {r.get('estimator') or '-'} | {_fmt(r['sustained_fraction'])} | "
                     f"{_fmt(r.get('apex_mean_m'))} | {_fmt(r.get('apex_error_mean_m'))} | {_fmt(r.get('power_mean_W'))} | "
                     f"{_fmt(None if pos is None else 1e3 * pos)} | {_fmt(r.get('att_rms_deg'))} | "
                     f"{r.get('safety_trips', '-')} |")
    for k, v in d.get("skipped", {}).items():
        lines.append(f"\nSkipped {k}: {v}")
    lines += ["", "The paper gives no numbers for this (it describes the deployment stack); the table shows the "
              "estimated-state loop changes sustained hopping, apex and power by little against truth.",
              f"![]({rel(p.with_suffix('.png'))})", ""]
    return lines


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
    try:
        sha = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=str(root), capture_output=True, text=True,
                             timeout=10).stdout.strip() or "?"
    except Exception:  # not a checkout
        sha = "?"
    modes = sorted({r["mode"] for r in loaded.values() if r})
    L = ["# warphop: the paper's results reproduced in simulation", "",
         f"Generated by `{command}` on {datetime.date.today().isoformat()} at commit {sha}; results from "
         f"`{rel(results_dir)}` (mode: {', '.join(modes) or 'none'}).", "",
         "Everything here is simulation: the paper's hardware (INA260, Vicon, the real battery) is replaced by the "
         "simulator, the electrical plant model (docs/power.md) and the deployment models (docs/deployment.md). "
         "Each section gives the paper's number, ours, the command that produced ours, an automatic verdict "
         "(relative difference <= 10 %: agrees, <= 30 %: close, otherwise differs; rows with an absolute tolerance or a "
         "bound say so in docs/experiments.md) and why they agree or not.",
         "", "## Summary", "", "| result | quantity | paper | ours | verdict |", "| --- | --- | --- | --- | --- |"]
    meta = {e[0]: e for e in EXPERIMENTS}
    for n in names:
        r = loaded[n]
        ref = meta[n][1]
        if r is None:
            L.append(f"| {ref} | (not run) | | | missing |")
            continue
        for c in r["comparisons"]:
            if c["paper"] is None:
                continue
            L.append(f"| {ref} | {_cell(c['quantity'])} | {_fmt(c['paper'], c['unit'])} {c['unit']} | "
                     f"{_fmt(c['ours'], c['unit'])} {c['unit']} | {_verdict(c)} |")
    L.append("")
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
        L += ["| quantity | paper | ours | unit | verdict | note |", "| --- | --- | --- | --- | --- | --- |"]
        for c in r["comparisons"]:
            L.append(f"| {_cell(c['quantity'])} | {_fmt(c['paper'], c['unit'])} | {_fmt(c['ours'], c['unit'])} | "
                     f"{c['unit']} | {_verdict(c)} | {_cell(c.get('note') or '')} |")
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
