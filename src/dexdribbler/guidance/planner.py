"""The feedback guidance as a planner at run time: ``guided:<locomotion policy>``.

A hierarchical baseline (the controller used at deployment, as DTC does): the walking policy
of the locomotion stage is commanded at every control step by the guidance's reference body
velocity v_ref (``guidance/feedback.py``, the same controller and gains that shape the
DexDribbler reward) and a yaw rate that turns the body towards the ball:

    c_xy  = sat(R_z(-yaw) v_ref_w, 1)                (yaw frame, m/s; length at most 1)
    c_yaw = clip(k_yaw atan2(y_ball,b, x_ball,b), -1, 1)   (rad/s)

with the ball position the policy observes (``ball_observed_b``: lagged by the camera rate).
v_ref is the env's own (``DribbleEnv.guidance_state``): it is computed from the simulator's
ball and body state, as during training, so the figures are an upper bound on what the same
planner reaches with perceived ball velocities. The saturation (direction kept) and the clip
keep the command inside the range the walker was trained on (``tasks/locomotion.py``);
training saturates v_ref at 1 m/s too (``TrainCfg.env.guidance``). Nothing here is trained: the
baseline shows what the guidance alone achieves with a walking policy under it.

``pusher:<locomotion policy>`` commands the same walker with a hand planner instead
(:func:`behind_ball_command`): get behind the ball along the command with the ball before one
front foot, going round it if need be, and follow it at the command's speed (at most 0.6 m/s:
a faster walk kicks the ball further). It reads the
simulator's ball and body positions (privileged, like v_ref above); it is the teacher of the
distillation stage (``learning/distill.py``) and a second hierarchical baseline.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from tensordict import TensorDict

from dexdribbler.guidance.feedback import saturate
from dexdribbler.tasks.env import DribbleEnv
from dexdribbler.utils.rotations import rotate_yaw_inverse

PREFIX = "guided:"
PUSHER = "pusher:"
PLANNERS = ("guidance", "behind-ball")


def planner_command(v_ref_w: torch.Tensor, yaw: torch.Tensor, ball_b: torch.Tensor, yaw_gain: float) -> torch.Tensor:
    """(N, 3) locomotion command (vx, vy yaw frame; yaw rate) from v_ref (world, (N, 2)), the
    body yaw (N,) and the observed ball position (body frame, (N, >= 2))."""
    v_yaw = saturate(rotate_yaw_inverse(yaw, v_ref_w), 1.0)
    turn = (yaw_gain * torch.atan2(ball_b[:, 1], ball_b[:, 0])).clamp(-1.0, 1.0)
    return torch.cat([v_yaw, turn[:, None]], dim=-1)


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


class GuidedPolicy:
    """A locomotion policy commanded by the guidance in a dribbling env (module docstring);
    ``state``: the walker file's state when the caller has read it (read from ``source`` if None).

    Attributes:
        env: the dribbling env the policy acts in.
        walker: the locomotion actor (deterministic), built for a one-env locomotion task.
        command: (N, 3) the last locomotion command given.
        history: (N, H, 47) the walker's observation history, oldest first.
        yaw_gain: k_yaw (1/s).
    """

    def __init__(
        self, source: str, env: DribbleEnv, yaw_gain: float = 2.0, planner: str = "guidance", state: dict | None = None,
        planner_kwargs: dict[str, float] | None = None,
    ) -> None:  # fmt: skip
        if planner not in PLANNERS:
            raise ValueError(f"planner must be one of {PLANNERS}, got {planner!r}")
        self.planner = planner
        self.planner_kwargs = dict(planner_kwargs or {})
        """Further keyword arguments of :func:`behind_ball_command` (its defaults where absent)."""
        from dexdribbler.learning.checkpoint import load_checkpoint, restore_actor
        from dexdribbler.tasks.locomotion import LocomotionEnv, locomotion_cfg

        state = load_checkpoint(source) if state is None else state
        if state["train_cfg"].get("task") != "locomotion":
            raise ValueError(f"guided:{source}: the planner commands a locomotion policy, not a dribbling one")
        shell = LocomotionEnv(locomotion_cfg("flat", robot=env.robot.name), 1, seed=0)
        self.env = env
        self.walker = restore_actor(state, shell, source, str(env.device))
        # the leading slots (gravity, joints, last action, gait clock, yaw; Go1: 0-43) mean the same
        # in both tasks (docs/learning.md): they end with the body yaw
        self.yaw_slot = dict(env.observation_layout()["policy_step"])["body_yaw_w"].start
        """The slot of the body yaw in a step observation."""
        self.shared = self.yaw_slot + 1
        """The number of leading slots both tasks share."""
        self.scale = shell.obs_scale[self.shared : shell.step_obs_dim].to(env.device)
        self.history_length = shell.cfg.observations.history_length
        shell.close()
        if env.cfg.observations.history_length != self.history_length:
            raise ValueError(f"guided:{source}: history lengths differ ({self.history_length} vs the env's)")
        self.yaw_gain = yaw_gain
        self.command = torch.zeros(env.num_envs, 3, device=env.device)
        self.command_history = torch.zeros(env.num_envs, self.history_length, 3, device=env.device)
        self._started = torch.zeros(env.num_envs, dtype=torch.bool, device=env.device)

    def __call__(self, obs: TensorDict) -> torch.Tensor:
        env = self.env
        yaw = env.history[:, -1, self.yaw_slot] / env.obs_scale[self.yaw_slot]
        if self.planner == "behind-ball":
            s = env.world.snapshot(env.device)
            kwargs = {"yaw_gain": self.yaw_gain, **self.planner_kwargs}
            command = behind_ball_command(s.ball_pos_w, s.base_pos_w, env.command_w, yaw, **kwargs)
        else:
            v_ref_w = env.guidance_state.get("v_ref_w", env.command_w)
            command = planner_command(v_ref_w, yaw, env.state.ball_observed_b, self.yaw_gain)
        return self.act(command)

    def act(self, command: torch.Tensor) -> torch.Tensor:
        """The walker's joint actions under the locomotion ``command`` (N, 3): vx, vy (yaw
        frame, m/s), yaw rate (rad/s); any planner, hand-made or learned, gives it."""
        env = self.env
        scaled = command * self.scale
        fresh = (env.episode_length_buf == 0) | ~self._started
        self.command_history = torch.cat([self.command_history[:, 1:], scaled[:, None]], dim=1)
        self.command_history[fresh] = scaled[fresh, None].expand(-1, self.history_length, -1)
        self._started[:] = True
        self.command = command
        walker_obs = torch.cat([env.history[..., : self.shared], self.command_history], dim=-1)
        with torch.inference_mode():
            return self.walker(TensorDict({"policy": walker_obs.reshape(env.num_envs, -1)}, batch_size=[env.num_envs]))


def guided_policy(source: str, env: DribbleEnv, state: dict | None = None) -> Callable[[TensorDict], torch.Tensor]:
    """``guided:<source>`` (the guidance's v_ref) or ``pusher:<source>`` (the behind-the-ball
    planner) -> the policy; ``source`` a locomotion checkpoint, policy file or ``pretrained:NAME``
    (``state``: that file's state when the caller has read it)."""
    if source.startswith(PUSHER):
        return GuidedPolicy(source[len(PUSHER) :], env, planner="behind-ball", state=state)
    return GuidedPolicy(source[len(PREFIX) :] if source.startswith(PREFIX) else source, env, state=state)
