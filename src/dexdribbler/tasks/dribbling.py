"""The dribbling task, declared: its reward terms, their scales and settings, its observation
groups and the dynamic supervision of a step (paper Sec. "Environment Design", "Reward
Design", "Dynamic Supervision").

Reward (the DribbleBot set, Ji et al. 2023, kept by the paper): every term below times its
scale and the control period dt, combined as the released code did,

    r = r_pos exp(r_neg / 0.02),   r_pos = sum of terms with scale > 0, r_neg = of those < 0,

then shaped by the guidance (DexDribbler only, ``guidance/shaping.py``). Terms of scale 0
are not computed. Policy step observation (49 values, paper Sec. "State Definition"): the
shared proprioceptive blocks (``observations.proprioceptive_terms``), the observed ball
position in the body frame and the ball-velocity command in the yaw frame.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import torch

from dexdribbler.guidance.behind_ball import behind_ball_command
from dexdribbler.guidance.feedback import integrate_relative_velocity, reference_velocity
from dexdribbler.guidance.raibert import raibert_foot_targets_yaw
from dexdribbler.guidance.shaping import shape, shaping_factor
from dexdribbler.sim.state import Snapshot
from dexdribbler.tasks import rewards as R
from dexdribbler.tasks import terminations as T
from dexdribbler.tasks.observations import body_terms, predict_with_gains, proprioceptive_terms
from dexdribbler.tasks.terms import ObsTerm, StepContext, TerminationTerm, reward_term, scales_config, without_noise
from dexdribbler.utils.rotations import rotate_yaw_inverse
from dexdribbler.utils.vectors import planar_norm


def _rc(c: StepContext):
    return c.env.cfg.rewards


def _pusher_command(c: StepContext) -> torch.Tensor:
    """(N, 3) the behind-the-ball planner's body command of this step (vx, vy yaw frame; yaw rate)."""
    return behind_ball_command(c.s.ball_pos_w, c.s.base_pos_w, c.env.command_w, c.s.yaw)


