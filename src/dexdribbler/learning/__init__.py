"""Learning: the actor with the context estimator, PPO with the estimator loss, the method
presets, the training loop with checkpoints, and ONNX export."""
