"""PPO on the hopping env with rsl-rl-lib: presets, training, checkpoints, evaluation, ONNX export."""
