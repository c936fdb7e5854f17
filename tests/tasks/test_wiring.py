"""How the env puts its parts together, pinned against values computed here by hand: frames of
the critic and estimator blocks, each termination cause, the observation noise per term."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from dexdribbler.guidance.shaping import ShapingCfg
from dexdribbler.sim.randomization import DomainRandCfg
from dexdribbler.sim.world import WorldCfg
from dexdribbler.tasks.config import DribbleEnvCfg, ObservationCfg
from dexdribbler.tasks.dribbling import RewardCfg, RewardScales
from dexdribbler.tasks.env import DribbleEnv
from dexdribbler.tasks.terminations import TerminationCfg
from tests.sim.helpers import state

YAW = 0.7
DOCUMENTED_NOISE = {  # the released code's uniform noise per term (docs/task.md), after scaling
    "projected_gravity_b": 0.05, "joint_pos_rel": 0.01, "joint_vel": 0.1, "last_action": 0.0,
    "gait_clock": 0.0, "body_yaw_w": 0.03, "ball_pos_b": 0.05, "command_yaw": 0.0,
}  # fmt: skip
BASE_VEL_W = np.array([0.5, -0.2, 0.05])
BASE_ANG_VEL_B = np.array([0.1, -0.2, 0.3])
BALL_OFFSET_W = np.array([0.6, 0.3])
BALL_VEL_W = np.array([0.4, 0.1])


def _env(num_envs: int = 2, **overrides: object) -> DribbleEnv:
    world = WorldCfg(randomization=DomainRandCfg(enabled=False))
    return DribbleEnv(DribbleEnvCfg(world=world, **overrides), num_envs, seed=0, threads=1)  # type: ignore[arg-type]


def _rot_inv(yaw: float) -> np.ndarray:
    """World -> yaw frame (the body frame of a level base)."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])


def _hand_set_state(env: DribbleEnv) -> None:
    """Env 0: level base at heading YAW, moving and turning, the ball offset and rolling."""
    w = env.world
    qpos, qvel = w.backend.qpos.clone(), w.backend.qvel.clone()
    b, bv, c, cv = w.index.base_qpos.start, w.index.base_qvel.start, w.index.ball_qpos.start, w.index.ball_qvel.start
    qpos[0, b + 3 : b + 7] = torch.tensor([math.cos(YAW / 2), 0.0, 0.0, math.sin(YAW / 2)], dtype=qpos.dtype)
    qvel[0, bv : bv + 3] = torch.from_numpy(BASE_VEL_W)
    qvel[0, bv + 3 : bv + 6] = torch.from_numpy(BASE_ANG_VEL_B)
    qpos[0, c : c + 2] = qpos[0, b : b + 2] + torch.from_numpy(BALL_OFFSET_W)
    qvel[0, cv : cv + 6] = 0.0
    qvel[0, cv : cv + 2] = torch.from_numpy(BALL_VEL_W)
    w.backend.set_state(torch.arange(env.num_envs), qpos, qvel, time=w.backend.sim_time.clone())
    env.reset_history()


def _block(env: DribbleEnv, group: str, name: str, values: torch.Tensor) -> np.ndarray:
    sl = dict(env.observation_layout()[group])[name]
    return values[0, sl].double().numpy()


