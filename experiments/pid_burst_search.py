"""Gains for the phase-scheduled PID that give its hop the minimum-energy shape: a seeded random search.

    python experiments/pid_burst_search.py                  # 120 + 3 x 50 evaluations (about 15 min on one core)
    python experiments/pid_burst_search.py --test           # 3 + 1 x 2 short evaluations (seconds)
    python experiments/pid_burst_search.py --gains-out assets/pid_burst.json   # the shipped file

Not a figure of the paper. The open-loop minimum-energy hop (``warphop min-energy-hop``,
docs/min_energy.md) commands a full-duty burst just before and through the stance, a partial-duty
tail into the first ~0.3 s of flight and almost nothing in the rest of the flight. The paper's PID
(§III-A) can be given that shape with its own gains, with no new logic:

* ``contact_on_z`` above the touchdown height (0.31-0.36 m instead of 0.291 m), so its stance
  phase starts 10-20 ms before the foot touches, as the optimum's burst does;
* ``stance_u`` = 1: the stance phase is the full-duty burst;
* ``rebound_vz`` negative (-0.3 to -2.5 m/s): the burst ends, and the pulse starts, while the body
  still moves down;
* ``pulse_u`` 0.38-0.6 for ``pulse_s`` 0.2-0.4 s: the pulse is the partial-duty tail, still lengthened
  or shortened by the apex feedback;
* ``aerial_u`` 0.03-0.1 instead of 0.15: less thrust in the climb's end and the descent, where it
  does negative or little work. It cannot go to zero: the attitude loop's corrections are added to
  it and clipped at zero, and below about 0.05 the loop loses the authority to land level.

Search: ``--global`` draws uniform in those ranges (and ``pulse_max_s`` 0.4-0.8 s, ``apex_kp``
0.2-0.7 s/m, ``apex_ki`` 0.03-0.2 s/m; ``contact_off_z`` = ``contact_on_z`` + 5 mm, ``pulse_min_s``
0.01 s); then ``--rounds`` rounds of ``--local`` draws around the best so far, each gain times
exp(0.15 N(0, 1)) (``contact_on_z`` plus 1 cm N(0, 1)), the landing and attitude gains included.
Every draw is scored by ``warphop evaluate --per-height 4`` (1.0-1.5 m, 24 seeded drops, play
actuation, 15 s): it is *feasible* if all 24 drops sustain hopping and the mean apex error is at
most ``--max-apex-error`` at every height; the best is the feasible draw with the least mean cycle
power. The best is then evaluated once more with the training randomisation (delay, tau_m,
effectiveness, §II-C; seeds 0 and 1), which is what a behaviour clone of it meets in the env.

Writes pid_burst_search.json (every draw: gains, sustained fraction, power, F_z/(m g), apex error
per height; the best and its randomised evaluation), pid_burst_search.png (power against the worst
height's apex error, feasible draws marked) and, with ``--gains-out``, the best as a gains file
(``--controller pid:FILE``).
"""

from __future__ import annotations

import pathlib
import sys
import tempfile

import _common as C

NAME = "pid_burst_search"
GLOBAL_RANGES = {
    "contact_on_z": (0.31, 0.36),
    "rebound_vz": (-2.5, -0.3),
    "pulse_u": (0.38, 0.6),
    "pulse_s": (0.2, 0.4),
    "aerial_u": (0.03, 0.1),
    "pulse_max_s": (0.4, 0.8),
    "apex_kp": (0.2, 0.7),
    "apex_ki": (0.03, 0.2),
}
"""Uniform ranges of the global draws (the rest of the gains: the paper's)."""
LOCAL_KEYS = tuple(GLOBAL_RANGES) + ("landing_kp", "landing_kv", "tilt_per_speed", "att_gain")
"""Gains the local rounds perturb."""
FIXED = {"stance_u": 1.0, "pulse_min_s": 0.01}
"""Gains every draw shares: the stance is the full-duty burst; the tail may shrink to one step."""
HYSTERESIS_M = 0.005
"""contact_off_z - contact_on_z [m] (choice; the paper's band, 0.291-0.295 m, is 4 mm wide)."""
LOCAL_SCALE = 0.15
"""Log-normal scale of the local perturbations."""


