"""Temporally correlated exploration: a coloured-noise Gaussian policy distribution for rsl-rl 5.5.

The hopper's actions pass a 2-4 step command delay and a first-order motor lag with
tau_m = 0.10-0.14 s (paper §II-C) before they become thrust: a corner near 1.1-1.6 Hz, while the
policy acts at 100 Hz. I.i.d. Gaussian action noise is white, so most of its power lies far above
that corner and is filtered away before it changes the state. Coloured noise with a power spectrum
S(f) ~ 1 / f^beta (beta = 1: pink) keeps the same marginal N(0, std^2) per step but puts its power
at low frequencies, where the actuators pass it (Eberhard et al., "Pink noise is all you need",
ICLR 2023).

rsl-rl 5.5 builds the actor's output distribution from ``distribution_cfg["class_name"]``; this
module provides

* :class:`ColoredGaussianDistribution`: rsl-rl's ``GaussianDistribution`` (same parameters, same
  ``log_prob``, entropy and KL: the Gaussian marginal, so PPO's ratio is unchanged) whose rollout
  samples are ``mean + std * eps_t`` with eps a per-environment coloured-noise sequence;
* :class:`NoiseStateMLPModel`: rsl-rl's ``MLPModel`` whose ``reset(dones)`` (called by PPO after
  every environment step) gives the finished environments fresh noise sequences.

The noise state advances only while :func:`rollout_sampling` is active (``WarmStartPPO.act`` turns
it on); the samples PPO's update draws while recomputing log-probabilities are plain Gaussian draws
that leave the state alone. The state is not part of the checkpoint: a resumed run draws new
sequences from its restored torch RNG.
"""

from __future__ import annotations

import contextlib
import math

import torch
from rsl_rl.models import MLPModel
from rsl_rl.modules.distribution import GaussianDistribution

__all__ = [
    "BETA_RANGE",
    "DISTRIBUTIONS",
    "colored_noise",
    "motor_modes",
    "ClippedGaussianDistribution",
    "ColoredGaussianDistribution",
    "NoiseStateMLPModel",
    "rollout_sampling",
]

BETA_RANGE = (0.0, 2.0)
"""Allowed spectral exponents: 0 is white noise, 1 pink, 2 red (Brownian)."""

DISTRIBUTIONS = ("white", "colored", "modes", "collective")
"""Names of ``TrainConfig.action_noise``: i.i.d. Gaussian per motor; coloured noise per motor;
coloured noise on the collective and white noise on the roll, pitch and yaw modes; noise on the
collective only (roll, pitch and yaw follow the policy mean, and the likelihood is the collective's)."""


def colored_noise(
    shape: tuple[int, ...], beta: float, length: int, generator: torch.Generator | None = None, device=None
) -> torch.Tensor:
    """Unit-variance Gaussian sequences with power spectrum ~ 1 / f^beta, shape (*shape, length).

    Frequency-domain synthesis (Timmer and Koenig 1995): complex Gaussian coefficients scaled by
    f^(-beta / 2), frequencies below 1 / length clamped to 1 / length, then an inverse real FFT.
    The result is divided by its exact standard deviation, so every sample is N(0, 1) marginally.
    """
    if not BETA_RANGE[0] <= beta <= BETA_RANGE[1]:
        raise ValueError(f"coloured-noise beta must lie in {list(BETA_RANGE)}, got {beta}")
    if length < 2:
        raise ValueError(f"coloured-noise sequence length must be >= 2, got {length}")
    f = torch.fft.rfftfreq(length, device=device)
    f = f.clamp(min=1.0 / length)
    s = f.pow(-beta / 2.0)
    re = torch.randn((*shape, s.numel()), generator=generator, device=device) * s
    im = torch.randn((*shape, s.numel()), generator=generator, device=device) * s
    im[..., 0] = 0.0  # the DC and (for even lengths) the Nyquist coefficient of a real signal are real
    if length % 2 == 0:
        im[..., -1] = 0.0
    x = torch.fft.irfft(torch.complex(re, im), n=length)
    var = _variance(s, length)
    return x / math.sqrt(var)