def test_critic_and_estimator_blocks_are_in_the_body_frame() -> None:
    env = _env(observations=ObservationCfg(noise_level=0.0))
    _hand_set_state(env)
    obs = env.get_observations()
    r = _rot_inv(YAW)
    base_w = state(env.world).base_pos_w[0].numpy()
    ball_w = state(env.world).ball_pos_w[0].numpy()
    ball_b = r @ (ball_w - base_w)
    ball_v_b = r @ np.append(BALL_VEL_W, 0.0)
    critic, estimator = obs["critic"], obs["estimator"]
    np.testing.assert_allclose(_block(env, "critic", "base_lin_vel_b", critic), r @ BASE_VEL_W, atol=1e-5)
    np.testing.assert_allclose(_block(env, "critic", "base_ang_vel_b", critic), BASE_ANG_VEL_B, atol=1e-5)
    np.testing.assert_allclose(_block(env, "critic", "base_height", critic), [base_w[2]], atol=1e-5)
    for lag in range(3):  # every lag slot holds the ball state now (just filled)
        np.testing.assert_allclose(
            _block(env, "critic", f"ball_pos_vel_b_lag{lag}", critic), np.concatenate([ball_b, ball_v_b]), atol=1e-5
        )
    np.testing.assert_allclose(_block(env, "estimator", "ball_pos_b", estimator), ball_b, atol=1e-5)
    np.testing.assert_allclose(_block(env, "estimator", "ball_vel_b", estimator), ball_v_b, atol=1e-5)
    drag = env.world.randomizer.params.ball_drag[0, 0]
    gains = [(1 - math.exp(-drag * k * env.dt_s)) / drag if abs(drag) > 1e-9 else k * env.dt_s for k in (1, 2)]
    predicted = np.concatenate([ball_b + ball_v_b * g for g in gains])
    np.testing.assert_allclose(_block(env, "estimator", "ball_pos_pred_b", estimator), predicted, atol=1e-5)
    # the policy's ball is the lagged observation with z = 0; the yaw is the heading
    step = obs["policy"].reshape(env.num_envs, 25, -1)[:, -1]
    np.testing.assert_allclose(_block(env, "policy_step", "ball_pos_b", step), [*ball_b[:2], 0.0], atol=1e-5)
    np.testing.assert_allclose(_block(env, "policy_step", "body_yaw_w", step), [YAW], atol=1e-5)
    np.testing.assert_allclose(_block(env, "critic", "dr/ball_drag", critic), [drag], atol=1e-6)
    # the ball command in the yaw frame, also when an experiment sets it between steps
    command_w = env.command_w[0].double().numpy()
    np.testing.assert_allclose(_block(env, "policy_step", "command_yaw", step), (r @ [*command_w, 0])[:2], atol=1e-5)
    env.command_w[0] = torch.tensor([0.7, -0.4])
    env.observe_command()
    step = env.history[:, -1]
    np.testing.assert_allclose(_block(env, "policy_step", "command_yaw", step), (r @ [0.7, -0.4, 0])[:2], atol=1e-5)
    env.close()


def _ends(env: DribbleEnv, edit) -> tuple[bool, dict]:
    w = env.world
    qpos, qvel = w.backend.qpos.clone(), w.backend.qvel.clone()
    edit(env, qpos, qvel)
    w.backend.set_state(torch.arange(env.num_envs), qpos, qvel, time=w.backend.sim_time.clone())
    _, _, dones, extras = env.step(torch.zeros(env.num_envs, 12))
    return bool(dones[0]), extras["log"]


def _ball_at(dx: float, dy: float):
    def edit(env: DribbleEnv, qpos: torch.Tensor, qvel: torch.Tensor) -> None:
        b, c, cv = env.world.index.base_qpos.start, env.world.index.ball_qpos.start, env.world.index.ball_qvel.start
        qpos[0, c : c + 2] = qpos[0, b : b + 2] + torch.tensor([dx, dy], dtype=qpos.dtype)
        qvel[0, cv : cv + 6] = 0.0

    return edit


def _ball_moving(vx: float, vy: float):
    def edit(env: DribbleEnv, qpos: torch.Tensor, qvel: torch.Tensor) -> None:
        cv = env.world.index.ball_qvel.start
        qvel[0, cv : cv + 6] = 0.0
        qvel[0, cv : cv + 2] = torch.tensor([vx, vy], dtype=qvel.dtype)

    return edit


