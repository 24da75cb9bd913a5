"""How long each controller keeps hopping when the battery has weakened the thrust: constant derating.

    python experiments/derating_robustness.py              # 32 hoppers x 60 s per controller and eta (about 8 min)
    python experiments/derating_robustness.py --test       # 4 hoppers x 6 s, two etas (seconds)
    python experiments/derating_robustness.py --etas 1.0 1.04 1.08 --duration 300
    python experiments/derating_robustness.py --derate thrust   # eta on the thrust alone (eta_tau 1)

Not a figure of the paper: the measurement behind the endurance result (Fig. 8, §IV-E,
experiments/fig7_endurance.py). There the battery's sag weakens the vehicle as it discharges:
thrust and torque effectiveness eta_F = eta_tau = 1 / d(soc), from 1 at full charge to about 1.24
where the PID hop falls. Here that weakening is held constant, so a controller's tolerance of it is
measured apart from the discharge: for each eta, ``--envs`` hoppers start at (0, 0, 1.0) m commanded
to 1.2 m under the play actuation (delay 3 steps, tau_m 0.125 s) with every effectiveness set to
eta, each with its own observation noise, for ``--duration`` seconds (dynamics only, no plant).
``--derate thrust`` holds eta on the thrust alone (eta_tau 1), ``--derate torque`` on the torques
alone (eta_F 1), so the two halves of the battery's weakening are measured apart.
A hopper has failed at the first of: a fall (the env's termination rule) or no apex within 0.25 m
of the command for 3 s after t = 2 s (the endurance run's rules). The paper's training randomises
eta_F in U[0.95, 1.05] and eta_tau in U[0.9, 1.1] (§II-C).

Controllers: the hand-tuned PID, the same PID without its hop-to-hop apex integral (``apex_ki`` 0:
the PID's only memory across hops, docs/pid.md), the PID clone (assets/policy/pid_clone.pt), the
shipped PPO policy (``--policy``), the same policy inside the thrust adaptation (``adapt:ppo``,
warphop/adaptation.py: a hop-to-hop thrust gain learned from the apex error) and any ``--extra``
specs (e.g. ``ppo:runs/x/model_20.pt``).

Writes derating_robustness.json (per controller and eta: the fraction still hopping at the end,
each hopper's failure time) and derating_robustness.png (the fraction hopping against eta, one line
per controller).
"""

from __future__ import annotations

import json
import pathlib
import tempfile

import _common as C
from fig7_endurance import APEX_TOL, HOP_GAP_S  # the endurance run's failure rules

NAME = "derating_robustness"
ETAS = (1.0, 1.04, 1.08, 1.12, 1.16, 1.20, 1.24)
START, COMMAND = (0.0, 0.0, 1.0), 1.2
NO_INTEGRAL = {"apex_ki": 0.0}
"""PID gains of the variant without the hop-to-hop apex integral (the rest: the hand-tuned values)."""


def failure_times(arrays: dict) -> list[float | None]:
    """Per hopper: the time [s] of its first failure (a fall, or the last good apex before a gap of
    ``HOP_GAP_S`` without one after t = 2 s), None if it hopped to the end."""
    import numpy as np

    from warphop.metrics import apexes, fell

    t = arrays["t"]
    out = []
    for e in range(arrays["p"].shape[1]):
        z, c, q = arrays["p"][:, e, 2], arrays["contact"][:, e], arrays["q"][:, e]
        k = fell(z, q)
        t_fall = float(t[k]) if k is not None else None
        good = [ta for ta, za in apexes(t, z, c) if abs(za - COMMAND) <= APEX_TOL]
        marks = np.array([2.0] + [g for g in good if g >= 2.0] + [float(t[-1])])
        gaps = np.nonzero(np.diff(marks) > HOP_GAP_S)[0]
        t_lost = float(marks[gaps[0]]) if len(gaps) else None
        times = [x for x in (t_fall, t_lost) if x is not None]
        out.append(min(times) if times else None)
    return out


DERATE = ("both", "thrust", "torque")
"""Which effectiveness ``--derate`` holds at eta; the other stays at 1."""


def run(spec: str, eta: float, envs: int, duration: float, seed: int, derate: str = "both") -> dict:
    import numpy as np

    from warphop.rl.evaluate import _sim_for, hold_effectiveness, make_controller, play_actuation
    from warphop.rollout import run_rollout

    ctrl = make_controller(spec, seed)
    sim = _sim_for(ctrl, envs)
    play_actuation(sim)
    hold_effectiveness(sim, 1.0 if derate == "torque" else eta, 1.0 if derate == "thrust" else eta)
    a = run_rollout(sim, ctrl, duration, init_pos=START, target=(0.0, 0.0, COMMAND))
    fails = failure_times(a)
    done = [f for f in fails if f is not None]
    return {
        "eta": eta,
        "hopping_fraction": 1.0 - len(done) / envs,
        "median_failure_s": float(np.median(done)) if done else None,
        "failure_s": fails,
    }


