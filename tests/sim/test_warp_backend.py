"""The MuJoCo Warp backend against the CPU backend (Warp's CPU device, a few worlds).

Tolerances: with nominal parameters both engines agree to float32 rounding (Warp computes
in float32, MuJoCo C in float64): 1e-5 m and 1e-4 rad over 0.5 s. With domain randomisation
the ball's stiff restitution contact (direct-form solref) amplifies the rounding: the ball
stays within 4 cm, the robot within 2 mm and 0.01 rad over 0.5 s. Warp compiles its kernels
on first use (about a minute on 2 cores, then cached in ~/.cache/warp), once per session.
``DEXDRIBBLER_TEST_WARP_DEVICE=cuda`` runs the same tests on a GPU (scripts/gpu_check.py).
"""

from __future__ import annotations

import os

import numpy as np
import pytest
import torch

pytest.importorskip("mujoco_warp", reason="the warp extra is not installed")

from dexdribbler.sim.backend import make_backend
from dexdribbler.sim.world import World, WorldCfg
from dexdribbler.tasks.config import DribbleEnvCfg
from dexdribbler.tasks.env import DribbleEnv
from tests.sim.helpers import place_ball, quiet_world, stand, state

NUM_ENVS = 4
DEVICE = os.environ.get("DEXDRIBBLER_TEST_WARP_DEVICE", "cpu")
"""Warp device of these tests: Warp's CPU device by default; ``cuda`` in scripts/gpu_check.py."""


def _pair(randomized: bool, seed: int = 1) -> tuple[World, World]:
    """A CPU and a Warp world with the same parameters, the Warp one set to the CPU one's state."""
    if randomized:
        cpu = World(WorldCfg(), NUM_ENVS, seed=seed, threads=1)
        gpu = World(WorldCfg(), NUM_ENVS, seed=seed, backend="warp", backend_device=DEVICE)
    else:
        cpu = quiet_world(NUM_ENVS, seed=seed)
        gpu = quiet_world(NUM_ENVS, seed=seed, backend="warp", backend_device=DEVICE)
    gpu.backend.set_state(torch.arange(NUM_ENVS), cpu.backend.qpos.clone(), cpu.backend.qvel.clone())
    return cpu, gpu


def _targets(world: World, step: int) -> torch.Tensor:
    """A 2 Hz sinusoid of 0.3 rad around the default pose, a different phase per joint."""
    default = torch.as_tensor(world.robot.default_joint_pos_rad, dtype=torch.float64)
    phase = torch.arange(world.robot.num_joints, dtype=torch.float64) * 0.7
    return (default + 0.3 * torch.sin(2 * np.pi * 2.0 * step * world.control_dt_s + phase)).expand(world.num_envs, -1)


def _errors(cpu: World, gpu: World) -> dict[str, float]:
    def err(a: torch.Tensor, b: torch.Tensor) -> float:
        return float((a.double() - b.double().cpu()).abs().max())

    a, b = state(cpu), gpu.snapshot(dtype=torch.float64)
    return {
        "base_m": err(a.base_pos_w, b.base_pos_w),
        "joints_rad": err(a.joint_pos, b.joint_pos),
        "ball_m": err(a.ball_pos_w, b.ball_pos_w),
        "feet_m": err(a.foot_pos_w, b.foot_pos_w),
        "foot_force_n": err(a.foot_force, b.foot_force),  # magnitudes
    }


@pytest.mark.parametrize(
    ("randomized", "tolerance"),
    [
        (False, {"base_m": 1e-5, "joints_rad": 1e-4, "ball_m": 1e-5, "feet_m": 1e-5, "foot_force_n": 0.05}),
        (True, {"base_m": 2e-3, "joints_rad": 1e-2, "ball_m": 0.04, "feet_m": 2e-3, "foot_force_n": 10.0}),
    ],
)
def test_trajectories_match_the_cpu_backend(randomized: bool, tolerance: dict[str, float]) -> None:
    cpu, gpu = _pair(randomized)
    worst = dict.fromkeys(tolerance, 0.0)
    start = state(cpu).base_pos_w
    for step in range(25):  # 0.5 s, 100 physics steps
        targets = _targets(cpu, step)
        assert len(cpu.step(targets)) == 0 and len(gpu.step(targets)) == 0
        for key, value in _errors(cpu, gpu).items():
            worst[key] = max(worst[key], value)
    print(f"randomized={randomized}: worst " + ", ".join(f"{k} {v:.2g}" for k, v in worst.items()))  # -s shows it
    for key, limit in tolerance.items():
        assert worst[key] <= limit, f"{key}: {worst[key]:.3g} > {limit}"
    # the motion is real, so agreement is not trivial
    assert float((state(cpu).joint_pos - cpu.robot.default_joint_pos_rad[0]).abs().max()) > 0.1
    assert float((state(cpu).base_pos_w - start).abs().max()) > 1e-3
    np.testing.assert_allclose(gpu.sim_time_s.cpu().numpy(), cpu.sim_time_s.numpy(), atol=1e-5)


