"""The anchor of a warm start: fine-tuning regularised towards the source policy.

    L = L_PPO + beta_k KL(pi_init(.|o) || pi(.|o))

on each mini-batch's recorded observations, pi_init the actor as ``train --init`` transferred it
(frozen), beta_k falling linearly from ``TrainCfg.anchor_coef`` to 0 over
``TrainCfg.anchor_iterations`` policy updates (0: constant). This is kickstarting's distillation
term (Schmitt et al. 2018) with the source policy as the teacher: the policy keeps what the
source does (here the walker's gait) unless the reward pays more for leaving it than beta
charges. Not in the paper; off by default (docs/learning.md, warm start).
"""

from __future__ import annotations

import copy

from torch import nn

from dexdribbler.learning.config import TrainCfg


def frozen_copy(actor: nn.Module) -> nn.Module:
    """A copy of ``actor`` that takes no gradients and keeps its normalisers (eval mode)."""
    anchor = copy.deepcopy(actor)
    anchor.eval()
    for p in anchor.parameters():
        p.requires_grad_(False)
    return anchor


def anchor_weight(cfg: TrainCfg, policy_updates: int) -> float:
    """beta after ``policy_updates`` updates of the policy (negative: still in the critic warm-up)."""
    if cfg.anchor_coef == 0 or policy_updates < 0:
        return 0.0
    if cfg.anchor_iterations == 0:
        return cfg.anchor_coef
    return cfg.anchor_coef * max(0.0, 1.0 - policy_updates / cfg.anchor_iterations)
