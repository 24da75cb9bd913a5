"""rsl-rl's PPO with a critic-only warm-up, for fine-tuning a warm-started actor.

rsl-rl-lib 5.5 builds its algorithm from ``train_cfg["algorithm"]["class_name"]``; warphop's
``TrainConfig.to_rsl_rl`` names this class there, so the runner and the checkpoints are rsl-rl's own.
"""

from __future__ import annotations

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

    def __init__(self, *args, frozen_actor_updates: int = 0, **kwargs):
        super().__init__(*args, **kwargs)
        if frozen_actor_updates < 0:
            raise ValueError(f"frozen_actor_updates must be >= 0, got {frozen_actor_updates}")
        self.frozen_actor_updates = int(frozen_actor_updates)
        self.updates_done = 0

    def act(self, obs):
        """PPO's act; a stateful (coloured-noise) action distribution advances its noise here only."""
        with rollout_sampling(self.actor):
            return super().act(obs)

    @property
    def actor_frozen(self) -> bool:
        """Whether the next update leaves the actor unchanged."""
        return self.updates_done < self.frozen_actor_updates

    def update(self) -> dict[str, float]:
        params = [p for p in self.actor.parameters() if p.requires_grad] if self.actor_frozen else []
        for p in params:
            p.requires_grad_(False)
        try:
            losses = super().update()
            losses["kl"] = self.rollout_kl()
            return losses
        finally:
            for p in params:
                p.requires_grad_(True)
            self.updates_done += 1

    def rollout_kl(self) -> float:
        """Mean KL(pi_old || pi_new) over the whole rollout just used, after the update (logged as
        ``Loss/kl``; rsl-rl's adaptive schedule sees only per-mini-batch values)."""
        st = self.storage
        with torch.inference_mode():
            obs = st.observations.flatten(0, 1)
            self.actor.distribution.update(self.actor.mlp(self.actor.get_latent(obs)))
            old = tuple(p.flatten(0, 1) for p in st.distribution_params)
            return float(self.actor.get_kl_divergence(old, self.actor.output_distribution_params).mean())
