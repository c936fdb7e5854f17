"""Terrains: registry, gravel heights as built, ramp gravity, ball deflection."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from dexdribbler.sim.terrains import TerrainCfg, available_terrains, gravel_lattice, make_terrain
from dexdribbler.sim.world import WorldCfg, compile_scene
from tests.sim.helpers import place_ball, quiet_world, stand, state


def test_registry_has_the_paper_terrains() -> None:
    assert {"flat", "low", "mid", "high", "ramp", "gravel"} <= set(available_terrains())
    assert make_terrain(TerrainCfg(name="low")).drag_range == (-0.1, 0.1)
    assert make_terrain(TerrainCfg(name="mid")).drag_range == (0.1, 0.3)
    assert make_terrain(TerrainCfg(name="high")).drag_range == (0.3, 0.5)
    with pytest.raises(ValueError, match=r"unknown terrain 'ice'.*gravel"):
        make_terrain(TerrainCfg(name="ice"))


def _ray_height(model: mujoco.MjModel, data: mujoco.MjData, x: float, y: float, floor: int) -> float:
    geomid = np.zeros(1, dtype=np.int32)
    dist = mujoco.mj_ray(model, data, np.array([x, y, 1.0]), np.array([0.0, 0.0, -1.0]), None, 1, -1, geomid)
    assert geomid[0] == floor
    return 1.0 - dist


def test_gravel_heights_are_the_heights_built() -> None:
    cfg = TerrainCfg(name="gravel")
    terrain = make_terrain(cfg)
    _, _, model, index = compile_scene(WorldCfg(terrain=cfg))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    rng = np.random.default_rng(1)
    # on the heightfield's grid points the surface is exactly the built height
    cell = cfg.gravel_cell_m
    half = cfg.gravel_period_m / 2 + cfg.gravel_margin_m
    for i, j in rng.integers(1, int(2 * half / cell) - 1, size=(30, 2)):
        x, y = -half + i * cell, -half + j * cell
        assert _ray_height(model, data, x, y, index.floor_geom_id) == pytest.approx(
            float(terrain.height_at(np.array(x), np.array(y))), abs=1e-4
        )
    # between grid points MuJoCo interpolates linearly: within a few mm of the smooth field
    for x, y in rng.uniform(-half + 0.1, half - 0.1, size=(30, 2)):
        assert _ray_height(model, data, x, y, index.floor_geom_id) == pytest.approx(
            float(terrain.height_at(np.array(x), np.array(y))), abs=0.003
        )
    lattice = gravel_lattice(cfg)
    assert 0.9 * cfg.gravel_bump_height_m < lattice.max() <= cfg.gravel_bump_height_m  # uniform bumps up to h
    assert lattice.min() < 0.1 * cfg.gravel_bump_height_m and 0.3 < lattice.mean() / cfg.gravel_bump_height_m < 0.7
    # periodic: one period away is the same surface
    x, y = rng.uniform(-1, 1, size=(2, 50))
    np.testing.assert_allclose(terrain.height_at(x, y), terrain.height_at(x + cfg.gravel_period_m, y))


def test_gravel_period_must_fit_the_lattice() -> None:
    with pytest.raises(ValueError, match="multiple"):
        make_terrain(TerrainCfg(name="gravel", gravel_period_m=4.0, gravel_lattice_m=0.15))


def _lateral_drift(terrain: str) -> float:
    world = quiet_world(4, terrain=terrain, seed=3)
    world.randomizer.params.ball_drag[:, 0] = 0.0
    world.randomizer.apply_drag(world.backend, world.all_envs())
    base = state(world).base_pos_w.numpy()[:, :2]
    place_ball(world, base + [1.0, 0.0], np.tile([1.0, 0.0], (4, 1)))
    start = state(world).ball_pos_w.numpy()[:, 1].copy()
    for _ in range(75):
        world.step(stand(world))
    return float(np.abs(state(world).ball_pos_w.numpy()[:, 1] - start).mean())


def test_gravel_deflects_a_rolling_ball_and_flat_does_not() -> None:
    assert _lateral_drift("flat") < 0.005
    assert _lateral_drift("gravel") > 0.02


def test_ramp_is_felt_by_ball_and_robot() -> None:
    cfg = TerrainCfg(name="ramp", ramp_deg=3.0)
    world = quiet_world(1, terrain="ramp")
    # the robot starts upright in the world frame: its IMU sees the slope at once
    tilt = np.linalg.norm(state(world).projected_gravity_b.numpy()[0, :2])
    assert tilt == pytest.approx(math.sin(math.radians(cfg.ramp_deg)), rel=1e-6)
    world.randomizer.params.ball_drag[:, 0] = 0.0
    world.randomizer.apply_drag(world.backend, world.all_envs())
    base = state(world).base_pos_w.numpy()[:, :2]
    place_ball(world, base + [0.0, 1.0], np.zeros((1, 2)))
    for _ in range(50):  # 1 s
        world.step(stand(world))
    # a rolling shell accelerates down the slope at g sin(a) / (1 + 2/3)
    accel = 9.81 * math.sin(math.radians(cfg.ramp_deg)) / (5 / 3)
    assert state(world).ball_vel_w.numpy()[0, 0] == pytest.approx(-accel * 1.0, rel=0.05)
    gravity_w = np.asarray(world.model.opt.gravity)
    assert gravity_w[0] == pytest.approx(-9.81 * math.sin(math.radians(3.0)))


@pytest.mark.parametrize("name", available_terrains())
def test_flat_terrains_are_the_plane_z_0(name: str) -> None:
    """``Terrain.flat`` (which lets the task skip the height lookup) holds exactly where the
    surface is z = 0 everywhere with nothing to wrap."""
    terrain = make_terrain(TerrainCfg(name=name))
    xy = np.random.default_rng(0).uniform(-5.0, 5.0, size=(2, 200))
    zero_everywhere = bool(np.all(np.asarray(terrain.height_at(xy[0], xy[1])) == 0.0))
    assert terrain.flat == (zero_everywhere and terrain.period_m is None)