def _variance(s: torch.Tensor, length: int) -> float:
    """Var(x_t) of ``irfft`` of coefficients with Re, Im ~ N(0, s_k^2) (Im = 0 at DC and Nyquist)."""
    s2 = s * s
    if length % 2 == 0:
        inner = s2[1:-1].sum() * 4.0 + s2[0] + s2[-1]
    else:
        inner = s2[1:].sum() * 4.0 + s2[0]
    return float(inner) / (length * length)


def motor_modes(asset) -> list[list[float]]:
    """Orthonormal basis of the four motor commands (rows: collective, roll, pitch, yaw), from the
    asset's rotor layout: all motors together; sign(y_i); sign(x_i); the spin direction (Gram-Schmidt
    orthonormalised). A command change along one row moves mainly that wrench component."""
    import numpy as np

    rot = sorted(asset.rotors, key=lambda r: r.index)
    raw = np.array(
        [
            [1.0] * len(rot),
            [np.sign(r.position[1]) for r in rot],
            [np.sign(r.position[0]) for r in rot],
            [float(r.spin) for r in rot],
        ]
    )
    q, _ = np.linalg.qr(raw.T)
    basis = q.T * np.sign(np.sum(q.T * raw, axis=1, keepdims=True))  # keep each row's orientation
    return basis.tolist()


