"""Metrics over trajectories, shared by tests, experiments, the CLI and the viewer.

All functions take numpy arrays of one environment (time along axis 0) unless noted.
Event times are interpolated between 100 Hz samples where the signal allows it, so that event
metrics are not quantised to the control step.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from warphop.task import TERMINATION, cycle_energy

__all__ = [
    "ground_contacts",
    "touchdowns",
    "contact_touchdowns",
    "touchdown_speeds",
    "stance_intervals",
    "apexes",
    "fell",
    "cycle_boundaries",
    "cycle_means",
    "energy_per_hop",
    "thrust_ratio",
    "landing_errors",
    "steady_excursion",
    "SustainedCriterion",
    "sustained_hopping",
    "hop_summary",
    "summarize_batch",
]


def ground_contacts(foot_z: np.ndarray, tol: float = 1e-4) -> np.ndarray:
    """Boolean [T]: the foot touches the ground (foot contact point within ``tol`` of z = 0)."""
    return np.asarray(foot_z) <= tol


def touchdowns(foot_z: np.ndarray, tol: float = 1e-4) -> np.ndarray:
    """Sample indices k where the foot is airborne at k - 1 and on the ground at k."""
    g = ground_contacts(foot_z, tol)
    return np.nonzero(~g[:-1] & g[1:])[0] + 1


def contact_touchdowns(vz_contact: np.ndarray) -> np.ndarray:
    """Sample indices k whose step had foot contact in some physics substep while the step before
    had none: the touchdowns of a record's ``vz_contact`` (NaN where a step had no foot contact)."""
    f = np.isfinite(np.asarray(vz_contact, np.float64))
    return np.nonzero(~f[:-1] & f[1:])[0] + 1


def touchdown_speeds(
    v_z: np.ndarray,
    foot_z: np.ndarray,
    accel: float | np.ndarray = -9.81,
    tol: float = 1e-4,
    vz_contact: np.ndarray | None = None,
) -> np.ndarray:
    """Vertical speed at each touchdown [m/s] (positive numbers).

    With ``vz_contact`` (the record's COM vertical velocity at the first foot-contact substep of
    each step, NaN without contact; :mod:`warphop.trajectory`) holding any value, the speed is read
    there, at the substep in which the foot meets the ground: it then depends on where and when
    the contact fires, not only on the flight. Otherwise (a backend that does not report it) the
    last airborne sample (foot height h, vertical speed v) is extrapolated to the ground at
    constant acceleration ``accel`` [m/s^2] (gravity for a passive drop; a scalar or one value per
    sample): |v_td| = sqrt(v^2 - 2 a h), which checks the flight integration only.
    """
    if vz_contact is not None and np.isfinite(np.asarray(vz_contact, np.float64)).any():
        vc = np.asarray(vz_contact, np.float64)
        return np.abs(vc[contact_touchdowns(vc)])
    k = touchdowns(foot_z, tol) - 1
    a = np.broadcast_to(np.asarray(accel, np.float64), np.shape(v_z))[k]
    v = np.asarray(v_z, np.float64)[k]
    h = np.maximum(np.asarray(foot_z, np.float64)[k], 0.0)
    return np.sqrt(np.maximum(v * v - 2.0 * a * h, 0.0))


def stance_intervals(t: np.ndarray, qs: np.ndarray, foot_z: np.ndarray) -> list[tuple[float, float]]:
    """(touchdown, lift-off) times [s] of each stance phase (leg compressed, q_s > 0).

    Event times are interpolated on the signed coordinate ``x = q_s`` in stance and ``x = -foot_z``
    in flight, which crosses zero with non-zero slope at touchdown and lift-off (q_s alone is
    clamped at zero in flight and would pin the events to samples). Phases cut by either end of
    the record are dropped.
    """
    t = np.asarray(t, np.float64)
    qs = np.asarray(qs, np.float64)
    x = np.where(qs > 1e-7, qs, -np.maximum(np.asarray(foot_z, np.float64), 0.0))
    on = qs > 1e-7
    edges = np.diff(on.astype(np.int8))
    starts = np.nonzero(edges == 1)[0]  # on[k] False, on[k + 1] True
    ends = np.nonzero(edges == -1)[0]  # on[k] True, on[k + 1] False

    def cross(k):
        x0, x1 = x[k], x[k + 1]
        f = 0.0 if x1 == x0 else float(np.clip(-x0 / (x1 - x0), 0.0, 1.0))
        return float(t[k] + f * (t[k + 1] - t[k]))

    out = []
    for k in starts:
        later = ends[ends > k]
        if len(later):
            out.append((cross(k), cross(later[0])))
    return out


