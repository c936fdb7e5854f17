"""Reward shaping by the dynamic supervision.

Paper (Sec. "Feedback Controller in the Learning Loop"):

    r' = exp(-dp_feet / sigma) (r + exp(-|v - v_ref|)),   sigma = 0.02
    dp_feet = sum_i (1 - near_i) |p_foot_i - p_RH_i(v_ref)|

with near_i = 1 when the ball is within 10 cm of foot i (its error does not count, so the
foot near the ball is free to manoeuvre). Released code (``released``):

    r' = exp(-10 dt err / 0.02) (r + 2 dt exp(-|v_ref - v|^2 / 0.25)),
    err = sum_i (1 - near_i) |p_foot_i - p_RH_i|^2,  near_i: foot within 0.2 m of the ball centre.

Which one the DexDribbler preset uses, and why: ``docs/task.md`` (Dynamic supervision).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import torch

from dexdribbler.utils.vectors import planar_norm


@dataclass(frozen=True)
class ShapingCfg:
    """Shaping settings.

    Attributes:
        mode: ``paper``, ``released`` or ``off`` (no shaping: DribbleBot, DribbleBot+); in a
            training config ``preset``: the method's own (``learning/config.method_env_cfg``).
        sigma_m: sigma of the foot-error factor (both forms).
        near_ball_surface_m: paper form: a foot within this distance of the ball's
            surface is free.
        released_near_ball_center_m: released form: a foot within this distance of the
            ball's centre is free.
        released_error_gain: released form: the 10 in exp(-10 dt err / sigma).
        released_bonus: released form: the 2 in 2 dt exp(-|dv|^2 / s).
        released_velocity_sigma: released form: s in exp(-|dv|^2 / s) ((m/s)^2).
    """

    mode: Literal["preset", "paper", "released", "off"] = "released"
    sigma_m: float = 0.02
    near_ball_surface_m: float = 0.10
    released_near_ball_center_m: float = 0.20
    released_error_gain: float = 10.0
    released_bonus: float = 2.0
    released_velocity_sigma: float = 0.25


def near_ball_mask(foot_pos_w: torch.Tensor, ball_pos_w: torch.Tensor, threshold_m: float) -> torch.Tensor:
    """(N, feet) True where |p_foot - p_ball| < threshold (distance between centres)."""
    return (foot_pos_w - ball_pos_w[:, None, :]).norm(dim=-1) < threshold_m


def feet_error(
    foot_xy_yaw: torch.Tensor, target_xy_yaw: torch.Tensor, near: torch.Tensor, squared: bool
) -> torch.Tensor:
    """sum_i (1 - near_i) e_i with e_i = |dp_i| (paper) or |dp_i|^2 (released), (N,)."""
    dist = planar_norm(foot_xy_yaw - target_xy_yaw)
    error = dist.square() if squared else dist
    return (error * (~near)).sum(dim=-1)


def shape_paper(reward: torch.Tensor, dp_feet: torch.Tensor, vel_error: torch.Tensor, sigma_m: float) -> torch.Tensor:
    """r' = exp(-dp_feet / sigma) (r + exp(-|v - v_ref|)), (N,)."""
    return torch.exp(-dp_feet / sigma_m) * (reward + torch.exp(-vel_error))


def shape_released(
    reward: torch.Tensor, err: torch.Tensor, vel_error: torch.Tensor, dt_s: float, cfg: ShapingCfg
) -> torch.Tensor:
    """r' = exp(-10 dt err / sigma) (r + 2 dt exp(-|dv|^2 / 0.25)), (N,)."""
    factor = torch.exp(-cfg.released_error_gain * dt_s * err / cfg.sigma_m)
    return factor * (reward + cfg.released_bonus * dt_s * torch.exp(-vel_error.square() / cfg.released_velocity_sigma))


def shaping_factor(err: torch.Tensor, dt_s: float, cfg: ShapingCfg) -> torch.Tensor:
    """The multiplicative foot factor of ``cfg.mode`` (logged), (N,)."""
    if cfg.mode == "paper":
        return torch.exp(-err / cfg.sigma_m)
    if cfg.mode == "released":
        return torch.exp(-cfg.released_error_gain * dt_s * err / cfg.sigma_m)
    return torch.ones_like(err)


def shape(
    cfg: ShapingCfg,
    reward: torch.Tensor,
    foot_xy_yaw: torch.Tensor,
    target_xy_yaw: torch.Tensor,
    foot_pos_w: torch.Tensor,
    ball_pos_w: torch.Tensor,
    ball_radius_m: float,
    vel_error: torch.Tensor,
    dt_s: float,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Shaped reward and the foot error of ``cfg.mode``; ``off`` returns r unchanged."""
    if cfg.mode == "off":
        return reward, torch.zeros_like(reward)
    if cfg.mode == "paper":
        near = near_ball_mask(foot_pos_w, ball_pos_w, ball_radius_m + cfg.near_ball_surface_m)
        err = feet_error(foot_xy_yaw, target_xy_yaw, near, squared=False)
        return shape_paper(reward, err, vel_error, cfg.sigma_m), err
    if cfg.mode == "released":
        near = near_ball_mask(foot_pos_w, ball_pos_w, cfg.released_near_ball_center_m)
        err = feet_error(foot_xy_yaw, target_xy_yaw, near, squared=True)
        return shape_released(reward, err, vel_error, dt_s, cfg), err
    raise ValueError(f"unknown shaping mode {cfg.mode!r}; choose 'paper', 'released' or 'off'")
