"""The task on a robot other than the Go1: what the robot definition decides (feet, gait groups,
stance, ball, command scale) reaches the env, and nothing of the Go1 is left behind."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from dexdribbler.guidance.raibert import RaibertCfg, raibert_foot_targets_yaw
from dexdribbler.learning.config import TrainCfg, task_env_cfg
from dexdribbler.sim.randomization import DomainRandCfg
from dexdribbler.sim.world import World, WorldCfg
from dexdribbler.tasks.config import DribbleEnvCfg
from dexdribbler.tasks.env import DribbleEnv
from dexdribbler.tasks.gait import GaitCfg, desired_contact_states, foot_indices
from dexdribbler.tasks.locomotion import LocomotionEnv, locomotion_cfg
from tests.sim.helpers import state


def test_a_bipeds_two_feet_alternate_and_the_go1_keeps_its_trot() -> None:
    g = torch.tensor([0.1, 0.6])
    biped = foot_indices(g, GaitCfg(), (0, 1))
    torch.testing.assert_close(biped[:, 1], torch.remainder(biped[:, 0] + 0.5, 1.0))
    contact = desired_contact_states(biped, 0.07)
    assert (contact.sum(dim=1) - 1.0).abs().max() < 0.05  # always one foot down
    torch.testing.assert_close(foot_indices(g, GaitCfg()), foot_indices(g, GaitCfg(), (0, 1, 1, 0)))


def test_a_bipeds_raibert_targets_stay_beside_the_base_when_turning() -> None:
    signs = torch.tensor([[1.0, 1.0], [1.0, -1.0]])  # (x sign, left/right) of two feet
    idx = torch.tensor([[0.25, 0.75]])
    out = raibert_foot_targets_yaw(torch.zeros(1, 2), torch.tensor([1.0]), idx, signs, 2.0, 0.5, RaibertCfg(),
                                   (0.0, 0.27))[0]  # fmt: skip
    torch.testing.assert_close(out, torch.tensor([[0.0, 0.135], [0.0, -0.135]]))  # l = 0: no yaw-rate offset


@pytest.mark.parametrize("robot", ["cassie", "nao"])
def test_the_dribbling_env_follows_the_robot_definition(robot: str) -> None:
    env = DribbleEnv(DribbleEnvCfg(world=WorldCfg(robot=robot)), 64, seed=0, threads=1)
    spec = env.robot
    assert env.num_actions == spec.num_joints and env.world.robot.name == robot
    assert env.world.ball.radius_m == spec.ball_radius_m
    assert env.world.ball.nominal_mass_kg == spec.ball_mass_kg
    lo, hi = env.world.randomizer.cfg.ball_mass_kg
    assert lo == pytest.approx(0.2 * spec.ball_mass_kg / 0.3) and hi == pytest.approx(0.4 * spec.ball_mass_kg / 0.3)
    masses = env.world.randomizer.params.ball_mass_kg
    assert (masses >= lo - 1e-12).all() and (masses <= hi + 1e-12).all()
    s = state(env.world)
    assert np.allclose(s.ball_pos_w[:, 2].numpy(), spec.ball_radius_m + 0.005, atol=0.02)  # resting ball, its radius
    assert env.foot_signs.shape == (2, 2)
    layout = dict(env.observation_layout()["policy_step"])
    assert layout["gait_clock"].stop - layout["gait_clock"].start == 2
    assert layout["joint_pos_rel"].stop - layout["joint_pos_rel"].start == spec.num_joints
    env.command_scale = 1.0
    env._resample_commands(torch.arange(64))  # the task's own sampler, with the robot's speed scale
    assert env.command_w.abs().max() <= 1.5 * spec.speed_scale + 1e-6
    obs, *_ = env.step(torch.zeros(64, env.num_actions))
    assert torch.isfinite(obs["policy"]).all()
    env.close()


def test_the_locomotion_commands_scale_with_the_robot() -> None:
    env = LocomotionEnv(locomotion_cfg(robot="nao"), 256, seed=0, threads=1)
    assert env.velocity_command[:, :2].abs().max() <= 1.0 * env.robot.speed_scale + 1e-6
    assert env.velocity_command[:, :2].abs().max() > 0.5 * env.robot.speed_scale
    env.close()


def test_an_explicit_ball_overrides_the_robots_and_the_go1_ball_is_unchanged() -> None:
    from dexdribbler.sim.ball import BallCfg

    go1 = World(WorldCfg(randomization=DomainRandCfg(enabled=False)), 1, seed=0, threads=1)
    assert (go1.ball.radius_m, go1.ball.nominal_mass_kg) == (0.09, 0.3)
    assert go1.randomizer.cfg.ball_mass_kg == pytest.approx((0.2, 0.4))  # the paper's range
    nao = World(WorldCfg(robot="nao", ball=BallCfg(radius_m=0.11)), 1, seed=0, threads=1)
    assert (nao.ball.radius_m, nao.ball.nominal_mass_kg) == (0.11, 0.044)
    assert nao.randomizer.cfg.ball_mass_kg == pytest.approx((0.2 * 0.044 / 0.3, 0.4 * 0.044 / 0.3))
    typed = World(WorldCfg(robot="nao", randomization=DomainRandCfg(ball_mass_kg=(0.2, 0.4))), 1, seed=0, threads=1)
    assert typed.randomizer.cfg.ball_mass_kg == (0.2, 0.4)  # a range set by hand is used as given, the paper's too
    heavy = World(WorldCfg(ball=BallCfg(nominal_mass_kg=0.45)), 1, seed=0, threads=1)
    assert heavy.randomizer.cfg.ball_mass_kg == pytest.approx((0.3, 0.6))  # the default follows the ball's mass
    with pytest.raises(ValueError, match="radius_m must be > 0"):
        World(WorldCfg(ball=BallCfg(radius_m=-1.0)), 1, threads=1)


def test_robot_flag_reaches_the_training_env_and_auto_init_is_the_go1s_only() -> None:
    import tyro

    cfg = tyro.cli(TrainCfg, args=["--robot", "cassie", "--task", "locomotion"])
    assert task_env_cfg(cfg).world.robot == "cassie"
    assert cfg.init_source is None
    cfg = tyro.cli(TrainCfg, args=["--robot", "nao"])
    assert cfg.init_source is None and task_env_cfg(cfg).world.robot == "nao"
    assert tyro.cli(TrainCfg, args=[]).init_source == "pretrained:go1_locomotion_v1"


def test_an_unknown_robot_is_one_line_naming_the_known_ones() -> None:
    with pytest.raises(ValueError, match=r"unknown robot 'spot'; known robots: \['cassie', 'go1', 'nao'\]"):
        World(WorldCfg(robot="spot"), 1, threads=1)


def test_a_trained_policy_evaluates_on_its_own_robot_and_refuses_another(tmp_path) -> None:
    from dexdribbler.eval.common import resolve_policy_spec
    from dexdribbler.learning.config import on_robot, stage_env
    from dexdribbler.learning.runner import Trainer
    from tests.learning.helpers import tiny_cfg

    cfg = tiny_cfg(tmp_path, iterations=1, env=on_robot(stage_env(), "nao"))
    trainer = Trainer(cfg, quiet=True)
    trainer.learn()
    trainer.close()
    spec = resolve_policy_spec(str(trainer.run_dir / "last.pt"))
    assert spec.robot == "nao"
    with pytest.raises(ValueError, match="drives the nao, not the cassie"):
        resolve_policy_spec(str(trainer.run_dir / "last.pt"), robot="cassie")
    assert resolve_policy_spec("zero", robot="cassie").robot == "cassie"
    assert resolve_policy_spec("pretrained:go1_dexdribbler").robot == "go1"
