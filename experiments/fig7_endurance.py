"""Fig. 8 of the paper: endurance from a full battery to physical failure (PPO hopping, PID hopping, PID hovering).

    python experiments/fig7_endurance.py                  # full: from soc 1 (about 15-20 min simulated per condition)
    python experiments/fig7_endurance.py --test           # from soc 0.01, at most 20 s simulated (seconds)
    python experiments/fig7_endurance.py --conditions pid-hover --soc0 0.5
    python experiments/fig7_endurance.py --runs 16          # hoppers per condition (default 8)

Paper (§IV-E, one run per condition): 18.16 min PPO hopping, 11.49 min PID hopping, 3.58 min PID
hovering, ending at 2.24, 3.34 and 3.45 V (3.00 V: the manufacturer's reference); ratios 1.58 and
5.07. Failure is loss of stable hopping or hovering followed by a fall.

Here the electrical plant's battery (docs/power.md: 3.1 Wh 1S LiPo, OCV table, internal resistance)
runs beside the dynamics in simulated time, and it acts back on the vehicle (the simulator's
thrust map alone knows no battery): thrust and torque effectiveness follow the plant's own
steady-state thrust ratio d(soc) = T_ss(u, soc) / T_ss(u, soc = 1) at the hover duty (the ratio is
the same within 1 % for every duty from 0.15 to 1; the thrust map was calibrated at full charge),
i.e. eta_F = eta_tau = 1 / d(soc), updated every 0.1 s. Controllers see a vehicle that weakens as
the battery sags and compensate with their own feedback.

Physical failure (choice, documented in docs/experiments.md), the first of:
  * a fall: the env's termination rule (z < 0.05 m or q_x^2 + q_y^2 > 0.5);
  * loss of stable hopping: no apex within 0.25 m of the command (the sustained criterion's
    tolerance, ``warphop.metrics.SustainedCriterion``) for 3 s; the failure time is the last good apex;
  * loss of stable hovering: |z - z*| > 0.25 m for 1 s; the failure time is where it began;
  * battery exhausted: soc reaches 0, the end of the plant's OCV table (the model would otherwise
    hold 3.27 V open-circuit and make energy; a real cell's voltage collapses there).
The voltage curve is the midpoint of the upper and lower terminal-voltage envelopes over 5 s windows
(several hop cycles); the end voltage is that midpoint over the last 5 s before failure. The time
the 1 s mean terminal voltage first falls below the 3.0 V reference is reported too.

Each condition runs ``--runs`` hoppers at once, each with its own battery and its own observation
noise, since one run is one draw: over a long horizon a hop controller's failure time is a random
variable (experiments/derating_robustness.py measures it at constant derating). The endurance is
the median over the runs (range in the table), and the voltage curve and end voltage are those of
the run of median endurance.

Conditions: PPO hopping and PID hopping at the Fig. 3 protocol (start (0, 0, 1.0) m, command
1.2 m; play actuation), PID hovering at (0, 0, 1.0) m with the cascaded hover PID of
experiments/_hover.py (the paper gives no hover gains), starting in hover. A fourth, not in the
paper: PPO hopping inside the thrust adaptation (``ppo-hop-adapt``, ``--controller adapt:ppo``,
warphop/adaptation.py): a hop-to-hop thrust gain learned from the apex error, the memory across
hops the paper's observation lacks (the PID's apex integral is its own).

Writes fig7_endurance.png (terminal voltage over minutes: midpoint of the 5 s upper and lower
envelopes with the band, failure markers, 3.0 V line), fig7_endurance.json and
fig7_voltage.csv (the envelopes).
"""

from __future__ import annotations

import json
import sys

import _common as C
import _explain as E

NAME = "fig7_endurance"
PAPER = {
    "ppo-hop": {"min": 18.16, "end_v": 2.24},
    "ppo-hop-adapt": {"min": 18.16, "end_v": 2.24},
    "pid-hop": {"min": 11.49, "end_v": 3.34},
    "pid-hover": {"min": 3.58, "end_v": 3.45},
    "ratio_ppo_pid": 1.58,
    "ratio_pidhop_hover": 5.07,
}
CONDITIONS = ("ppo-hop", "ppo-hop-adapt", "pid-hop", "pid-hover")
"""ppo-hop-adapt: the same policy inside the thrust adaptation (``--controller adapt:ppo``,
warphop/adaptation.py), the memory across hops that the paper's o_t lacks; not a condition of the
paper, whose PPO row it is compared with."""
HOP_HEIGHT = 1.2
HOVER_HEIGHT = 1.0
APEX_TOL = 0.25
HOP_GAP_S = 3.0
HOVER_BAND_S = 1.0
DERATE_EVERY_S = 0.1
ENVELOPE_S = 5.0


