"""The guided baseline: a locomotion policy commanded by the feedback guidance at run time."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict

from dexdribbler.eval.common import load_eval_policy, make_eval_env, resolve_policy_spec
from dexdribbler.guidance.planner import GuidedPolicy, planner_command
from dexdribbler.learning.runner import Trainer
from tests.learning.helpers import tiny_cfg


def test_the_command_is_v_ref_in_the_yaw_frame_and_a_turn_towards_the_ball() -> None:
    yaw = torch.tensor([math.pi / 2, 0.0])
    v_ref_w = torch.tensor([[0.0, 0.5], [3.0, -0.2]])
    ball_b = torch.tensor([[1.0, 1.0, 0.0], [1.0, -0.05, 0.0]])
    command = planner_command(v_ref_w, yaw, ball_b, yaw_gain=2.0)
    # heading +y: a world +y velocity is forward; the ball 45 deg left: turn left 2 x pi/4 -> clipped 1
    torch.testing.assert_close(command[0], torch.tensor([0.5, 0.0, 1.0]), atol=1e-6, rtol=0)
    # saturated at 1 m/s, direction kept (the walker's trained range); a small right turn
    norm = math.hypot(3.0, 0.2)
    expected = torch.tensor([3.0 / norm, -0.2 / norm, 2.0 * math.atan2(-0.05, 1.0)])
    torch.testing.assert_close(command[1], expected, atol=1e-6, rtol=0)


@pytest.fixture
def walker(locomotion_run: Path) -> Path:
    return locomotion_run


def test_the_walker_sees_the_shared_slots_and_the_planner_command(walker: Path) -> None:
    spec = resolve_policy_spec(f"guided:{walker}")
    assert spec.name == "guided:last" and spec.method == "dexdribbler"
    env = make_eval_env(spec, "flat", 4, seed=0, duration_s=1.0)
    policy = load_eval_policy(spec, env, seed=0)
    assert isinstance(policy, GuidedPolicy)
    obs = env.get_observations()
    for _ in range(3):
        actions = policy(obs)
        obs, _, _, _ = env.step(actions)
    # the same actions from the walker on an observation built here
    actions = policy(obs)
    v_ref_w = env.guidance_state["v_ref_w"]
    yaw = env.history[:, -1, 43]
    command = planner_command(v_ref_w, yaw, env.state.ball_observed_b, policy.yaw_gain)
    torch.testing.assert_close(policy.command, command)
    assert policy.shared == 44 and policy.yaw_slot == 43  # the Go1's layout (docs/learning.md)
    newest = torch.cat([env.history[:, -1, : policy.shared], command * policy.scale], dim=-1)
    window = policy.command_history
    rebuilt = torch.cat([env.history[..., : policy.shared], window], dim=-1)
    torch.testing.assert_close(rebuilt[:, -1], newest)
    expected = policy.walker(TensorDict({"policy": rebuilt.reshape(4, -1)}, batch_size=[4]))
    torch.testing.assert_close(actions, expected)
    env.close()


def test_any_planner_commands_the_walker_through_act(walker: Path) -> None:
    spec = resolve_policy_spec(f"guided:{walker}")
    env = make_eval_env(spec, "flat", 3, seed=0, duration_s=1.0)
    policy = load_eval_policy(spec, env, seed=0)
    command = torch.tensor([[0.5, 0.0, 0.0], [0.0, -0.3, 0.2], [0.0, 0.0, 0.0]])
    actions = policy.act(command)
    torch.testing.assert_close(policy.command, command)
    # a fresh episode's command window holds the first command throughout
    torch.testing.assert_close(policy.command_history, (command * policy.scale)[:, None].expand(-1, 25, -1))
    rebuilt = torch.cat([env.history[..., : policy.shared], policy.command_history], dim=-1)
    torch.testing.assert_close(actions, policy.walker(TensorDict({"policy": rebuilt.reshape(3, -1)}, batch_size=[3])))
    assert not torch.allclose(actions[0], actions[2])  # the command reaches the walker
    env.close()


def test_a_dribbling_policy_or_a_missing_file_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="does not exist"):
        resolve_policy_spec(f"guided:{tmp_path / 'none.pt'}")
    trainer = Trainer(tiny_cfg(tmp_path, iterations=1), quiet=True)
    trainer.learn()
    trainer.close()
    with pytest.raises(ValueError, match="locomotion policy"):
        resolve_policy_spec(f"guided:{trainer.run_dir / 'last.pt'}")


def test_a_locomotion_policy_evaluated_as_a_dribbler_is_pointed_to_guided(walker: Path) -> None:
    with pytest.raises(ValueError, match=f"is a locomotion policy.*guided:{walker}"):
        resolve_policy_spec(str(walker))


def test_pusher_is_the_same_walker_under_the_behind_the_ball_planner(walker: Path, tmp_path: Path) -> None:
    from dexdribbler.guidance.behind_ball import behind_ball_command

    spec = resolve_policy_spec(f"pusher:{walker}")
    assert spec.name == "pusher:last"
    env = make_eval_env(spec, "flat", 4, seed=0, duration_s=1.0)
    policy = load_eval_policy(spec, env, seed=0)
    obs = env.get_observations()
    for _ in range(3):
        obs, _, _, _ = env.step(policy(obs))
    policy(obs)
    s = env.world.snapshot(env.device)
    expected = behind_ball_command(s.ball_pos_w, s.base_pos_w, env.command_w, env.history[:, -1, 43])
    torch.testing.assert_close(policy.command, expected)
    env.close()
    with pytest.raises(ValueError, match="does not exist"):
        resolve_policy_spec(f"pusher:{tmp_path / 'none.pt'}")