REWARD_TERMS = (
    reward_term(
        4.0,
        R.tracking_contacts_shaped_force,
        lambda c: R.tracking_contacts_shaped_force(c.s.foot_force, c.desired_contact, _rc(c).contact_force_sigma),
    ),
    reward_term(
        4.0,
        R.tracking_contacts_shaped_vel,
        lambda c: R.tracking_contacts_shaped_vel(c.s.foot_speed, c.desired_contact, _rc(c).contact_vel_sigma),
    ),
    reward_term(
        0.5,
        R.dribbling_robot_ball_vel,
        lambda c: R.dribbling_robot_ball_vel(c.s.ball_pos_b, c.s.reference_pos_b, c.s.reference_vel_b, c.env.command_w),
    ),
    reward_term(
        4.0, R.dribbling_robot_ball_pos, lambda c: R.dribbling_robot_ball_pos(c.s.ball_pos_b, c.s.reference_pos_b)
    ),
    reward_term(
        4.0,
        R.dribbling_ball_vel,
        lambda c: R.dribbling_ball_vel(c.env.command_w, c.s.ball_vel_w, _rc(c).ball_vel_sigma * c.speed_width),
    ),
    reward_term(
        4.0,
        R.dribbling_robot_ball_yaw,
        lambda c: R.dribbling_robot_ball_yaw(c.s.ball_pos_w, c.s.base_pos_w, c.env.command_w, c.s.yaw),
    ),
    reward_term(
        4.0,
        R.dribbling_ball_vel_norm,
        lambda c: R.dribbling_ball_vel_norm(c.env.command_w, c.s.ball_vel_w, c.speed_width),
    ),
    reward_term(4.0, R.dribbling_ball_vel_angle, lambda c: R.dribbling_ball_vel_angle(c.env.command_w, c.s.ball_vel_w)),
    reward_term(
        -5.0,
        R.collision,
        lambda c: R.collision(c.s.body_contact_force[:, c.env.penalty_idx], _rc(c).collision_threshold_n),
    ),
    reward_term(-5.0, R.orientation, lambda c: R.orientation(c.s.projected_gravity_b)),
    reward_term(-0.02, R.lin_vel_z, lambda c: R.lin_vel_z(c.s.base_lin_vel_b)),
    reward_term(-1e-4, R.torques, lambda c: R.torques(c.s.joint_torque)),
    reward_term(-0.05, R.dof_pos, lambda c: R.dof_pos(c.s.joint_pos, c.env.default_joint_pos)),
    reward_term(-2.5e-7, R.dof_acc, lambda c: R.dof_acc(c.s.joint_vel, c.state.last_joint_vel, c.env.dt_s)),
    reward_term(-1e-4, R.dof_vel, lambda c: R.dof_vel(c.s.joint_vel)),
    reward_term(-0.01, R.action_rate, lambda c: R.action_rate(c.actions, c.state.last_action)),
    reward_term(
        -0.1,
        R.action_smoothness_1,
        lambda c: R.action_smoothness_1(c.target, c.state.last_target, c.state.last_action),
    ),
    reward_term(
        -0.1,
        R.action_smoothness_2,
        lambda c: R.action_smoothness_2(c.target, c.state.last_target, c.state.last_last_target, c.state.last_action),
    ),
    reward_term(-10.0, R.dof_pos_limits, lambda c: R.dof_pos_limits(c.s.joint_pos, c.env.soft_low, c.env.soft_high)),
    # not in the DribbleBot set (0 in every preset):
    reward_term(
        0.0,
        R.ball_body_contact,
        lambda c: R.ball_body_contact(
            c.s.body_contact_force[:, c.env.termination_idx],
            c.s.ground_contact_force,
            c.env.cfg.terminations.contact_force_n,
        ),
    ),
    reward_term(
        0.0,
        R.tracking_lin_vel,
        lambda c: R.tracking_lin_vel(c.env.command_w, c.s.base_lin_vel_w, _rc(c).body_vel_sigma * c.speed_width),
    ),
    reward_term(
        0.0,
        R.dribbling_ball_in_front,
        lambda c: R.dribbling_ball_in_front(c.s.ball_pos_b, _rc(c).front_spot_b_m, _rc(c).front_spot_sigma_m),
    ),
    reward_term(
        0.0,
        R.ball_foot_impact,
        lambda c: R.ball_foot_impact(c.s.foot_pos_w, c.s.foot_speed, c.s.ball_pos_w, _rc(c).foot_impact_near_m),
    ),
    reward_term(
        0.0,
        R.dribbling_ball_vel_linear,
        lambda c: R.dribbling_ball_vel_linear(c.env.command_w, c.s.ball_vel_w, _rc(c).linear_min_speed_mps),
    ),
    # the body follows the behind-the-ball planner (``pusher:`` policies, guidance/behind_ball.py):
    reward_term(
        0.0,
        R.tracking_lin_vel_yaw,
        name="tracking_pusher_lin_vel",
        doc="exp(-|u_xy - v_xy|^2 / body_vel_sigma), yaw frame: the body follows the behind-the-ball planner's "
        "velocity command u (guidance/behind_ball.py; Go1 defaults).",
        bind=lambda c: R.tracking_lin_vel_yaw(
            _pusher_command(c),
            rotate_yaw_inverse(c.s.yaw, c.s.base_lin_vel_w[:, :2]),
            _rc(c).body_vel_sigma * c.speed_width,
        ),
    ),
    reward_term(
        0.0,
        R.tracking_ang_vel,
        name="tracking_pusher_yaw_rate",
        doc="exp(-(u_w - w_z)^2 / body_vel_sigma): the body turns at the behind-the-ball planner's yaw-rate command "
        "u_w (rad/s).",
        bind=lambda c: R.tracking_ang_vel(
            _pusher_command(c)[:, 2], c.s.base_ang_vel_b[:, 2], _rc(c).body_vel_sigma * c.speed_width
        ),
    ),
)
"""The dribbling reward terms with their default scales (``docs/references.md`` §5), in row order."""

