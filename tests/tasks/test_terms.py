"""Gait clock, commands, reward and termination terms on hand-computed cases."""

from __future__ import annotations

import math

import pytest
import torch

from dexdribbler.tasks import dribbling as D
from dexdribbler.tasks import rewards as R
from dexdribbler.tasks import terminations as T
from dexdribbler.tasks.commands import CommandCfg, sample_commands
from dexdribbler.tasks.gait import GaitCfg, advance_gait_index, clock_inputs, desired_contact_states, foot_indices
from dexdribbler.tasks.observations import predicted_ball_positions
from dexdribbler.tasks.terms import RewardTable, RewardTerm, StepContext, scales_config, width


def test_trot_pairs_diagonal_feet() -> None:
    idx = foot_indices(torch.tensor([0.1]), GaitCfg())
    fr, fl, rr, rl = idx[0].tolist()
    assert fr == pytest.approx(rl) and fl == pytest.approx(rr)
    assert fl == pytest.approx((fr + 0.5) % 1.0)
    contact = desired_contact_states(idx, 0.07)[0]
    assert contact[0] > 0.9 and contact[1] < 0.1  # FR in stance, FL in swing
    assert advance_gait_index(torch.tensor([0.95]), 0.02, 3.0).item() == pytest.approx(0.01)
    torch.testing.assert_close(clock_inputs(torch.tensor([[0.25, 0.0]])), torch.tensor([[1.0, 0.0]]))


def test_commands_range_and_dead_zone() -> None:
    gen = torch.Generator().manual_seed(0)
    c = sample_commands(20000, CommandCfg(), gen)
    assert c.abs().max() <= 1.5
    speed = c.norm(dim=-1)
    assert ((speed == 0) | (speed >= 0.2)).all()
    assert (speed == 0).float().mean() == pytest.approx(math.pi * 0.2**2 / 9, abs=0.005)
    with pytest.raises(ValueError, match="resample_interval_s"):
        CommandCfg(resample_interval_s=0)


def test_policy_observation_is_49_values() -> None:
    go1 = D.policy_terms(12, 4)
    assert width(go1) == 49 and width(D.policy_terms(10, 2)) == 3 + 30 + 2 + 1 + 5  # a biped's
    assert go1[0].name == "projected_gravity_b"
    assert next(t for t in go1 if t.name == "joint_vel").scale == 0.05


def test_predicted_ball_positions_follow_the_drag_model() -> None:
    p, v = torch.tensor([[1.0, 0.0, 0.0]]), torch.tensor([[1.0, 0.0, 0.0]])
    out = predicted_ball_positions(p, v, torch.tensor([0.5]), 0.02)
    assert out[0, 0].item() == pytest.approx(1 + (1 - math.exp(-0.01)) / 0.5)
    assert out[0, 3].item() == pytest.approx(1 + (1 - math.exp(-0.02)) / 0.5)
    zero = predicted_ball_positions(p, v, torch.tensor([0.0]), 0.02)
    assert zero[0, 3].item() == pytest.approx(1.04)


def test_task_reward_terms() -> None:
    c = torch.tensor([[1.0, 0.0]])
    assert R.dribbling_ball_vel(c, torch.tensor([[1.0, 0.0, 0.0]]), 0.25).item() == 1.0
    assert R.dribbling_ball_vel(c, torch.tensor([[0.5, 0.0, 0.0]]), 0.25).item() == pytest.approx(math.exp(-0.5))
    assert R.dribbling_ball_vel_angle(c, torch.tensor([[0.0, 1.0, 0.0]])).item() == pytest.approx(0.75)
    assert R.dribbling_ball_vel_norm(c, torch.tensor([[0.0, 0.5, 0.0]])).item() == pytest.approx(math.exp(-0.5))
    ball_b, shoulder_b = torch.tensor([[0.5, 0.0, 0.0]]), torch.tensor([[0.2, 0.0, 0.0]])
    assert R.dribbling_robot_ball_pos(ball_b, shoulder_b).item() == pytest.approx(math.exp(-4 * 0.09))
    # shoulder moving at the command speed towards the ball: full reward; standing: exp(-1)
    assert R.dribbling_robot_ball_vel(ball_b, shoulder_b, torch.tensor([[1.0, 0, 0]]), c).item() == 1.0
    assert R.dribbling_robot_ball_vel(ball_b, shoulder_b, torch.zeros(1, 3), c).item() == pytest.approx(math.exp(-1))
    # ball ahead of the robot, robot facing it, command along it: yaw reward 1
    yaw_r = R.dribbling_robot_ball_yaw(torch.tensor([[1.0, 0, 0]]), torch.zeros(1, 3), c, torch.tensor([0.0]))
    assert yaw_r.item() == pytest.approx(1.0)
    # the body at the command: 1; at rest under a 1 m/s command: exp(-1 / 0.25)
    assert R.tracking_lin_vel(c, torch.tensor([[1.0, 0.0, 0.3]]), 0.25).item() == 1.0
    assert R.tracking_lin_vel(c, torch.zeros(1, 3), 0.25).item() == pytest.approx(math.exp(-4.0))
    assert D.RewardScales().tracking_lin_vel == 0.0  # not in the DribbleBot set
    # linear ball tracking: 1 at the command, 0 at rest, 1 - |c - v| / max(|c|, v0) between
    ball = torch.tensor([[1.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.5, 0.5, 0.0], [-1.0, 0.0, 0.0]])
    fast = torch.tensor([[1.0, 0.0]]).expand(4, 2)
    linear = R.dribbling_ball_vel_linear(fast, ball, 0.3)
    assert linear.tolist() == pytest.approx([1.0, 0.0, 1.0 - math.sqrt(0.5), -1.0])
    slow = torch.tensor([[0.1, 0.0], [0.0, 0.0]])  # below v0 the error is measured against v0
    resting = R.dribbling_ball_vel_linear(slow, torch.zeros(2, 3), 0.3)
    assert resting.tolist() == pytest.approx([1.0 - 0.1 / 0.3, 1.0])
    assert R.dribbling_ball_vel_linear(slow[1:], torch.tensor([[0.3, 0.0, 0.0]]), 0.3).item() == pytest.approx(0.0)
    assert D.RewardScales().dribbling_ball_vel_linear == 0.0
    with pytest.raises(ValueError, match=r"dribbling-ball-vel-linear needs --env\.rewards\.combination additive"):
        D.RewardCfg(scales=D.RewardScales(dribbling_ball_vel_linear=1.0))
    D.RewardCfg(scales=D.RewardScales(dribbling_ball_vel_linear=1.0), combination="additive")


