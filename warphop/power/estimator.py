"""The history-aware power estimator (paper Sec. II-G): MLP, training, checkpoint files, and the
batched evaluator that runs inside the env loop.

Network: 49-128-128-64-32-1, ELU, Softplus output (paper). Inputs are min-max normalised to [0, 1]
with the training split's per-feature range; the target is normalised by ``p_scale`` (the training
split's maximum power) and the output is ``p_scale * softplus(.)`` in watts (choice: the paper
normalises "commands, voltage, and current" to [0, 1]; this is the same for the power label).

Training (paper): 150 epochs, batch 512, Adam 1e-3, MSE, 85/15 temporal split (first 85% of the
record trains, last 15% validates; inputs of the first validation samples look back into the
training period's commands, never its labels), lowest-validation-loss checkpoint frozen. The
training split is shuffled each epoch by a generator seeded from the run's seed.
"""

from __future__ import annotations

import copy
import dataclasses
import os
import time

import numpy as np
import torch
from torch import nn

from warphop.power.features import MEAN_LONG, NUM_FEATURES, S_GAIN, features

__all__ = [
    "PowerMLP",
    "EstimatorFileError",
    "TrainConfig",
    "temporal_split",
    "train_estimator",
    "save_estimator",
    "load_estimator",
    "predict",
    "BatchedPowerEstimator",
    "FORMAT",
    "default_estimator_path",
]

FORMAT = "warphop.power_estimator/1"
ARCH = (NUM_FEATURES, 128, 128, 64, 32, 1)
TIME_BASE = 0.02


def default_estimator_path() -> str:
    from importlib import resources

    return str(resources.files("warphop.assets") / "power_estimator.pt")


class EstimatorFileError(ValueError):
    """A checkpoint that is missing, corrupt or not a warphop power estimator."""


class PowerMLP(nn.Module):
    """f_xi(z): raw 49-d features in, estimated electrical power [W] out."""

    def __init__(self):
        super().__init__()
        layers = []
        for a, b in zip(ARCH[:-2], ARCH[1:-1]):
            layers += [nn.Linear(a, b), nn.ELU()]
        layers += [nn.Linear(ARCH[-2], ARCH[-1]), nn.Softplus()]
        self.net = nn.Sequential(*layers)
        self.register_buffer("x_min", torch.zeros(NUM_FEATURES))
        self.register_buffer("x_max", torch.ones(NUM_FEATURES))
        self.register_buffer("p_scale", torch.ones(()))

    def set_normalisation(self, x: np.ndarray, p: np.ndarray) -> None:
        lo, hi = x.min(axis=0), x.max(axis=0)
        hi = np.where(hi - lo < 1e-6, lo + 1.0, hi)  # constant feature: map to 0
        self.x_min.copy_(torch.as_tensor(lo, dtype=torch.float32))
        self.x_max.copy_(torch.as_tensor(hi, dtype=torch.float32))
        self.p_scale.copy_(torch.as_tensor(float(np.max(p)), dtype=torch.float32))

    def normalised(self, z: torch.Tensor) -> torch.Tensor:
        """Output in units of p_scale, from raw features."""
        return self.net((z - self.x_min) / (self.x_max - self.x_min)).squeeze(-1)

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        return self.p_scale * self.normalised(z)


@dataclasses.dataclass
class TrainConfig:
    epochs: int = 150
    batch_size: int = 512
    lr: float = 1e-3
    val_fraction: float = 0.15
    seed: int = 0
    threads: int = 2


def temporal_split(n: int, val_fraction: float = 0.15) -> tuple[np.ndarray, np.ndarray]:
    """Indices of the first (1 - val_fraction) and the last val_fraction of n time-ordered samples."""
    n_val = int(round(n * val_fraction))
    if n_val < 1 or n - n_val < 1:
        raise ValueError(f"cannot split {n} samples with val_fraction {val_fraction}")
    return np.arange(0, n - n_val), np.arange(n - n_val, n)


def train_estimator(u: np.ndarray, power: np.ndarray, config: TrainConfig | None = None, log=None):
    """Train on one time-ordered record (commands ``u`` (T, 4) at 20 ms, measured ``power`` (T,) [W]).

    Returns (model frozen at the lowest validation loss, history dict).
    """
    cfg = config or TrainConfig()
    previous_threads = torch.get_num_threads()
    torch.set_num_threads(cfg.threads)
    try:
        return _train(u, power, cfg, log)
    finally:  # leave the caller's thread count as it was
        torch.set_num_threads(previous_threads)


