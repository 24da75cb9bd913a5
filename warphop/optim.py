"""Adam on a small numpy parameter vector (Kingma & Ba, 2015): the optimiser of the tuners whose
parameters are a handful of gains or reward weights (``warphop pid-tune``, ``warphop reward-tune``)."""

from __future__ import annotations

import numpy as np

__all__ = ["Adam"]


class Adam:
    """Bias-corrected Adam; :meth:`step` returns the update to add to the parameters."""

    def __init__(self, n: int, lr: float, b1: float = 0.9, b2: float = 0.999, eps: float = 1e-8):
        self.m, self.v, self.k = np.zeros(n), np.zeros(n), 0
        self.lr, self.b1, self.b2, self.eps = lr, b1, b2, eps

    def step(self, grad: np.ndarray) -> np.ndarray:
        """The update -lr m_hat / (sqrt(v_hat) + eps) for the gradient ``grad`` (descent)."""
        self.k += 1
        self.m = self.b1 * self.m + (1 - self.b1) * grad
        self.v = self.b2 * self.v + (1 - self.b2) * grad * grad
        mh = self.m / (1 - self.b1**self.k)
        vh = self.v / (1 - self.b2**self.k)
        return -self.lr * mh / (np.sqrt(vh) + self.eps)
