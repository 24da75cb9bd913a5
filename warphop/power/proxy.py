"""The Power Proxy constant k of paper Sec. II-J (estimator-level ablation).

P_proxy = k sum_i u_i^2 with k the ratio of means, over N = 4096 synthetic sequences of 250 control
steps (100 Hz) drawn from seed 20260718, of the frozen estimator's terminal output to the terminal
sum_i u_i^2. Each sequence (choices where the paper is silent): per-motor target commands drawn
independently from U[0, 1] and held for the whole sequence, tau_m ~ U[0.10, 0.14] s, delay 3 steps
(the test value), realized commands from the first-order dynamics of eq. 6 starting at u = 0; the
estimator sees the realized commands through the same batched path the env uses.
"""

from __future__ import annotations

import numpy as np
import torch

from warphop.power.estimator import BatchedPowerEstimator, load_estimator

__all__ = ["proxy_sequences", "compute_k", "PROXY_SEED"]

PROXY_SEED = 20260718


def proxy_sequences(n: int = 4096, steps: int = 250, seed: int = PROXY_SEED, dt: float = 0.01, delay: int = 3,
                    tau_range=(0.10, 0.14)) -> np.ndarray:
    """Realized commands (steps + 1, n, 4), float32; sample 0 is the initial u = 0."""
    rng = np.random.default_rng(seed)
    target = rng.uniform(0.0, 1.0, size=(n, 4)).astype(np.float32)
    tau = rng.uniform(*tau_range, size=n).astype(np.float32)
    alpha = (dt / (tau + dt)).astype(np.float32)[:, None]
    u = np.zeros((steps + 1, n, 4), np.float32)
    for t in range(1, steps + 1):
        ut = target if t - 1 - delay >= 0 else np.zeros_like(target)  # target issued at step 0
        u[t] = alpha * ut + (1.0 - alpha) * u[t - 1]
    return u


def compute_k(estimator=None, n: int = 4096, steps: int = 250, seed: int = PROXY_SEED) -> dict:
    torch.set_num_threads(2)
    model = estimator if isinstance(estimator, torch.nn.Module) else load_estimator(estimator)
    u = proxy_sequences(n, steps, seed)
    est = BatchedPowerEstimator(model, n, dt=0.01)
    est.reset(u0=0.0)
    for t in range(1, steps + 1):
        est.push(torch.from_numpy(u[t]))
    p = est.estimate().double().numpy()  # terminal sample only (paper)
    s2 = (u[-1].astype(np.float64) ** 2).sum(axis=1)
    k = float(p.mean() / s2.mean())
    return {"k_w": k, "n": n, "steps": steps, "seed": seed, "mean_p_hat_w": float(p.mean()),
            "mean_sum_u2": float(s2.mean()), "k_hex": float.hex(k)}