def _train(u, power, cfg: TrainConfig, log):
    torch.manual_seed(cfg.seed)
    x = features(u)
    p = np.asarray(power, np.float64)
    tr, va = temporal_split(len(p), cfg.val_fraction)
    model = PowerMLP()
    model.set_normalisation(x[tr], p[tr])
    X = torch.as_tensor(x, dtype=torch.float32)
    Y = torch.as_tensor(p, dtype=torch.float32) / model.p_scale
    Xtr, Ytr, Xva, Yva = X[tr], Y[tr], X[va], Y[va]
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    gen = torch.Generator().manual_seed(cfg.seed)
    lossf = nn.MSELoss()
    best = (float("inf"), -1, None)
    hist = {"train_loss": [], "val_loss": []}
    t0 = time.perf_counter()
    for ep in range(cfg.epochs):
        model.train()
        perm = torch.randperm(len(Xtr), generator=gen)
        tot = 0.0
        for b in range(0, len(perm), cfg.batch_size):
            idx = perm[b : b + cfg.batch_size]
            opt.zero_grad()
            loss = lossf(model.normalised(Xtr[idx]), Ytr[idx])
            loss.backward()
            opt.step()
            tot += float(loss.detach()) * len(idx)
        model.eval()
        with torch.no_grad():
            vl = float(lossf(model.normalised(Xva), Yva))
        hist["train_loss"].append(tot / len(perm))
        hist["val_loss"].append(vl)
        if vl < best[0]:
            best = (vl, ep, copy.deepcopy(model.state_dict()))
        if log is not None and (ep % 25 == 0 or ep == cfg.epochs - 1):
            log(f"epoch {ep + 1}/{cfg.epochs}: train {hist['train_loss'][-1]:.3e} val {vl:.3e} (normalised MSE)")
    model.load_state_dict(best[2])
    model.eval()
    for q in model.parameters():
        q.requires_grad_(False)
    ps = float(model.p_scale)
    hist.update(
        {
            "best_epoch": best[1] + 1,
            "best_val_loss": best[0],
            "best_val_mse_w2": best[0] * ps * ps,
            "wall_time_s": time.perf_counter() - t0,
            "n_train": int(len(tr)),
            "n_val": int(len(va)),
            "train_range": [int(tr[0]), int(tr[-1])],
            "val_range": [int(va[0]), int(va[-1])],
            "p_scale_w": ps,
        }
    )
    return model, hist


def save_estimator(path: str, model: PowerMLP, info: dict | None = None) -> None:
    """State dict + normalisation + format tag; loads with ``torch.load(path, weights_only=True)``."""
    os.makedirs(os.path.dirname(os.path.abspath(path)) or ".", exist_ok=True)
    torch.save(
        {
            "format": FORMAT,
            "arch": list(ARCH),
            "time_base_s": TIME_BASE,
            "state_dict": {k: v.detach().cpu().clone() for k, v in model.state_dict().items()},
            "info": dict(info or {}),
        },
        path,
    )


def load_estimator(path: str | None = None) -> PowerMLP:
    """Load a frozen estimator written by :func:`save_estimator` (the shipped one by default).

    Raises:
        EstimatorFileError: the file is missing, corrupt, or not a warphop power estimator.
    """
    path = default_estimator_path() if path is None else os.fspath(path)
    if not os.path.isfile(path):
        raise EstimatorFileError(f"{path}: power estimator checkpoint not found (run `warphop power train`)")
    try:
        ck = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise EstimatorFileError(f"{path}: not a readable torch checkpoint (corrupt or foreign file: {msg[:200]})") from None
    if not isinstance(ck, dict) or ck.get("format") != FORMAT:
        raise EstimatorFileError(
            f"{path}: not a warphop power estimator (expected format {FORMAT!r}, got "
            f"{ck.get('format') if isinstance(ck, dict) else type(ck).__name__!r})"
        )
    if list(ck.get("arch", [])) != list(ARCH):
        raise EstimatorFileError(f"{path}: architecture {ck.get('arch')} is not {list(ARCH)}")
    model = PowerMLP()
    try:
        model.load_state_dict(ck["state_dict"])
    except Exception as exc:
        raise EstimatorFileError(f"{path}: state dict does not match the estimator ({str(exc).splitlines()[0]})") from None
    if not all(torch.isfinite(v).all() for v in model.state_dict().values()):
        raise EstimatorFileError(f"{path}: non-finite parameters")
    model.eval()
    for q in model.parameters():
        q.requires_grad_(False)
    model.info = ck.get("info", {})
    return model