class ColoredGaussianDistribution(GaussianDistribution):
    """Gaussian policy distribution with temporally correlated rollout samples.

    The action is a = mu + B^T (sigma * eps): eps has one unit-variance noise sequence per mode
    (row of the orthonormal basis B; the identity by default, so modes are motors), each with its
    own spectral exponent; sigma (one learned std per mode) scales it. Marginally a is Gaussian with
    covariance B^T diag(sigma^2) B, and ``log_prob``, entropy and KL are those of that Gaussian.

    Args (as keys of ``distribution_cfg`` besides ``class_name``):
        init_std, std_range, std_type, learn_std: as rsl-rl's ``GaussianDistribution``.
        beta: spectral exponent of every mode's noise, in ``BETA_RANGE`` (0 = white, 1 = pink).
        seq_len: length of each environment's noise sequence [control steps]; its lowest
            frequency is 1 / seq_len. A sequence that runs out is replaced by a fresh one.
        basis: orthonormal (output_dim x output_dim) rows of the noise modes (e.g.
            :func:`motor_modes`); None = the identity.
        mode_betas: per-mode exponents (override ``beta``).
        mode_stds: per-mode initial std (override ``init_std``).
        active_modes: per-mode flags; the inactive modes carry no noise (the action there is the
            policy mean) and are left out of ``log_prob``, entropy, KL and ``std``, so PPO's ratio,
            its surrogate gradient and its KL-adaptive step see only the active modes. None = all.
    """

    def __init__(
        self,
        output_dim: int,
        init_std: float = 1.0,
        std_range: tuple[float, float] = (1e-6, 1e6),
        std_type: str = "scalar",
        learn_std: bool = True,
        beta: float = 1.0,
        seq_len: int = 1500,
        basis: list[list[float]] | None = None,
        mode_betas: list[float] | None = None,
        mode_stds: list[float] | None = None,
        active_modes: list[bool] | None = None,
    ) -> None:
        super().__init__(output_dim, init_std=init_std, std_range=std_range, std_type=std_type, learn_std=learn_std)
        betas = [float(beta)] * output_dim if mode_betas is None else [float(b) for b in mode_betas]
        if len(betas) != output_dim:
            raise ValueError(f"distribution_cfg.mode_betas needs {output_dim} values, got {len(betas)}")
        for b in betas:
            if not BETA_RANGE[0] <= b <= BETA_RANGE[1]:
                raise ValueError(f"distribution_cfg.beta must lie in {list(BETA_RANGE)}, got {b}")
        if int(seq_len) < 2:
            raise ValueError(f"distribution_cfg.seq_len must be >= 2, got {seq_len}")
        if mode_stds is not None:
            stds = torch.as_tensor(mode_stds, dtype=torch.float32)
            if stds.shape != (output_dim,) or not bool((stds > 0).all()):
                raise ValueError(f"distribution_cfg.mode_stds needs {output_dim} positive values, got {mode_stds}")
            with torch.no_grad():
                if std_type == "scalar":
                    self.std_param.copy_(stds)
                else:
                    self.log_std_param.copy_(stds.log())
        if basis is not None:
            b = torch.as_tensor(basis, dtype=torch.float32)
            if b.shape != (output_dim, output_dim) or not torch.allclose(b @ b.T, torch.eye(output_dim), atol=1e-5):
                raise ValueError(f"distribution_cfg.basis must be an orthonormal {output_dim} x {output_dim} matrix")
            self.register_buffer("basis", b, persistent=False)
        else:
            self.basis = None
        if active_modes is None:
            active_modes = [True] * output_dim
        if len(active_modes) != output_dim or not any(active_modes):
            raise ValueError(f"distribution_cfg.active_modes needs {output_dim} flags, at least one True, got {active_modes}")
        self.register_buffer("active", torch.as_tensor([bool(a) for a in active_modes]), persistent=False)
        self.all_active = bool(self.active.all())
        self.betas = betas
        self.seq_len = int(seq_len)
        self.rollout = False
        """True while rollout samples should use (and advance) the noise state."""
        self._buf: torch.Tensor | None = None  # (num_envs, output_dim, seq_len), not in the state dict
        self._idx: torch.Tensor | None = None  # (num_envs,) next position in each sequence
        self._mu: torch.Tensor | None = None

    # -- noise state ------------------------------------------------------------------------------
    def _fresh(self, k: int, device) -> torch.Tensor:
        out = torch.empty(k, self.output_dim, self.seq_len, device=device)
        for beta in sorted(set(self.betas)):
            modes = [m for m, b in enumerate(self.betas) if b == beta]
            out[:, modes] = colored_noise((k, len(modes)), beta, self.seq_len, device=device)
        return out

    def _ensure_state(self, n: int, device) -> None:
        if self._buf is None or self._buf.shape[0] != n or self._buf.device != torch.device(device):
            self._buf = self._fresh(n, device)
            self._idx = torch.zeros(n, dtype=torch.long, device=device)

    def reset(self, dones: torch.Tensor | None = None) -> None:
        """Fresh sequences for the environments flagged in ``dones`` (num_envs,) (all if None)."""
        if self._buf is None:
            return
        if dones is None:
            ids = torch.arange(self._buf.shape[0], device=self._buf.device)
        else:
            ids = torch.nonzero(dones.to(self._buf.device).reshape(-1).bool()).flatten()
        if ids.numel():
            self._buf[ids] = self._fresh(ids.numel(), self._buf.device)
            self._idx[ids] = 0

    def noise_state(self) -> tuple[torch.Tensor, torch.Tensor] | None:
        """(sequences (N, A, T), positions (N,)) or None before the first rollout sample (tests)."""
        return None if self._buf is None else (self._buf, self._idx)

    # -- rsl-rl Distribution API ------------------------------------------------------------------
    def _to_modes(self, x: torch.Tensor) -> torch.Tensor:
        return x if self.basis is None else x @ self.basis.T

    def _from_modes(self, z: torch.Tensor) -> torch.Tensor:
        return z if self.basis is None else z @ self.basis

    def update(self, mlp_output: torch.Tensor) -> None:
        """The distribution lives in mode coordinates: Normal(B mu, sigma)."""
        self._mu = mlp_output
        super().update(self._to_modes(mlp_output))

    @property
    def mean(self) -> torch.Tensor:
        return self._mu

    def _active(self, z: torch.Tensor) -> torch.Tensor:
        return z if self.all_active else z[..., self.active]

    @property
    def std(self) -> torch.Tensor:
        """Std of the active modes (all modes unless ``active_modes`` says otherwise)."""
        return self._active(self._distribution.stddev)

    @property
    def entropy(self) -> torch.Tensor:
        return self._active(self._distribution.entropy()).sum(dim=-1)

    @property
    def params(self) -> tuple[torch.Tensor, ...]:
        """(mode-space mean B mu, mode std sigma) of the active modes: what KL(old || new) needs."""
        return (self._active(self._distribution.mean), self._active(self._distribution.stddev))

    def log_prob(self, outputs: torch.Tensor) -> torch.Tensor:
        return self._active(self._distribution.log_prob(self._to_modes(outputs))).sum(dim=-1)

    def sample(self) -> torch.Tensor:
        z_mean, std = self._distribution.mean, self._distribution.stddev
        if not self.all_active:
            std = std * self.active  # inactive modes: the mean
            if not self.rollout:
                return self._mu + self._from_modes(std * torch.randn_like(z_mean))
        if not self.rollout:
            return self._from_modes(self._distribution.sample())
        n = z_mean.shape[0]
        self._ensure_state(n, z_mean.device)
        eps = self._buf[torch.arange(n, device=z_mean.device), :, self._idx]
        self._idx += 1
        spent = self._idx >= self.seq_len
        if bool(spent.any()):
            self.reset(spent)
        return self._mu + self._from_modes(std * eps)


