"""Fig. 4 of the paper: COM vertical velocity from apex to maximum compression, PPO vs PID, with the ballistic prediction.

    python experiments/fig3_descent_velocity.py            # full: 20 s records at 1.2 m, ten cycles each
    python experiments/fig3_descent_velocity.py --test     # 5 s, two cycles (seconds)

Paper (§IV-B): from apex to contact the PPO stack reaches -4.0 m/s and the PID stack -3.0 m/s;
for the apex-to-contact drop of 0.90 m the ballistic free-fall speed is sqrt(2 g 0.90) = 4.20 m/s,
so PPO descends nearly ballistically and PID brakes with thrust; (4.0 / 3.0)^2 = 1.78 is the
touchdown kinetic-energy ratio. Mean +- 1 SD over ten consecutive complete cycles of the Fig. 3 record.

Here: the Fig. 3 protocol (play actuation, start (0, 0, 1.0) m, command 1.2 m, same seed, so the
first 15 s are Fig. 3's record) run for 20 s. For each of ten consecutive cycles from t = 2 s:
apex = maximum of z in the flight phase (warphop.metrics.apexes), maximum compression = maximum
of q_s in the stance that follows; the phase axis is normalised apex (0 %) -> maximum compression
(100 %), v_z is interpolated onto 101 phase points. The touchdown velocity is the COM vertical
velocity the simulator records at the first physics substep in which the foot meets the ground
(``vz_contact`` of warphop.trajectory); the touchdown time and height are where the last airborne
sample, extrapolated at its flight acceleration, puts the foot on the ground. Ballistic
prediction: v_free = -sqrt(2 g (z_apex - z)) at the height z reached at each phase point until
touchdown, i.e. sqrt(2 g dh) at touchdown with dh = z_apex - z_touchdown. It is context for the
touchdown rows (how much of the free-fall speed the thrust removes), not a comparison row: our
sqrt(2 g dh) against the paper's restates our apex height against the paper's.

Writes fig3_descent_velocity.png, fig3_descent_velocity.json and fig3_cycles.csv.
"""

from __future__ import annotations

import sys
import warnings

import _common as C
import _explain as E

NAME = "fig3_descent_velocity"
PAPER = {"PPO": -4.0, "PID": -3.0, "ballistic": -4.20, "drop_m": 0.90, "energy_ratio": 1.78, "cycles": 10}
HEIGHT = 1.2
PHASE = 101


def descent_cycles(arrays: dict, n_cycles: int, t_start: float, g: float) -> dict:
    """Per-cycle descent data of environment 0: v_z on the normalised phase axis [m/s] (n, 101),
    touchdown phase and velocity, apex and touchdown heights, the ballistic prediction."""
    import numpy as np

    from warphop import metrics

    t = arrays["t"]
    z, vz, c = arrays["p"][:, 0, 2], arrays["v"][:, 0, 2], arrays["contact"][:, 0]
    vc = arrays["vz_contact"][:, 0] if "vz_contact" in arrays else np.full(len(t), np.nan)
    substep = bool(np.isfinite(vc).any())
    qs, foot = arrays["qs"][:, 0], arrays["foot"][:, 0, 2]
    dt = t[1] - t[0]
    ph = np.linspace(0.0, 1.0, PHASE)
    curves, free, rows = [], [], []
    for ta, za in metrics.apexes(t, z, c):
        if ta < t_start or len(rows) >= n_cycles:
            continue
        ka = int(np.searchsorted(t, ta))
        # first sample with the foot on the ground: within 1e-4 m of it and the spring compressed (a
        # foot that ends a step a few micrometres above the ground is still in flight)
        on = np.nonzero((foot[ka:] <= 1e-4) & (qs[ka:] > 1e-7))[0]
        if not len(on):
            break
        ktd = ka + int(on[0])
        off = np.nonzero(qs[ktd:] <= 1e-7)[0]  # end of this stance
        if not len(off):
            break
        kend = ktd + int(off[0])
        kmc = ktd + int(np.argmax(qs[ktd : kend + 1]))
        # touchdown time and height: extrapolate the last airborne sample at its flight acceleration
        # (the foot moves with the body in flight); the first ground sample is already decelerated
        # by the spring. The velocity: the simulator's at the first contact substep (the step into
        # sample ktd, or the one before when the foot came down in its last substep)
        a = (vz[ktd - 1] - vz[ktd - 2]) / dt
        v0, h = vz[ktd - 1], max(foot[ktd - 1], 0.0)
        v_par = -np.sqrt(max(v0 * v0 - 2.0 * a * h, 0.0))
        tau = (v_par - v0) / a if abs(a) > 1e-6 else h / max(-v0, 1e-6)
        k_sub = next((k for k in (ktd - 1, ktd) if np.isfinite(vc[k]) and not np.isfinite(vc[k - 1])), None)
        if substep and k_sub is None:
            raise RuntimeError(f"no first contact substep recorded at the touchdown near t = {t[ktd]:.2f} s")
        v_td = float(vc[k_sub]) if substep else v_par
        t_td = t[ktd - 1] + tau
        z_td = z[ktd - 1] - h
        t_mc = t[kmc]
        tt = ta + ph * (t_mc - ta)
        curves.append(np.interp(tt, t, vz))
        # free fall from the apex to the height reached at each phase point (until touchdown)
        free.append(np.where(tt <= t_td, -np.sqrt(2 * g * np.maximum(za - np.interp(tt, t, z), 0.0)), np.nan))
        rows.append(
            {
                "t_apex_s": ta,
                "z_apex_m": za,
                "t_touchdown_s": float(t_td),
                "z_touchdown_m": float(z_td),
                "v_touchdown_mps": float(v_td),
                "v_min_mps": float(vz[ka : kmc + 1].min()),
                "t_max_compression_s": float(t_mc),
                "qs_max_m": float(qs[kmc]),
                "touchdown_phase": float((t_td - ta) / (t_mc - ta)),
                "ballistic_v_mps": -float(np.sqrt(2 * g * max(za - z_td, 0.0))),
            }
        )
    curves = np.asarray(curves).reshape(-1, PHASE)
    free = np.asarray(free).reshape(-1, PHASE)
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # after touchdown the prediction is NaN in every cycle
        free_mean = np.nanmean(free, 0) if len(rows) else np.zeros(0)
    out = {
        "cycles": rows,
        "n": len(rows),
        "phase": ph.tolist(),
        "v_mean": curves.mean(0).tolist() if len(rows) else [],
        "v_sd": curves.std(0, ddof=1).tolist() if len(rows) > 1 else [0.0] * PHASE,
        "ballistic_mean": free_mean.tolist(),
    }
    for k in ("v_touchdown_mps", "v_min_mps", "ballistic_v_mps", "touchdown_phase", "z_apex_m", "z_touchdown_m"):
        out[k] = C.mean_sd([r[k] for r in rows])
    out["touchdown_read"] = "first contact substep" if substep else "extrapolated from the last airborne sample"
    return out


