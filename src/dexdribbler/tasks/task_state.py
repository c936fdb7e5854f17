"""What a task carries from one control step to the next, per env: the state the step's math
(``tasks/step.py``) reads and updates, and what a reset clears."""

from __future__ import annotations

from dataclasses import dataclass

import torch

from dexdribbler.tasks.observations import ball_pos_in_body


@dataclass
class TaskState:
    """Per-env buffers, float32 on the env's device, edited in place (only :meth:`record_step`
    swaps the last and the second-to-last action and target buffers, instead of copying).

    Attributes:
        gait_index: (N,) gait phase in [0, 1) (``tasks/gait.py``).
        integral_w: (N, 2) the guidance's integral of v_ball - v_robot (world frame, m; paper Eq. 4).
        ball_history_b: (N, lag + 1, 6) the ball's position and velocity (body frame) of the
            last lag + 1 steps, newest first.
        ball_observed_b: (N, 3) the ball position the policy sees: the lagged one of the last
            camera frame, z = 0.
        episode_sums: (T + 2, N) each computed reward term, the unshaped and the shaped reward,
            summed over the episode so far (term-major).
        last_action: (N, J) the policy output of the last step (the lagged action applied now).
        last_last_action: (N, J) the one before.
        last_target: (N, J) the joint targets of the last step.
        last_last_target: (N, J) the ones before.
        last_joint_vel: (N, J) the joint velocities after the last step.
    """

    gait_index: torch.Tensor
    integral_w: torch.Tensor
    ball_history_b: torch.Tensor
    ball_observed_b: torch.Tensor
    episode_sums: torch.Tensor
    last_action: torch.Tensor
    last_last_action: torch.Tensor
    last_target: torch.Tensor
    last_last_target: torch.Tensor
    last_joint_vel: torch.Tensor

    @classmethod
    def zeros(
        cls, num_envs: int, default_joint_pos: torch.Tensor, vision_lag_steps: int, reward_rows: int
    ) -> TaskState:
        """A fresh state: targets at the default pose, everything else 0."""
        n, nj, dev = num_envs, default_joint_pos.numel(), default_joint_pos.device
        z = lambda *shape: torch.zeros(*shape, device=dev)  # noqa: E731
        target = default_joint_pos.expand(n, nj).clone()
        return cls(
            gait_index=z(n), integral_w=z(n, 2), ball_history_b=z(n, vision_lag_steps + 1, 6),
            ball_observed_b=z(n, 3), episode_sums=z(reward_rows, n), last_action=z(n, nj),
            last_last_action=z(n, nj), last_target=target, last_last_target=target.clone(),
            last_joint_vel=z(n, nj),
        )  # fmt: skip

    def reset(self, ids: torch.Tensor, default_joint_pos: torch.Tensor) -> None:
        """Episode start of ``ids``: clock, integral, actions, targets, joint velocities and
        episode sums (the ball buffers follow the new state: :meth:`fill_ball`)."""
        for buffer in (self.gait_index, self.integral_w, self.last_action, self.last_last_action, self.last_joint_vel):
            buffer[ids] = 0.0
        self.last_target[ids] = default_joint_pos
        self.last_last_target[ids] = default_joint_pos
        self.episode_sums[:, ids] = 0.0

    def fill_ball(self, ids: torch.Tensor, ball_pos_b: torch.Tensor, ball_vel_b: torch.Tensor) -> None:
        """Every lag slot and the observed ball of ``ids`` = the ball's state now (rows of all envs)."""
        current = torch.cat([ball_pos_b, ball_vel_b], dim=-1)[ids]
        self.ball_history_b[ids] = current[:, None].expand(-1, self.ball_history_b.shape[1], -1)
        self.ball_observed_b[ids] = ball_pos_in_body(current[:, :3])

    def push_ball(self, ball_pos_b: torch.Tensor, ball_vel_b: torch.Tensor, arrived: torch.Tensor) -> None:
        """The ball's state now enters the lag buffer; where a camera frame ``arrived``, the
        observed ball becomes the lagged one."""
        current = torch.cat([ball_pos_b, ball_vel_b], dim=-1)
        self.ball_history_b.copy_(torch.cat([current[:, None], self.ball_history_b[:, :-1]], dim=1))
        lagged = ball_pos_in_body(self.ball_history_b[:, -1, :3])
        self.ball_observed_b.copy_(torch.where(arrived[:, None], lagged, self.ball_observed_b))

    def record_step(self, actions: torch.Tensor, target: torch.Tensor, joint_vel: torch.Tensor) -> None:
        """This step's actions, targets and joint velocities become the last ones (the buffers
        of the step before are swapped, then overwritten: no copies)."""
        self.last_last_action, self.last_action = self.last_action, self.last_last_action
        self.last_action.copy_(actions)
        self.last_last_target, self.last_target = self.last_target, self.last_last_target
        self.last_target.copy_(target)
        self.last_joint_vel.copy_(joint_vel)
