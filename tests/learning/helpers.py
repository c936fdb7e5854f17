"""Tiny training configs for the learning tests."""

from __future__ import annotations

from pathlib import Path

from dexdribbler.learning.config import ModelCfg, PPOCfg, TrainCfg

SMALL_MODEL = ModelCfg(actor_hidden_dims=(32, 16), critic_hidden_dims=(32, 16), estimator_hidden_dims=(32,))


def tiny_cfg(tmp_path: Path, **overrides: object) -> TrainCfg:
    base = {
        "num_envs": 8,
        "iterations": 2,
        "threads": 1,
        "log_dir": str(tmp_path),
        "save_interval": 1,
        "keep_last": 2,
        "model": SMALL_MODEL,
        "init": "none",  # the tiny networks cannot take the shipped policy's weights
        "precision": "fp32",  # exact comparisons; bf16 has its own tests
        "ppo": PPOCfg(num_steps_per_env=8, num_learning_epochs=2, num_mini_batches=2),
    }
    base.update(overrides)
    return TrainCfg(**base)  # type: ignore[arg-type]
