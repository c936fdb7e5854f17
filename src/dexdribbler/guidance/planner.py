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
(``guidance/behind_ball.py``): get behind the ball along the command with the ball before one
front foot, going round it if need be, and follow it at the command's speed (at most 0.6 m/s:
a faster walk kicks the ball further). It reads the
simulator's ball and body positions (privileged, like v_ref above); it is the teacher of the
distillation stage (``learning/distill.py``) and a second hierarchical baseline.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from tensordict import TensorDict

from dexdribbler.guidance.behind_ball import behind_ball_command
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
