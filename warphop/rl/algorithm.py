"""rsl-rl's PPO with a critic-only warm-up, for fine-tuning a warm-started actor, and an optional
auxiliary phase that holds the actor's roll / pitch / yaw outputs at the warm start.

rsl-rl-lib 5.5 builds its algorithm from ``train_cfg["algorithm"]["class_name"]``; warphop's
``TrainConfig.to_rsl_rl`` names this class there, so the runner and the checkpoints are rsl-rl's own.
"""

from __future__ import annotations

import copy

import torch
from rsl_rl.algorithms import PPO

from warphop.rl.noise import rollout_sampling

__all__ = ["WarmStartPPO"]


class WarmStartPPO(PPO):
    """PPO whose first ``frozen_actor_updates`` updates train only the critic.

    A behaviour-cloned actor should not be moved by advantages from a critic that has not seen a
    return yet: during the warm-up the actor's parameters (its MLP and its action std) take no
    gradient, so the clipped surrogate and the entropy bonus leave them unchanged while the value
    loss trains the critic. ``updates_done`` counts updates across a resume (the runner restores it
    from the checkpoint's iteration), so a resumed run does not freeze the actor again.
    """

    def __init__(
        self,
        *args,
        frozen_actor_updates: int = 0,
        mode_basis: list[list[float]] | None = None,
        anchor_epochs: int = 0,
        anchor_learning_rate: float = 1.0e-4,
        **kwargs,
    ):
        super().__init__(*args, **kwargs)
        if frozen_actor_updates < 0:
            raise ValueError(f"frozen_actor_updates must be >= 0, got {frozen_actor_updates}")
        if anchor_epochs < 0 or anchor_learning_rate <= 0:
            raise ValueError(
                f"anchor_epochs must be >= 0 and anchor_learning_rate > 0, got {anchor_epochs}, " f"{anchor_learning_rate}"
            )
        if anchor_epochs and mode_basis is None:
            raise ValueError("anchor_epochs > 0 needs the motor-mode basis (mode_basis)")
        self.frozen_actor_updates = int(frozen_actor_updates)
        self.updates_done = 0
        self.basis = None if mode_basis is None else torch.as_tensor(mode_basis, dtype=torch.float32, device=self.device)
        self.anchor_epochs = int(anchor_epochs)
        self.anchor_learning_rate = float(anchor_learning_rate)
        self.reference = None
        """A frozen copy of the actor as it was at the first update (the warm start): the drift
        diagnostics and the anchor phase measure against it. Saved with the checkpoint."""
        self._anchor_optimizer = None

    def act(self, obs):
        """PPO's act; a stateful (coloured-noise) action distribution advances its noise here only."""
        with rollout_sampling(self.actor):
            return super().act(obs)

    @property
    def actor_frozen(self) -> bool:
        """Whether the next update leaves the actor unchanged."""
        return self.updates_done < self.frozen_actor_updates

    def update(self) -> dict[str, float]:
        if self.reference is None and self.basis is not None:
            self._take_reference()
        obs = self.storage.observations.flatten(0, 1).clone() if self.basis is not None else None
        params = [p for p in self.actor.parameters() if p.requires_grad] if self.actor_frozen else []
        for p in params:
            p.requires_grad_(False)
        try:
            losses = super().update()
            losses["kl"] = self.rollout_kl()
            if obs is not None:
                if self.anchor_epochs and not self.actor_frozen:
                    losses["anchor"] = self.anchor_phase(obs)
                losses.update(self.mode_drift(obs))
            return losses
        finally:
            for p in params:
                p.requires_grad_(True)
            self.updates_done += 1

    def _take_reference(self) -> None:
        self.reference = copy.deepcopy(self._raw_actor)
        for p in self.reference.parameters():
            p.requires_grad_(False)

    def _mode_delta(self, obs) -> torch.Tensor:
        """(B (mu(o) - mu_ref(o))) in the motor-mode basis, shape (N, 4): collective, roll, pitch, yaw."""
        mu = self.actor(obs)
        with torch.no_grad():
            ref = self.reference(obs)
        return (mu - ref) @ self.basis.T

    def mode_drift(self, obs) -> dict[str, float]:
        """RMS distance of the actor's mean from the warm start over the rollout just used, per mode
        (logged as ``Loss/drift_collective`` and ``Loss/drift_attitude``, in action units)."""
        with torch.inference_mode():
            z = self._mode_delta(obs)
        return {
            "drift_collective": float(z[:, 0].pow(2).mean().sqrt()),
            "drift_attitude": float(z[:, 1:].pow(2).sum(-1).mean().sqrt()),
        }

    def anchor_phase(self, obs) -> float:
        """After PPO's epochs: ``anchor_epochs`` passes of Adam over the rollout's observations that
        fit the actor's mean to a target equal to PPO's result on the collective mode and to the
        warm start on the roll, pitch and yaw modes (mean squared error in the mode basis). PPO's
        noisy advantages move the attitude outputs as a side effect through the shared layers; this
        returns them to the warm start's while the collective keeps PPO's step. Returns the last
        pass's mean loss."""
        if self._anchor_optimizer is None:
            self._anchor_optimizer = torch.optim.Adam(self._raw_actor.mlp.parameters(), lr=self.anchor_learning_rate)
        with torch.no_grad():
            target = self.actor(obs) @ self.basis.T
            target[:, 1:] = (self.reference(obs) @ self.basis.T)[:, 1:]
        n = obs.batch_size[0]
        size = max(1, n // self.num_mini_batches)
        total = 0.0
        for _ in range(self.anchor_epochs):
            total, perm = 0.0, torch.randperm(n, device=self.device)
            for i in range(0, n, size):
                idx = perm[i : i + size]
                loss = (self.actor(obs[idx]) @ self.basis.T - target[idx]).pow(2).sum(-1).mean()
                self._anchor_optimizer.zero_grad()
                loss.backward()
                self._anchor_optimizer.step()
                total += loss.item() * idx.numel() / n
        return total

    def save(self) -> dict:
        d = super().save()
        if self.reference is not None:
            d["reference_actor_state_dict"] = self.reference.state_dict()
        if self._anchor_optimizer is not None:
            d["anchor_optimizer_state_dict"] = self._anchor_optimizer.state_dict()
        return d

    def load(self, loaded_dict: dict, load_cfg: dict | None, strict: bool) -> bool:
        out = super().load(loaded_dict, load_cfg, strict)
        if "reference_actor_state_dict" in loaded_dict:
            self._take_reference()
            self.reference.load_state_dict(loaded_dict["reference_actor_state_dict"])
        if "anchor_optimizer_state_dict" in loaded_dict and self.anchor_epochs:
            self._anchor_optimizer = torch.optim.Adam(self._raw_actor.mlp.parameters(), lr=self.anchor_learning_rate)
            self._anchor_optimizer.load_state_dict(loaded_dict["anchor_optimizer_state_dict"])
        return out

    def rollout_kl(self) -> float:
        """Mean KL(pi_old || pi_new) over the whole rollout just used, after the update (logged as
        ``Loss/kl``; rsl-rl's adaptive schedule sees only per-mini-batch values)."""
        st = self.storage
        with torch.inference_mode():
            obs = st.observations.flatten(0, 1)
            self.actor.distribution.update(self.actor.mlp(self.actor.get_latent(obs)))
            old = tuple(p.flatten(0, 1) for p in st.distribution_params)
            return float(self.actor.get_kl_divergence(old, self.actor.output_distribution_params).mean())
