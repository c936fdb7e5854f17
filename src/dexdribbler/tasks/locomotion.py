"""The locomotion task: the Go1 tracks a body-velocity command (the first training stage).

Same world as dribbling (robot, terrains, the full DR table, PD, action mapping and lag,
observation noise and 25-step history, gait clock), with:

- commands (vx, vy) in the yaw frame, uniform in [-1, 1] m/s each, and a yaw rate uniform
  in [-1, 1] rad/s, resampled every 10 s; a share of them is 0 (stand still) and a planar
  command slower than 0.2 m/s is 0;
- an additive reward of the legged_gym / walk-these-ways kind, velocity tracking the largest
  term, the gait-clock contact terms, the usual penalties; the total is clipped at 0 from
  below (legged_gym's ``only_positive_rewards``) so that ending an episode never pays;
- the ball parked out of reach (30 m ahead) and no ball terminations.

Policy step observation (47 values) and how it lines up with dribbling's (49):

    slots 0-43   projected gravity 3, joint position - default 12, joint velocity x 0.05 12,
                 last action 12, gait clock 4, body yaw 1      (identical in both tasks)
    slots 44-46  locomotion: velocity command (vx, vy, yaw rate), yaw frame
                 dribbling:   ball position in the body frame 3, then the ball command 2 (yaw frame)

so a dribbling policy starts from a locomotion policy's weights on slots 0-43 of every
history step, and its ball command (slots 47-48) from the weights of the body command's
(vx, vy) (slots 44-45): at first it walks at the ball's commanded velocity
(``learning/transfer.py``).
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields

import torch

from dexdribbler.sim.state import Snapshot
from dexdribbler.tasks import rewards as R
from dexdribbler.tasks import terminations as T
from dexdribbler.tasks.config import DribbleEnvCfg
from dexdribbler.tasks.dribbling import dr_terms
from dexdribbler.tasks.env import DribbleEnv, Tensors
from dexdribbler.tasks.gait import desired_contact_states
from dexdribbler.tasks.observations import body_terms, proprioceptive_terms
from dexdribbler.tasks.terms import ObsTerm, StepContext, TerminationTerm, reward_term, scales_config, without_noise
from dexdribbler.utils.vectors import planar_norm


def locomotion_policy_terms(num_joints: int, num_feet: int) -> tuple[ObsTerm, ...]:
    """The locomotion step observation (Go1: 47 values): the shared blocks, then the velocity command."""
    return (
        *proprioceptive_terms(num_joints, num_feet),
        ObsTerm("velocity_command_yaw", 3, 1.0, 0.0, "m/s, m/s, rad/s", get=lambda c: c.env.velocity_command),
    )


@dataclass(frozen=True)
class VelocityCommandCfg:
    """Body-velocity commands.

    Attributes:
        lin_vel_range_mps: range of each of vx, vy (yaw frame).
        yaw_rate_range_radps: range of the yaw rate.
        stand_fraction: share of commands that are exactly 0.
        zero_below_mps: a planar command slower than this becomes 0 (the yaw rate stays).
        resample_interval_s: commands are resampled this often.
    """

    lin_vel_range_mps: tuple[float, float] = (-1.0, 1.0)
    yaw_rate_range_radps: tuple[float, float] = (-1.0, 1.0)
    stand_fraction: float = 0.1
    zero_below_mps: float = 0.2
    resample_interval_s: float = 10.0

    def __post_init__(self) -> None:
        flag = "--locomotion.velocity-commands."
        for name in ("lin_vel_range_mps", "yaw_rate_range_radps"):
            low, high = getattr(self, name)
            if not low <= high:
                raise ValueError(f"{flag}{name.replace('_', '-')}={getattr(self, name)}: low must be <= high")
        if not 0.0 <= self.stand_fraction <= 1.0:
            raise ValueError(f"{flag}stand-fraction must be in [0, 1], got {self.stand_fraction}")
        if self.resample_interval_s <= 0:
            raise ValueError(f"{flag}resample-interval-s must be > 0, got {self.resample_interval_s}")


def ang_vel_xy(base_ang_vel_b: torch.Tensor) -> torch.Tensor:
    """|w_xy|^2 (body frame)."""
    return base_ang_vel_b[:, :2].square().sum(dim=-1)


def yaw_frame_velocity(base_lin_vel_w: torch.Tensor, yaw: torch.Tensor) -> torch.Tensor:
    """(N, 2) planar base velocity in the yaw frame: R_z(-yaw) v_xy."""
    c, s = torch.cos(yaw), torch.sin(yaw)
    vx, vy = base_lin_vel_w[:, 0], base_lin_vel_w[:, 1]
    return torch.stack([c * vx + s * vy, -s * vx + c * vy], dim=-1)


def _rc(c: StepContext) -> LocomotionRewardCfg:
    return c.env.cfg.locomotion.rewards


REWARD_TERMS = (
    reward_term(
        1.5,
        R.tracking_lin_vel_yaw,
        name="tracking_lin_vel",
        bind=lambda c: R.tracking_lin_vel_yaw(
            c.env.velocity_command,
            yaw_frame_velocity(c.s.base_lin_vel_w, c.s.yaw),
            _rc(c).tracking_sigma * c.speed_width,
        ),
    ),
    reward_term(
        0.75,
        R.tracking_ang_vel,
        lambda c: R.tracking_ang_vel(
            c.env.velocity_command[:, 2], c.s.base_ang_vel_b[:, 2], _rc(c).tracking_sigma * c.speed_width
        ),
    ),
    # walk-these-ways' gait-clock terms (there 4 in a multiplicative combination)
    reward_term(
        0.5,
        R.tracking_contacts_shaped_force,
        lambda c: R.tracking_contacts_shaped_force(c.s.foot_force, c.desired_contact, _rc(c).contact_force_sigma),
    ),
    reward_term(
        0.5,
        R.tracking_contacts_shaped_vel,
        lambda c: R.tracking_contacts_shaped_vel(c.s.foot_speed, c.desired_contact, _rc(c).contact_vel_sigma),
    ),
    reward_term(-2.0, R.lin_vel_z, lambda c: R.lin_vel_z(c.s.base_lin_vel_b)),
    reward_term(-0.05, ang_vel_xy, lambda c: ang_vel_xy(c.s.base_ang_vel_b)),
    reward_term(-1.0, R.orientation, lambda c: R.orientation(c.s.projected_gravity_b)),
    reward_term(-1e-4, R.torques, lambda c: R.torques(c.s.joint_torque)),
    reward_term(-2.5e-7, R.dof_acc, lambda c: R.dof_acc(c.s.joint_vel, c.state.last_joint_vel, c.env.dt_s)),
    reward_term(-0.01, R.action_rate, lambda c: R.action_rate(c.actions, c.state.last_action)),
    reward_term(
        -1.0,
        R.collision,
        lambda c: R.collision(c.s.body_contact_force[:, c.env.penalty_idx], _rc(c).collision_threshold_n),
    ),
    reward_term(-10.0, R.dof_pos_limits, lambda c: R.dof_pos_limits(c.s.joint_pos, c.env.soft_low, c.env.soft_high)),
)
"""The locomotion reward terms with their default scales (legged_gym's flat values unless noted)."""

LocomotionScales = scales_config(
    "LocomotionScales", REWARD_TERMS, __name__, "Scale of every locomotion reward term (each multiplied by dt)."
)
"""One float per term of :data:`REWARD_TERMS` (``--locomotion.rewards.scales.<name>``), generated from it."""


@dataclass(frozen=True)
class LocomotionRewardCfg:
    """Reward settings.

    Attributes:
        scales: per-term scales.
        tracking_sigma: sigma of both tracking kernels exp(-err^2 / sigma) ((m/s)^2, (rad/s)^2).
        contact_force_sigma: sigma of tracking_contacts_shaped_force (N^2).
        contact_vel_sigma: sigma of tracking_contacts_shaped_vel ((m/s)^2).
        collision_threshold_n: contact force above which a penalised body counts.
        soft_joint_limit: fraction of each joint range inside which dof_pos_limits is 0.
        only_positive: clip the total reward at 0 from below.
    """

    scales: LocomotionScales = field(default_factory=LocomotionScales)  # type: ignore[valid-type]
    tracking_sigma: float = 0.25
    contact_force_sigma: float = 100.0
    contact_vel_sigma: float = 10.0
    collision_threshold_n: float = 0.1
    soft_joint_limit: float = 0.9
    only_positive: bool = True

    def __post_init__(self) -> None:
        for name in ("tracking_sigma", "contact_force_sigma", "contact_vel_sigma"):
            if getattr(self, name) <= 0:
                value = getattr(self, name)
                raise ValueError(f"--locomotion.rewards.{name.replace('_', '-')} must be > 0, got {value}")


@dataclass(frozen=True)
class LocomotionTaskCfg:
    """What the locomotion task sets on top of the shared env (``TrainCfg.locomotion``).

    Attributes:
        episode_length_s: episode duration (20 s).
        velocity_commands: body-velocity commands.
        rewards: the additive reward set.
        ball_parking_distance_m: the ball is put this far ahead at every reset.
    """

    episode_length_s: float = 20.0
    velocity_commands: VelocityCommandCfg = field(default_factory=VelocityCommandCfg)
    rewards: LocomotionRewardCfg = field(default_factory=LocomotionRewardCfg)
    ball_parking_distance_m: float = 30.0


@dataclass(frozen=True)
class LocomotionEnvCfg(DribbleEnvCfg):
    """The locomotion task: the shared env's fields (world, observations, actions, gait,
    terminations) and the task's own (``locomotion``); dribbling's commands, kick-offs, rewards,
    guidance and shaping are not used.

    Attributes:
        locomotion: the task's commands, rewards and episode length.
    """

    episode_length_s: float = 20.0
    locomotion: LocomotionTaskCfg = field(default_factory=LocomotionTaskCfg)


def sample_velocity_commands(
    n: int, cfg: VelocityCommandCfg, generator: torch.Generator, scale: float = 1.0, speed_scale: float = 1.0
) -> torch.Tensor:
    """(n, 3) commands (vx, vy, yaw rate): uniform over the ranges times ``scale`` (a command
    curriculum's factor) and the robot's ``speed_scale`` k (``RobotSpec.speed_scale``), a
    ``stand_fraction`` share all 0, planar parts slower than k ``zero_below_mps`` 0."""
    u = torch.rand(n, 4, generator=generator)
    (lo, hi), (wlo, whi) = cfg.lin_vel_range_mps, cfg.yaw_rate_range_radps
    command = speed_scale * (scale * torch.cat([lo + (hi - lo) * u[:, :2], wlo + (whi - wlo) * u[:, 2:3]], dim=-1))
    slow = planar_norm(command[:, :2], keepdim=True) < speed_scale * cfg.zero_below_mps
    command[:, :2] = torch.where(slow, torch.zeros_like(command[:, :2]), command[:, :2])
    return torch.where(u[:, 3:] < cfg.stand_fraction, torch.zeros_like(command), command)


TERMINATION_TERMS = (
    TerminationTerm(
        "illegal_contact",
        lambda c: T.illegal_contact(
            c.s.body_contact_force[:, c.env.termination_idx], c.env.cfg.terminations.contact_force_n
        ),
        "a trunk, hip or thigh contact above contact_force_n (the ball is parked out of reach)",
    ),
)
"""The locomotion task's failure cause: a fall (no ball terminations)."""


class LocomotionEnv(DribbleEnv):
    """Velocity-tracking locomotion on the dribbling env's machinery (see module docstring)."""

    cfg: LocomotionEnvCfg
    reward_terms = REWARD_TERMS
    step_terms = staticmethod(locomotion_policy_terms)
    termination_terms = TERMINATION_TERMS
    tracking_term = "tracking_lin_vel"

    def __init__(self, cfg: LocomotionEnvCfg, num_envs: int, **kwargs: object) -> None:
        self.velocity_command = torch.zeros(num_envs, 3, device=torch.device(str(kwargs.get("device", "cpu"))))
        """(N, 3) the command (vx, vy in the yaw frame, yaw rate)."""
        super().__init__(cfg, num_envs, **kwargs)  # type: ignore[arg-type]
        self.command_interval = max(1, round(cfg.locomotion.velocity_commands.resample_interval_s / self.dt_s))
        rc = cfg.locomotion.rewards
        ranges = torch.tensor(self.robot.joint_range_rad, device=self.device)
        mid, half = ranges.mean(dim=1), (ranges[:, 1] - ranges[:, 0]) / 2
        self.soft_low, self.soft_high = mid - rc.soft_joint_limit * half, mid + rc.soft_joint_limit * half

    def _reward_scales(self) -> LocomotionScales:  # type: ignore[override]
        return self.cfg.locomotion.rewards.scales

    def _resample_commands(self, ids: torch.Tensor) -> None:
        commands = sample_velocity_commands(
            len(ids), self.cfg.locomotion.velocity_commands, self.generator, self.command_scale, self.robot.speed_scale
        )
        self.velocity_command[ids] = commands.to(self.device)

    def _start_episodes(self, ids: torch.Tensor) -> None:
        self._resample_commands(ids)
        self.world.place_ball_ahead(ids.cpu().numpy(), self.cfg.locomotion.ball_parking_distance_m)

    def _reward(
        self, s: Snapshot, actions: torch.Tensor, target: torch.Tensor, feet_idx: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, Tensors]:
        """r = sum of the declared terms times scale x dt (additive; clipped at 0 with ``only_positive``)."""
        table = self.reward_table
        desired = desired_contact_states(feet_idx, self.cfg.gait.kappa)
        stacked = table.stack(StepContext(self, s, feet_idx, actions, target, desired))  # (T, N)
        reward = ((table.positive_w + table.negative_w)[:, None] * stacked).sum(dim=0)
        if self.cfg.locomotion.rewards.only_positive:
            reward = reward.clamp_min(0.0)
        return reward, stacked, {"unshaped": reward}

    def _metrics(self, s: Snapshot, stacked: torch.Tensor, guidance: Tensors) -> Tensors:
        error = planar_norm(self.velocity_command[:, :2] - yaw_frame_velocity(s.base_lin_vel_w, s.yaw))
        return {
            "Metrics/lin_vel_tracking_per_s": stacked[self.tracking_row].mean() / self.dt_s,
            "Metrics/lin_vel_error_mps": error.mean(),
            "Metrics/yaw_rate_error_radps": (self.velocity_command[:, 2] - s.base_ang_vel_b[:, 2]).abs().mean(),
        }

    def _step_log(self, s: Snapshot) -> Tensors:
        return {}

    def critic_terms(self, dr_layout: list[tuple[str, int]]) -> tuple[ObsTerm, ...]:
        return without_noise(self.policy_terms) + body_terms() + dr_terms(dr_layout)

    def estimator_terms(self, dr_layout: list[tuple[str, int]]) -> tuple[ObsTerm, ...]:
        return body_terms()


def locomotion_cfg(
    terrain: str = "flat", base: LocomotionEnvCfg | None = None, robot: str | None = None
) -> LocomotionEnvCfg:
    """The locomotion task on ``terrain`` (with ``robot``; default: ``base``'s, the Go1)."""
    from dataclasses import replace

    from dexdribbler.sim.terrains import TerrainCfg

    base = base or LocomotionEnvCfg()
    world = replace(base.world, robot=robot or base.world.robot, terrain=TerrainCfg(name=terrain))
    return replace(base, world=world)


def locomotion_env_cfg(env: DribbleEnvCfg, task: LocomotionTaskCfg) -> LocomotionEnvCfg:
    """The locomotion task on the shared fields of ``env`` (world, observations, actions, ...)."""
    shared = {f.name: getattr(env, f.name) for f in fields(DribbleEnvCfg)}
    return LocomotionEnvCfg(**{**shared, "episode_length_s": task.episode_length_s}, locomotion=task)