def complete(g: dict) -> dict:
    """A draw's gains with the shared ones and the hysteresis added, bounded to valid values."""
    g = dict(g)
    g["pulse_u"] = min(g["pulse_u"], 1.0)
    g["aerial_u"] = min(g["aerial_u"], 0.3)
    g["pulse_max_s"] = max(g["pulse_max_s"], g.get("pulse_s", 0.0), FIXED["pulse_min_s"])
    g.update(FIXED, contact_off_z=g["contact_on_z"] + HYSTERESIS_M)
    return g


def score(gains: dict, per_height: int, duration: float, heights, randomize: bool = False, seed: int = 0) -> dict:
    """``warphop evaluate`` of the PID with these gains: sustained fraction, cycle power, F_z/(m g),
    mean apex error per height."""
    from warphop.pid.config import PIDConfig, save_gains
    from warphop.rl.evaluate import evaluate

    with tempfile.TemporaryDirectory() as d:
        path = pathlib.Path(d) / "gains.json"
        save_gains(path, PIDConfig().replace(**gains))
        _, m = evaluate(f"pid:{path}", heights=heights, per_height=per_height, duration=duration, randomize=randomize, seed=seed)
    s = m["summary"]
    return {
        "sustained": float(s["sustained_fraction"]),
        "power_w": float(s["cycle_power_mean"]),
        "thrust_ratio": float(s["cycle_thrust_ratio_mean"]),
        "apex_error_m": {k: float(v["apex_error_mean"]) for k, v in s["per_target"].items()},
    }


def feasible(r: dict, max_err: float) -> bool:
    return r["sustained"] == 1.0 and max(r["apex_error_m"].values()) <= max_err


def search(
    n_global: int, rounds: int, n_local: int, seed: int, max_err: float, per_height: int, duration: float, heights, log=C.log
):
    """Every draw (dicts with ``stage``, ``gains`` and the scores) and the index of the best."""
    import numpy as np

    from warphop.pid.config import PIDConfig

    rng = np.random.default_rng(seed)
    draws, best = [], None

    def add(stage, g):
        nonlocal best
        g = complete(g)
        r = {"stage": stage, "gains": g, **score(g, per_height, duration, heights)}
        r["feasible"] = feasible(r, max_err)
        draws.append(r)
        if r["feasible"] and (best is None or r["power_w"] < draws[best]["power_w"]):
            best = len(draws) - 1
        log(
            f"{stage:8s} {len(draws):4d}: sustained {r['sustained']:.2f}, {r['power_w']:.2f} W, "
            f"worst apex error {max(r['apex_error_m'].values()):.3f} m"
            + (f"; best {draws[best]['power_w']:.2f} W" if best is not None else "")
        )

    for _ in range(n_global):
        add("global", {k: float(rng.uniform(*lim)) for k, lim in GLOBAL_RANGES.items()})
    for k in range(rounds):
        if best is None:
            log(f"round {k}: no feasible draw yet, the local round draws around the paper's gains")
        centre = PIDConfig().replace(**(draws[best]["gains"] if best is not None else {}))
        for _ in range(n_local):
            g = {}
            for key in LOCAL_KEYS:
                v = getattr(centre, key)
                if key == "contact_on_z":
                    g[key] = float(np.clip(v + 0.01 * rng.normal(), 0.30, 0.37))
                else:
                    g[key] = float(v * np.exp(LOCAL_SCALE * rng.normal()))
            add(f"local{k}", g)
    return draws, best


