"""Gradient-based tuning through differentiable rollouts: the reward weights (``warphop reward-tune``,
docs/reward_tuning.md)."""
