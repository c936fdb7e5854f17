"""The locomotion task: layout shared with dribbling, commands, rewards, the parked ball."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from dexdribbler.tasks.config import DribbleEnvCfg
from dexdribbler.tasks.env import DribbleEnv
from dexdribbler.tasks.locomotion import (
    LocomotionEnv,
    VelocityCommandCfg,
    locomotion_cfg,
    sample_velocity_commands,
    yaw_frame_velocity,
)
from dexdribbler.tasks.rewards import tracking_ang_vel, tracking_lin_vel_yaw
from tests.sim.helpers import state


@pytest.fixture(scope="module")
def env() -> LocomotionEnv:
    return LocomotionEnv(locomotion_cfg("flat"), 4, seed=0, threads=1)


def test_the_first_44_slots_mean_the_same_in_both_tasks(env: LocomotionEnv) -> None:
    dribble = DribbleEnv(DribbleEnvCfg(), 2, seed=0, threads=1)
    ours, theirs = env.observation_layout()["policy_step"], dribble.observation_layout()["policy_step"]
    shared = [(n, sl) for n, sl in theirs if sl.stop <= 44]
    assert ours[: len(shared)] == shared and shared[-1] == ("body_yaw_w", slice(43, 44))
    assert ours[-1] == ("velocity_command_yaw", slice(44, 47)) and env.step_obs_dim == 47
    assert env.get_observations()["policy"].shape == (4, 25 * 47)
    dribble.close()


def test_commands_follow_their_ranges_stand_share_and_zeroing() -> None:
    cfg = VelocityCommandCfg(stand_fraction=0.2)
    c = sample_velocity_commands(20000, cfg, torch.Generator().manual_seed(0))
    assert c.abs().max() <= 1.0
    all_zero = (c == 0).all(dim=1).float().mean()
    assert 0.18 < all_zero < 0.23  # the stand share, plus planar commands zeroed with a zero yaw rate: rare
    planar = c[:, :2].norm(dim=1)
    assert ((planar > 0) & (planar < 0.2)).sum() == 0
    assert c[:, 2].std() > 0.5


def test_tracking_terms_on_hand_computed_values() -> None:
    yaw = torch.tensor([math.pi / 2])
    v_w = torch.tensor([[0.0, 1.0, 0.3]])  # moving along world +y while facing +y: forward at 1 m/s
    v_yaw = yaw_frame_velocity(v_w, yaw)
    torch.testing.assert_close(v_yaw, torch.tensor([[1.0, 0.0]]), atol=1e-6, rtol=0)
    command = torch.tensor([[0.5, 0.0, 0.2]])
    assert tracking_lin_vel_yaw(command, v_yaw, 0.25).item() == pytest.approx(math.exp(-0.25 / 0.25))
    assert tracking_ang_vel(command[:, 2], torch.tensor([0.7]), 0.25).item() == pytest.approx(math.exp(-1.0))


def test_the_ball_is_parked_out_of_reach_and_never_ends_an_episode(env: LocomotionEnv) -> None:
    distance = (state(env.world).ball_pos_w[:, :2] - state(env.world).base_pos_w[:, :2]).norm(dim=1)
    np.testing.assert_allclose(distance.numpy(), 30.0, atol=1e-6)
    for _ in range(3):
        _, reward, dones, extras = env.step(torch.zeros(4, 12))
    assert not dones.any() and (reward >= 0).all()  # only-positive total
    assert {"Metrics/lin_vel_error_mps", "Metrics/yaw_rate_error_radps"} <= set(extras["log"])


def test_the_reward_pays_for_walking_as_commanded(env: LocomotionEnv) -> None:
    """Same state, two commands: the one the robot follows (standing: zero) pays more."""
    env.reset_all()
    env.velocity_command[:] = torch.tensor([0.0, 0.0, 0.0])
    _, stand_reward, _, _ = env.step(torch.zeros(4, 12))
    env.reset_all()
    env.velocity_command[:] = torch.tensor([1.0, 0.0, 1.0])
    _, walk_reward, _, _ = env.step(torch.zeros(4, 12))
    assert (stand_reward > walk_reward + 0.5 * env.dt_s).all()
