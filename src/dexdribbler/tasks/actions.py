"""Actions: the policy's output as joint position targets (released code; paper Sec. "State
Definition", action space).

    q* = q_default + s a,   s = scale (abduction joints: scale x hip_factor),

the raw action ``a`` clipped to +-``clip`` first and ``q*`` to the joint ranges after. With
``lag_steps`` 1 the targets of a step come from the previous policy output (released code),
which the deployment runtime reproduces from the policy's metadata.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from dexdribbler.sim.robots import RobotSpec


@dataclass(frozen=True)
class ActionCfg:
    """Action to joint target.

    Attributes:
        scale: rad per unit action (0.5).
        hip_factor: extra factor on abduction joints (0.5, so 0.25 rad per unit).
        clip: raw actions are clipped to +-clip before scaling.
        lag_steps: 0 or 1; with 1 the joint targets of a step come from the previous policy
            output (released code).
    """

    scale: float = 0.5
    hip_factor: float = 0.5
    clip: float = 10.0
    lag_steps: int = 1

    def __post_init__(self) -> None:
        if self.lag_steps not in (0, 1):
            raise ValueError(f"--actions.lag-steps must be 0 or 1, got {self.lag_steps}")
        if not self.clip > 0:
            raise ValueError(f"--actions.clip must be > 0, got {self.clip}")


class JointPositionAction:
    """The action mapping of one robot (see module docstring)."""

    def __init__(self, cfg: ActionCfg, robot: RobotSpec, device: torch.device) -> None:
        self.cfg = cfg
        self.default_joint_pos = torch.tensor(robot.default_joint_pos_rad, device=device)
        """(joints,) q_default (rad)."""
        ranges = torch.tensor(robot.joint_range_rad, device=device)
        self.joint_low, self.joint_high = ranges[:, 0], ranges[:, 1]
        """(joints,) the joint ranges (rad) the targets are clipped to."""
        hips = torch.tensor([n in robot.abduction_joints for n in robot.joint_names], device=device)
        self.scale = cfg.scale * torch.where(hips, cfg.hip_factor, 1.0)
        """(joints,) rad per unit action."""

    def clip(self, actions: torch.Tensor) -> torch.Tensor:
        """The raw actions (N, joints) as float32 on the targets' device, clipped to +-``clip``."""
        return actions.to(self.scale.device, torch.float32).clamp(-self.cfg.clip, self.cfg.clip)

    def targets(self, clipped: torch.Tensor) -> torch.Tensor:
        """q* = q_default + s a, clipped to the joint ranges, (N, joints)."""
        return (self.default_joint_pos + self.scale * clipped).clamp(self.joint_low, self.joint_high)
