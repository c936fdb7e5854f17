"""The feedback block: a reference body velocity from ball, robot and command.

Two forms, selected by ``GuidanceCfg.mode``:

- ``paper`` (paper Eq. in Sec. "Feedback Controller in the Learning Loop"):
  v_ref = K_P (v_ball - v_robot) + K_I ∫ (v_ball - v_robot) dt + K_CMD (v_ball - c),
  K_P = 0.5, K_I = 4.0, K_CMD = 1.0, horizontal, world frame. The integral lives per env and
  restarts at zero with the episode; it equals the change of the ball's position relative to
  the robot since the reset.
- ``released`` (the code that produced the paper's checkpoints, proportional only):
  p_target = p_ball + k1 (v_ball - c); v_ref = k2 (p_target - p_base) + k3 (v_ball - v_base),
  k1 = 1, k2 = 4, k3 = 0.5.

Both give the "deliberate overshoot": with the robot at (or behind) a ball that rolls faster
than the command, v_ref exceeds the ball's velocity, so the body must get ahead of the ball
to stop it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import torch

from dexdribbler.utils.vectors import planar_norm


@dataclass(frozen=True)
class GuidanceCfg:
    """Feedback-controller settings.

    Attributes:
        mode: ``paper`` (PI + command term) or ``released`` (position-target form).
        kp: K_P, gain on v_ball - v_robot (paper form), 1/1.
        ki: K_I, gain on the integral of v_ball - v_robot (paper form), 1/s.
        kcmd: K_CMD, gain on v_ball - c (paper form), 1/1.
        k1_s: released form: lead time of the position target along v_ball - c (s).
        k2_per_s: released form: gain on p_target - p_base (1/s).
        k3: released form: gain on v_ball - v_base.
        max_speed_mps: if set, v_ref is saturated to this speed (direction kept), as a
            controller's output is limited to what its plant can reach; None: unlimited
            (paper and released code). A training option, measured in ``docs/learning.md``.
    """

    mode: Literal["paper", "released"] = "paper"
    kp: float = 0.5
    ki: float = 4.0
    kcmd: float = 1.0
    k1_s: float = 1.0
    k2_per_s: float = 4.0
    k3: float = 0.5
    max_speed_mps: float | None = None

    def __post_init__(self) -> None:
        if self.mode not in ("paper", "released"):
            raise ValueError(f"unknown guidance mode {self.mode!r}; choose 'paper' or 'released'")
        if self.max_speed_mps is not None and self.max_speed_mps <= 0:
            raise ValueError(f"guidance max_speed_mps must be > 0 or None, got {self.max_speed_mps}")


def integrate_relative_velocity(
    integral_w: torch.Tensor, ball_vel_w: torch.Tensor, robot_vel_w: torch.Tensor, dt_s: float
) -> torch.Tensor:
    """I_t = I_{t-1} + (v_ball - v_robot) dt, (N, 2) in the world frame (forward Euler)."""
    return integral_w + (ball_vel_w - robot_vel_w) * dt_s


def reference_velocity_paper(
    ball_vel_w: torch.Tensor,
    robot_vel_w: torch.Tensor,
    integral_w: torch.Tensor,
    command_w: torch.Tensor,
    cfg: GuidanceCfg,
) -> torch.Tensor:
    """v_ref = K_P (v_ball - v_robot) + K_I I + K_CMD (v_ball - c), (N, 2) world frame."""
    return cfg.kp * (ball_vel_w - robot_vel_w) + cfg.ki * integral_w + cfg.kcmd * (ball_vel_w - command_w)


def reference_velocity_released(
    ball_pos_w: torch.Tensor,
    ball_vel_w: torch.Tensor,
    robot_pos_w: torch.Tensor,
    robot_vel_w: torch.Tensor,
    command_w: torch.Tensor,
    cfg: GuidanceCfg,
) -> torch.Tensor:
    """p_target = p_ball + k1 (v_ball - c); v_ref = k2 (p_target - p_base) + k3 (v_ball - v_base)."""
    target_w = ball_pos_w + cfg.k1_s * (ball_vel_w - command_w)
    return cfg.k2_per_s * (target_w - robot_pos_w) + cfg.k3 * (ball_vel_w - robot_vel_w)


def reference_velocity(
    cfg: GuidanceCfg,
    ball_pos_w: torch.Tensor,
    ball_vel_w: torch.Tensor,
    robot_pos_w: torch.Tensor,
    robot_vel_w: torch.Tensor,
    integral_w: torch.Tensor,
    command_w: torch.Tensor,
) -> torch.Tensor:
    """The reference body velocity of ``cfg.mode``, saturated at ``cfg.max_speed_mps`` when
    set; all arguments (N, 2) world frame."""
    if cfg.mode == "paper":
        v_ref_w = reference_velocity_paper(ball_vel_w, robot_vel_w, integral_w, command_w, cfg)
    elif cfg.mode == "released":
        v_ref_w = reference_velocity_released(ball_pos_w, ball_vel_w, robot_pos_w, robot_vel_w, command_w, cfg)
    else:
        raise ValueError(f"unknown guidance mode {cfg.mode!r}; choose 'paper' or 'released'")
    return v_ref_w if cfg.max_speed_mps is None else saturate(v_ref_w, cfg.max_speed_mps)


def saturate(vec_w: torch.Tensor, max_norm: float) -> torch.Tensor:
    """v min(1, max_norm / |v|): the vector's direction, its length at most ``max_norm``, (N, 2)."""
    return vec_w * (max_norm / planar_norm(vec_w, keepdim=True).clamp_min(1e-9)).clamp_max(1.0)
