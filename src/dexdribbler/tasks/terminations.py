"""Terminations (released code, ``docs/references.md`` §6; the ball-speed check uses |v| on both signs).

Each returns (N,) bool. A timeout is not a failure: the env reports it as ``time_outs`` so
that PPO bootstraps the value there.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from dexdribbler.utils.vectors import planar_norm


@dataclass(frozen=True)
class TerminationCfg:
    """Termination thresholds.

    Attributes:
        contact_force_n: body, hip or thigh contact above this ends the episode.
        ball_contact_ends: with True (released code) any such contact ends it, the ball's
            included; with False only contacts with the terrain do (a fall), and the ball
            touching those bodies is left to the ``ball_body_contact`` penalty.
        ball_too_far_is_failure: with True (released code) a ball beyond
            ``max_ball_distance_m`` ends the episode as a failure; with False the env restarts
            the episode but reports it among ``time_outs``, so that PPO bootstraps the value
            there: losing the ball then costs the reward of the steps without it, not every
            future reward (which a robot standing still beside the ball never risks).
        max_ball_distance_m: horizontal robot-ball distance above this ends it.
        max_ball_speed_mps: a world ball-velocity component above this (either sign) ends it.
    """

    contact_force_n: float = 1.0
    ball_contact_ends: bool = True
    ball_too_far_is_failure: bool = True
    max_ball_distance_m: float = 3.0
    max_ball_speed_mps: float = 3.0


def illegal_contact(contact_force: torch.Tensor, threshold_n: float) -> torch.Tensor:
    """Any termination body in contact above the threshold; contact_force (N, bodies)."""
    return (contact_force > threshold_n).any(dim=-1)


def ball_too_far(ball_pos_w: torch.Tensor, base_pos_w: torch.Tensor, max_distance_m: float) -> torch.Tensor:
    return planar_norm(ball_pos_w[:, :2] - base_pos_w[:, :2]) > max_distance_m


def ball_too_fast(ball_vel_w: torch.Tensor, max_speed_mps: float) -> torch.Tensor:
    """|v_x| or |v_y| above the limit (the released code forgot the absolute value)."""
    return (ball_vel_w[:, :2].abs() > max_speed_mps).any(dim=-1)


def timeout(episode_length: torch.Tensor, max_episode_length: int) -> torch.Tensor:
    return episode_length >= max_episode_length
