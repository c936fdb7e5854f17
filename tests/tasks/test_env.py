"""The dribbling env: interface, layouts, lags, terminations, logging, determinism."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from rsl_rl.env import VecEnv

from dexdribbler.guidance.shaping import ShapingCfg
from dexdribbler.sim.randomization import DomainRandCfg
from dexdribbler.sim.world import WorldCfg
from dexdribbler.tasks.actions import ActionCfg
from dexdribbler.tasks.config import DribbleEnvCfg, ObservationCfg
from dexdribbler.tasks.env import DribbleEnv


def make_env(num_envs: int = 4, **overrides: object) -> DribbleEnv:
    cfg = DribbleEnvCfg(**overrides)  # type: ignore[arg-type]
    return DribbleEnv(cfg, num_envs, seed=0, threads=1)


def quiet_cfg(**obs: object) -> dict[str, object]:
    rand = DomainRandCfg(enabled=False)
    return {"world": WorldCfg(randomization=rand), "observations": ObservationCfg(**obs)}  # type: ignore[arg-type]


def test_interface_and_layouts_match_the_tensors() -> None:
    env = make_env()
    assert isinstance(env, VecEnv)
    obs = env.get_observations()
    assert obs["policy"].shape == (4, 25 * 49)
    assert obs["critic"].shape == (4, 49 + 76)
    assert obs["estimator"].shape == (4, 70)
    layout = env.observation_layout()
    for group, key in (("critic", "critic"), ("estimator", "estimator")):
        assert layout[group][-1][1].stop == obs[key].shape[1]
    assert layout["policy_step"][-1][1].stop == 49
    obs, reward, dones, extras = env.step(torch.zeros(4, 12))
    assert reward.shape == (4,) and dones.shape == (4,) and extras["time_outs"].shape == (4,)
    assert torch.isfinite(reward).all()
    reduced = make_env(observations=ObservationCfg(estimator_targets="reduced"))
    assert reduced.get_observations()["estimator"].shape == (4, 13)


def test_observations_are_clipped_at_exactly_the_clip_value_and_not_below() -> None:
    env = make_env(2, **quiet_cfg(noise_level=0.0))
    actions = torch.full((2, 12), 3.0)
    actions[0, :6] = 8.0  # inside the action clip (10), outside the observation clip (5)
    actions[1, :6] = -8.0
    obs, *_ = env.step(actions)
    last_action = dict(env.observation_layout()["policy_step"])["last_action"]
    newest = obs["policy"].view(2, 25, 49)[:, -1, last_action]
    assert newest[0, :6].tolist() == [5.0] * 6 and newest[1, :6].tolist() == [-5.0] * 6
    assert newest[:, 6:].tolist() == [[3.0] * 6] * 2  # below the clip: the value itself


def test_episode_starts_leave_the_held_observation_intact() -> None:
    """rsl-rl stores the observation it acted on after ``step`` returns: an env that ends its
    episode in that step must not overwrite it with the next episode's first observation."""
    env = make_env(8)
    torch.manual_seed(0)
    obs = env.get_observations()
    resets = 0
    for _ in range(150):
        held = obs["policy"]
        snapshot = held.clone()
        obs, _, dones, _ = env.step(3.0 * torch.randn(8, 12))
        resets += int(dones.sum())
        torch.testing.assert_close(held, snapshot)
        for i in dones.nonzero().squeeze(-1).tolist():  # a new episode's history is its first step, repeated
            first = obs["policy"][i].reshape(env.cfg.observations.history_length, -1)
            torch.testing.assert_close(first, first[-1:].expand_as(first))
    assert resets > 0


def test_action_lag_of_one_step() -> None:
    env = make_env(2, **quiet_cfg())
    sent: list[torch.Tensor] = []
    step = env.world.step
    env.world.step = lambda targets: (sent.append(targets.clone()), step(targets))[1]  # type: ignore[method-assign]
    env.step(torch.ones(2, 12))
    env.step(torch.zeros(2, 12))
    default = env.default_joint_pos.double()
    torch.testing.assert_close(sent[0][0], default)  # the first action is not applied yet
    expected = (default + env.action.scale.double()).clamp(
        env.action.joint_low.double(), env.action.joint_high.double()
    )
    torch.testing.assert_close(sent[1][0], expected)
    assert env.action.scale[0].item() == pytest.approx(0.25) and env.action.scale[1].item() == 0.5


