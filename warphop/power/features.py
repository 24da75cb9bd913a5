"""The 49-d input of the history-aware power estimator (paper eq. 16).

For a command series u_t in [0, 1]^4 on the estimator's time base (20 ms, paper Sec. II-G):

    z_t = [vec(u_{t-9:t}), mean(u_{t-14:t}), mean(u_{t-24:t}), s_t]        (10*4 + 4 + 4 + 1 = 49)

* ``vec`` is time-major, oldest first: z[0:4] = u_{t-9}, ..., z[36:40] = u_t (choice of order);
* the means are per motor over the last 15 and 25 samples, u_t included (0.3 s and 0.5 s);
* s_0 = 0, s_t = s_{t-1} + 1e-4 sum_i u_{i,t} for t >= 1 (cumulative command: a battery-drain proxy);
* before the record starts the command is taken as held at u_0 (edge padding, choice).

On a finer time base (the env's 100 Hz) ``stride = 0.02 / dt`` samples make one estimator step:
the history uses every ``stride``-th sample and s_t grows by 1e-4 sum_i u_{i,t} / stride per sample,
so the windows stay 0.2/0.3/0.5 s and s_t keeps its rate per second.
"""

from __future__ import annotations

import numpy as np

__all__ = ["HIST", "MEAN_SHORT", "MEAN_LONG", "S_GAIN", "NUM_FEATURES", "features", "feature_names"]

HIST, MEAN_SHORT, MEAN_LONG = 10, 15, 25
S_GAIN = 1e-4
NUM_FEATURES = HIST * 4 + 4 + 4 + 1


def feature_names() -> list[str]:
    names = [f"u{i + 1}[t-{HIST - 1 - k}]" for k in range(HIST) for i in range(4)]
    names += [f"mean15_u{i + 1}" for i in range(4)] + [f"mean25_u{i + 1}" for i in range(4)] + ["s"]
    return names


def features(u, stride: int = 1, s0: float = 0.0) -> np.ndarray:
    """Features (T, 49) of a command series ``u`` (T, 4), float64."""
    u = np.asarray(u, np.float64)
    if u.ndim != 2 or u.shape[1] != 4:
        raise ValueError(f"u must have shape (T, 4), got {u.shape}")
    stride = int(stride)
    if stride < 1:
        raise ValueError(f"stride must be >= 1, got {stride}")
    T = len(u)
    idx = np.arange(T)

    def lag(k):
        return u[np.maximum(idx - k * stride, 0)]

    hist = np.concatenate([lag(k) for k in range(HIST - 1, -1, -1)], axis=1)
    m15 = np.mean([lag(k) for k in range(MEAN_SHORT)], axis=0)
    m25 = np.mean([lag(k) for k in range(MEAN_LONG)], axis=0)
    inc = S_GAIN * u.sum(axis=1) / stride
    inc[0] = 0.0
    s = s0 + np.cumsum(inc)
    return np.concatenate([hist, m15, m25, s[:, None]], axis=1)