def apexes(t: np.ndarray, z: np.ndarray, contact: np.ndarray) -> list[tuple[float, float]]:
    """(time, height) of each apex: the maximum of z over each flight phase between two contacts.

    Flight phases are maximal runs of ``contact == 0`` bounded by contact on both sides (a phase
    still running at the end of the record is included if z has already turned down).
    The apex height is refined by a parabola through the maximum and its neighbours.
    """
    t = np.asarray(t, np.float64)
    z = np.asarray(z, np.float64)
    c = np.asarray(contact) > 0.5
    out = []
    n = len(z)
    k = 0
    seen_contact = False
    while k < n:
        if c[k]:
            seen_contact = True
            k += 1
            continue
        j = k
        while j + 1 < n and not c[j + 1]:
            j += 1
        if seen_contact:
            m = k + int(np.argmax(z[k : j + 1]))
            closed = j + 1 < n
            if closed or (m < j):
                if 0 < m < n - 1:
                    y0, y1, y2 = z[m - 1], z[m], z[m + 1]
                    den = y0 - 2 * y1 + y2
                    off = 0.5 * (y0 - y2) / den if den < 0 else 0.0
                    off = float(np.clip(off, -1.0, 1.0))
                    out.append((float(t[m] + off * (t[1] - t[0])), float(y1 - 0.25 * (y0 - y2) * off)))
                else:
                    out.append((float(t[m]), float(z[m])))
        k = j + 1
    return out


def fell(
    z: np.ndarray, quat_wxyz: np.ndarray, z_min: float = TERMINATION.z_min, tilt_max: float = TERMINATION.tilt_max
) -> int | None:
    """First sample index where the task's termination rule fires (``warphop.task.TERMINATION``:
    z < 0.05 m or q_x^2 + q_y^2 > 0.5, paper Table III), or None."""
    q = np.asarray(quat_wxyz)
    bad = (np.asarray(z) < z_min) | (q[:, 1] ** 2 + q[:, 2] ** 2 > tilt_max)
    k = np.nonzero(bad)[0]
    return int(k[0]) if len(k) else None


def cycle_boundaries(z: np.ndarray, contact: np.ndarray) -> np.ndarray:
    """Sample index of the lowest height in each complete stance phase (a cycle runs
    between successive lowest points). Stance phases cut by either end of the record are dropped."""
    c = np.asarray(contact) > 0.5
    z = np.asarray(z)
    edges = np.diff(c.astype(np.int8))
    starts = np.nonzero(edges == 1)[0] + 1
    ends = np.nonzero(edges == -1)[0] + 1
    out = []
    for s in starts:
        later = ends[ends > s]
        if len(later):
            out.append(s + int(np.argmin(z[s : later[0]])))
    return np.asarray(out, dtype=np.int64)


def cycle_means(x: np.ndarray, boundaries: np.ndarray) -> np.ndarray:
    """Mean of ``x`` [T] over each cycle [b_k, b_{k+1}); shape (len(boundaries) - 1,)."""
    x = np.asarray(x, np.float64)
    return np.asarray([x[a:b].mean() for a, b in zip(boundaries[:-1], boundaries[1:])])


