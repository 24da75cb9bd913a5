"""Fig. 3 of the paper: electrical power and rotor thrust over consecutive 1.2 m hopping cycles, PPO vs PID.

    python experiments/fig2_power_cycles.py                       # full: 15 s records, 6 PPO / 5 PID cycles
    python experiments/fig2_power_cycles.py --test                # 5 s, 2 cycles each (seconds)
    python experiments/fig2_power_cycles.py --policy runs/x/policy.pt

Paper (§IV-A): over consecutive 1.2 m cycles the PPO stack draws 11.27 +- 0.78 W at
F_z/(m g) = 0.287 +- 0.028, the tuned PID 16.26 +- 0.30 W at 0.572 +- 0.012 (30.7 % less power,
49.8 % less normalised thrust), mean +- SD over six PPO and five PID cycle averages.

Here: one hopper per stack under the play actuation (delay 3 steps, tau_m 0.125 s, unit
effectiveness), start at rest at (0, 0, 1.0) m, command (0, 0, 1.2) m. Cycles run between
successive lowest-height points (warphop.metrics.cycle_boundaries, paper §III-B); the first boundary at
or after t = 2 s is B1 (the drop and the first bounces are left out), and the next six (PPO) / five
(PID) cycles are averaged. Power is the electrical plant's P_elec = V_bat I (the "measured"
power; docs/power.md); F_z/(m g) is the sum of the four thrust-map forces over the total mass's weight.

Writes fig2_power_cycles.png (height, power and F_z/(m g) with the boundaries B1..., per-cycle
means), fig2_power_cycles.json (comparisons with the paper, per-cycle values), fig2_cycles.csv
(one row per cycle) and the two trajectories as .npz (warphop.trajectory format).
"""

from __future__ import annotations

import sys

import _common as C
import _explain as E

NAME = "fig2_power_cycles"
PAPER = {
    "PPO": {"power_w": (11.27, 0.78), "thrust_ratio": (0.287, 0.028), "cycles": 6},
    "PID": {"power_w": (16.26, 0.30), "thrust_ratio": (0.572, 0.012), "cycles": 5},
    "power_reduction_pct": 30.7,
    "thrust_reduction_pct": 49.8,
}
HEIGHT = 1.2


def cycle_table(arrays: dict, n_cycles: int, t_start: float, mass: float, g: float) -> dict:
    """Per-cycle means of plant power [W] and F_z/(m g) of environment 0 over ``n_cycles``
    consecutive cycles from the first lowest point at or after ``t_start`` [s]."""
    import numpy as np

    from warphop import metrics

    t = arrays["t"]
    z, c = arrays["p"][:, 0, 2], arrays["contact"][:, 0]
    b = metrics.cycle_boundaries(z, c)
    b = b[t[b] >= t_start][: n_cycles + 1]
    P = arrays["power_plant"][:, 0]
    fr = metrics.thrust_ratio(arrays["thrust"][:, 0], mass, g)
    pc = metrics.cycle_means(P, b) if len(b) > 1 else np.zeros(0)
    fc = metrics.cycle_means(fr, b) if len(b) > 1 else np.zeros(0)
    return {
        "boundaries_s": t[b].tolist(),
        "boundary_idx": b.tolist(),
        "cycle_power_w": pc.tolist(),
        "cycle_thrust_ratio": fc.tolist(),
        "power_w": C.mean_sd(pc),
        "thrust_ratio": C.mean_sd(fc),
        "cycles": int(len(pc)),
        "period_s": float(np.mean(np.diff(t[b]))) if len(b) > 1 else float("nan"),
    }


