from __future__ import annotations

import math
from dataclasses import fields

import torch

from dexdribbler.sim.state import Kinematics, Snapshot
from dexdribbler.utils.rotations import rotate_yaw, rotate_yaw_inverse
from tests.sim.helpers import quiet_world, stand


def test_yaw_rotations_by_hand_and_as_inverses() -> None:
    yaw = torch.tensor([math.pi / 2, 0.0])
    turned = rotate_yaw(yaw, torch.tensor([[1.0, 0.0], [2.0, 3.0]]))
    torch.testing.assert_close(turned, torch.tensor([[0.0, 1.0], [2.0, 3.0]]))
    back = rotate_yaw_inverse(yaw, torch.tensor([[0.0, 1.0], [1.0, 0.0]]))
    torch.testing.assert_close(back, torch.tensor([[1.0, 0.0], [1.0, 0.0]]))
    gen = torch.Generator().manual_seed(0)
    yaw = torch.rand(5, generator=gen) * 6.0 - 3.0
    feet = torch.randn(5, 4, 3, generator=gen)[..., :2]  # a strided slice, as the env passes them
    torch.testing.assert_close(rotate_yaw(yaw[:, None], rotate_yaw_inverse(yaw, feet)), feet)
    c, s = torch.cos(yaw)[:, None], torch.sin(yaw)[:, None]  # R(-yaw) v, written out
    expected = torch.stack([c * feet[..., 0] + s * feet[..., 1], -s * feet[..., 0] + c * feet[..., 1]], dim=-1)
    torch.testing.assert_close(rotate_yaw_inverse(yaw, feet), expected)


def test_kinematics_are_the_snapshot_fields_of_qpos_and_qvel() -> None:
    world = quiet_world(6)
    for _ in range(3):
        world.step(stand(world))
    full = world.snapshot("cpu")
    rows = torch.tensor([4, 1])
    kin = world.kinematics("cpu", rows)
    assert {f.name for f in fields(kin)} == {f.name for f in fields(Kinematics)}
    assert len(fields(Snapshot)) - len(fields(Kinematics)) == 9  # the sensor fields
    for f in fields(kin):
        torch.testing.assert_close(getattr(kin, f.name), getattr(full, f.name)[rows], rtol=0, atol=0)
    # update_rows replaces just the fields it is given
    target = world.snapshot("cpu")
    target.base_pos_w[rows] = 0.0
    target.foot_force[rows] = -1.0
    target.update_rows(rows, kin)
    torch.testing.assert_close(target.base_pos_w, full.base_pos_w)
    assert (target.foot_force[rows] == -1.0).all()
    world.close()


def test_a_snapshot_is_a_copy_in_either_precision_and_matches_the_engine() -> None:
    """A float64 snapshot must not alias the engine's arrays (the deploy log keeps them), and both
    precisions read the same state."""
    world = quiet_world(2)
    world.step(stand(world))
    exact, single = world.snapshot(dtype=torch.float64), world.snapshot()
    before = exact.joint_pos.clone(), exact.foot_pos_w.clone()
    torch.testing.assert_close(exact.joint_pos, world.backend.qpos[:, world.index.joint_qpos], rtol=0, atol=0)
    for f in fields(Snapshot):
        torch.testing.assert_close(getattr(single, f.name), getattr(exact, f.name).float(), rtol=1e-5, atol=1e-5)
    for _ in range(5):
        world.step(stand(world) + 0.3)
    assert torch.equal(exact.joint_pos, before[0]) and torch.equal(exact.foot_pos_w, before[1])
    assert not torch.equal(world.snapshot(dtype=torch.float64).joint_pos, before[0])  # the world did move
    world.close()