def test_ball_observation_is_two_steps_old_and_follows_frame_arrivals() -> None:
    env = make_env(2, **quiet_cfg(noise_level=0.0))
    env.world.randomizer.params.camera_frame_rate[:] = [[1.0], [0.0]]
    env.frame_rate.copy_(torch.tensor([1.0, 0.0]))
    ball = slice(44, 47)  # ball_pos_b in the step observation
    initial = env.get_observations()["critic"][1, ball].clone()
    truth = []
    for _ in range(6):
        truth.append(env.world.snapshot(env.device).ball_pos_b.clone())
        obs, *_ = env.step(torch.zeros(2, 12))
    true_now = env.world.snapshot(env.device).ball_pos_b
    truth.append(true_now)
    seen = obs["critic"][0, ball]
    torch.testing.assert_close(seen[:2], truth[-3][0, :2], atol=1e-5, rtol=0)  # 2 steps old
    assert seen[2].item() == 0.0
    torch.testing.assert_close(obs["critic"][1, ball], initial)  # no frame ever arrived


def test_timeout_is_not_a_failure() -> None:
    env = make_env(2, episode_length_s=0.2, **quiet_cfg())
    for i in range(10):
        _, _, dones, extras = env.step(torch.zeros(2, 12))
        if i < 9:
            assert not dones.any()
    assert dones.all() and extras["time_outs"].all()
    assert extras["log"]["Episode_Termination/time_out"] == 2.0
    assert "Episode_Reward/dribbling_ball_vel" in extras["log"]
    assert "Episode_Reward/total_reward" in extras["log"]
    assert (env.episode_length_buf == 0).all()


def test_ball_too_far_terminates_and_resets_the_guidance_integral() -> None:
    env = make_env(2, **quiet_cfg())
    for _ in range(3):
        env.step(torch.zeros(2, 12))
    assert env.state.integral_w.abs().sum() > 0
    qpos = env.world.backend.qpos.clone()
    qpos[1, env.world.index.ball_qpos.start] += 5.0
    env.world.backend.set_state(torch.arange(2), qpos, env.world.backend.qvel.clone(),
                                time=env.world.backend.sim_time.clone())  # fmt: skip
    _, _, dones, extras = env.step(torch.zeros(2, 12))
    assert dones.tolist() == [False, True] and not extras["time_outs"].any()
    assert extras["log"]["Episode_Termination/ball_too_far"] == 1.0
    assert env.state.integral_w[1].abs().sum() == 0 and env.state.integral_w[0].abs().sum() > 0


def test_unstable_env_is_done_and_counted() -> None:
    env = make_env(2, **quiet_cfg())
    qvel = env.world.backend.qvel.clone()
    qvel[0, 0] = float("nan")
    env.world.backend.set_state(torch.arange(2), env.world.backend.qpos.clone(), qvel)
    obs, _, dones, extras = env.step(torch.zeros(2, 12))
    assert dones[0] and not extras["time_outs"][0]
    assert extras["log"]["Episode_Termination/unstable"] == 1.0
    assert torch.isfinite(obs["policy"]).all() and torch.isfinite(obs["critic"]).all()


def test_shaping_off_returns_the_unshaped_reward() -> None:
    env = make_env(3, shaping=ShapingCfg(mode="off"))
    for _ in range(3):
        env.step(0.3 * torch.randn(3, 12))
    unshaped = env.state.episode_sums[-2]
    torch.testing.assert_close(env.state.episode_sums[-1], unshaped)
    # the shaped form of each mode against the unshaped reward on a hand-set state:
    # tests/tasks/test_wiring.py (shaping per mode)


def test_same_seed_same_rollout() -> None:
    def run() -> list[np.ndarray]:
        env = make_env(3)
        gen = torch.Generator().manual_seed(1)
        out = []
        for _ in range(5):
            obs, reward, *_ = env.step(torch.randn(3, 12, generator=gen))
            out += [obs["policy"].numpy().copy(), reward.numpy().copy()]
        return out

    for a, b in zip(run(), run(), strict=True):
        assert np.array_equal(a, b)


