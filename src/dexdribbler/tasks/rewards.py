"""Reward terms (the DribbleBot set, Ji et al. 2023; kept by the paper, Sec. "Reward
Design"; and a few more) and their combination.

Each term is a small pure function over batched tensors returning (N,), tested without an
env. A task declares which it uses, with their scales (``tasks/dribbling.py``,
``tasks/locomotion.py``); the env multiplies each by its scale and the control period dt and
combines them (:func:`combine_stacked`).
"""

from __future__ import annotations

import math

import torch

from dexdribbler.utils.rotations import wrap_to_pi
from dexdribbler.utils.vectors import planar_norm


def tracking_contacts_shaped_force(
    foot_force: torch.Tensor, desired_contact: torch.Tensor, sigma: float
) -> torch.Tensor:
    """-mean_i (1 - C_i) (1 - exp(-|F_i|^2 / sigma)): no force on swing feet. In [-1, 0]."""
    return -((1.0 - desired_contact) * (1.0 - torch.exp(-foot_force.square() / sigma))).mean(dim=-1)


def tracking_contacts_shaped_vel(foot_speed: torch.Tensor, desired_contact: torch.Tensor, sigma: float) -> torch.Tensor:
    """-mean_i C_i (1 - exp(-|v_i|^2 / sigma)): no motion of stance feet. In [-1, 0]."""
    return -(desired_contact * (1.0 - torch.exp(-foot_speed.square() / sigma))).mean(dim=-1)


def dribbling_robot_ball_vel(
    ball_pos_b: torch.Tensor, shoulder_pos_b: torch.Tensor, shoulder_vel_b: torch.Tensor, command_w: torch.Tensor
) -> torch.Tensor:
    """exp(-max(0, |c| - d . v_shoulder)^2): the FR shoulder approaches the ball at >= |c|."""
    offset = ball_pos_b[:, :2] - shoulder_pos_b[:, :2]
    direction = offset / planar_norm(offset, keepdim=True).clamp_min(1e-6)
    shortfall = planar_norm(command_w) - (direction * shoulder_vel_b[:, :2]).sum(dim=-1)
    return torch.exp(-shortfall.clamp_min(0.0).square())


def dribbling_robot_ball_pos(ball_pos_b: torch.Tensor, shoulder_pos_b: torch.Tensor) -> torch.Tensor:
    """exp(-4 |p_ball - p_FR_shoulder|^2), body frame."""
    return torch.exp(-4.0 * (ball_pos_b - shoulder_pos_b).square().sum(dim=-1))


def dribbling_ball_in_front(ball_pos_b: torch.Tensor, spot_b: tuple[float, float], sigma_m: float) -> torch.Tensor:
    """exp(-|p_ball,xy - p_spot|^2 / sigma^2), body frame: the ball at a spot ahead of the front
    feet (ours: ``dribbling_robot_ball_pos`` pays the ball under the front of the trunk about as
    much as ahead of it, and a walker walks over the ball, docs/experiments/2026-12-21-*)."""
    dx, dy = ball_pos_b[:, 0] - spot_b[0], ball_pos_b[:, 1] - spot_b[1]  # no tensor built per step
    return torch.exp(-(dx.square() + dy.square()) / sigma_m**2)


def dribbling_ball_vel(command_w: torch.Tensor, ball_vel_w: torch.Tensor, sigma: float) -> torch.Tensor:
    """exp(-|c - v_ball|^2 / (2 sigma)), world frame: the task reward."""
    return torch.exp(-(command_w - ball_vel_w[:, :2]).square().sum(dim=-1) / (2.0 * sigma))


def dribbling_robot_ball_yaw(
    ball_pos_w: torch.Tensor, base_pos_w: torch.Tensor, command_w: torch.Tensor, yaw: torch.Tensor
) -> torch.Tensor:
    """exp(-2 (e_cmd + e_body)): the robot-ball direction agrees with the command direction
    (e_cmd = |u_c| - d . u_c) and with the body heading (e_body = 1 - d . u_yaw)."""
    offset = ball_pos_w[:, :2] - base_pos_w[:, :2]
    direction = offset / planar_norm(offset, keepdim=True).clamp_min(1e-6)
    speed = planar_norm(command_w, keepdim=True)
    unit_command = command_w / speed.clamp_min(1e-6)
    cmd_error = planar_norm(unit_command) - (direction * unit_command).sum(dim=-1)
    heading = torch.stack([torch.cos(yaw), torch.sin(yaw)], dim=-1)
    body_error = 1.0 - (direction * heading).sum(dim=-1)
    return torch.exp(-2.0 * (cmd_error + body_error))