class ClippedGaussianDistribution(GaussianDistribution):
    """rsl-rl's ``GaussianDistribution`` with the likelihood of the action the env executes.

    The env clips every action to [-1, 1] (paper eq. 5). A sample beyond a bound acts exactly like
    the bound, yet the Gaussian log-density rewards or blames it for how far beyond it lies; near a
    bound (the motors off in flight, full thrust in the pulse) that biases the policy gradient
    toward the bound. As in clipped-action policy gradient (Fujita and Maeda, ICML 2018), a motor
    whose sample lies beyond a bound contributes the log-probability of that whole tail,
    log Phi((low - mu) / sigma) or log Phi((mu - high) / sigma), and the others their Gaussian
    log-density. Sampling, entropy and KL are the Gaussian's, so the checkpoints are plain
    ``GaussianDistribution`` ones.
    """

    def __init__(self, output_dim: int, low: float = -1.0, high: float = 1.0, **kwargs) -> None:
        super().__init__(output_dim, **kwargs)
        if not low < high:
            raise ValueError(f"distribution_cfg.low must be below high, got {low}, {high}")
        self.low, self.high = float(low), float(high)

    def log_prob(self, outputs: torch.Tensor) -> torch.Tensor:
        mu, std = self._distribution.mean, self._distribution.stddev
        inner = self._distribution.log_prob(outputs)
        below = torch.special.log_ndtr((self.low - mu) / std)
        above = torch.special.log_ndtr((mu - self.high) / std)
        lp = torch.where(outputs <= self.low, below, torch.where(outputs >= self.high, above, inner))
        return lp.sum(dim=-1)


class NoiseStateMLPModel(MLPModel):
    """rsl-rl's ``MLPModel`` that forwards ``reset(dones)`` to a stateful output distribution.

    Same parameters and state dict as ``MLPModel``, so its checkpoints load into a plain
    ``MLPModel`` with a ``GaussianDistribution`` (deterministic inference, ONNX export)."""

    def reset(self, dones: torch.Tensor | None = None, hidden_state=None) -> None:
        reset = getattr(self.distribution, "reset", None)
        if reset is not None and hidden_state is None:
            reset(dones)


@contextlib.contextmanager
def rollout_sampling(model):
    """Within this block, the model's stochastic outputs are rollout samples (advancing its noise)."""
    dist = getattr(model, "distribution", None)
    if not hasattr(dist, "rollout"):
        yield
        return
    dist.rollout = True
    try:
        yield
    finally:
        dist.rollout = False