def test_reading_the_observations_changes_nothing() -> None:
    """``get_observations`` is a pure read: a policy that calls it while it is built (every trained
    one does) meets the same runs, observation noise included, as one that does not."""

    def run(reads: int) -> list[np.ndarray]:
        env = make_env(3, kickoff=dataclasses.replace(DribbleEnvCfg().kickoff, fraction=1.0))
        gen = torch.Generator().manual_seed(1)
        out = []
        for t in range(6):
            held = env.get_observations()["policy"].clone()
            for _ in range(reads):
                assert torch.equal(env.get_observations()["policy"], held)
            obs, reward, dones, _ = env.step(torch.randn(3, 12, generator=gen) * (3.0 if t == 2 else 0.3))
            out += [obs["policy"].numpy().copy(), reward.numpy().copy(), dones.numpy().copy()]
        return out

    for a, b in zip(run(0), run(3), strict=True):
        assert np.array_equal(a, b)


def test_config_errors_name_the_value() -> None:
    with pytest.raises(ValueError, match=r"--actions\.lag-steps must be 0 or 1, got 3"):
        ActionCfg(lag_steps=3)
    with pytest.raises(ValueError, match="episode_length_s must be > 0"):
        dataclasses.replace(DribbleEnvCfg(), episode_length_s=0.0)


def test_kickoff_starts_behind_the_ball_facing_the_command() -> None:
    from dexdribbler.tasks.commands import KickoffCfg

    env = make_env(64, **quiet_cfg(), kickoff=KickoffCfg(fraction=1.0, ball_distance_m=(0.4, 0.6), yaw_noise_rad=0.3))
    s = env.world.snapshot(env.device)
    moving = env.command_w.norm(dim=-1) > 0
    direction = torch.atan2(env.command_w[:, 1], env.command_w[:, 0])
    yaw_error = torch.atan2(torch.sin(s.yaw - direction), torch.cos(s.yaw - direction))
    assert moving.sum() > 50 and yaw_error[moving].abs().max() <= 0.3 + 1e-4
    assert yaw_error[moving].abs().max() > 0.1  # the noise is there
    ahead = s.ball_pos_b[:, 0]  # body frame: the ball straight ahead of the base
    assert ahead.min() >= 0.4 - 1e-3 and ahead.max() <= 0.6 + 1e-3 and s.ball_pos_b[:, 1].abs().max() < 1e-3
    # none: the world's random starts (the ball somewhere around the robot)
    plain = make_env(64, **quiet_cfg()).world.snapshot(env.device)
    assert plain.ball_pos_b[:, 1].abs().max() > 0.2
    assert s.ball_vel_w[:, :2].abs().max() < 1e-6  # at rest by default
    with pytest.raises(ValueError, match="kickoff fraction must be in"):
        KickoffCfg(fraction=1.5)
    with pytest.raises(ValueError, match="ball_speed_fraction must be in"):
        KickoffCfg(ball_speed_fraction=-0.5)


def test_kickoff_ball_can_start_rolling_at_the_command() -> None:
    from dexdribbler.tasks.commands import KickoffCfg

    kick = KickoffCfg(fraction=1.0, yaw_noise_rad=0.0, ball_speed_fraction=0.5)
    env = make_env(32, **quiet_cfg(), kickoff=kick)
    s = env.world.snapshot(env.device)
    torch.testing.assert_close(s.ball_vel_w[:, :2], 0.5 * env.command_w, atol=1e-4, rtol=1e-4)
    assert env.command_w.norm(dim=-1).max() > 1.0


def test_cached_dr_parameters_follow_every_resample() -> None:
    env = make_env(8)
    dr = env.world.randomizer
    for step in range(6):
        env.step(torch.randn(8, 12, generator=torch.Generator().manual_seed(step)))
        if step == 2:
            env.world.reset(np.array([1, 5]))  # new parameters for two envs
        if step == 4:
            dr.sample(np.array([3]), ("ball_drag",))  # an interval resample of one field
        full = torch.from_numpy(dr.params.privileged(dr.cfg, dr.drag_range)).float()
        torch.testing.assert_close(env.privileged.read(), full)


def test_guidance_state_is_empty_before_the_first_step() -> None:
    """Its values are recomputed from the world's state in tests/tasks/test_wiring.py (v_ref: the
    feedback law; foot targets: the Raibert heuristic)."""
    env = make_env(4, **quiet_cfg())
    assert env.guidance_state == {}  # nothing before the first step
    env.step(torch.zeros(4, 12))
    assert set(env.guidance_state) == {"v_ref_w", "foot_targets_w"}