def dribbling_ball_vel_norm(command_w: torch.Tensor, ball_vel_w: torch.Tensor, width: float = 1.0) -> torch.Tensor:
    """exp(-2 (|c| - |v_ball|)^2 / width) (width: the robot's speed scale squared, the Go1's 1)."""
    return torch.exp(-2.0 * (planar_norm(command_w) - planar_norm(ball_vel_w)).square() / width)


def dribbling_ball_vel_angle(command_w: torch.Tensor, ball_vel_w: torch.Tensor) -> torch.Tensor:
    """1 - dtheta^2 / pi^2, dtheta the angle between c and v_ball (wrapped)."""
    angle = torch.atan2(command_w[:, 1], command_w[:, 0]) - torch.atan2(ball_vel_w[:, 1], ball_vel_w[:, 0])
    return 1.0 - wrap_to_pi(angle).square() / math.pi**2


def tracking_lin_vel(command_w: torch.Tensor, base_lin_vel_w: torch.Tensor, sigma: float) -> torch.Tensor:
    """exp(-|c - v_base,xy|^2 / sigma), world frame: the body moves at the ball's commanded
    velocity. Walk-these-ways' velocity-tracking term (there against a body command, sigma
    0.25), not part of the DribbleBot set: with ``--env.rewards.scales.tracking-lin-vel`` it teaches
    walking, which the dribbling terms reward only weakly (docs/learning.md)."""
    return torch.exp(-(command_w - base_lin_vel_w[:, :2]).square().sum(dim=-1) / sigma)


def tracking_lin_vel_yaw(command_yaw: torch.Tensor, lin_vel_yaw: torch.Tensor, sigma: float) -> torch.Tensor:
    """exp(-|c_xy - v_xy|^2 / sigma), both in the yaw frame."""
    return torch.exp(-(command_yaw[:, :2] - lin_vel_yaw[:, :2]).square().sum(dim=-1) / sigma)


def tracking_ang_vel(yaw_rate_command: torch.Tensor, yaw_rate: torch.Tensor, sigma: float) -> torch.Tensor:
    """exp(-(c_w - w_z)^2 / sigma)."""
    return torch.exp(-(yaw_rate_command - yaw_rate).square() / sigma)


def dribbling_ball_vel_linear(command_w: torch.Tensor, ball_vel_w: torch.Tensor, min_speed_mps: float) -> torch.Tensor:
    """1 - |c - v_ball| / max(|c|, v0), world frame: 1 when the ball moves as commanded, 0 for a
    ball at rest under a command of at least v0, negative for a ball moving the wrong way.

    Not in the DribbleBot set. The set's Gaussian ``dribbling_ball_vel`` (sigma 0.25) pays a
    resting ball 84 % of its maximum under a 0.3 m/s command and 7 % under 1.15 m/s; this term
    is linear in the evaluation's absolute tracking error (ATE, ``eval/experiments.py``) and
    pays standing nothing at any commanded speed (docs/experiments/2026-12-20-dribbling-curriculum.md).
    Unbounded below, so it is accepted only with the additive combination (``RewardCfg``)."""
    error = planar_norm(command_w - ball_vel_w[:, :2])
    return 1.0 - error / planar_norm(command_w).clamp_min(min_speed_mps)


def collision(contact_force: torch.Tensor, threshold_n: float) -> torch.Tensor:
    """Number of penalised bodies in contact above the threshold."""
    return (contact_force > threshold_n).float().sum(dim=-1)


def ball_body_contact(body_force: torch.Tensor, ground_force: torch.Tensor, threshold_n: float) -> torch.Tensor:
    """1 where a termination body (trunk, hip, thigh) touches something other than the terrain
    (in the scene: the ball) above the threshold, else 0. ``body_force``: each body's largest
    contact force, ``ground_force``: its largest with the terrain (both (N, bodies)): a larger
    contact than any with the ground is one with another object."""
    return ((body_force - ground_force) > threshold_n).any(dim=-1).float()


