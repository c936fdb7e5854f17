import pytest
import torch

from dexdribbler.sim.bench import BenchSimCfg, _PhysicsRecorder, run_bench_sim
from tests.sim.helpers import quiet_world


def test_replay_repeats_the_recorded_physics_calls_and_restores_the_state() -> None:
    world = quiet_world(3)  # no DR events: a world step is the physics call alone
    recorder = _PhysicsRecorder(world.backend)
    default = torch.as_tensor(world.robot.default_joint_pos_rad, dtype=torch.float64)
    gen = torch.Generator().manual_seed(0)
    recorder.start()
    for _ in range(3):
        world.step(default + 0.3 * torch.randn(3, world.robot.num_joints, dtype=torch.float64, generator=gen))
    recorder.stop()
    assert len(recorder.calls) == 3
    after = world.backend.qpos.clone()
    # call k again from its own state gives the state call k + 1 started from
    for k in range(2):
        qpos, qvel, sim_time, ctrl = recorder.calls[k]
        world.backend.set_state(torch.arange(3), qpos, qvel, sim_time)
        world.backend.step(ctrl, world.cfg.physics.substeps)
        torch.testing.assert_close(world.backend.qpos, recorder.calls[k + 1][0], rtol=0, atol=0)
    world.backend.set_state(torch.arange(3), after, world.backend.qvel.clone())
    assert recorder.replay(world.cfg.physics.substeps) > 0 and recorder.raw_steps == 3
    torch.testing.assert_close(world.backend.qpos, after, rtol=0, atol=0)  # put back
    world.close()


def test_task_bench_runs_and_replays_the_task_loops_physics() -> None:
    result = run_bench_sim(BenchSimCfg(num_envs=8, threads=1, seconds=0.6, blocks=2, task=True))
    assert result["env_steps_per_s"] > 0 and result["raw_env_steps_per_s"] > 0 and 0.05 < result["ratio"] < 20
    assert result["full_step_ms"] == pytest.approx(result["world_step_ms"] + result["outside_world_step_ms"])


def test_task_bench_measures_the_locomotion_task() -> None:
    cfg = BenchSimCfg(num_envs=8, threads=1, seconds=0.6, blocks=2, task=True, task_name="locomotion", compile=False)
    result = run_bench_sim(cfg)
    assert result["env_steps_per_s"] > 0 and result["settings"]["task_name"] == "locomotion"
    assert result["outside_world_step_ms"] > 0  # the task's own work was timed