RewardScales = scales_config(
    "RewardScales", REWARD_TERMS, __name__, "Scale of every dribbling reward term (each multiplied by dt)."
)
"""One float per term of :data:`REWARD_TERMS` (``--env.rewards.scales.<name>``), generated from it."""


@dataclass(frozen=True)
class RewardCfg:
    """Reward settings.

    Attributes:
        scales: per-term scales.
        contact_force_sigma: sigma of tracking_contacts_shaped_force (N^2).
        contact_vel_sigma: sigma of tracking_contacts_shaped_vel ((m/s)^2).
        ball_vel_sigma: sigma of dribbling_ball_vel ((m/s)^2; exp(-|c - v|^2 / (2 sigma))).
        body_vel_sigma: sigma of tracking_lin_vel ((m/s)^2; exp(-|c - v_base|^2 / sigma)) and of the
            two tracking_pusher terms (the same number in (m/s)^2 and, for the yaw rate, (rad/s)^2).
        linear_min_speed_mps: v0 of dribbling_ball_vel_linear (1 - |c - v_ball| / max(|c|, v0)).
        front_spot_b_m: (x, y) of dribbling_ball_in_front's spot, body frame (m; the Go1's: the
            ball, radius 0.09 m, touching the front feet, 0.19 m ahead of the base, from in front).
        front_spot_sigma_m: width of dribbling_ball_in_front (m).
        foot_impact_near_m: a foot counts in ball_foot_impact when its centre is this close to the
            ball's (m; the Go1's ball radius 0.09 m plus its foot radius 0.02 m plus a 0.04 m margin).
        negative_sigma: sigma of the combination r_pos exp(r_neg / sigma).
        combination: ``multiplicative`` (released code: r = r_pos exp(r_neg / sigma)) or
            ``additive`` (legged_gym: r = max(r_pos + r_neg, 0), as the locomotion stage; a
            robot standing beside the ball then no longer earns more by moving less).
        collision_threshold_n: contact force above which a penalised body counts.
        soft_joint_limit: fraction of each joint range inside which dof_pos_limits is 0.
    """

    scales: RewardScales = field(default_factory=RewardScales)  # type: ignore[valid-type]
    contact_force_sigma: float = 100.0
    contact_vel_sigma: float = 10.0
    ball_vel_sigma: float = 0.25
    body_vel_sigma: float = 0.25
    linear_min_speed_mps: float = 0.3
    front_spot_b_m: tuple[float, float] = (0.32, 0.0)
    front_spot_sigma_m: float = 0.12
    foot_impact_near_m: float = 0.15
    negative_sigma: float = 0.02
    combination: Literal["multiplicative", "additive"] = "multiplicative"
    collision_threshold_n: float = 0.1
    soft_joint_limit: float = 0.9

    def __post_init__(self) -> None:
        positive = (
            "contact_force_sigma",
            "contact_vel_sigma",
            "ball_vel_sigma",
            "body_vel_sigma",
            "negative_sigma",
            "front_spot_sigma_m",
            "foot_impact_near_m",
        )
        for name in (*positive, "linear_min_speed_mps"):
            if not getattr(self, name) > 0:
                raise ValueError(f"--env.rewards.{name.replace('_', '-')} must be > 0, got {getattr(self, name)}")
        if self.scales.dribbling_ball_vel_linear > 0 and self.combination != "additive":
            raise ValueError(
                "--env.rewards.scales.dribbling-ball-vel-linear needs --env.rewards.combination additive: the term is "
                "negative without bound for a ball moving the wrong way, and in r_pos exp(r_neg / sigma) a negative "
                "r_pos turns the penalties into rewards"
            )
        if self.combination not in ("multiplicative", "additive"):
            raise ValueError(f"--env.rewards.combination must be multiplicative or additive, got {self.combination!r}")
        if not 0 < self.soft_joint_limit <= 1:
            raise ValueError(f"--env.rewards.soft-joint-limit must be in (0, 1], got {self.soft_joint_limit}")