def ball_foot_impact(
    foot_pos_w: torch.Tensor, foot_speed: torch.Tensor, ball_pos_w: torch.Tensor, near_m: float
) -> torch.Tensor:
    """sum_i 1[|p_foot,i - p_ball| < near_m] |v_foot,i|^2 ((m/s)^2), the feet's speed at the ball.

    A trotting walker's swing feet meet the ball at 1.8 m/s (median; 3 m/s at the 90th
    percentile) and send it off faster than the robot walks (docs/experiments/2026-12-21-pusher-kicks.md).
    ``foot_pos_w`` (N, F, 3), ``foot_speed`` (N, F), ``ball_pos_w`` (N, 3)."""
    near = (foot_pos_w - ball_pos_w[:, None, :]).square().sum(dim=-1) < near_m**2
    return (near * foot_speed.square()).sum(dim=-1)


def orientation(projected_gravity_b: torch.Tensor) -> torch.Tensor:
    """|g_xy|^2 in the body frame: 0 when upright."""
    return projected_gravity_b[:, :2].square().sum(dim=-1)


def lin_vel_z(base_lin_vel_b: torch.Tensor) -> torch.Tensor:
    """v_z^2 (body frame): no bouncing."""
    return base_lin_vel_b[:, 2].square()


def torques(joint_torque: torch.Tensor) -> torch.Tensor:
    """sum tau^2 over the joints."""
    return joint_torque.square().sum(dim=-1)


def dof_pos(joint_pos: torch.Tensor, default_joint_pos: torch.Tensor) -> torch.Tensor:
    """sum (q - q_default)^2: stay near the default pose."""
    return (joint_pos - default_joint_pos).square().sum(dim=-1)


def dof_acc(joint_vel: torch.Tensor, last_joint_vel: torch.Tensor, dt_s: float) -> torch.Tensor:
    """sum ((qd_t - qd_{t-1}) / dt)^2: joint accelerations."""
    return ((joint_vel - last_joint_vel) / dt_s).square().sum(dim=-1)


def dof_vel(joint_vel: torch.Tensor) -> torch.Tensor:
    """sum qd^2: joint velocities."""
    return joint_vel.square().sum(dim=-1)


def action_rate(action: torch.Tensor, last_action: torch.Tensor) -> torch.Tensor:
    """sum (a_t - a_{t-1})^2."""
    return (action - last_action).square().sum(dim=-1)


def action_smoothness_1(target: torch.Tensor, last_target: torch.Tensor, last_action: torch.Tensor) -> torch.Tensor:
    """sum (q*_t - q*_{t-1})^2, not on the first step after a reset (last action 0)."""
    return ((target - last_target).square() * (last_action != 0)).sum(dim=-1)


def action_smoothness_2(
    target: torch.Tensor, last_target: torch.Tensor, last_last_target: torch.Tensor, last_action: torch.Tensor
) -> torch.Tensor:
    """sum (q*_t - 2 q*_{t-1} + q*_{t-2})^2, not right after a reset."""
    return ((target - 2.0 * last_target + last_last_target).square() * (last_action != 0)).sum(dim=-1)


def dof_pos_limits(joint_pos: torch.Tensor, soft_low: torch.Tensor, soft_high: torch.Tensor) -> torch.Tensor:
    """sum of how far each joint is outside its soft limits (rad)."""
    return ((soft_low - joint_pos).clamp_min(0.0) + (joint_pos - soft_high).clamp_min(0.0)).sum(dim=-1)


def combine_stacked(
    stacked: torch.Tensor,
    positive_w: torch.Tensor,
    negative_w: torch.Tensor,
    negative_sigma: float,
    additive: bool = False,
) -> torch.Tensor:
    """r = r_pos exp(r_neg / sigma) from term-major stacked terms (T, N) and the group weights
    (T,). Term-major because stacking T tensors of (N,) along a new first dim is a plain copy
    of each, several times faster on the CPU than interleaving them into (N, T)."""
    if additive:  # r = max(r_pos + r_neg, 0)
        return ((positive_w + negative_w) @ stacked).clamp_min(0.0)
    return (positive_w @ stacked) * torch.exp((negative_w @ stacked) / negative_sigma)
