"""Mirror symmetry (``--ppo.symmetry-augmentation``): the rules are the physics' reflection.

The strong check: a robot started in the mirrored state of another, with the mirrored command
and gait phase, driven by the mirrored actions, produces the mirrored observations of every
group, step after step (the engine is the judge of every sign and permutation).
"""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
import torch
from tensordict import TensorDict

from dexdribbler.learning.config import eval_env_cfg
from dexdribbler.learning.runner import Trainer
from dexdribbler.learning.symmetry import MirrorAugmentation, rules
from dexdribbler.sim.randomization import DomainRandCfg
from dexdribbler.sim.robots import get_robot
from dexdribbler.tasks.env import DribbleEnv
from dexdribbler.tasks.locomotion import LocomotionEnv, locomotion_cfg
from tests.learning.helpers import tiny_cfg


def _quiet_env(task: str = "locomotion") -> DribbleEnv:
    cfg = locomotion_cfg("flat") if task == "locomotion" else eval_env_cfg("dexdribbler")
    cfg = replace(
        cfg, world=replace(cfg.world, randomization=DomainRandCfg(enabled=False)),
        observations=replace(cfg.observations, noise_level=0.0),
    )  # fmt: skip
    return (LocomotionEnv if task == "locomotion" else DribbleEnv)(cfg, 2, seed=0, threads=1)


def _augmentation(env: DribbleEnv) -> MirrorAugmentation:
    obs = env.get_observations()
    return MirrorAugmentation(env.observation_layout(), {k: v.shape[-1] for k, v in obs.items()}, env.robot)


def _mirrored_pair(env: DribbleEnv) -> None:
    """Env 0: tilted, turning, moving, legs bent asymmetrically, the ball off to its left and
    rolling; env 1: its mirror image."""
    w, gen = env.world, torch.Generator().manual_seed(4)
    qpos, qvel = w.backend.qpos.clone(), w.backend.qvel.clone()
    b, bv, j, jv = w.index.base_qpos.start, w.index.base_qvel.start, w.index.joint_qpos, w.index.joint_qvel
    roll, pitch, yaw = 0.08, -0.05, 0.7
    quat = torch.tensor([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)], dtype=qpos.dtype)
    tilt = torch.tensor([math.cos(roll / 2), math.sin(roll / 2), math.sin(pitch / 2), 0.0], dtype=qpos.dtype)
    tilt = tilt / tilt.norm()
    w_, z = quat[0], quat[3]  # a yaw rotation
    a, bx, by, bz = tilt
    q0 = torch.stack([w_ * a - z * bz, w_ * bx - z * by, w_ * by + z * bx, w_ * bz + z * a])  # yaw * tilt
    qpos[0, b + 3 : b + 7] = q0
    qpos[1, b + 3 : b + 7] = q0 * torch.tensor([1.0, -1.0, 1.0, -1.0], dtype=qpos.dtype)
    qpos[:, b + 1] = torch.tensor([0.3, -0.3], dtype=qpos.dtype)
    joints = qpos[0, j] + 0.2 * torch.randn(12, generator=gen, dtype=qpos.dtype)
    table = rules(env.robot)
    qpos[0, j], qpos[1, j] = joints, table["joint_pos_rel"](joints)
    vel = torch.tensor([0.5, 0.3, 0.05], dtype=qvel.dtype)
    ang = torch.tensor([0.2, -0.1, 0.6], dtype=qvel.dtype)
    qvel[0, bv : bv + 3], qvel[1, bv : bv + 3] = vel, vel * torch.tensor([1.0, -1.0, 1.0], dtype=qvel.dtype)
    qvel[0, bv + 3 : bv + 6], qvel[1, bv + 3 : bv + 6] = ang, ang * torch.tensor([-1.0, 1.0, -1.0], dtype=qvel.dtype)
    joint_vel = torch.randn(12, generator=gen, dtype=qvel.dtype)
    qvel[0, jv], qvel[1, jv] = joint_vel, table["joint_vel"](joint_vel)
    c, cv = w.index.ball_qpos.start, w.index.ball_qvel.start
    qpos[0, c : c + 2] = qpos[0, b : b + 2] + torch.tensor([0.5, 0.25], dtype=qpos.dtype)
    qpos[1, c : c + 2] = qpos[1, b : b + 2] + torch.tensor([0.5, -0.25], dtype=qpos.dtype)  # (b is mirrored)
    qvel[:, cv : cv + 6] = 0.0
    qvel[0, cv : cv + 2], qvel[1, cv : cv + 2] = torch.tensor([0.4, -0.3]), torch.tensor([0.4, 0.3])
    w.backend.set_state(torch.arange(2), qpos, qvel, time=w.backend.sim_time.clone())
    env.state.gait_index[1] = torch.remainder(env.state.gait_index[0] + 0.5, 1.0)  # the mirrored trot: half a period on
    env.reset_history()