def test_per_world_drag_follows_the_exponential_law() -> None:
    drags = np.array([-0.1, 0.0, 0.2, 0.5])
    world = quiet_world(len(drags), backend="warp", backend_device=DEVICE)
    world.randomizer.params.ball_drag[:, 0] = drags
    world.randomizer.apply_drag(world.backend, world.all_envs())
    base = state(world).base_pos_w.cpu().numpy()[:, :2]
    place_ball(world, base + [1.0, 0.0], np.tile([1.0, 0.0], (len(drags), 1)))
    speeds = []
    for _ in range(50):  # 1 s
        world.step(stand(world))
        speeds.append(np.linalg.norm(state(world).ball_vel_w.cpu().numpy()[:, :2], axis=1))
    times = np.arange(1, 51) * world.control_dt_s
    np.testing.assert_allclose(np.array(speeds), np.exp(-np.outer(times, drags)), rtol=0.02)


def test_model_fields_are_per_world_and_resets_touch_only_their_envs() -> None:
    cpu, gpu = _pair(randomized=True, seed=3)
    for name in ("body_mass", "geom_friction", "geom_solref", "actuator_gainprm", "dof_damping"):
        for env in range(NUM_ENVS):
            np.testing.assert_allclose(
                gpu.backend.get_model_field(name, env), cpu.backend.get_model_field(name, env), rtol=1e-5, atol=1e-6
            )
    masses = [gpu.backend.get_model_field("body_mass", e)[gpu.index.ball_body_id] for e in range(NUM_ENVS)]
    assert len(set(np.round(masses, 6))) == NUM_ENVS  # really one row per world
    for _ in range(5):
        gpu.step(stand(gpu))
    before = gpu.backend.qpos.clone()
    gpu.reset(np.array([2]))
    after = gpu.backend.qpos
    torch.testing.assert_close(after[[0, 1, 3]], before[[0, 1, 3]])
    assert float((after[2] - before[2]).abs().max()) > 1e-4
    assert float(gpu.sim_time_s[2]) == 0.0 and float(gpu.sim_time_s[0]) > 0.0


def test_sensors_are_recorded_at_every_substep() -> None:
    cpu, gpu = _pair(randomized=False)
    for step in range(3):
        cpu.step(_targets(cpu, step))
        gpu.step(_targets(gpu, step))
    assert gpu.backend.sensordata.shape == cpu.backend.sensordata.shape
    np.testing.assert_allclose(
        gpu.backend.sensordata.cpu().numpy(), cpu.backend.sensordata.numpy(), rtol=1e-3, atol=2e-3
    )
    assert not torch.equal(gpu.backend.sensordata[:, 0], gpu.backend.sensordata[:, -1])


def test_nan_state_is_reset_and_counted() -> None:
    world = quiet_world(2, backend="warp", backend_device=DEVICE)
    qpos, qvel = world.backend.qpos.clone(), world.backend.qvel.clone()
    qvel[1, 0] = float("nan")
    world.backend.set_state(torch.arange(2), qpos, qvel, time=world.backend.sim_time.clone())
    bad = world.step(stand(world))
    assert list(bad) == [1] and world.unstable_resets == 1
    assert torch.isfinite(world.backend.qvel).all()


def test_dribbling_task_runs_end_to_end() -> None:
    env = DribbleEnv(DribbleEnvCfg(), 3, seed=0, backend="warp", backend_device=DEVICE)
    obs = env.get_observations()
    generator = torch.Generator().manual_seed(0)
    for _ in range(10):
        actions = torch.randn(3, env.num_actions, generator=generator)
        obs, rewards, dones, extras = env.step(actions)
        assert torch.isfinite(rewards).all() and rewards.shape == (3,)
        assert dones.shape == (3,) and "time_outs" in extras
    assert torch.isfinite(obs["policy"]).all() and torch.isfinite(obs["critic"]).all()
    assert env.world.backend.qpos.dtype == torch.float32


def test_warp_on_cuda_without_a_gpu_is_a_clear_error() -> None:
    import warp as wp

    if wp.is_cuda_available():
        pytest.skip("this machine has a GPU")
    world = quiet_world(1)
    with pytest.raises(RuntimeError, match=r"needs an NVIDIA GPU.*--backend cpu"):
        make_backend("warp", world.model, 2)