def derating_table(spec, u_ref: float = 0.669, n: int = 201):
    """(soc grid, d(soc)): the plant's steady-state thrust at ``u_ref`` relative to full charge."""
    import numpy as np

    from warphop.power.plant import steady_state

    soc = np.linspace(0.0, 1.0, n)
    full = steady_state(spec, np.array([u_ref]), soc=1.0)["thrust"][0]
    d = np.asarray([steady_state(spec, np.array([u_ref]), soc=s)["thrust"][0] / full for s in soc])
    return soc, d


def endurance(condition: str, spec: str | None, soc0: float, max_s: float, seed: int, show: bool, runs: int = 1) -> dict:
    """Simulate one condition from ``soc0`` until physical failure or ``max_s`` simulated seconds,
    ``runs`` hoppers at once (each with its own battery and its own observation noise). Returns the
    run of median endurance (its voltage envelope, end voltage, energy) with every run's summary
    under ``runs`` and the median, minimum and maximum endurance over them."""
    import numpy as np
    import warp as wp

    from warphop.power import PowerPlant
    from warphop.power.plant import steady_state
    from warphop.rl.evaluate import _sim_for, make_controller, play_actuation

    hover = condition == "pid-hover"
    n = int(runs)
    if hover:
        from _hover import HoverPID

        ctrl, z_cmd, init, u0 = HoverPID(), HOVER_HEIGHT, (0.0, 0.0, HOVER_HEIGHT), 0.669
    else:
        ctrl, z_cmd, init, u0 = make_controller(C.spec_at(spec, HOP_HEIGHT), seed), HOP_HEIGHT, (0.0, 0.0, 1.0), 0.0
    sim = _sim_for(ctrl, n)
    play_actuation(sim)
    dt = sim.dt
    s0, s1 = sim.state(), sim.state()
    sim.reset(s0, pos=init, u0=u0)
    control = sim.control()
    ctrl.set_target(np.tile(np.array([[0.0, 0.0, z_cmd]], np.float32), (n, 1)))
    ctrl.reset(sim, s0, control)
    plant = PowerPlant(sim.asset.path, n, sim.device)
    p0, p1 = plant.state(), plant.state()
    w0 = steady_state(plant.spec, np.array([u0]))["rotor_speed"][0] if u0 > 0 else 0.0
    plant.reset(p0, soc=soc0, rotor_speed=w0)
    pwm = wp.zeros(n, dtype=wp.vec4, device=sim.device)
    soc_grid, d_grid = derating_table(plant.spec)
    steps = int(round(max_s / dt))
    every = max(int(round(DERATE_EVERY_S / dt)), 1)
    log = {k: np.zeros((steps, n), np.float32) for k in ("v", "soc", "p", "d")}
    cb = C.progress(show, f"{condition} x {n} (simulated {max_s / 60:.1f} min at most)")
    # online apex detection per hopper (as warphop.metrics.apexes: the maximum of z over a flight
    # phase that starts after a contact), so the run stops once every hopper has failed
    seen_contact, in_flight = np.zeros(n, bool), np.zeros(n, bool)
    zmax, tmax, last_good = np.full(n, -1.0), np.zeros(n), np.zeros(n)
    out_since = np.full(n, np.nan)
    reason = ["no failure within the simulated time"] * n
    t_fail, k_fail = np.full(n, np.nan), np.full(n, -1)
    thr = sim.asset.contact_threshold
    d = np.ones(n)
    k = -1
    for k in range(steps):
        if k % every == 0:
            d = np.interp(p0.soc.numpy(), soc_grid, d_grid)
            sim.actuation.eff_force.assign((1.0 / d).astype(np.float32))
            sim.actuation.eff_torque.assign(np.repeat((1.0 / d)[:, None], 3, 1).astype(np.float32))
        ctrl.compute(sim, s0, k, control)
        plant.pwm_from_sim(sim.actuation, s0, control, pwm)
        sim.step(s0, s1, control)
        s0, s1 = s1, s0
        plant.step(p0, p1, pwm, dt)
        p0, p1 = p1, p0
        t = (k + 1) * dt
        pos, q = s0.body_p.numpy(), s0.body_q.numpy()  # q: x, y, z, w
        z, soc = pos[:, 2].astype(np.float64), p0.soc.numpy()
        log["v"][k], log["soc"][k], log["p"][k], log["d"][k] = p0.voltage.numpy(), soc, p0.power.numpy(), d
        if cb and k % 1000 == 0:
            cb(k, steps)
        alive = np.isnan(t_fail)
        new = {}
        for e in np.nonzero(alive & ((z < 0.05) | (q[:, 0] ** 2 + q[:, 1] ** 2 > 0.5)))[0]:
            new[e] = ("fall (termination rule)", t)
        for e in np.nonzero(alive & (soc <= 0.0))[0]:
            new.setdefault(e, ("battery exhausted (soc 0)", t))
        if hover:
            out = np.abs(z - z_cmd) > APEX_TOL
            out_since = np.where(out, np.where(np.isnan(out_since), t, out_since), np.nan)
            for e in np.nonzero(alive & out & (t - out_since >= HOVER_BAND_S))[0]:
                new.setdefault(e, (f"loss of stable hovering (|z - z*| > {APEX_TOL} m for {HOVER_BAND_S} s)", out_since[e]))
        else:
            contact = s0.leg_q.numpy() > thr
            good = contact & in_flight & seen_contact & (np.abs(zmax - z_cmd) <= APEX_TOL)
            last_good = np.where(good, tmax, last_good)
            higher = ~contact & (z > zmax)
            zmax = np.where(contact, -1.0, np.where(higher, z, zmax))
            tmax = np.where(~contact & higher, t, tmax)
            seen_contact |= contact
            in_flight = ~contact
            lost = alive & (t - np.maximum(last_good, 2.0) > HOP_GAP_S)
            for e in np.nonzero(lost)[0]:
                new.setdefault(
                    e,
                    (
                        f"loss of stable hopping (no apex within {APEX_TOL} m of the command for {HOP_GAP_S} s)",
                        last_good[e] if last_good[e] > 0 else t,
                    ),
                )
        for e, (why, tf) in new.items():
            reason[e], t_fail[e], k_fail[e] = why, tf, k
        if not np.isnan(t_fail).any():
            break
    if cb:
        cb(steps, steps)
    summaries = [
        _run_summary(log, e, int(k_fail[e]) if k_fail[e] >= 0 else k, t_fail[e], reason[e], dt, plant.spec) for e in range(n)
    ]
    ends = np.array([r["endurance_min"] for r in summaries])
    rep = int(np.argsort(ends)[(n - 1) // 2])  # the run of median endurance (the lower middle one for even n)
    out = dict(summaries[rep])
    out.update(
        condition=condition,
        controller="pid-hover (experiments/_hover.py)" if hover else C.spec_label(C.spec_at(spec, HOP_HEIGHT)),
        command_z_m=z_cmd,
        soc0=soc0,
        representative_run=rep,
        endurance_min_median=float(np.median(ends)),
        endurance_min_min=float(ends.min()),
        endurance_min_max=float(ends.max()),
        runs=[{k2: v for k2, v in r.items() if k2 != "envelope"} for r in summaries],
    )
    return out


def _run_summary(log: dict, e: int, k_last: int, t_fail: float, reason: str, dt: float, spec) -> dict:
    """One hopper's endurance record from the batch logs: the samples up to its failure."""
    import math

    import numpy as np

    failed = not math.isnan(t_fail)
    n = k_last + 1
    v, soc, p, d = log["v"][:n, e], log["soc"][:n, e], log["p"][:n, e], log["d"][:n, e]
    # voltage envelopes over windows of several hop cycles (a 1.2 s cycle swings the terminal voltage
    # between its no-load and pulse values; the paper plots the midpoint of the upper and lower envelopes)
    win = max(int(round(ENVELOPE_S / dt)), 1)
    m = n // win
    V = v[: m * win].reshape(m, win)
    env = {
        "window_s": ENVELOPE_S,
        "t_min": ((np.arange(m) + 1) * win * dt / 60.0).tolist(),
        "v_upper": V.max(1).tolist(),
        "v_lower": V.min(1).tolist(),
        "v_mean": V.mean(1).tolist(),
    }
    env["v_mid"] = [(a + b) / 2 for a, b in zip(env["v_upper"], env["v_lower"])]
    sec = max(int(round(1.0 / dt)), 1)
    k1 = n // sec
    v1 = v[: k1 * sec].reshape(k1, sec).mean(1)  # 1 s means for the 3.0 V reference crossing
    cut = np.nonzero(v1 < spec.cutoff_voltage)[0]
    t_end = t_fail if failed else n * dt
    k_end = max(int(round(t_end / dt)), 1)
    last = v[max(k_end - win, 0) : k_end]  # the last envelope window before failure
    return {
        "failed": failed,
        "reason": reason,
        "endurance_min": float(t_end / 60.0),
        "end_voltage_v": float(0.5 * (last.max() + last.min())) if len(last) else None,
        "cutoff_3v_min": float((cut[0] + 1) / 60.0) if len(cut) else None,
        "final_soc": float(soc[-1]) if n else None,
        "mean_power_w": float(p.mean()) if n else None,
        "energy_wh": float(p.sum() * dt / 3600.0),
        "thrust_derating_final": float(d[-1]) if n else 1.0,
        "simulated_s": n * dt,
        "envelope": env,
    }


def figure(rows: dict, cutoff: float, path) -> None:
    plt = C.pyplot()
    fig, ax = plt.subplots(figsize=(8.0, 4.4))
    cols = {"ppo-hop": "C0", "ppo-hop-adapt": "C4", "pid-hop": "C1", "pid-hover": "C2"}
    for c, r in rows.items():
        e = r["envelope"]
        if not e["t_min"]:
            continue
        ax.fill_between(e["t_min"], e["v_lower"], e["v_upper"], color=cols.get(c, "C3"), alpha=0.2, lw=0)
        ax.plot(
            e["t_min"],
            e["v_mid"],
            color=cols.get(c, "C3"),
            lw=1.2,
            label=f"{c}: median run {r['endurance_min']:.2f} min, end {r['end_voltage_v']:.2f} V "
            f"({r['reason'].split(' (')[0]}); {len(r.get('runs') or [r])} runs "
            f"{r.get('endurance_min_min', r['endurance_min']):.2f}-{r.get('endurance_min_max', r['endurance_min']):.2f} min",
        )
        ax.plot([r["endurance_min"]], [r["end_voltage_v"]], "x", color=cols.get(c, "C3"), ms=9, mew=2)
        ends = [x["endurance_min"] for x in r.get("runs") or []]
        ax.plot(ends, [2.3] * len(ends), "|", color=cols.get(c, "C3"), ms=14, mew=1.5)  # every run's end
    ax.axhline(cutoff, color="k", ls="--", lw=0.8, label=f"{cutoff:.2f} V reference")
    ax.set_xlabel("time [min] (simulated)")
    ax.set_ylabel("battery terminal voltage [V]")
    ax.set_title(
        "Endurance to physical failure, median run (band: 5 s voltage envelope; line: midpoint); ticks: each run's end",
        fontsize=8,
    )
    ax.legend(fontsize=6.5, loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


# ---- the report's sentences -------------------------------------------------------------------


def _ocv_range():
    """(min, max) of the plant's open-circuit voltage table [V], None without a plant spec."""
    try:
        from warphop.power.plant import load_plant_spec

        s = load_plant_spec()
        return min(s.ocv_voltage), max(s.ocv_voltage)
    except Exception:
        return None


def _calibration() -> dict:
    """The plant calibration's record (``warphop power calibrate``), {} when there is none."""
    try:
        return json.loads((C.ROOT / "docs" / "figures" / "power" / "calibration.json").read_text())
    except (OSError, json.JSONDecodeError):
        return {}


def explain(r: dict, verdicts) -> list[str]:
    """The sentences REPORT.md prints under this result (``r``: its result file; ``verdicts``:
    the report's verdict rules, experiments/_explain.py)."""
    from warphop.report import PAPER_PID_HOP_W  # the paper's PID power that sized the battery (a calibration rule)

    out = []
    d = (r.get("data") or {}).get("conditions", {})
    for c, lab in (
        ("pid-hover", "PID hovering"),
        ("pid-hop", "PID hopping"),
        ("ppo-hop", "PPO hopping"),
        ("ppo-hop-adapt", "PPO hopping with thrust adaptation"),
    ):
        if c in d:
            x = d[c]
            runs = x.get("runs") or [x]
            spread = (
                f"median of {len(runs)} runs {x['endurance_min_median']:.2f} min (range {x['endurance_min_min']:.2f}-"
                f"{x['endurance_min_max']:.2f}; {sum(not y['failed'] or y['reason'].startswith('battery') for y in runs)} "
                "ended by the battery or the time limit); the median run: "
                if len(runs) > 1
                else ""
            )
            out.append(
                f"{lab}: {spread}{x['endurance_min']:.2f} min, {x['reason']}, {x['mean_power_w']:.1f} W mean, "
                f"{x['energy_wh']:.2f} Wh delivered, final soc {x['final_soc']:.3f}."
            )
    if "ppo-hop" in d and "pid-hop" in d and not d["ppo-hop"]["reason"].startswith("battery"):
        e, pw = d["pid-hop"]["energy_wh"], d["ppo-hop"]["mean_power_w"]
        if E.ok(e, pw) and pw > 0:
            out.append(
                f"PPO's median run ended with soc {d['ppo-hop']['final_soc']:.3f} left, not by the battery (reason: "
                f"{d['ppo-hop']['reason']}): the {e:.2f} Wh the median PID-hop run delivered would carry PPO's "
                f"{pw:.1f} W for {60 * e / pw:.1f} min."
            )
    cap = (r.get("config") or {}).get("battery_wh")
    ph = E.paper(r, "pid-hop endurance")
    if E.ok(cap) and E.ok(ph):
        th = PAPER_PID_HOP_W * ph / 60
        if abs(cap - th) <= 0.02 * th:
            hover = _calibration().get("hover_u0.669", {}).get("power_w")
            pred = [
                c["quantity"] for c in r.get("comparisons", []) if c["paper"] is not None and verdicts.kind(c) != "calibrated"
            ]
            calib = [
                c["quantity"] for c in r.get("comparisons", []) if c["paper"] is not None and verdicts.kind(c) == "calibrated"
            ]
            out.append(
                f"The battery's {cap:g} Wh is the paper's PID-hop cycle power times its endurance "
                f"({PAPER_PID_HOP_W} W x {ph:g} min = {th:.2f} Wh)"
                + (f", and the plant draws {hover:.1f} W at hover by calibration (docs/power.md)" if E.ok(hover) else "")
                + f', so the rows {E.and_(calib)} restate the calibration and read "calibrated"; the rows '
                f"that test the model are {E.and_(pred)}."
            )
    x = d.get("pid-hop", {})
    if E.ok(cap, x.get("mean_power_w"), x.get("endurance_min")) and x["mean_power_w"] > 0:
        out.append(
            f"The battery's {cap:g} Wh would carry the simulated PID's {x['mean_power_w']:.1f} W for "
            f"{60 * cap / x['mean_power_w']:.1f} min; its run ended after {x['endurance_min']:.2f} min at soc "
            f"{x['final_soc']:.3f} (reason: {x['reason']})."
        )
    ocv = _ocv_range()
    if ocv:
        out.append(
            f"The plant's open-circuit voltage table spans {ocv[0]:.2f}-{ocv[1]:.2f} V; a terminal voltage below "
            f"{ocv[0]:.2f} V is the internal-resistance sag under load. The paper's end voltages come from single "
            "hardware runs."
        )
    return out


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    ap = C.parser(NAME, __doc__)
    ap.add_argument("--conditions", default=",".join(CONDITIONS), help="comma-separated subset of %(default)s")
    ap.add_argument("--soc0", type=float, default=None, help="initial state of charge (default 1, --test 0.01)")
    ap.add_argument(
        "--max-min", type=float, default=None, help="simulated minutes at most per condition (default 40, --test 0.33)"
    )
    ap.add_argument(
        "--runs",
        type=int,
        default=None,
        help="hoppers per condition, each with its own battery and observation noise (default 8, --test 2); "
        "the endurance is their median",
    )
    ap.add_argument(
        "--adapt-options",
        default="",
        help="options of the ppo-hop-adapt condition's thrust adaptation, e.g. ki=0.1 (--controller "
        "adapt:OPTIONS:SPEC; default: its defaults)",
    )
    args = ap.parse_args(argv)
    out = C.setup(args)
    from warphop.power.plant import load_plant_spec

    soc0 = args.soc0 if args.soc0 is not None else (0.01 if args.test else 1.0)
    runs = args.runs if args.runs is not None else (2 if args.test else 8)
    if runs < 1:
        raise SystemExit(f"--runs must be >= 1, got {runs}")
    max_s = 60.0 * (args.max_min if args.max_min is not None else (20.0 / 60.0 if args.test else 40.0))
    ppo, ppo_label, note = C.resolve_ppo(args)
    rows = {}
    options = args.adapt_options.strip()
    adapt = f"adapt:{options}:{ppo}" if options else f"adapt:{ppo}"
    for c in [c.strip() for c in args.conditions.split(",") if c.strip()]:
        if c not in CONDITIONS:
            raise SystemExit(f"unknown condition {c!r}; choose from {CONDITIONS}")
        spec = {"ppo-hop": ppo, "ppo-hop-adapt": ppo and adapt, "pid-hop": "pid", "pid-hover": None}[c]
        if c.startswith("ppo-hop") and spec is None:
            continue
        r = endurance(c, spec, soc0, max_s, args.seed, args.progress, runs)
        rows[c] = r
        C.log(
            f"{c:9s} median {r['endurance_min_median']:.2f} min (range {r['endurance_min_min']:.2f}-"
            f"{r['endurance_min_max']:.2f} over {runs}); median run: {r['reason']}, end {r['end_voltage_v']:.2f} V, "
            f"mean {r['mean_power_w']:.1f} W, {r['energy_wh']:.2f} Wh, thrust derating {r['thrust_derating_final']:.3f}"
        )
    cutoff = load_plant_spec().cutoff_voltage
    figure(rows, cutoff, out / f"{NAME}.png")
    csv_rows = []
    for c, r in rows.items():
        e = r["envelope"]
        csv_rows += [[c, tm, lo, hi, mid] for tm, lo, hi, mid in zip(e["t_min"], e["v_lower"], e["v_upper"], e["v_mid"])]
    C.write_csv(out / "fig7_voltage.csv", ["condition", "t_min", "v_lower", "v_upper", "v_mid"], csv_rows)
    comps = []
    for c, r in rows.items():
        why = sorted({x["reason"].split(" (")[0] for x in r["runs"]})
        comps.append(
            C.comparison(
                f"{c} endurance",
                PAPER[c]["min"],
                r["endurance_min_median"],
                "min",
                f"median of {len(r['runs'])} runs, range {r['endurance_min_min']:.2f}-{r['endurance_min_max']:.2f} min; "
                f"ended by {', '.join(why)}",
            )
        )
        comps.append(
            C.comparison(
                f"{c} end voltage",
                PAPER[c]["end_v"],
                r["end_voltage_v"],
                "V",
                f"mean {r['mean_power_w']:.1f} W, final soc {r['final_soc']:.3f}",
                tol=0.15,
            )
        )
    for c, label in (("ppo-hop", "PPO hop"), ("ppo-hop-adapt", "PPO hop with thrust adaptation")):
        if c in rows and "pid-hop" in rows:
            ratio = rows[c]["endurance_min_median"] / rows["pid-hop"]["endurance_min_median"]
            comps.append(C.comparison(f"endurance ratio {label} / PID hop", PAPER["ratio_ppo_pid"], ratio, ""))
    if "pid-hop" in rows and "pid-hover" in rows:
        comps.append(
            C.comparison(
                "endurance ratio PID hop / PID hover",
                PAPER["ratio_pidhop_hover"],
                rows["pid-hop"]["endurance_min_median"] / rows["pid-hover"]["endurance_min_median"],
                "",
            )
        )
    C.write_result(
        out,
        NAME,
        NAME,
        argv,
        args,
        comps,
        {"conditions": rows},
        {
            "soc0": soc0,
            "max_simulated_s": max_s,
            "seed": args.seed,
            "runs_per_condition": runs,
            "hop_command_m": HOP_HEIGHT,
            "hover_command_m": HOVER_HEIGHT,
            "apex_tol_m": APEX_TOL,
            "hop_gap_s": HOP_GAP_S,
            "hover_band_s": HOVER_BAND_S,
            "derating": "eta_F = eta_tau = T_ss(0.669, 1) / T_ss(0.669, soc), " f"every {DERATE_EVERY_S} s",
            "battery_wh": load_plant_spec().battery_capacity_wh,
            "actuation": C.play_actuation_label(effectiveness=False),
        },
        notes=[note],
        figures=[f"{NAME}.png"],
        tables=[f"{NAME}.json", "fig7_voltage.csv"],
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
