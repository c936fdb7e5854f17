"""The distillation stage: the behind-the-ball planner it imitates, its schedule, and a tiny run
whose student imitates the teacher better than the walker it started from."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import pytest
import torch

from dexdribbler.guidance.behind_ball import behind_ball_command
from dexdribbler.guidance.planner import guided_policy
from dexdribbler.learning.checkpoint import load_checkpoint
from dexdribbler.learning.distill import DistillCfg, beta, imitation_update, run_distill
from dexdribbler.learning.runner import Trainer
from tests.learning.helpers import tiny_cfg


def test_the_planner_puts_the_ball_before_a_front_foot_and_goes_round_a_ball_it_is_ahead_of() -> None:
    ball = torch.tensor([[1.0, 0.0], [1.0, 0.0], [1.0, 0.0], [1.0, 0.0], [1.0, 0.0]])
    # lined up (ball 0.28 m ahead, 0.13 m left: before the left front foot); centred; ahead of the ball;
    # lined up before the right front foot; lined up, the ball only 0.05 m ahead of the trunk's centre
    base = torch.tensor([[0.72, -0.13], [0.72, 0.0], [1.3, 0.1], [0.72, 0.13], [0.95, -0.13]])
    command = torch.tensor([[0.5, 0.0]]).expand(5, 2)
    yaw = torch.zeros(5)
    out = behind_ball_command(ball, base, command, yaw, behind_m=0.28, foot_offset_m=0.13, cone=1.0, align_m=0.15,
                              gain_per_s=2.5, clear_m=0.45, speed_mps=0.6)  # fmt: skip
    torch.testing.assert_close(out[0], torch.tensor([0.5, 0.0, 0.0]), atol=1e-6, rtol=0)  # follow at |c|
    # centred (the ball would pass between the front legs): 0.13 m off the foot's line, so the target
    # is (1 - 0.28 - 0.13, -0.13); the follow term is 0.5 exp(-(0.13 / 0.15)^2) = 0.2360
    expected = torch.tensor([0.5 * math.exp(-((0.13 / 0.15) ** 2)) + 2.5 * (0.59 - 0.72), 2.5 * -0.13])
    torch.testing.assert_close(out[1, :2], expected, atol=1e-5, rtol=0)
    assert out[1, 0] < 0 and out[1, 1] < 0  # backs off and steps right, clear of the ball
    # past the ball, left of its line: round it on the left, to (1 - 0.45, 0.45), saturated at 0.6 m/s
    to = torch.tensor([1.0 - 0.45 - 1.3, 0.45 - 0.1])
    torch.testing.assert_close(out[2, :2], 0.6 * to / to.norm(), atol=1e-6, rtol=0)
    torch.testing.assert_close(out[3], torch.tensor([0.5, 0.0, 0.0]), atol=1e-6, rtol=0)  # the right foot too
    # still behind (a > 0): back to 0.28 m at 2.5 /s against the follow term, 0.5 - 2.5 x 0.23
    torch.testing.assert_close(out[4], torch.tensor([0.5 - 2.5 * 0.23, 0.0, 0.0]), atol=1e-5, rtol=0)
    # the defaults: a target 2 m behind the body is walked to at 0.6 m/s, not 1 (a faster walk kicks the ball)
    far = behind_ball_command(ball[:1], torch.tensor([[3.0, 0.0]]), command[:1], yaw[:1])
    assert float(far[0, :2].norm()) == pytest.approx(0.6, abs=1e-6)
    turned = behind_ball_command(ball[:1], base[:1], command[:1], torch.tensor([0.3]), yaw_gain=2.0)
    assert turned[0, 2] == pytest.approx(-0.6, abs=1e-6)  # the body turns back onto the command
    # the world-frame command (0.5, 0) in the yaw frame of a body turned by 0.3 rad
    in_yaw_frame = torch.tensor([0.5 * math.cos(0.3), -0.5 * math.sin(0.3)])
    torch.testing.assert_close(turned[0, :2], in_yaw_frame, atol=1e-6, rtol=0)


def test_the_teacher_share_falls_from_one_to_zero() -> None:
    assert [beta(i, 4) for i in range(6)] == [1.0, 0.75, 0.5, 0.25, 0.0, 0.0]
    assert beta(0, 0) == 0.0
    with pytest.raises(ValueError, match="--teacher must be"):
        DistillCfg(teacher="pretrained:go1_locomotion")
    with pytest.raises(ValueError, match="--batch-size must be >= 1"):
        DistillCfg(batch_size=0)


def test_a_tiny_run_writes_curves_and_a_policy_file_and_its_update_imitates(
    locomotion_run: Path, tmp_path: Path
) -> None:
    cfg = DistillCfg(teacher=f"pusher:{locomotion_run}", steps_per_iteration=8, teacher_iterations=2,
                     updates_per_iteration=4, batch_size=32, buffer_iterations=2, learning_rate=3e-4,
                     train=tiny_cfg(tmp_path, iterations=4, init=str(locomotion_run)))  # fmt: skip
    run_dir = run_distill(cfg)
    with open(run_dir / "curves.csv") as f:
        rows = list(csv.DictReader(f))
    assert [float(r["beta"]) for r in rows] == [1.0, 0.5, 0.0, 0.0]
    assert all(math.isfinite(float(r["bc_loss"])) and float(r["ball_vel_error_mps"]) >= 0 for r in rows)
    student = load_checkpoint(run_dir / "student.pt")
    assert "critic" not in student and "optimizer" not in student  # a policy file: `train --init` warms the critic
    # the update itself: on a fixed batch of teacher actions the student's error falls
    trainer = Trainer(tiny_cfg(tmp_path, iterations=4, init=str(locomotion_run), run_name="fixed"), quiet=True)
    env, actor = trainer.env, trainer.alg.actor
    teacher = guided_policy(f"pusher:{locomotion_run}", env)
    assert teacher.planner == "behind-ball"
    obs, batch, targets = env.get_observations(), [], []
    with torch.no_grad():
        for _ in range(8):
            targets.append(teacher(obs).clone())
            batch.append(obs.clone())
            obs, _, _, _ = env.step(targets[-1])
    obs_b, act_b = torch.cat(batch), torch.cat(targets)
    with torch.no_grad():
        before = float((actor(obs_b) - act_b).square().mean())
    optimizer = torch.optim.Adam(actor.parameters(), lr=1e-3)
    imitation_update(actor, optimizer, obs_b, act_b, 1.0, trainer.alg.estimator_slices, 30, 64, torch.Generator())
    with torch.no_grad():
        after = float((actor(obs_b) - act_b).square().mean())
    trainer.close()
    assert after < 0.5 * before