def predict(model: PowerMLP, u: np.ndarray, stride: int = 1) -> np.ndarray:
    """Estimated power [W] over a command series (T, 4) on the 20 ms base (``stride`` samples per step)."""
    with torch.no_grad():
        return model(torch.as_tensor(features(u, stride), dtype=torch.float32)).double().numpy()


class BatchedPowerEstimator:
    """P_hat for N environments per control step, with the command history on the device.

    A ring buffer (N, L, 4) of the last ``L = stride * 24 + 1`` commands (``stride = 0.02 / dt``)
    and the cumulative s_t (N,) live on ``device`` as torch tensors; :meth:`update` writes one
    column and gathers the 49 features with index arithmetic (no per-environment Python), then runs
    the MLP. Works on Warp arrays through zero-copy ``wp.to_torch``.

    Equivalence with the offline features: after ``reset(u0)`` and updates with u_1..u_t, the output
    equals ``predict(model, [u0, u_1, ..., u_t], stride)[1:]``.
    """

    def __init__(self, model: PowerMLP | str | None, num_envs: int, dt: float = 0.01, device="cpu"):
        self.model = model if isinstance(model, PowerMLP) else load_estimator(model)
        ratio = TIME_BASE / dt
        self.stride = int(round(ratio))
        if self.stride < 1 or abs(ratio - self.stride) > 1e-6:
            raise ValueError(f"dt = {dt} s must divide the estimator's {TIME_BASE} s time base")
        self.device = torch.device(str(device).replace("cuda:0", "cuda") if str(device) != "cpu" else "cpu")
        self.model = self.model.to(self.device)
        self.N = int(num_envs)
        self.L = self.stride * (MEAN_LONG - 1) + 1
        self.buf = torch.zeros(self.N, self.L, 4, device=self.device)
        self.s = torch.zeros(self.N, device=self.device)
        self.ptr = 0  # column of the newest sample (same for all envs)
        k = torch.arange(MEAN_LONG, device=self.device) * self.stride  # lags in samples, newest first
        self._lags = k

    @staticmethod
    def _as_torch(x):
        try:
            import warp as wp

            if isinstance(x, wp.array):
                return wp.to_torch(x)
        except ImportError:  # pragma: no cover
            pass
        return torch.as_tensor(x)

    def reset(self, env_ids=None, u0=0.0) -> None:
        """Fill the history of ``env_ids`` (all when None; tensor of indices or bool mask) with ``u0``."""
        u0 = (
            torch.as_tensor(u0, dtype=torch.float32, device=self.device).expand(4)
            if np.ndim(u0) == 0
            else torch.as_tensor(u0, dtype=torch.float32, device=self.device)
        )
        if env_ids is None:
            self.buf[:] = u0
            self.s.zero_()
        else:
            ids = torch.as_tensor(env_ids, device=self.device)
            self.buf[ids] = u0.reshape(-1, 1, 4) if u0.ndim == 2 else u0
            self.s[ids] = 0.0

    def features(self) -> torch.Tensor:
        cols = (self.ptr - self._lags) % self.L  # (25,) newest first
        h = self.buf[:, cols]  # (N, 25, 4)
        hist = h[:, :10].flip(1).reshape(self.N, 40)  # oldest first
        return torch.cat([hist, h[:, :15].mean(1), h.mean(1), self.s[:, None]], dim=1)

    @torch.no_grad()
    def push(self, u) -> None:
        """Append this step's commands (N, 4) in [0, 1] to the history (no evaluation)."""
        u = self._as_torch(u).to(self.device, torch.float32).reshape(self.N, 4)
        self.ptr = (self.ptr + 1) % self.L
        self.buf[:, self.ptr] = u
        self.s += S_GAIN * u.sum(1) / self.stride

    @torch.no_grad()
    def estimate(self) -> torch.Tensor:
        """P_hat (N,) [W] for the current history, on the device."""
        return self.model(self.features())

    def update(self, u) -> torch.Tensor:
        """Push this step's commands (N, 4) in [0, 1] and return P_hat (N,) [W] on the device."""
        self.push(u)
        return self.estimate()
