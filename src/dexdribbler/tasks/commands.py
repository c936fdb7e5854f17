"""Commands: the target ball velocity (paper Sec. "State Definition").

(vx, vy) in the world frame, uniform in [-1.5, 1.5]^2 (paper DR table); a command slower
than 0.2 m/s is set to 0 so that standing still with the ball is trained; resampled every
10 s of a 40 s episode.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch


@dataclass(frozen=True)
class CommandCfg:
    """Ball-velocity command sampling.

    Attributes:
        vel_range_mps: range of each of vx, vy (world frame).
        zero_below_mps: commands with a smaller norm become 0.
        resample_interval_s: commands are resampled this often.
    """

    vel_range_mps: tuple[float, float] = (-1.5, 1.5)
    zero_below_mps: float = 0.2
    resample_interval_s: float = 10.0

    def __post_init__(self) -> None:
        low, high = self.vel_range_mps
        if not low <= high:
            raise ValueError(f"vel_range_mps={self.vel_range_mps}: low must be <= high")
        if self.resample_interval_s <= 0:
            raise ValueError(f"resample_interval_s must be > 0, got {self.resample_interval_s}")


def sample_commands(n: int, cfg: CommandCfg, generator: torch.Generator) -> torch.Tensor:
    """(n, 2) commands: U[low, high]^2, zeroed below ``zero_below_mps``."""
    low, high = cfg.vel_range_mps
    command = low + (high - low) * torch.rand(n, 2, generator=generator)
    slow = command.norm(dim=-1, keepdim=True) < cfg.zero_below_mps
    return torch.where(slow, torch.zeros_like(command), command)
