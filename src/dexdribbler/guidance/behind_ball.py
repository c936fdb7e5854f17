"""The behind-the-ball planner: the body-velocity command that puts the ball before a front
foot along the ball command and follows it (``pusher:`` policies, ``guidance/planner.py``; the
reference of the ``tracking_pusher_*`` dribbling reward terms, ``tasks/dribbling.py``).

A pure function of positions, the ball command and the body yaw: no env, no state.
"""

from __future__ import annotations

import torch

from dexdribbler.guidance.feedback import saturate
from dexdribbler.utils.rotations import rotate_yaw_inverse


def behind_ball_command(
    ball_pos_w: torch.Tensor, base_pos_w: torch.Tensor, command_w: torch.Tensor, yaw: torch.Tensor,
    behind_m: float = 0.28, foot_offset_m: float = 0.13, cone: float = 2.0, align_m: float = 0.15,
    gain_per_s: float = 2.5, yaw_gain: float = 2.0, clear_m: float = 0.6, speed_mps: float = 0.6,
) -> torch.Tensor:  # fmt: skip
    """(N, 3) locomotion command of the behind-the-ball planner (``pusher:`` policies).

    In the frame of the ball command c (c_hat along it, n_hat to its left), with the ball at
    a = (p_ball - p_base) . c_hat ahead of the body and l = (p_ball - p_base) . n_hat to its left:

    - the body is level with or past the ball (a <= 0): it goes round it on its own side,
      to p_ball - r c_hat - sign(l) r n_hat (``r = clear_m``; sign(0) = +1), at gain k;
    - otherwise it puts the ball before the front foot on the ball's side (l* = sign(l) w,
      ``w = foot_offset_m``, the front feet's lateral offset): a size-3 ball lined up with the
      body's centre passes between the front legs, under the trunk. The target backs off in
      a cone while the ball is off that line, so that the legs clear the ball as the body moves
      across:

        p* = p_ball - (d + k_c |l - l*|) c_hat - l* n_hat                  (``d = behind_m``, ``k_c = cone``)
        v  = |c| c_hat exp(-((l - l*) / sigma)^2) + k (p* - p_base)        (``sigma = align_m``, ``k = gain_per_s``)

      following the ball at the command's speed only once it is lined up (capped below).

    v is saturated at ``speed_mps`` (direction kept) in the yaw frame and the yaw rate k_yaw
    (angle of c_hat in the yaw frame) turns the body along the command (clipped to 1 rad/s).
    Positions and c in the world frame (N, 2 or 3). Defaults: the Go1 and its size-3 ball
    (0.28 m = the front feet's 0.19 m ahead of the trunk's centre plus the ball's radius); the
    gains were chosen on training seeds (``docs/experiments/2026-12-21-pusher-front-foot.md``);
    the slower walk (0.6 m/s: the swing feet kick the ball less far), the wider way round and
    the wider cone on 2026-12-22 (``docs/experiments/2026-12-22-pusher-low-drag.md``).
    """
    c = command_w[:, :2]
    c_hat = c / c.norm(dim=1, keepdim=True).clamp_min(1e-3)
    n_hat = torch.stack([-c_hat[:, 1], c_hat[:, 0]], dim=1)
    rel = ball_pos_w[:, :2] - base_pos_w[:, :2]
    ahead = (rel * c_hat).sum(dim=1, keepdim=True)
    lateral = (rel * n_hat).sum(dim=1, keepdim=True)
    ball_side = torch.where(lateral >= 0, 1.0, -1.0)
    off_line = lateral - ball_side * foot_offset_m
    behind_target = ball_pos_w[:, :2] - (behind_m + cone * off_line.abs()) * c_hat - ball_side * foot_offset_m * n_hat
    round_target = ball_pos_w[:, :2] - clear_m * c_hat - ball_side * clear_m * n_hat
    behind = ahead > 0
    target = torch.where(behind, behind_target, round_target)
    lined_up = torch.exp(-((off_line / align_m) ** 2))
    follow = torch.where(behind, lined_up * c.norm(dim=1, keepdim=True) * c_hat, torch.zeros_like(c))
    v_yaw = saturate(rotate_yaw_inverse(yaw, follow + gain_per_s * (target - base_pos_w[:, :2])), speed_mps)
    c_hat_yaw = rotate_yaw_inverse(yaw, c_hat)
    turn = (yaw_gain * torch.atan2(c_hat_yaw[:, 1], c_hat_yaw[:, 0])).clamp(-1.0, 1.0)
    return torch.cat([v_yaw, turn[:, None]], dim=-1)
