"""The feedback controller on hand-computed states."""

from __future__ import annotations

import pytest
import torch

from dexdribbler.guidance.feedback import (
    GuidanceCfg,
    integrate_relative_velocity,
    reference_velocity,
    reference_velocity_paper,
    reference_velocity_released,
    saturate,
)


def t(*rows: list[float]) -> torch.Tensor:
    return torch.tensor(rows, dtype=torch.float32)


def test_paper_form_hand_computed() -> None:
    cfg = GuidanceCfg()  # K_P 0.5, K_I 4, K_CMD 1
    v_ref = reference_velocity_paper(t([1.0, 0.0]), t([0.5, 0.2]), t([0.1, -0.05]), t([0.8, 0.0]), cfg)
    # 0.5 (0.5, -0.2) + 4 (0.1, -0.05) + 1 (0.2, 0) = (0.25 + 0.4 + 0.2, -0.1 - 0.2 + 0)
    torch.testing.assert_close(v_ref, t([0.85, -0.3]))


def test_released_form_hand_computed() -> None:
    cfg = GuidanceCfg(mode="released")  # k1 1, k2 4, k3 0.5
    v_ref = reference_velocity_released(t([2.0, 1.0]), t([1.0, 0.0]), t([1.8, 1.0]), t([0.6, 0.0]), t([0.5, 0.0]), cfg)
    # p_target = (2.5, 1.0); 4 (0.7, 0) + 0.5 (0.4, 0) = (3.0, 0)
    torch.testing.assert_close(v_ref, t([3.0, 0.0]))


@pytest.mark.parametrize("mode", ["paper", "released"])
def test_overshoot_when_the_ball_outruns_the_command(mode: str) -> None:
    """Ball at 1.2 m/s, command 0.5 m/s, robot 0.2 m behind the ball at the ball's speed:
    the reference body velocity must exceed the ball's, so the robot gets ahead of it."""
    cfg = GuidanceCfg(mode=mode)  # type: ignore[arg-type]
    ball_pos, ball_vel = t([1.0, 0.0]), t([1.2, 0.0])
    robot_pos, robot_vel = t([0.8, 0.0]), t([1.2, 0.0])
    integral = t([0.2, 0.0])  # the ball gained 0.2 m on the robot since the reset
    v_ref = reference_velocity(cfg, ball_pos, ball_vel, robot_pos, robot_vel, integral, t([0.5, 0.0]))
    assert v_ref[0, 0] > ball_vel[0, 0]
    # and with the command matched and the robot at the ball, no push beyond the ball
    matched = reference_velocity(cfg, ball_pos, ball_vel, ball_pos, ball_vel, t([0.0, 0.0]), ball_vel)
    torch.testing.assert_close(matched, t([0.0, 0.0]))


def test_integral_accumulates_and_resets() -> None:
    integral = torch.zeros(2, 2)
    for _ in range(50):  # 1 s at 50 Hz, ball 0.3 m/s faster than the robot in x
        integral = integrate_relative_velocity(integral, t([1.0, 0.0], [0.0, 0.0]), t([0.7, 0.0], [0.0, 0.0]), 0.02)
    torch.testing.assert_close(integral, t([0.3, 0.0], [0.0, 0.0]))


def test_unknown_mode_and_bad_limit_are_errors() -> None:
    with pytest.raises(ValueError, match="unknown guidance mode 'pid'"):
        GuidanceCfg(mode="pid")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"max_speed_mps must be > 0 or None, got -1\.0"):
        GuidanceCfg(max_speed_mps=-1.0)


def test_saturation_keeps_the_direction_and_limits_the_speed() -> None:
    torch.testing.assert_close(saturate(t([3.0, 4.0], [0.3, 0.4], [0.0, 0.0]), 1.0), t([0.6, 0.8], [0.3, 0.4], [0, 0]))
    # a ball 2 m ahead of where it started relative to the robot: K_I alone asks for 8 m/s
    cfg, zero = GuidanceCfg(max_speed_mps=1.0), t([0.0, 0.0])
    v_ref = reference_velocity(cfg, zero, zero, zero, zero, t([2.0, 0.0]), zero)
    torch.testing.assert_close(v_ref, t([1.0, 0.0]))
    assert reference_velocity(GuidanceCfg(), zero, zero, zero, zero, t([2.0, 0.0]), zero)[0, 0] == 8.0
