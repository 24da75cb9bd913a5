"""Metrics over trajectories (SPEC section 8), shared by tests, experiments, the CLI and the viewer.

All functions take numpy arrays of one environment (time along axis 0) unless noted.
Event times are interpolated between 100 Hz samples where the signal allows it, so that event
metrics are not quantised to the control step.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "ground_contacts", "touchdowns", "touchdown_speeds", "stance_intervals", "apexes",
]


def ground_contacts(foot_z: np.ndarray, tol: float = 1e-4) -> np.ndarray:
    """Boolean [T]: the foot touches the ground (foot contact point within ``tol`` of z = 0)."""
    return np.asarray(foot_z) <= tol


def touchdowns(foot_z: np.ndarray, tol: float = 1e-4) -> np.ndarray:
    """Sample indices k where the foot is airborne at k - 1 and on the ground at k."""
    g = ground_contacts(foot_z, tol)
    return np.nonzero(~g[:-1] & g[1:])[0] + 1


def touchdown_speeds(v_z: np.ndarray, foot_z: np.ndarray, accel: float | np.ndarray = -9.81,
                     tol: float = 1e-4) -> np.ndarray:
    """Vertical speed at each touchdown [m/s] (positive numbers).

    ``accel``: the vertical acceleration in flight [m/s^2], a scalar or one value per sample.
    The last airborne sample (foot height h, vertical speed v) is extrapolated to the ground at
    constant acceleration ``accel`` (gravity for a passive drop): |v_td| = sqrt(v^2 - 2 a h).
    Without this the 100 Hz sampling would under-read a 4 m/s touchdown by up to 0.1 m/s.
    """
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
            m = k + int(np.argmax(z[k:j + 1]))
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
