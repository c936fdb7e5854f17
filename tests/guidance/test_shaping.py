"""Near-ball mask, foot errors and the two shaping forms."""

from __future__ import annotations

import math

import pytest
import torch

from dexdribbler.guidance.shaping import ShapingCfg, feet_error, near_ball_mask, shape, shape_paper, shape_released


def test_near_ball_mask_uses_the_ball_surface() -> None:
    ball = torch.tensor([[0.0, 0.0, 0.09]])
    feet = torch.tensor([[[0.18, 0.0, 0.09], [0.20, 0.0, 0.09], [0.0, 0.5, 0.02], [0.0, 0.0, 0.09]]])
    near = near_ball_mask(feet, ball, 0.09 + 0.10)  # 10 cm from the surface
    assert near.tolist() == [[True, False, False, True]]


def test_feet_error_skips_feet_near_the_ball() -> None:
    feet = torch.tensor([[[0.1, 0.0], [0.0, 0.0], [0.0, 0.3], [0.0, 0.0]]])
    target = torch.zeros(1, 4, 2)
    near = torch.tensor([[False, False, True, False]])
    assert feet_error(feet, target, near, squared=False).item() == pytest.approx(0.1)
    assert feet_error(feet, target, near, squared=True).item() == pytest.approx(0.01)


def test_paper_shaping_values() -> None:
    r = torch.tensor([0.3])
    out = shape_paper(r, torch.tensor([0.01]), torch.tensor([0.5]), 0.02)
    assert out.item() == pytest.approx(math.exp(-0.5) * (0.3 + math.exp(-0.5)))
    # perfect feet and perfect velocity: r + 1
    assert shape_paper(r, torch.tensor([0.0]), torch.tensor([0.0]), 0.02).item() == pytest.approx(1.3)


def test_released_shaping_values() -> None:
    cfg = ShapingCfg(mode="released")
    out = shape_released(torch.tensor([0.3]), torch.tensor([0.004]), torch.tensor([0.5]), 0.02, cfg)
    expected = math.exp(-10 * 0.02 * 0.004 / 0.02) * (0.3 + 2 * 0.02 * math.exp(-0.25 / 0.25))
    assert out.item() == pytest.approx(expected)


def test_off_leaves_the_reward_alone() -> None:
    r = torch.tensor([0.7, -0.1])
    out, err = shape(ShapingCfg(mode="off"), r, torch.zeros(2, 4, 2), torch.ones(2, 4, 2), torch.zeros(2, 4, 3),
                     torch.zeros(2, 3), 0.09, torch.zeros(2), 0.02)  # fmt: skip
    assert torch.equal(out, r) and torch.equal(err, torch.zeros(2))


def test_foot_far_from_target_shrinks_the_reward_more() -> None:
    cfg = ShapingCfg(mode="paper")
    r = torch.tensor([0.5, 0.5])
    target = torch.zeros(2, 4, 2)
    feet = torch.zeros(2, 4, 2)
    feet[1, 0, 0] = 0.05
    far_ball = torch.tensor([[5.0, 5.0, 0.09]] * 2)
    out, err = shape(cfg, r, feet, target, torch.zeros(2, 4, 3), far_ball, 0.09, torch.zeros(2), 0.02)
    assert err.tolist() == pytest.approx([0.0, 0.05])
    assert out[1] < out[0]