def test_the_ball_in_front_term_pays_the_spot_ahead_of_the_feet_not_the_ball_under_the_trunk() -> None:
    ball_b = torch.tensor([[0.32, 0.0, -0.2], [0.15, 0.0, -0.2], [0.32, 0.12, -0.2], [0.0, 0.0, -0.2]])
    front = R.dribbling_ball_in_front(ball_b, (0.32, 0.0), 0.12)
    assert front[0] == pytest.approx(1.0) and front[2] == pytest.approx(math.exp(-1.0))
    assert front[1] < 0.2 and front[3] < 1e-3  # under the front of the trunk, under its middle
    shoulder_b = torch.tensor([0.1881, -0.04675, 0.0])
    released = R.dribbling_robot_ball_pos(ball_b, shoulder_b)
    assert released[1] > released[0]  # the released term pays the ball under the trunk more than in front


def test_gait_and_penalty_terms() -> None:
    desired = torch.tensor([[1.0, 0.0, 1.0, 0.0]])
    forces = torch.tensor([[50.0, 0.0, 50.0, 0.0]])
    assert R.tracking_contacts_shaped_force(forces, desired, 100.0).item() == 0.0
    swing_loaded = R.tracking_contacts_shaped_force(torch.tensor([[0.0, 10.0, 0.0, 0.0]]), desired, 100.0)
    assert swing_loaded.item() == pytest.approx(-(1 - math.exp(-1)) / 4)
    speeds = torch.tensor([[1.0, 0.0, 0.0, 0.0]])
    assert R.tracking_contacts_shaped_vel(speeds, desired, 10.0).item() == pytest.approx(-(1 - math.exp(-0.1)) / 4)
    assert R.orientation(torch.tensor([[0.1, 0.2, -0.97]])).item() == pytest.approx(0.05)
    assert R.collision(torch.tensor([[0.05, 0.2, 3.0]]), 0.1).item() == 2.0
    q = torch.tensor([[0.0, 1.0]])
    assert R.dof_pos_limits(q, torch.tensor([0.1, -1.0]), torch.tensor([1.0, 0.8])).item() == pytest.approx(0.3)
    a, last = torch.tensor([[1.0, 2.0]]), torch.tensor([[0.0, 0.0]])
    assert R.action_rate(a, last).item() == 5.0
    assert R.action_smoothness_1(a, last, last).item() == 0.0  # right after a reset
    assert R.action_smoothness_2(a, last, last, torch.ones(1, 2)).item() == 5.0


def test_combine_is_positive_times_exp_negative() -> None:
    stacked = torch.tensor([[1.0], [0.1]])  # dribbling_ball_vel, orientation at their default scales
    positive, negative = torch.tensor([4.0 * 0.02, 0.0]), torch.tensor([0.0, -5.0 * 0.02])
    r = R.combine_stacked(stacked, positive, negative, 0.02)
    assert r.item() == pytest.approx(4.0 * 0.02 * math.exp(-5.0 * 0.02 * 0.1 / 0.02))


def _never(ctx: StepContext) -> torch.Tensor:
    raise AssertionError("a term of scale 0 was computed")