def policy_terms(num_joints: int, num_feet: int) -> tuple[ObsTerm, ...]:
    """The step observation, in order (released code, ``docs/references.md`` §3; Go1: 49 values): the
    shared blocks, then the observed ball (lagged, z = 0) and the ball command in the yaw frame."""
    return (
        *proprioceptive_terms(num_joints, num_feet),
        ObsTerm("ball_pos_b", 3, 1.0, 0.05, "m", get=lambda c: c.state.ball_observed_b),
        ObsTerm("command_yaw", 2, 1.0, 0.0, "m/s", get=lambda c: rotate_yaw_inverse(c.s.yaw, c.env.command_w)),
    )


def dr_terms(dr_layout: list[tuple[str, int]]) -> tuple[ObsTerm, ...]:
    """The DR parameters (normalised to [0, 1], the drag physical), one block per parameter; the
    values come as one tensor (``StepContext.params``), so only the first block has a getter."""
    terms = [
        ObsTerm(f"dr/{name}", w, unit="physical" if name == "ball_drag" else "normalised [0, 1]")
        for name, w in dr_layout
    ]
    terms[0] = ObsTerm(terms[0].name, terms[0].width, unit=terms[0].unit, get=lambda c: c.params)
    return tuple(terms)


def critic_terms(policy_terms: tuple[ObsTerm, ...], lags: int, dr_layout: list[tuple[str, int]]) -> tuple[ObsTerm, ...]:
    """The step observation without noise, then the privileged state (76 values for Go1): body
    velocities and height, the ball's true state at lags 0..``lags - 1``, the DR parameters."""
    ball = [ObsTerm(f"ball_pos_vel_b_lag{k}", 6, unit="m, m/s") for k in range(lags)]
    ball[0] = ObsTerm(ball[0].name, 6, unit="m, m/s", get=lambda c: c.state.ball_history_b.flatten(1))
    return without_noise(policy_terms) + body_terms() + tuple(ball) + dr_terms(dr_layout)


def estimator_terms(targets: str, dr_layout: list[tuple[str, int]]) -> tuple[ObsTerm, ...]:
    """The estimator's regression targets (paper Sec. "Environment Design": i, ii, iii):
    ``full`` DR parameters, body state, ball state, ball positions predicted 1 and 2 steps
    ahead under the drag; ``reduced`` (DribbleBot) body and ball state."""
    ball = (
        ObsTerm("ball_pos_b", 3, unit="m", get=lambda c: c.s.ball_pos_b),
        ObsTerm("ball_vel_b", 3, unit="m/s", get=lambda c: c.s.ball_vel_b),
    )
    if targets == "reduced":
        return body_terms() + ball
    predicted = ObsTerm(
        "ball_pos_pred_b",
        6,
        unit="m (t+1, t+2)",
        get=lambda c: predict_with_gains(c.s.ball_pos_b, c.s.ball_vel_b, c.env.privileged.gains),
    )
    return dr_terms(dr_layout) + body_terms() + ball + (predicted,)


