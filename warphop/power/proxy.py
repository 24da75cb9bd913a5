"""The Power Proxy constant k of the estimator-level ablation (paper §II-J).

P_proxy = k sum_i u_i^2, where u is the **delayed target command u_target[t-d]**, the PWM the ESCs
see: the same signal the history-aware estimator reads in the env (``HopperEnv.power_input``), so
the two arms of the ablation differ only in the power model.

k is the ratio of means, over N = 4096 synthetic sequences of 250 control steps (100 Hz) drawn
from seed 20260718, of the frozen estimator's terminal output P_hat to the terminal sum_i u_i^2:
``k = mean(P_hat) / mean(sum u^2)``. This is the k that makes the proxy's mean power equal the
estimator's mean power over the sequences (zero mean residual), equivalently the weighted least
squares fit of P_hat ~ k s with weights 1/s (s = sum u^2). Each sequence (choices where the paper is
silent): per-motor target commands drawn independently from U[0, 1], issued at step 0 and held for
the whole sequence; the ESC sees them after the asset's nominal delay (``warphop:motorDelaySteps``),
zero before; the estimator sees that delayed command through the same batched path the env uses.

The shipped estimator's k is stored in its record (``assets/power_estimator.json``, key
``power_proxy``), written by ``warphop power proxy --write`` (and by ``warphop power train``);
``EnvConfig.proxy_k = None`` reads it from there (:func:`recorded_k`).
"""

from __future__ import annotations

import json
import os

import numpy as np
import torch

from warphop.power.estimator import BatchedPowerEstimator, EstimatorFileError, default_estimator_path, load_estimator

__all__ = [
    "proxy_sequences",
    "estimate_terminal",
    "compute_k",
    "record_path",
    "recorded_k",
    "write_k",
    "PROXY_SEED",
    "PROXY_SIGNAL",
]

PROXY_SEED = 20260718
PROXY_SIGNAL = "delayed target command u_target[t-d]"
"""The signal both the proxy and the estimator read (stored in the record with k)."""


def proxy_sequences(n: int = 4096, steps: int = 250, seed: int = PROXY_SEED, delay: int | None = None, asset=None) -> np.ndarray:
    """ESC commands u_target[t-d] (steps + 1, n, 4), float32; sample 0 is the initial u = 0.

    ``delay`` [control steps]: None = the asset's nominal ``warphop:motorDelaySteps``
    (``asset``: a :class:`~warphop.asset.HopperAsset`, a USD path, or None for the shipped one)."""
    if delay is None:
        delay = _asset(asset).actuation.nominal_delay
    rng = np.random.default_rng(seed)
    target = rng.uniform(0.0, 1.0, size=(n, 4)).astype(np.float32)
    u = np.zeros((steps + 1, n, 4), np.float32)
    u[1 + int(delay) :] = target  # target issued at control step 0, seen by the ESC d steps later
    return u


def _asset(asset):
    from warphop.asset import load_asset

    return asset if hasattr(asset, "actuation") else load_asset(asset)


def estimate_terminal(model, u: np.ndarray, dt: float = 0.01) -> np.ndarray:
    """The estimator's terminal P_hat [W] (n,) after reading the command sequences ``u`` (T + 1, n, 4)
    whose sample 0 is the initial command 0 (as after an env reset)."""
    if np.any(u[0] != 0):
        raise ValueError("sample 0 of the command sequences must be the initial u = 0")
    est = BatchedPowerEstimator(model, u.shape[1], dt=dt)
    est.reset(u0=0.0)
    for t in range(1, u.shape[0]):
        est.push(torch.from_numpy(u[t]))
    return est.estimate().double().numpy()


def compute_k(estimator=None, n: int = 4096, steps: int = 250, seed: int = PROXY_SEED, asset=None) -> dict:
    """k and its inputs for ``estimator`` (module, checkpoint path, or None for the shipped one)."""
    torch.set_num_threads(2)
    model = estimator if isinstance(estimator, torch.nn.Module) else load_estimator(estimator)
    a = _asset(asset)
    delay = a.actuation.nominal_delay
    u = proxy_sequences(n, steps, seed, delay=delay)
    p = estimate_terminal(model, u, dt=a.control_dt)  # terminal sample only (paper)
    s2 = (u[-1].astype(np.float64) ** 2).sum(axis=1)
    k = float(p.mean() / s2.mean())
    return {
        "k_w": k,
        "n": n,
        "steps": steps,
        "seed": seed,
        "signal": PROXY_SIGNAL,
        "delay_steps": int(delay),
        "asset": os.path.basename(a.path),
        "fit": "ratio of means mean(P_hat) / mean(sum u^2), terminal sample",
        "mean_p_hat_w": float(p.mean()),
        "mean_sum_u2": float(s2.mean()),
        "k_hex": float.hex(k),
    }


def record_path(estimator: str | None = None) -> str:
    """The JSON record beside an estimator checkpoint (``.pt`` -> ``.json``)."""
    path = default_estimator_path() if estimator is None else os.fspath(estimator)
    return os.path.splitext(path)[0] + ".json"


def recorded_k(estimator: str | None = None) -> float:
    """The Power Proxy k [W] stored in the estimator's record.

    Raises:
        EstimatorFileError: no record, no ``power_proxy`` entry, or one fitted on another signal.
    """
    path = record_path(estimator)
    fix = f"run `warphop power proxy --write{'' if estimator is None else ' --estimator ' + str(estimator)}`"
    try:
        with open(path) as f:
            rec = json.load(f)
    except FileNotFoundError:
        raise EstimatorFileError(
            f"{path}: no estimator record, so no Power Proxy k ({fix} or set " "EnvConfig.proxy_k)"
        ) from None
    except (OSError, ValueError) as exc:
        raise EstimatorFileError(f"{path}: unreadable estimator record ({exc})") from None
    entry = rec.get("power_proxy") if isinstance(rec, dict) else None
    if not isinstance(entry, dict) or "k_w" not in entry:
        raise EstimatorFileError(f"{path}: record has no 'power_proxy' k ({fix})")
    if entry.get("signal") != PROXY_SIGNAL:
        raise EstimatorFileError(
            f"{path}: the recorded Power Proxy k was fitted on "
            f"{entry.get('signal', 'an unnamed signal')!r}, not the {PROXY_SIGNAL} the env "
            f"feeds ({fix})"
        )
    k = float(entry["k_w"])
    if not (np.isfinite(k) and k > 0):
        raise EstimatorFileError(f"{path}: 'power_proxy' k_w must be a positive number, got {entry['k_w']!r}")
    return k


def write_k(result: dict, estimator: str | None = None) -> str:
    """Store a :func:`compute_k` result as ``power_proxy`` in the estimator's record; returns its path."""
    path = record_path(estimator)
    rec = {}
    if os.path.isfile(path):
        with open(path) as f:
            rec = json.load(f)
    rec["power_proxy"] = result
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        json.dump(rec, f, indent=2)
    os.replace(tmp, path)
    return path