def energy_per_hop(power: np.ndarray, z: np.ndarray, contact: np.ndarray, dt: float) -> tuple[float, int]:
    """(energy per hop [J], hops): the task's definition (``warphop.task.cycle_energy``), the plant
    energy between the first and the last of the :func:`cycle_boundaries` (lowest points of
    stance, paper §III-B) over the complete cycles between them; (nan, 0) without a complete cycle."""
    return cycle_energy(power, cycle_boundaries(z, contact), dt)


def thrust_ratio(thrust: np.ndarray, mass: float, g: float) -> np.ndarray:
    """F_z / (m g) from per-motor thrusts [..., 4] [N] (paper §III-B, through the thrust map)."""
    return np.asarray(thrust, np.float64).sum(-1) / (mass * g)


def landing_errors(p: np.ndarray, contact: np.ndarray, target_xy) -> np.ndarray:
    """Radial distance [m] of the COM from the xy target at each touchdown that follows a lift-off
    (the next post-liftoff contact). The first contact of a drop is not a landing."""
    c = np.asarray(contact) > 0.5
    k = np.nonzero(~c[:-1] & c[1:])[0] + 1
    first_lift = np.nonzero(c[:-1] & ~c[1:])[0]
    if len(first_lift) == 0:
        return np.zeros(0)
    k = k[k > first_lift[0]]
    d = np.asarray(p)[k, :2] - np.asarray(target_xy, np.float64)[:2]
    return np.linalg.norm(d, axis=1)


def steady_excursion(t: np.ndarray, z: np.ndarray, t0: float = 2.0, t1: float = 15.0) -> float:
    """Delta z_steady = P95 - P5 of z over t0 <= t <= t1 [m] (the ablation's Fig. 9 metric)."""
    t = np.asarray(t)
    m = (t >= t0) & (t <= t1 + 1e-9)
    if not m.any():
        return float("nan")
    zz = np.asarray(z)[m]
    return float(np.percentile(zz, 95) - np.percentile(zz, 5))


@dataclasses.dataclass
class SustainedCriterion:
    """Thresholds of the sustained-target-hopping classification: the paper's criterion is behavioural,
    these numbers are this library's choice (docs/ppo.md)."""

    t_start: float = 2.0
    """Ignore apexes before this time [s] (the drop and the first bounces)."""
    max_gap: float = 1.5
    """At least one apex per this many seconds after ``t_start`` [s]."""
    apex_tol: float = 0.25
    """Every counted apex within this distance of the commanded height [m]."""


def sustained_hopping(t, z, contact, quat_wxyz, target_z: float, crit: SustainedCriterion | None = None) -> tuple[bool, str]:
    """(passed, reason): the whole record without a fall, with repeated apexes (no gap longer than
    ``max_gap`` from ``t_start`` to the end) each within ``apex_tol`` of ``target_z``."""
    crit = crit or SustainedCriterion()
    t = np.asarray(t)
    k = fell(z, quat_wxyz)
    if k is not None:
        return False, f"fell at t = {t[k]:.2f} s"
    ap = [(ta, za) for ta, za in apexes(t, z, contact) if ta >= crit.t_start]
    if not ap:
        return False, "no apex after t_start"
    times = np.asarray([crit.t_start] + [a[0] for a in ap] + [float(t[-1])])
    gap = float(np.max(np.diff(times)))
    if gap > crit.max_gap:
        return False, f"no apex for {gap:.2f} s"
    err = max(abs(za - target_z) for _, za in ap)
    if err > crit.apex_tol:
        return False, f"apex {err:.3f} m from the command"
    return True, "sustained"