def _trunk_down(env: DribbleEnv, qpos: torch.Tensor, qvel: torch.Tensor) -> None:
    b = env.world.index.base_qpos.start
    qpos[0, b + 2] = 0.055  # upside down, the trunk resting on the floor
    qpos[0, b + 3 : b + 7] = torch.tensor([0.0, 1.0, 0.0, 0.0], dtype=qpos.dtype)
    qvel[0, :] = 0.0


@pytest.mark.parametrize(
    ("edit", "cause", "ends"),
    [
        (_ball_at(0.0, -3.2), "ball_too_far", True),
        (_ball_at(-3.2, 0.0), "ball_too_far", True),
        (_ball_at(2.0, -2.0), "ball_too_far", False),  # 2.83 m: inside
        (_ball_moving(-3.3, 0.0), "ball_too_fast", True),
        (_ball_moving(0.0, 3.3), "ball_too_fast", True),
        (_ball_moving(-2.5, 2.5), "ball_too_fast", False),  # each component under 3 m/s
        (_trunk_down, "illegal_contact", True),
    ],
)
def test_each_cause_ends_the_episode_when_and_only_when_it_should(edit, cause: str, ends: bool) -> None:
    env = _env()
    env.step(torch.zeros(2, 12))
    done, log = _ends(env, edit)
    assert done == ends
    if ends:
        assert log[f"Episode_Termination/{cause}"] == 1.0
        others = {"illegal_contact", "ball_too_far", "ball_too_fast", "unstable", "time_out"} - {cause}
        assert all(log[f"Episode_Termination/{o}"] == 0.0 for o in others)
    env.close()


def _ball_on_trunk(env: DribbleEnv, qpos: torch.Tensor, qvel: torch.Tensor) -> None:
    """The ball resting on the standing robot's trunk (2 mm into its top face)."""
    b, c, cv = env.world.index.base_qpos.start, env.world.index.ball_qpos.start, env.world.index.ball_qvel.start
    qpos[0, c : c + 3] = qpos[0, b : b + 3] + torch.tensor([0.0, 0.0, 0.057 + 0.09 - 0.002], dtype=qpos.dtype)
    qvel[0, cv : cv + 6] = 0.0


@pytest.mark.parametrize("ball_contact_ends", [True, False])
def test_the_ball_touching_the_trunk_ends_the_episode_only_under_the_released_rule(ball_contact_ends: bool) -> None:
    # without the termination the contact is penalised instead (a term of scale 0 is not computed)
    rewards = RewardCfg(scales=RewardScales(ball_body_contact=0.0 if ball_contact_ends else -1.0))
    env = _env(terminations=TerminationCfg(ball_contact_ends=ball_contact_ends), rewards=rewards)
    env.step(torch.zeros(2, 12))
    done, log = _ends(env, _ball_on_trunk)
    assert done == ball_contact_ends
    assert state(env.world).ground_contact_force[0].max().item() == 0.0  # the trunk is not on the floor
    assert ("ball_body_contact" in env.reward_table.names) != ball_contact_ends
    if not ball_contact_ends:  # the penalty term saw the contact in env 0 only
        row = env.reward_table.row("ball_body_contact")
        assert env.state.episode_sums[row, 0].item() == 1.0 and env.state.episode_sums[row, 1].item() == 0.0
    # a fall ends it under both rules
    done, log = _ends(env, _trunk_down)
    assert done and log["Episode_Termination/illegal_contact"] == 1.0
    env.close()


@pytest.mark.parametrize("is_failure", [True, False])
def test_a_lost_ball_is_a_failure_or_a_bootstrapped_restart(is_failure: bool) -> None:
    env = _env(terminations=TerminationCfg(ball_too_far_is_failure=is_failure))
    env.step(torch.zeros(2, 12))
    done, log = _ends(env, _ball_at(0.0, -3.2))
    assert done and log["Episode_Termination/ball_too_far"] == 1.0
    assert env.extras["time_outs"].tolist() == [not is_failure, False]
    env.close()