def figure(records: dict, tables: dict, mass: float, g: float, path) -> None:
    from warphop import metrics

    plt = C.pyplot()
    labels = list(records)
    fig, axes = plt.subplots(3, len(labels), figsize=(6.0 * len(labels), 7.0), squeeze=False, sharey="row")
    for j, lab in enumerate(labels):
        a, tab = records[lab], tables[lab]
        t = a["t"]
        b = tab["boundary_idx"]
        lo, hi = (b[0], b[-1]) if len(b) > 1 else (0, len(t) - 1)
        pad = int(0.3 / (t[1] - t[0]))
        sl = slice(max(lo - pad, 0), min(hi + pad, len(t) - 1) + 1)
        series = [
            (a["p"][:, 0, 2], "z [m]"),
            (a["power_plant"][:, 0], "P_elec [W] (plant)"),
            (metrics.thrust_ratio(a["thrust"][:, 0], mass, g), "F_z / (m g)"),
        ]
        for r, (y, ylab) in enumerate(series):
            ax = axes[r, j]
            ax.plot(t[sl], y[sl], lw=0.9, color="C0" if lab.startswith("PPO") else "C1")
            for k, i in enumerate(b):
                ax.axvline(t[i], color="0.5", ls="--", lw=0.7)
                if r == 0:
                    ax.text(t[i], 1.02, f"B{k + 1}", transform=ax.get_xaxis_transform(), ha="center", fontsize=8)
            if r == 1:
                vals = tab["cycle_power_w"]
            elif r == 2:
                vals = tab["cycle_thrust_ratio"]
            else:
                vals = []
            for k, v in enumerate(vals):
                ax.hlines(v, t[b[k]], t[b[k + 1]], color="k", lw=1.6)
            if r == 1:
                m, s = tab["power_w"]
                ax.text(
                    0.02,
                    0.92,
                    f"cycle mean {m:.2f} +- {s:.2f} W (n = {tab['cycles']})",
                    transform=ax.transAxes,
                    fontsize=8,
                    va="top",
                    bbox=dict(fc="w", ec="0.7"),
                )
            if r == 2:
                m, s = tab["thrust_ratio"]
                ax.text(
                    0.02,
                    0.92,
                    f"cycle mean {m:.3f} +- {s:.3f}",
                    transform=ax.transAxes,
                    fontsize=8,
                    va="top",
                    bbox=dict(fc="w", ec="0.7"),
                )
            if j == 0:
                ax.set_ylabel(ylab)
        axes[0, j].set_title(lab, pad=14)
        axes[0, j].axhline(HEIGHT, color="k", ls=":", lw=0.8)
        axes[-1, j].set_xlabel("t [s]")
    fig.suptitle(
        f"Power and thrust over consecutive {HEIGHT} m cycles (B: lowest-point cycle boundaries; " "black bars: per-cycle means)",
        fontsize=10,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


# ---- the report's sentences -------------------------------------------------------------------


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


def explain(r: dict, verdicts) -> list[str]:
    """The sentences REPORT.md prints under this result (``r``: its result file; ``verdicts``:
    the report's verdict rules, experiments/_explain.py)."""
    pp, pd_ = E.ours(r, "PPO cycle power"), E.ours(r, "PID cycle power")
    fp, fd = E.ours(r, "PPO F_z/(m g), mean"), E.ours(r, "PID F_z/(m g), mean")
    out = []
    if E.ok(pd_, fd):
        out.append(
            f"The simulated PID draws {pd_:.2f} W at F_z/(m g) = {fd:.3f} (paper {E.paper(r, 'PID cycle power'):.2f} W "
            f"at {E.paper(r, 'PID F_z/(m g), mean'):.3f}): its cycle power {verdicts.phrase('PID cycle power')}, its "
            f"normalised thrust {verdicts.phrase('PID F_z/(m g), mean')}."
        )
        at = _aerial_thrust()
        if at:
            u, pu, ps, x = at
            out.append(
                f"The PID's aerial collective u = {u:.2f} gives 4 F(u)/(m g) = {x:.3f} through the thrust map; "
                f"the cycle mean of {fd:.3f} also holds its {ps:.2f} s rebound pulse at u = {pu:.2f} and the "
                "stance."
            )
    if E.ok(pp, pd_, fp, fd):
        dp, df = 100 * (1 - pp / pd_), 100 * (1 - fp / fd)
        line = (
            f"PPO draws {E.less(dp, 'cycle power')} and {E.less(df, 'normalised thrust')} than the PID (paper: "
            f"{E.paper(r, 'PPO power reduction'):.1f} % and {E.paper(r, 'PPO F_z/(m g) reduction'):.1f} % less). "
        )
        if dp > 0 and df > 0:
            line += (
                f"The direction agrees with the paper; the power reduction {verdicts.phrase('PPO power reduction')}, "
                f"the thrust reduction {verdicts.phrase('PPO F_z/(m g) reduction')}."
            )
        else:
            line += "The direction disagrees with the paper."
        out.append(line + f" The PPO policy is {E.policy_of(r)}." + E.shipped_note(r))
    return out


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    ap = C.parser(NAME, __doc__)
    ap.add_argument("--duration", type=float, default=None, help="record length [s] (default 15, --test 5)")
    args = ap.parse_args(argv)
    out = C.setup(args)
    from warphop.trajectory import save_trajectory

    duration = args.duration or (5.0 if args.test else 15.0)
    t_start = 1.0 if args.test else 2.0
    mass, g = C.mass_g()
    ppo, ppo_label, note = C.resolve_ppo(args)
    stacks = [
        (ppo_label, ppo, 2 if args.test else PAPER["PPO"]["cycles"]),
        ("PID", "pid", 2 if args.test else PAPER["PID"]["cycles"]),
    ]
    records, tables = {}, {}
    for lab, spec, n in stacks:
        if spec is None:
            continue
        spec = C.spec_at(spec, HEIGHT)
        a = C.play_record(spec, (0.0, 0.0, HEIGHT), (0.0, 0.0, 1.0), duration, args.seed, args.progress, lab)
        records[lab] = a
        tables[lab] = cycle_table(a, n, t_start, mass, g)
        save_trajectory(
            out / f"fig2_{'ppo' if lab.startswith('PPO') else 'pid'}.npz",
            {k: v for k, v in a.items() if k != "meta"},
            {
                "controller": C.spec_label(spec),
                "seed": args.seed,
                "protocol": "play",
                "target": [0, 0, HEIGHT],
                "init_pos": [0, 0, 1.0],
                "dt": float(a["t"][1] - a["t"][0]),
            },
        )
        tab = tables[lab]
        C.log(
            f"{lab:8s} {tab['cycles']} cycles: {tab['power_w'][0]:.2f} +- {tab['power_w'][1]:.2f} W, "
            f"F_z/(m g) {tab['thrust_ratio'][0]:.3f} +- {tab['thrust_ratio'][1]:.3f}, period {tab['period_s']:.3f} s"
        )
    figure(records, tables, mass, g, out / f"{NAME}.png")
    rows = []
    for lab, tab in tables.items():
        for k, (p, f) in enumerate(zip(tab["cycle_power_w"], tab["cycle_thrust_ratio"])):
            rows.append([lab, k + 1, tab["boundaries_s"][k], tab["boundaries_s"][k + 1], p, f])
    C.write_csv(out / "fig2_cycles.csv", ["stack", "cycle", "t_start_s", "t_end_s", "power_w", "thrust_ratio"], rows)

    comps = []
    for lab, key in ((ppo_label, "PPO"), ("PID", "PID")):
        if lab not in tables:
            continue
        tab = tables[lab]
        comps.append(
            C.comparison(
                f"{key} cycle power, mean (SD)", list(PAPER[key]["power_w"]), list(tab["power_w"]), "W", f"{tab['cycles']} cycles"
            )
        )
        comps.append(
            C.comparison(
                f"{key} F_z/(m g), mean (SD)",
                list(PAPER[key]["thrust_ratio"]),
                list(tab["thrust_ratio"]),
                "",
                f"{tab['cycles']} cycles",
            )
        )
    if ppo_label in tables and "PID" in tables:
        pp, pd_ = tables[ppo_label]["power_w"][0], tables["PID"]["power_w"][0]
        fp, fd = tables[ppo_label]["thrust_ratio"][0], tables["PID"]["thrust_ratio"][0]
        comps.append(C.comparison("PPO power reduction vs PID", PAPER["power_reduction_pct"], 100.0 * (1 - pp / pd_), "%"))
        comps.append(C.comparison("PPO F_z/(m g) reduction vs PID", PAPER["thrust_reduction_pct"], 100.0 * (1 - fp / fd), "%"))
    C.write_result(
        out,
        NAME,
        NAME,
        argv,
        args,
        comps,
        {"stacks": tables},
        {
            "height_m": HEIGHT,
            "init_pos": [0, 0, 1.0],
            "duration_s": duration,
            "t_start_s": t_start,
            "seed": args.seed,
            "controllers": {lab: C.spec_label(C.spec_at(s, HEIGHT)) for lab, s, _ in stacks if s is not None},
            "actuation": C.play_actuation_label(),
            "power": "plant P = V I",
        },
        notes=[note],
        figures=[f"{NAME}.png"],
        tables=[f"{NAME}.json", "fig2_cycles.csv"],
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