def figure(draws: list, best, max_err: float, path) -> None:
    plt = C.pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    for ok, style, label in ((False, "x", "infeasible"), (True, "o", "feasible (24/24, apex error bound)")):
        pts = [(max(r["apex_error_m"].values()), r["power_w"]) for r in draws if r["feasible"] == ok]
        if pts:
            ax.plot(*zip(*pts), style, ms=4, alpha=0.6, label=label)
    if best is not None:
        b = draws[best]
        ax.plot(max(b["apex_error_m"].values()), b["power_w"], "r*", ms=14, label=f"best: {b['power_w']:.2f} W")
    ax.axvline(max_err, color="0.5", ls=":", lw=1)
    ax.set_xscale("log")
    ax.set_xlabel("worst height's mean apex error [m]")
    ax.set_ylabel("mean cycle power, 24 drops [W]")
    ax.set_title("PID gains with the minimum-energy hop's shape: random search", fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None) -> int:
    ap = C.parser(NAME, __doc__)
    ap.add_argument("--global", dest="n_global", type=int, default=None, help="uniform draws (default 120; --test 3)")
    ap.add_argument("--rounds", type=int, default=None, help="local rounds (default 3; --test 1)")
    ap.add_argument("--local", dest="n_local", type=int, default=None, help="draws per local round (default 50; --test 2)")
    ap.add_argument("--max-apex-error", type=float, default=0.06, help="feasibility bound per height [m] (default 0.06)")
    ap.add_argument("--gains-out", default=None, help="write the best draw as a PID gains file here")
    args = ap.parse_args(argv)
    n_global = args.n_global if args.n_global is not None else (3 if args.test else 120)
    rounds = args.rounds if args.rounds is not None else (1 if args.test else 3)
    n_local = args.n_local if args.n_local is not None else (2 if args.test else 50)
    if n_global < 1 or rounds < 0 or n_local < 1:
        raise SystemExit(f"--global must be >= 1, --rounds >= 0 and --local >= 1, got {n_global}, {rounds}, {n_local}")
    if not 0.0 < args.max_apex_error < 1.0:
        raise SystemExit(f"--max-apex-error must be in (0, 1) m, got {args.max_apex_error}")
    out = C.setup(args)
    # --test: one height, one drop, 4 s (the sustained criterion needs apexes after 2 s)
    heights, per_height, duration = ((1.2,), 1, 4.0) if args.test else ((1.0, 1.1, 1.2, 1.3, 1.4, 1.5), 4, 15.0)
    max_err = 1.0 if args.test else args.max_apex_error
    draws, best = search(n_global, rounds, n_local, args.seed, max_err, per_height, duration, heights)
    randomized = None
    if best is not None and not args.test:
        randomized = {str(s): score(draws[best]["gains"], per_height, duration, heights, True, s) for s in (0, 1)}
        for s, r in randomized.items():
            C.log(f"best, randomised actuation (seed {s}): sustained {r['sustained']:.2f}, {r['power_w']:.2f} W")
    figure(draws, best, max_err, pathlib.Path(out) / f"{NAME}.png")
    if args.gains_out and best is not None:
        from warphop.pid.config import PIDConfig, save_gains

        meta = {
            "made_by": C.command_line(NAME, sys.argv[1:] if argv is None else argv),
            "evaluate_per_height_4": {k: v for k, v in draws[best].items() if k not in ("gains", "stage")},
            "evaluate_randomized": randomized,
        }
        save_gains(args.gains_out, PIDConfig().replace(**draws[best]["gains"]), meta)
        C.log(f"wrote {args.gains_out}")
    payload = {
        "config": {
            "global": n_global,
            "rounds": rounds,
            "local": n_local,
            "max_apex_error_m": max_err,
            "heights_m": list(heights),
            "per_height": per_height,
            "duration_s": duration,
            "ranges": GLOBAL_RANGES,
            "fixed": FIXED,
        },
        "best": None if best is None else {"index": best, **draws[best], "randomized": randomized},
        "draws": draws,
        "figures": [f"{NAME}.png"],
    }
    C.write_study(pathlib.Path(out), NAME, argv, args, payload)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