def test_the_timeout_ends_every_episode_at_its_length_and_is_not_a_failure() -> None:
    env = _env(episode_length_s=0.1)
    ends = []
    for _ in range(5):
        _, _, dones, extras = env.step(torch.zeros(2, 12))
        ends.append(bool(dones.all()))
    assert ends == [False, False, False, False, True] and extras["time_outs"].all()
    assert extras["log"]["Episode_Termination/time_out"] == 2.0


def test_policy_noise_has_each_terms_amplitude_and_the_other_groups_none() -> None:
    env = _env(num_envs=4)

    def draw() -> torch.Tensor:  # a fresh noisy observation of the same state (reading alone draws none)
        env.reset_history()
        return env.get_observations()["policy"].reshape(4, 25, -1)[:, -1].clone()

    draws = torch.stack([draw() for _ in range(300)])
    critic = torch.stack([env.get_observations()["critic"].clone() for _ in range(3)])
    estimator = torch.stack([env.get_observations()["estimator"].clone() for _ in range(3)])
    spread = (draws.amax(dim=0) - draws.amin(dim=0)).amax(dim=0) / 2  # half-width per value
    start = 0
    for term in env.policy_terms:
        half = spread[start : start + term.width]
        noise = DOCUMENTED_NOISE[term.name]
        # uniform in [-n, n]: 300 draws reach within 2 % of the edges
        torch.testing.assert_close(half, torch.full_like(half, noise), atol=0.02 * noise + 1e-7, rtol=0)
        start += term.width
    assert (critic == critic[0]).all() and (estimator == estimator[0]).all()
    quiet = _env(num_envs=4, observations=ObservationCfg(noise_level=0.0))
    obs = quiet.get_observations()
    step = obs["policy"].reshape(4, 25, -1)[:, -1]
    torch.testing.assert_close(step, obs["critic"][:, : step.shape[1]], atol=0, rtol=0)
    env.close()
    quiet.close()


@pytest.mark.parametrize("mode", ["paper", "released"])
def test_the_env_shapes_with_each_modes_form_on_a_hand_set_state(mode: str) -> None:
    """The reward the env returns, recomputed here from the state after the step (feet, ball,
    body velocity) and the guidance targets, by the formula of ``mode`` written out again;
    env 0 has its ball at a front foot (that foot's error does not count), env 1 a far ball."""
    env = _env(shaping=ShapingCfg(mode=mode), observations=ObservationCfg(noise_level=0.0))
    env.step(torch.zeros(2, 12))
    w = env.world
    qpos, qvel = w.backend.qpos.clone(), w.backend.qvel.clone()
    c = w.index.ball_qpos.start
    foot = state(w).foot_pos_w[0, 0].double()
    radius = env.world.ball.radius_m
    ball = foot + torch.tensor([0.12, 0.0, 0.0], dtype=foot.dtype)
    ball[2] = radius  # on the ground, 0.12 m ahead of the foot: within 0.1 m of the surface
    qpos[0, c : c + 3] = ball.to(qpos.dtype)
    qpos[1, c : c + 2] = qpos[1, w.index.base_qpos.start : w.index.base_qpos.start + 2] + 1.5
    w.backend.set_state(torch.arange(2), qpos, qvel, time=w.backend.sim_time.clone())
    env.reset_history()
    before = env.state.episode_sums.clone()
    _, reward, dones, _ = env.step(torch.zeros(2, 12))
    assert not dones.any()
    unshaped = (env.state.episode_sums - before)[-2].double()
    feet_xy = state(w).foot_pos_w[..., :2].double()
    targets = env.guidance_state["foot_targets_w"].double()
    distance = (feet_xy - targets).norm(dim=-1)
    to_ball = (state(w).foot_pos_w.double() - state(w).ball_pos_w[:, None].double()).norm(dim=-1)
    dv = (state(w).base_lin_vel_w[:, :2].double() - env.guidance_state["v_ref_w"].double()).norm(dim=-1)
    dt = env.dt_s
    if mode == "paper":
        free = to_ball < radius + 0.10
        dp = (distance * ~free).sum(dim=-1)
        expected = torch.exp(-dp / 0.02) * (unshaped + torch.exp(-dv))
    else:
        free = to_ball < 0.20
        err = (distance.square() * ~free).sum(dim=-1)
        expected = torch.exp(-10.0 * dt * err / 0.02) * (unshaped + 2.0 * dt * torch.exp(-dv.square() / 0.25))
    assert free[0, 0] and not free[1].any()
    torch.testing.assert_close(reward.double(), expected, rtol=1e-4, atol=1e-6)
    env.close()