def test_the_mirrored_robot_sees_the_mirrored_observations_step_after_step() -> None:
    env = _quiet_env()
    mirror = _augmentation(env)
    _mirrored_pair(env)
    command, mirrored = torch.tensor([0.6, -0.4, 0.5]), torch.tensor([0.6, 0.4, -0.5])  # (vx, vy, yaw rate)
    env.velocity_command[0], env.velocity_command[1] = command, mirrored
    env.reset_history()  # the hand-set commands into the history (reading the observations changes nothing)
    # the hand-set pair itself: every block of every group exactly mirrored (the signs and orders)
    assert _worst(env.get_observations(), mirror) < 1e-4
    gen = torch.Generator().manual_seed(5)
    worst = 0.0
    for _ in range(15):  # then driven by mirrored actions (the action map, the gait phase, the command)
        env.velocity_command[0], env.velocity_command[1] = command, mirrored
        action = 0.2 * torch.randn(12, generator=gen)
        obs, *_ = env.step(torch.stack([action, mirror.mirror_actions(action)]))
        worst = max(worst, _worst(obs, mirror))
    # not exact: the trunk's CoM is 2 mm off the mid-plane and the contact solver visits the feet in
    # order; measured at most 0.07 (rad/s of the base), where a wrong rule errs by a value's double
    assert worst < 0.15
    env.close()


def _worst(obs: TensorDict, mirror: MirrorAugmentation) -> float:
    """Largest difference between env 1's observations and the mirror of env 0's."""
    expected = mirror.mirror_obs(TensorDict({k: v[:1] for k, v in obs.items()}, batch_size=[1]))
    return max(float((value[1] - expected[group][0]).abs().max()) for group, value in obs.items())


def test_the_dribbling_blocks_mirror_exactly_on_a_mirrored_pair() -> None:
    # the ball terms, the ball command, the lag buffer and the ball targets of the estimator
    env = _quiet_env("dribble")
    mirror = _augmentation(env)
    _mirrored_pair(env)
    env.command_w[0], env.command_w[1] = torch.tensor([0.8, 0.3]), torch.tensor([0.8, -0.3])
    env.reset_history()
    obs = env.get_observations()
    assert _worst(obs, mirror) < 1e-4
    ball = dict(env.observation_layout()["policy_step"])["ball_pos_b"]
    assert obs["policy"][0, -env.step_obs_dim + ball.start + 1].abs() > 0.05  # the ball is off to one side
    env.close()


def test_a_wrong_rule_breaks_the_mirror() -> None:
    # the same check with the yaw left unmirrored fails: the comparison above can fail
    env = _quiet_env()
    mirror = _augmentation(env)
    _mirrored_pair(env)
    obs = env.get_observations()
    pair = TensorDict({k: v[:1] for k, v in obs.items()}, batch_size=[1])
    yaw = dict(env.observation_layout()["policy_step"])["body_yaw_w"]
    expected = mirror.mirror_obs(pair)["policy"][0]
    assert (obs["policy"][1, yaw.start] - expected[yaw.start]).abs() < 1e-4
    assert (obs["policy"][1, yaw.start] - pair["policy"][0, yaw.start]).abs() > 1.0  # 0.7 vs -0.7
    env.close()


def test_mirroring_twice_is_the_identity_and_unknown_blocks_are_refused() -> None:
    env = _quiet_env()
    mirror = _augmentation(env)
    obs = TensorDict({k: torch.randn_like(v) for k, v in env.get_observations().items()}, batch_size=[2])
    twice = mirror.mirror_obs(mirror.mirror_obs(obs))
    for group, value in obs.items():
        torch.testing.assert_close(twice[group], value)
    actions = torch.randn(3, 12)
    torch.testing.assert_close(mirror.mirror_actions(mirror.mirror_actions(actions)), actions)
    with pytest.raises(ValueError, match="'mystery' has no mirror rule"):
        MirrorAugmentation({"policy_step": [("mystery", slice(0, 2))]}, {"policy": 2}, env.robot)
    with pytest.raises(ValueError, match="robot 'nao' declares no left-right mirror"):
        MirrorAugmentation(env.observation_layout(), {"policy": 2}, get_robot("nao"))
    env.close()


@pytest.mark.parametrize("task", ["locomotion", "dribble"])
def test_a_run_with_augmentation_learns_from_both_halves(tmp_path, task: str) -> None:
    cfg = tiny_cfg(tmp_path, task=task, ppo=replace(tiny_cfg(tmp_path).ppo, symmetry_augmentation=True))
    trainer = Trainer(cfg, quiet=True)
    rows = trainer.learn()
    assert trainer.alg.symmetry is not None and trainer.alg.symmetry.use_data_augmentation
    assert all(math.isfinite(r["surrogate"]) for r in rows)
    trainer.close()
