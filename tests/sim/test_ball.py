"""The paper's ball-terrain drag: a = -C_D v (Sec. "Ball-Terrain Interaction Model")."""

from __future__ import annotations

import numpy as np
import pytest

from dexdribbler.sim.ball import BallCfg, drag_damping, inertia_ratio
from tests.sim.helpers import place_ball, quiet_world, stand, state

DRAGS = np.array([-0.1, 0.0, 0.2, 0.5])


def test_free_ball_speed_follows_exponential_drag() -> None:
    world = quiet_world(len(DRAGS))
    world.randomizer.params.ball_drag[:, 0] = DRAGS
    world.randomizer.apply_drag(world.backend, world.all_envs())
    base = state(world).base_pos_w.numpy()[:, :2]
    place_ball(world, base + [1.0, 0.0], np.tile([1.0, 0.0], (len(DRAGS), 1)))
    # keep the robot out of the ball's way: it stands 1 m behind and the ball rolls away
    speeds, times = [], []
    for step in range(1, 101):  # 2 s at 50 Hz
        world.step(stand(world))
        speeds.append(np.linalg.norm(state(world).ball_vel_w.numpy()[:, :2], axis=1))
        times.append(step * world.control_dt_s)
    expected = np.exp(-np.outer(times, DRAGS))
    np.testing.assert_allclose(np.array(speeds), expected, rtol=0.02)
    # and the drags are really different: after 2 s C_D = 0.5 leaves e^-1 of the speed
    assert speeds[-1][3] < 0.4 < 1.0 < speeds[-1][0]


def test_drag_damping_accounts_for_rolling_inertia() -> None:
    shell, solid = BallCfg(shell_inertia=True), BallCfg(shell_inertia=False)
    assert inertia_ratio(shell) == pytest.approx(2 / 3)
    assert inertia_ratio(solid) == pytest.approx(2 / 5)
    assert drag_damping(np.array(0.3), np.array(0.3), inertia_ratio(shell)) == pytest.approx(0.3 * 0.3 * 5 / 3)


def test_drag_is_damping_on_the_horizontal_dofs_only() -> None:
    world = quiet_world(2)
    world.randomizer.params.ball_drag[:, 0] = [0.5, -0.1]
    world.randomizer.apply_drag(world.backend, world.all_envs())
    v = world.index.ball_qvel.start
    for env, c_d in enumerate([0.5, -0.1]):
        damping = world.backend.get_model_field("dof_damping", env)[v : v + 6]
        mass = world.backend.get_model_field("body_mass", env)[world.index.ball_body_id]
        np.testing.assert_allclose(damping[:2], c_d * mass * (1 + 2 / 3))
        np.testing.assert_array_equal(damping[2:], 0.0)