def test_v_ref_is_the_papers_feedback_law_on_the_world_state() -> None:
    """v_ref = K_P (v_ball - v_robot) + K_I I + K_CMD (v_ball - c), world frame, with the integral
    I = (v_ball - v_robot) dt after the first step, for a moving, turned robot and a rolling ball."""
    env = _env()
    _hand_set_state(env)
    env.command_w[:] = torch.tensor([[0.8, -0.3], [0.0, 0.5]])
    env.step(torch.zeros(2, 12))
    w, g = env.world, env.cfg.guidance
    assert g.mode == "paper"
    v_ball, v_robot = state(w).ball_vel_w[:, :2].double(), state(w).base_lin_vel_w[:, :2].double()
    command = env.command_w.double()
    integral = (v_ball - v_robot) * env.dt_s
    expected = g.kp * (v_ball - v_robot) + g.ki * integral + g.kcmd * (v_ball - command)
    torch.testing.assert_close(env.guidance_state["v_ref_w"].double(), expected, rtol=1e-4, atol=1e-5)
    assert expected[0].norm() > 0.3  # a state where the law is far from zero
    env.close()


def test_foot_targets_are_the_raibert_heuristic_of_v_ref_in_the_yaw_frame() -> None:
    """p_i = p_base + R(yaw) (nominal_i + phase_i (v_ref_yaw,x, s_front,i w l/2 + v_ref_yaw,y) T/2),
    phase_i = |1 - 2 t_i| - 0.5, T/2 = duration / f, nominal (+-0.225, +-0.15) m (world frame
    out, yaw frame inside), recomputed from the world's state for a moving, turned robot."""
    from dexdribbler.tasks.gait import foot_indices

    env = _env()
    _hand_set_state(env)
    env.step(torch.zeros(2, 12))
    w, gait = env.world, env.cfg.gait
    q = state(w).base_quat_w.double()
    yaw = torch.atan2(2 * (q[:, 0] * q[:, 3] + q[:, 1] * q[:, 2]), 1 - 2 * (q[:, 2] ** 2 + q[:, 3] ** 2))
    c, s = torch.cos(yaw), torch.sin(yaw)
    v_ref_w = env.guidance_state["v_ref_w"].double()
    v_ref_yaw = torch.stack([c * v_ref_w[:, 0] + s * v_ref_w[:, 1], -s * v_ref_w[:, 0] + c * v_ref_w[:, 1]], dim=-1)
    front = torch.tensor([1.0, 1.0, -1.0, -1.0], dtype=torch.float64)  # FR, FL, RR, RL
    left = torch.tensor([-1.0, 1.0, -1.0, 1.0], dtype=torch.float64)
    phase = (1.0 - 2.0 * foot_indices(env.state.gait_index, gait).double()).abs() - 0.5
    half_period = gait.duration / gait.frequency_hz
    yaw_rate = state(w).base_ang_vel_b[:, 2].double()
    x = 0.225 * front + phase * v_ref_yaw[:, :1] * half_period
    y = 0.15 * left + phase * (front * yaw_rate[:, None] * 0.225 + v_ref_yaw[:, 1:]) * half_period
    base = state(w).base_pos_w[:, None, :2].double()
    expected = base + torch.stack([c[:, None] * x - s[:, None] * y, s[:, None] * x + c[:, None] * y], dim=-1)
    torch.testing.assert_close(env.guidance_state["foot_targets_w"].double(), expected, rtol=1e-4, atol=1e-5)
    assert (phase[0].abs() > 0.1).any() and v_ref_yaw[0].norm() > 0.3  # a state where the offsets matter
    env.close()