def test_a_declared_reward_computes_only_its_terms_with_a_scale_and_weighs_them_by_dt() -> None:
    terms = (
        RewardTerm("speed", 2.0, lambda c: c.s[:, 0], "the first column"),
        RewardTerm("unused", 0.0, _never),
        RewardTerm("effort", -0.5, lambda c: c.s[:, 1]),
        RewardTerm("watched", 0.0, lambda c: c.s[:, 2]),
    )
    Scales = scales_config("Scales", terms, __name__, "test scales")
    assert [name for name, _ in Scales().items()] == ["speed", "unused", "effort", "watched"]
    assert Scales().speed == 2.0 and Scales(effort=-1.0).effort == -1.0
    table = RewardTable(terms, Scales(effort=-1.0), 0.1, torch.device("cpu"), always=("watched",))
    assert table.names == ["speed", "effort", "watched"]
    torch.testing.assert_close(table.positive_w, torch.tensor([0.2, 0.0, 0.0]))
    torch.testing.assert_close(table.negative_w, torch.tensor([0.0, -0.1, 0.0]))
    state = torch.tensor([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]])
    stacked = table.stack(StepContext(env=None, s=state, feet_idx=torch.zeros(2, 4)))  # type: ignore[arg-type]
    torch.testing.assert_close(stacked, state.T)
    assert table.row("watched") == 2
    with pytest.raises(KeyError, match="'unused' is not computed"):
        table.row("unused")
    with pytest.raises(ValueError, match="do not match the task's reward terms"):
        RewardTable(terms[:2], Scales(), 0.1, torch.device("cpu"))
    with pytest.raises(ValueError, match="names repeat"):
        scales_config("Twice", terms[:1] * 2, __name__, "")


def test_every_dribbling_term_has_a_scale_flag_and_a_documented_equation() -> None:
    names = [t.name for t in D.REWARD_TERMS]
    assert [name for name, _ in D.RewardScales().items()] == names
    assert all(t.doc for t in D.REWARD_TERMS), [t.name for t in D.REWARD_TERMS if not t.doc]
    assert dict(D.RewardScales().items())["dribbling_ball_vel"] == 4.0  # notes section 5


def test_the_additive_combination_sums_and_clips_at_zero() -> None:
    stacked = torch.tensor([[1.0, 1.0], [0.1, 5.0]])  # (terms, envs): a positive and a penalty term
    positive, negative = torch.tensor([0.08, 0.0]), torch.tensor([0.0, -0.1])
    r = R.combine_stacked(stacked, positive, negative, 0.02, additive=True)
    torch.testing.assert_close(r, torch.tensor([0.08 - 0.01, 0.0]))  # the second: 0.08 - 0.5 < 0 -> 0
    with pytest.raises(ValueError, match=r"--env\.rewards\.combination must be multiplicative or additive"):
        D.RewardCfg(combination="product")  # type: ignore[arg-type]


def test_terminations() -> None:
    assert T.illegal_contact(torch.tensor([[0.5, 2.0], [0.1, 0.2]]), 1.0).tolist() == [True, False]
    base = torch.zeros(2, 3)
    assert T.ball_too_far(torch.tensor([[3.1, 0, 0], [2.0, 2.0, 0]]), base, 3.0).tolist() == [True, False]
    assert T.ball_too_fast(torch.tensor([[-3.5, 0, 0], [2.9, -2.9, 0]]), 3.0).tolist() == [True, False]
    assert T.timeout(torch.tensor([1999, 2000]), 2000).tolist() == [False, True]


def test_ball_body_contact_counts_contacts_larger_than_any_with_the_ground() -> None:
    body = torch.tensor([[0.0, 3.0], [5.0, 0.0], [4.0, 0.0], [0.5, 0.0]])  # (N, bodies) largest contact
    ground = torch.tensor([[0.0, 0.0], [5.0, 0.0], [0.0, 0.0], [0.0, 0.0]])  # largest with the terrain
    # ball on a body; the body on the ground only; the ball on another body; below the threshold
    assert R.ball_body_contact(body, ground, 1.0).tolist() == [1.0, 0.0, 1.0, 0.0]


def test_ball_foot_impact_counts_the_speed_of_the_feet_near_the_ball_only() -> None:
    ball = torch.tensor([[1.0, 0.0, 0.09], [1.0, 0.0, 0.09]])
    feet = torch.zeros(2, 4, 3)
    feet[:, :, 2] = 0.02
    feet[0, 0, :2] = torch.tensor([1.0 - (0.11**2 - 0.07**2) ** 0.5, 0.0])  # touching: 0.11 m between centres
    feet[0, 1, :2] = torch.tensor([0.80, 0.0])  # 0.21 m (3D): away
    feet[0, 2, :2] = torch.tensor([1.0, 0.14])  # 0.14 m horizontally, 0.157 m in 3D: away at 0.15
    feet[1, :, 0] = -1.0  # all far
    speed = torch.tensor([[2.0, 3.0, 1.0, 0.5], [4.0, 4.0, 4.0, 4.0]])
    assert R.ball_foot_impact(feet, speed, ball, 0.15).tolist() == pytest.approx([4.0, 0.0])
    assert R.ball_foot_impact(feet, speed, ball, 0.25).tolist() == pytest.approx([14.0, 0.0])
