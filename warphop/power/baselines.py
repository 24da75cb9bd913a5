"""Static (memoryless) power estimators of paper Sec. II-K and the metrics of Fig. 10.

Symmetric-additive polynomial of maximum degree D with coefficients shared by the motors:

    P_D(u) = b0 + sum_{l=1..D} b_l sum_i u_i^l,    D in {1, 2, 3, 4}

For each D, ridge strengths from a fixed grid are fitted on the first 85% of the fitting record
and the one with the lowest MAE on its last 15% is kept (the model fitted on the 85%, no refit);
the intercept is not penalised. ``beta_oracle`` is the label-informed amplitude scale of Fig. 10(A):
the MAE-optimal beta for beta * P_4 on the record it is evaluated on (a weighted median).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from warphop.power.estimator import temporal_split

__all__ = ["StaticPoly", "fit_static", "metrics", "beta_oracle", "RIDGE_GRID", "threshold_mae"]

RIDGE_GRID = (0.0, 1e-6, 1e-5, 1e-4, 1e-3, 1e-2, 1e-1, 1.0, 10.0, 100.0)


@dataclasses.dataclass
class StaticPoly:
    degree: int
    coeffs: np.ndarray
    """(b0, b1, ..., bD) [W]."""
    ridge: float
    val_mae: float

    def design(self, u):
        u = np.asarray(u, np.float64)
        return np.stack([np.ones(len(u))] + [np.sum(u**k, axis=1) for k in range(1, self.degree + 1)], axis=1)

    def __call__(self, u) -> np.ndarray:
        return self.design(u) @ self.coeffs


def _ridge(A, y, lam):
    reg = lam * np.eye(A.shape[1])
    reg[0, 0] = 0.0
    return np.linalg.solve(A.T @ A + reg, A.T @ y)


def fit_static(u, p, degree: int, grid=RIDGE_GRID, val_fraction: float = 0.15) -> StaticPoly:
    u = np.asarray(u, np.float64)
    p = np.asarray(p, np.float64)
    tr, va = temporal_split(len(p), val_fraction)
    best = None
    for lam in grid:
        m = StaticPoly(degree, np.zeros(degree + 1), float(lam), np.inf)
        m.coeffs = _ridge(m.design(u[tr]), p[tr], lam)
        m.val_mae = float(np.mean(np.abs(m(u[va]) - p[va])))
        if best is None or m.val_mae < best.val_mae:
            best = m
    return best


def metrics(pred, meas) -> dict:
    pred, meas = np.asarray(pred, np.float64), np.asarray(meas, np.float64)
    e = pred - meas
    ss = np.sum((meas - meas.mean()) ** 2)
    return {
        "mae": float(np.mean(np.abs(e))),
        "rmse": float(np.sqrt(np.mean(e * e))),
        "r2": float(1.0 - np.sum(e * e) / ss) if ss > 0 else float("nan"),
        "n": int(len(e)),
    }


def beta_oracle(pred, meas) -> float:
    """argmin_beta sum |meas - beta * pred| (weighted median of meas/pred, weights |pred|)."""
    pred, meas = np.asarray(pred, np.float64), np.asarray(meas, np.float64)
    ok = np.abs(pred) > 1e-9
    r, w = meas[ok] / pred[ok], np.abs(pred[ok])
    o = np.argsort(r)
    c = np.cumsum(w[o])
    return float(r[o][np.searchsorted(c, 0.5 * c[-1])])


def threshold_mae(pred, meas, thresholds) -> list[dict]:
    out = []
    for th in thresholds:
        m = meas >= th
        out.append({"p_th": float(th), "n": int(m.sum()), "mae": float(np.mean(np.abs(pred[m] - meas[m]))) if m.any() else None})
    return out