def figure(rows: dict, duration: float, path, derate: str = "both") -> None:
    plt = C.pyplot()
    fig, ax = plt.subplots(figsize=(7.0, 4.2))
    for i, (label, r) in enumerate(rows.items()):
        style = ("o-", "s--", "^-", "D-", "v:", "P-")[i % 6]  # distinct markers: identical curves stay visible
        ax.plot([x["eta"] for x in r], [x["hopping_fraction"] for x in r], style, label=label, ms=7 - i, alpha=0.85)
    lo, hi, name = (0.9, 1.1, "eta_tau") if derate == "torque" else (0.95, 1.05, "eta_F")
    ax.axvspan(lo, hi, color="0.85", zorder=0, label=f"trained {name} (paper §II-C)")
    held = {
        "both": "thrust and torque effectiveness",
        "thrust": "thrust effectiveness (eta_tau 1)",
        "torque": "torque effectiveness (eta_F 1)",
    }[derate]
    ax.set_xlabel(f"{held} eta (F / eta applied; the battery's sag)")
    ax.set_ylabel(f"fraction still hopping after {duration:g} s")
    ax.set_ylim(-0.05, 1.05)
    ax.set_title("Constant derating: start 1.0 m, command 1.2 m, play actuation", fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None) -> int:
    ap = C.parser(NAME, __doc__)
    ap.add_argument("--etas", type=float, nargs="+", default=None, help=f"effectiveness values (default {ETAS})")
    ap.add_argument("--envs", type=int, default=None, help="hoppers per controller and eta (default 32; --test 4)")
    ap.add_argument("--duration", type=float, default=None, help="simulated seconds (default 60; --test 6)")
    ap.add_argument("--extra", nargs="*", default=[], help="further controller specs, e.g. ppo:runs/x/model_20.pt")
    ap.add_argument(
        "--derate",
        choices=DERATE,
        default="both",
        help="hold eta on thrust and torques (both), the thrust alone or the torques alone",
    )
    ap.add_argument("--only-extra", action="store_true", help="run the --extra controllers alone (no PID, clone, shipped policy)")
    args = ap.parse_args(argv)
    out = C.setup(args)
    etas = tuple(args.etas or ((1.0, 1.5) if args.test else ETAS))
    envs = args.envs or (4 if args.test else 32)
    duration = args.duration or (6.0 if args.test else 60.0)
    if envs < 1 or duration <= 2.0 or any(not 0.5 <= e <= 3.0 for e in etas):
        raise SystemExit("--envs must be >= 1, --duration > 2 s and every --etas value in [0.5, 3]")
    ppo, ppo_label, _ = C.resolve_ppo(args)
    tmp = tempfile.TemporaryDirectory()
    no_int = pathlib.Path(tmp.name) / "pid_no_apex_integral.json"
    no_int.write_text(json.dumps({"format": "warphop-pid-gains", "version": 1, "gains": NO_INTEGRAL}))
    specs = {
        "PID (hand-tuned)": "pid",
        "PID, apex integral off": f"pid:{no_int}",
        "PID clone": f"ppo:{C.ROOT / 'assets' / 'policy' / 'pid_clone.pt'}",
    }
    if ppo is not None:
        specs[f"{ppo_label} (shipped)" if ppo_label == "PPO" else ppo_label] = ppo
        specs[f"{ppo_label} + thrust adaptation"] = f"adapt:{ppo}"
    if args.only_extra:
        specs = {}
    specs.update({s: s for s in args.extra})
    rows = {}
    for label, spec in specs.items():
        rows[label] = []
        for eta in etas:
            r = run(spec, eta, envs, duration, args.seed, args.derate)
            rows[label].append(r)
            C.log(f"{label:28s} eta {eta:.2f}: {r['hopping_fraction']:.0%} hopping after {duration:g} s")
    figure(rows, duration, pathlib.Path(out) / f"{NAME}.png", args.derate)
    payload = {
        "config": {
            "envs": envs,
            "duration_s": duration,
            "etas": list(etas),
            "derate": args.derate,
            "start": START,
            "command_z_m": COMMAND,
        },
        "controllers": {k: ("pid" if v == f"pid:{no_int}" else C.spec_label(v)) for k, v in specs.items()},
        "gains": {"PID, apex integral off": NO_INTEGRAL},
        "rows": rows,
        "figures": [f"{NAME}.png"],
    }
    C.write_study(pathlib.Path(out), NAME, argv, args, payload)
    tmp.cleanup()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
