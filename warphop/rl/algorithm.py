"""rsl-rl's PPO with a critic-only warm-up, for fine-tuning a warm-started actor.

rsl-rl-lib 5.5 builds its algorithm from ``train_cfg["algorithm"]["class_name"]``; warphop's
``TrainConfig.to_rsl_rl`` names this class there, so the runner and the checkpoints are rsl-rl's own.
"""

from __future__ import annotations

from rsl_rl.algorithms import PPO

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

    @property
    def actor_frozen(self) -> bool:
        """Whether the next update leaves the actor unchanged."""
        return self.updates_done < self.frozen_actor_updates

    def update(self) -> dict[str, float]:
        params = list(self.actor.parameters()) if self.actor_frozen else []
        for p in params:
            p.requires_grad_(False)
        try:
            return super().update()
        finally:
            for p in params:
                p.requires_grad_(True)
            self.updates_done += 1