def test_the_foot_impact_penalty_sees_the_feet_at_the_ball_of_its_own_env() -> None:
    from dexdribbler.tasks import rewards as R

    env = _env(rewards=RewardCfg(scales=RewardScales(ball_foot_impact=-1.0)))
    env.step(torch.zeros(2, 12))
    foot_w = env.world.snapshot().foot_pos_w[0, 0].double()  # env 0's first foot

    def ball_at_foot(env: DribbleEnv, qpos: torch.Tensor, qvel: torch.Tensor) -> None:
        c, cv = env.world.index.ball_qpos.start, env.world.index.ball_qvel.start
        qpos[0, c : c + 3] = foot_w + torch.tensor([0.12, 0.0, 0.07], dtype=qpos.dtype)
        qvel[0, cv : cv + 6] = 0.0

    row = env.reward_table.row("ball_foot_impact")
    before = env.state.episode_sums[row].clone()
    w = env.world
    qpos, qvel = w.backend.qpos.clone(), w.backend.qvel.clone()
    ball_at_foot(env, qpos, qvel)
    w.backend.set_state(torch.arange(env.num_envs), qpos, qvel, time=w.backend.sim_time.clone())
    actions = torch.zeros(2, 12)
    expected = torch.zeros(2)
    for k in range(10):  # the first leg swings back and forth at the ball
        actions[:, :3] = torch.tensor([0.0, -1.5, 1.5]) * (1 if k % 4 < 2 else -1)
        env.step(actions)
        s = env.world.snapshot()
        expected += R.ball_foot_impact(s.foot_pos_w, s.foot_speed, s.ball_pos_w, RewardCfg().foot_impact_near_m)
    gained = env.state.episode_sums[row] - before
    assert expected[0] > 0.01 and expected[1] == 0.0  # env 0's foot moves at its ball; env 1's ball is away
    torch.testing.assert_close(gained.double(), expected.double(), rtol=1e-4, atol=1e-6)
    env.close()


@pytest.mark.parametrize("term", ["tracking_pusher_lin_vel", "tracking_pusher_yaw_rate"])
def test_the_pusher_terms_track_the_planners_command_in_the_yaw_frame(term: str) -> None:
    from dexdribbler.guidance.behind_ball import behind_ball_command

    sigma = 0.4  # none of the other widths (all 0.25 by default): a term bound to another shows
    env = _env(rewards=RewardCfg(scales=RewardScales(**{term: 1.0}), body_vel_sigma=sigma))
    env.step(torch.zeros(2, 12))
    _hand_set_state(env)
    row = env.reward_table.row(term)
    before = env.state.episode_sums[row].clone()
    env.step(torch.zeros(2, 12))
    s = env.world.snapshot()
    command = behind_ball_command(s.ball_pos_w, s.base_pos_w, env.command_w, s.yaw)[0].double().numpy()
    if term == "tracking_pusher_lin_vel":  # the body velocity rotated into the yaw frame by hand
        v_yaw = _rot_inv(float(s.yaw[0])) @ s.base_lin_vel_w[0].double().numpy()
        error = float(np.square(command[:2] - v_yaw[:2]).sum())
    else:
        error = (command[2] - float(s.base_ang_vel_b[0, 2])) ** 2
    expected = math.exp(-error / sigma)
    gained = env.state.episode_sums[row] - before
    assert 0.02 < expected < 0.98  # a state on which a frame or sigma mistake shows
    assert float(gained[0]) == pytest.approx(expected, rel=1e-4)
    env.close()
