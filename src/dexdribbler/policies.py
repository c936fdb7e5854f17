"""Scripted policies: they let the MDP, the evaluation suite and the videos be checked
before any training.

- ``zero``: a = 0, the joint targets are the default pose (plus each env's calibration
  offset, which the world adds).
- ``stand``: cancels the calibration offset, so the joints aim exactly at the default pose.
- ``random``: a ~ U[-1, 1] per joint, seeded.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from tensordict import TensorDict

from dexdribbler.tasks.env import DribbleEnv

Policy = Callable[[TensorDict], torch.Tensor]
SCRIPTED = ("zero", "stand", "random")


def scripted_policy(name: str, env: DribbleEnv, seed: int = 0) -> Policy:
    """The scripted policy ``name`` for ``env``; unknown names raise a ValueError."""
    shape = (env.num_envs, env.num_actions)
    if name == "zero":
        return lambda obs: torch.zeros(shape, device=env.device)
    if name == "stand":

        def stand(obs: TensorDict) -> torch.Tensor:
            offset = torch.as_tensor(env.world.dr_params.joint_calibration_rad, dtype=torch.float32)
            return (-offset / env.action.scale.cpu()).to(env.device)

        return stand
    if name == "random":
        gen = torch.Generator().manual_seed(seed)
        return lambda obs: (2.0 * torch.rand(shape, generator=gen) - 1.0).to(env.device)
    raise ValueError(f"unknown scripted policy {name!r}; choose one of {list(SCRIPTED)}")