def supervise(env, s, reward: torch.Tensor, feet_idx: torch.Tensor) -> tuple[torch.Tensor, dict, dict]:
    """The dynamic supervision of one step (training only; never an observation): the guidance
    integral, v_ref (paper Eq. 3-5, ``guidance/feedback.py``), the Raibert foot targets of v_ref
    in the yaw frame and the shaped reward (``guidance/shaping.py``). Returns the shaped reward,
    the step's guidance figures (``integral_w`` the new integral, ``vel_error``, ``foot_error``,
    ``factor``) and what the viewer draws."""
    cfg = env.cfg
    integral_w = integrate_relative_velocity(
        env.state.integral_w, s.ball_vel_w[:, :2], s.base_lin_vel_w[:, :2], env.dt_s
    )
    v_ref_w = reference_velocity(
        cfg.guidance, s.ball_pos_w[:, :2], s.ball_vel_w[:, :2], s.base_pos_w[:, :2], s.base_lin_vel_w[:, :2],
        integral_w, env.command_w,
    )  # fmt: skip
    targets_yaw = raibert_foot_targets_yaw(
        rotate_yaw_inverse(s.yaw, v_ref_w), s.base_ang_vel_b[:, 2], feet_idx, env.foot_signs,
        cfg.gait.frequency_hz, cfg.gait.duration, cfg.raibert, env.robot.stance_m,
    )  # fmt: skip
    vel_error = planar_norm(s.base_lin_vel_w[:, :2] - v_ref_w)
    shaped, foot_error = shape(
        cfg.shaping, reward, s.foot_xy_yaw, targets_yaw, s.foot_pos_w, s.ball_pos_w, env.world.ball.radius_m,
        vel_error, env.dt_s,
    )  # fmt: skip
    guidance = {
        "integral_w": integral_w,
        "vel_error": vel_error,
        "foot_error": foot_error,
        "factor": shaping_factor(foot_error, env.dt_s, cfg.shaping),
    }
    # the base pose is copied: resets later in the step overwrite the snapshot's rows in place
    drawn = {"v_ref_w": v_ref_w, "targets_yaw": targets_yaw, "base_pos_w": s.base_pos_w[:, :2].clone(),
             "yaw": s.yaw.clone()}  # fmt: skip
    return shaped, guidance, drawn


def _ending_contact(c: StepContext) -> torch.Tensor:
    """The contact forces that end an episode: every contact of the termination bodies (released
    rule: the ball too), or only their contacts with the terrain (``no_ball_contact_ends``)."""
    if c.env.cfg.terminations.ball_contact_ends:
        return c.s.body_contact_force[:, c.env.termination_idx]
    return c.s.ground_contact_force


def _tc(c: StepContext):
    return c.env.cfg.terminations


TERMINATION_TERMS = (
    TerminationTerm(
        "illegal_contact",
        lambda c: T.illegal_contact(_ending_contact(c), _tc(c).contact_force_n),
        "a trunk, hip or thigh contact above contact_force_n",
    ),
    TerminationTerm(
        "ball_too_far",
        lambda c: T.ball_too_far(c.s.ball_pos_w, c.s.base_pos_w, _tc(c).max_ball_distance_m),
        "the ball farther than max_ball_distance_m from the base",
    ),
    TerminationTerm(
        "ball_too_fast",
        lambda c: T.ball_too_fast(c.s.ball_vel_w, _tc(c).max_ball_speed_mps),
        "a ball velocity component beyond max_ball_speed_mps, either sign",
    ),
)
"""The dribbling task's failure causes (released code; ``tasks/terminations.py``)."""


def metrics(env, s: Snapshot, stacked: torch.Tensor, guidance: dict) -> dict[str, torch.Tensor]:
    """Whole-batch figures of this step for the log (inside the compiled math)."""
    cfg = env.cfg
    width = cfg.rewards.ball_vel_sigma * env.robot.speed_scale**2
    resting = R.dribbling_ball_vel(env.command_w, torch.zeros_like(s.ball_vel_w), width)
    return {
        # the task reward over every env step (per s), and what a ball at rest would earn
        "Metrics/ball_vel_tracking_per_s": stacked[env.tracking_row].mean() / env.dt_s,
        "Metrics/ball_vel_tracking_resting_per_s": resting.mean() / env.dt_s,
        "Metrics/guidance_vel_error_mps": guidance["vel_error"].mean(),
        "Metrics/shaping_factor": guidance["factor"].mean(),
    }


def step_log(env, s: Snapshot) -> dict[str, torch.Tensor]:
    """Figures of this step for the log, outside the compiled math."""
    return {
        "Metrics/ball_vel_error_mps": planar_norm(env.command_w - s.ball_vel_w[:, :2]).mean(),
        "Metrics/command_speed_mps": planar_norm(env.command_w).mean(),  # what a resting ball's error is
    }
