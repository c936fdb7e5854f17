"""Observation terms every task shares, and the ball-state helpers of the observations.

Per-step policy observation (released code, paper Sec. "State Definition"): projected gravity
3, joint position - default 12, joint velocity x 0.05 12, last action 12, gait clock 4, body
yaw 1 (:func:`proprioceptive_terms`), then the task's own blocks (dribbling: the ball position
in the body frame 3 (z = 0) and the ball-velocity command 2 in the yaw frame,
``tasks/dribbling.py``; the released code fed the command in the world frame: with the yaw
observed the two carry the same information, and in the yaw frame it takes the columns of the
locomotion policy's body-velocity command, ``learning/transfer.py``). The policy sees the last
25 of them. ``critic`` adds the privileged state; ``estimator`` holds the estimator's
regression targets. Every block is named, so that the layout can be printed (``dexdribbler
describe``) and exported with a policy.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import torch

from dexdribbler.tasks.gait import clock_inputs
from dexdribbler.tasks.terms import ObsTerm

if TYPE_CHECKING:
    from dexdribbler.sim.world import World


def proprioceptive_terms(num_joints: int, num_feet: int) -> tuple[ObsTerm, ...]:
    """The leading values of every task's step observation (released code, ``docs/references.md`` §3):
    what a policy knows of its own body, 3 + 3 joints + feet + 1 values (Go1: 44)."""
    return (
        ObsTerm("projected_gravity_b", 3, 1.0, 0.05, "1", get=lambda c: c.s.projected_gravity_b),
        ObsTerm("joint_pos_rel", num_joints, 1.0, 0.01, "rad", get=lambda c: c.s.joint_pos - c.env.default_joint_pos),
        ObsTerm("joint_vel", num_joints, 0.05, 0.1, "rad/s", get=lambda c: c.s.joint_vel),
        ObsTerm("last_action", num_joints, 1.0, 0.0, "-", get=lambda c: c.state.last_action),
        ObsTerm("gait_clock", num_feet, 1.0, 0.0, "-", get=lambda c: clock_inputs(c.feet_idx)),
        ObsTerm("body_yaw_w", 1, 1.0, 0.03, "rad", get=lambda c: c.s.yaw[:, None]),
    )


def body_terms() -> tuple[ObsTerm, ...]:
    """The body state the critic and the estimator see: velocities (body frame) and height."""
    return (
        ObsTerm("base_lin_vel_b", 3, unit="m/s", get=lambda c: c.s.base_lin_vel_b),
        ObsTerm("base_ang_vel_b", 3, unit="rad/s", get=lambda c: c.s.base_ang_vel_b),
        ObsTerm("base_height", 1, unit="m", get=lambda c: c.s.base_height[:, None]),
    )


def ball_pos_in_body(ball_rel_b: torch.Tensor) -> torch.Tensor:
    """Ball position in the body frame with z = 0 (what the perception stage delivers), (N, 3)."""
    return torch.cat([ball_rel_b[:, :2], torch.zeros_like(ball_rel_b[:, 2:])], dim=-1)


def prediction_gains(drag: torch.Tensor, dt_s: float, steps: int = 2) -> torch.Tensor:
    """g_k = (1 - exp(-C_D k dt)) / C_D for k = 1..steps, (N, steps): the distance a ball at unit
    speed covers in k control steps under a = -C_D v (paper Eq. 1); it tends to k dt as C_D -> 0.
    Depends on the drag alone, so the env keeps it with the DR parameters."""
    horizon = dt_s * torch.arange(1, steps + 1, dtype=drag.dtype, device=drag.device)
    c = drag[:, None]
    small = c.abs() < 1e-6
    return torch.where(small, horizon.expand(c.shape[0], -1), -torch.expm1(-c * horizon) / torch.where(small, 1.0, c))


def predict_with_gains(ball_pos_b: torch.Tensor, ball_vel_b: torch.Tensor, gains: torch.Tensor) -> torch.Tensor:
    """p(t + k dt) = p + v g_k for the gains (N, steps) of :func:`prediction_gains`, (N, 3 steps)."""
    predicted = ball_pos_b[:, None] + ball_vel_b[:, None] * gains[..., None]
    return predicted.reshape(ball_pos_b.shape[0], -1)


def predicted_ball_positions(
    ball_pos_b: torch.Tensor, ball_vel_b: torch.Tensor, drag: torch.Tensor, dt_s: float, steps: int = 2
) -> torch.Tensor:
    """Ball positions k = 1..steps control steps ahead under a = -C_D v (paper Eq. 1), (N, 3 steps):
    p(t + k dt) = p + v (1 - exp(-C_D k dt)) / C_D, which tends to p + v k dt as C_D -> 0."""
    return predict_with_gains(ball_pos_b, ball_vel_b, prediction_gains(drag, dt_s, steps))


class PrivilegedParams:
    """The world's DR parameters as the task reads them: (N, P) float32, normalised (the drag,
    last, physical; ``DRParams.privileged``), and the ball prediction gains of each env's drag.

    On the CPU the tensor is a view of the randomiser's float32 array; elsewhere a copy whose
    changed rows are refreshed. The gains are recomputed only for rows that changed since the
    last :meth:`read` (the randomiser counts versions per row)."""

    def __init__(self, world: World, dt_s: float, device: torch.device) -> None:
        self._randomizer = world.randomizer
        self._dt_s = dt_s
        self._device = device
        self._version = -1
        self._params = torch.zeros(0)
        self.gains = torch.zeros(0)
        """(N, 2) :func:`prediction_gains` of each env's drag, as of the last :meth:`read`."""

    def read(self) -> torch.Tensor:
        dr = self._randomizer
        if self._version < 0:
            self._params = torch.from_numpy(dr.privileged_f32).to(self._device)
            self.gains = prediction_gains(self._params[:, -1], self._dt_s)
        elif self._version != dr.version:
            rows = torch.from_numpy(np.flatnonzero(dr.row_version > self._version)).to(self._device)
            if self._device.type != "cpu":
                self._params[rows] = torch.from_numpy(dr.privileged_f32[rows.cpu().numpy()]).to(self._device)
            self.gains[rows] = prediction_gains(self._params[rows, -1], self._dt_s)
        self._version = dr.version
        return self._params