def figure(tables: dict, path) -> None:
    import numpy as np

    plt = C.pyplot()
    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    for i, (lab, tab) in enumerate(tables.items()):
        if not tab["n"]:
            continue
        x = 100 * np.asarray(tab["phase"])
        m, s = np.asarray(tab["v_mean"]), np.asarray(tab["v_sd"])
        col = "C0" if lab.startswith("PPO") else "C1"
        ax.plot(x, m, color=col, lw=1.6, label=f"{lab} (n = {tab['n']}), touchdown {tab['v_touchdown_mps'][0]:.2f} m/s")
        ax.fill_between(x, m - s, m + s, color=col, alpha=0.25, lw=0)
        ax.plot(
            x,
            tab["ballistic_mean"],
            color=col,
            ls="--",
            lw=1.0,
            label=f"{lab} ballistic from its apex ({tab['ballistic_v_mps'][0]:.2f} m/s at touchdown)",
        )
        ax.axvline(100 * tab["touchdown_phase"][0], color=col, ls=":", lw=0.9)
    ax.axhline(PAPER["ballistic"], color="k", ls="-.", lw=0.8, label="paper: ballistic -4.20 m/s (0.90 m drop)")
    ax.set_xlabel("phase: apex (0 %) -> maximum compression (100 %)")
    ax.set_ylabel("v_z [m/s]")
    ax.legend(fontsize=7, loc="lower left")
    ax.set_title("Descent velocity, mean +- 1 SD over consecutive cycles (dotted: mean touchdown phase)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


# ---- the report's sentences -------------------------------------------------------------------


def _fig3_ballistic(r, lab):
    """The free-fall speed sqrt(2 g dh) from the stack's own apex to its touchdown [m/s] (negative),
    from the result's data: context for the touchdown row, not a row of its own."""
    for name, tab in ((r or {}).get("data") or {}).get("stacks", {}).items():
        if name.startswith("PID") == (lab == "PID"):
            b = tab.get("ballistic_v_mps")
            return E.first(b)
    return None


def explain(r: dict, verdicts) -> list[str]:
    """The sentences REPORT.md prints under this result (``r``: its result file; ``verdicts``:
    the report's verdict rules, experiments/_explain.py)."""
    out = []
    vp, vd = E.ours(r, "PPO touchdown"), E.ours(r, "PID touchdown")
    bp, bd = _fig3_ballistic(r, "PPO"), _fig3_ballistic(r, "PID")
    b_paper = (((r or {}).get("data") or {}).get("paper") or {}).get("ballistic", -4.20)
    for lab, v, b in (("PID", vd, bd), ("PPO", vp, bp)):
        if E.ok(v, b):
            out.append(
                f"{lab} touches down at {v:.2f} m/s against a ballistic {b:.2f} m/s from its own apex (paper "
                f"{E.paper(r, lab + ' touchdown'):.1f} vs {b_paper:.1f} m/s): "
                + (
                    f"its thrust in flight removes {abs(b) - abs(v):.2f} m/s of the fall; "
                    if abs(v) < abs(b)
                    else "it falls at least as fast as ballistic; "
                )
                + f"the touchdown row {verdicts.phrase(lab + ' touchdown')}."
            )
    if E.ok(vp, vd):
        dv = abs(vp) - abs(vd)
        pdv = abs(E.paper(r, "PPO touchdown")) - abs(E.paper(r, "PID touchdown"))
        out.append(
            f"PPO reaches the ground {abs(dv):.2f} m/s {'faster' if dv >= 0 else 'slower'} than the PID (paper: "
            f"{pdv:.1f} m/s faster): the direction {'agrees' if dv > 0 else 'disagrees'}; the kinetic-energy "
            f"ratio {verdicts.phrase('touchdown kinetic-energy ratio')}."
        )
    reads = {tab.get("touchdown_read") for tab in ((r or {}).get("data") or {}).get("stacks", {}).values()}
    where = (
        "the COM vertical velocity at the first physics substep in which the foot meets the ground"
        if reads == {"first contact substep"}
        else "read where the foot reaches the ground, extrapolated from the last airborne sample"
    )
    out.append(
        f"Touchdown velocities are {where}; the paper reads them from Vicon-differentiated velocity near "
        "contact. The ballistic speeds are context, not rows: ours against the paper's would only restate "
        "the apex heights."
    )
    return out


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    ap = C.parser(NAME, __doc__)
    ap.add_argument("--duration", type=float, default=None, help="record length [s] (default 20, --test 5)")
    ap.add_argument("--cycles", type=int, default=None, help="consecutive cycles (default 10, --test 2)")
    args = ap.parse_args(argv)
    out = C.setup(args)
    duration = args.duration or (5.0 if args.test else 20.0)
    n = args.cycles or (2 if args.test else PAPER["cycles"])
    t_start = 1.0 if args.test else 2.0
    _, g = C.mass_g()
    ppo, ppo_label, note = C.resolve_ppo(args)
    tables = {}
    for lab, spec in ((ppo_label, ppo), ("PID", "pid")):
        if spec is None:
            continue
        a = C.play_record(C.spec_at(spec, HEIGHT), (0.0, 0.0, HEIGHT), (0.0, 0.0, 1.0), duration, args.seed, args.progress, lab)
        tab = descent_cycles(a, n, t_start, g)
        tables[lab] = tab
        C.log(
            f"{lab:8s} {tab['n']} cycles: touchdown v_z {tab['v_touchdown_mps'][0]:.2f} +- "
            f"{tab['v_touchdown_mps'][1]:.2f} m/s, ballistic {tab['ballistic_v_mps'][0]:.2f} m/s, drop "
            f"{tab['z_apex_m'][0] - tab['z_touchdown_m'][0]:.3f} m"
        )
    figure(tables, out / f"{NAME}.png")
    C.write_csv(
        out / "fig3_cycles.csv",
        ["stack", "cycle"] + list(next(iter(tables.values()))["cycles"][0])
        if any(t["n"] for t in tables.values())
        else ["stack", "cycle"],
        [[lab, k + 1] + list(r.values()) for lab, tab in tables.items() for k, r in enumerate(tab["cycles"])],
    )
    comps = []
    for lab, key in ((ppo_label, "PPO"), ("PID", "PID")):
        if lab in tables:
            tab = tables[lab]
            comps.append(
                C.comparison(
                    f"{key} touchdown v_z",
                    PAPER[key],
                    list(tab["v_touchdown_mps"]),
                    "m/s",
                    f"mean (SD), {tab['n']} cycles, at the {tab['touchdown_read']}",
                    tol=0.3,
                )
            )
    if ppo_label in tables and "PID" in tables:
        r = (tables[ppo_label]["v_touchdown_mps"][0] / tables["PID"]["v_touchdown_mps"][0]) ** 2
        comps.append(C.comparison("touchdown kinetic-energy ratio PPO/PID", PAPER["energy_ratio"], r, ""))
    C.write_result(
        out,
        NAME,
        NAME,
        argv,
        args,
        comps,
        {"stacks": tables, "paper": PAPER},
        {
            "height_m": HEIGHT,
            "init_pos": [0, 0, 1.0],
            "duration_s": duration,
            "t_start_s": t_start,
            "cycles": n,
            "seed": args.seed,
            "controllers": {lab: C.spec_label(C.spec_at(s, HEIGHT)) for lab, s in ((ppo_label, ppo), ("PID", "pid")) if s},
            "actuation": C.play_actuation_label(),
        },
        notes=[note],
        figures=[f"{NAME}.png"],
        tables=[f"{NAME}.json", "fig3_cycles.csv"],
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