def hop_summary(arrays: dict, env: int, mass: float, g: float, crit: SustainedCriterion | None = None) -> dict:
    """Every metric of environment ``env`` of a trajectory (the arrays of
    :mod:`warphop.trajectory`): sustained classification, apex statistics and error, Delta z_steady,
    cycle-averaged plant power and F_z/(m g), energy per hop [J] (the task's definition over the
    same cycles), landing errors, touchdown speeds."""
    crit = crit or SustainedCriterion()
    t = arrays["t"]
    p, c, q = arrays["p"][:, env], arrays["contact"][:, env], arrays["q"][:, env]
    z = p[:, 2]
    tgt = arrays["target"][0, env]
    ok, why = sustained_hopping(t, z, c, q, float(tgt[2]), crit)
    ap = np.asarray([za for ta, za in apexes(t, z, c) if ta >= crit.t_start])
    b = cycle_boundaries(z, c)
    b = b[t[b] >= crit.t_start] if len(b) else b
    out = {
        "sustained": ok,
        "reason": why,
        "target_z": float(tgt[2]),
        "apex_count": int(len(ap)),
        "apex_mean": float(ap.mean()) if len(ap) else float("nan"),
        "apex_std": float(ap.std()) if len(ap) else float("nan"),
        "apex_error_mean": float(np.abs(ap - tgt[2]).mean()) if len(ap) else float("nan"),
        "apex_bias": float((ap - tgt[2]).mean()) if len(ap) else float("nan"),
        "dz_steady": steady_excursion(t, z, crit.t_start, float(t[-1])),
        "cycles": int(max(len(b) - 1, 0)),
        "thrust_ratio_mean": float(thrust_ratio(arrays["thrust"][:, env], mass, g)[t >= crit.t_start].mean()),
    }
    if "power_plant" in arrays:
        P = arrays["power_plant"][:, env]
        cyc = cycle_means(P, b) if len(b) > 1 else np.zeros(0)
        out["cycle_power_mean"] = float(cyc.mean()) if len(cyc) else float(P[t >= crit.t_start].mean())
        out["power_mean"] = float(P[t >= crit.t_start].mean())
        out["energy_per_hop"] = cycle_energy(P, b, float(t[1] - t[0]))[0] if len(t) > 1 else float("nan")
    out["cycle_thrust_ratio_mean"] = (
        float(cycle_means(thrust_ratio(arrays["thrust"][:, env], mass, g), b).mean()) if len(b) > 1 else float("nan")
    )
    le = landing_errors(p, c, tgt)
    out["landing_error_mean"] = float(le.mean()) if len(le) else float("nan")
    out["landings"] = int(len(le))
    vc = arrays["vz_contact"][:, env] if "vz_contact" in arrays else None
    td = touchdown_speeds(arrays["v"][:, env, 2], arrays["foot"][:, env, 2], vz_contact=vc)
    out["touchdown_speed_mean"] = float(td[1:].mean()) if len(td) > 1 else float("nan")
    return out


def _nanmean(vals) -> float:
    """Mean over the finite values; NaN (without a warning) when there are none."""
    v = np.asarray(vals, np.float64)
    v = v[np.isfinite(v)]
    return float(v.mean()) if len(v) else float("nan")


def summarize_batch(arrays: dict, mass: float, g: float, crit: SustainedCriterion | None = None) -> dict:
    """:func:`hop_summary` of every environment plus aggregates (sustained fraction, means over the
    sustained environments, and per commanded height)."""
    n = arrays["p"].shape[1]
    per = [hop_summary(arrays, i, mass, g, crit) for i in range(n)]
    keys = list(dict.fromkeys(k for r in per for k, v in r.items() if isinstance(v, float)))
    agg = {"num_envs": n, "sustained_fraction": float(np.mean([r["sustained"] for r in per]))}
    for k in keys:
        vals = np.asarray([r.get(k, float("nan")) for r in per], np.float64)
        agg[k] = float(np.nanmean(vals)) if np.isfinite(vals).any() else float("nan")
    by_h: dict = {}
    for r in per:
        by_h.setdefault(f"{r['target_z']:.2f}", []).append(r)
    agg["per_target"] = {
        h: {
            "n": len(rs),
            "sustained_fraction": float(np.mean([r["sustained"] for r in rs])),
            "apex_mean": _nanmean([r["apex_mean"] for r in rs]),
            "apex_error_mean": _nanmean([r["apex_error_mean"] for r in rs]),
        }
        for h, rs in sorted(by_h.items())
    }
    return {"summary": agg, "envs": per}
