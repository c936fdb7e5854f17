"""Training runs: files, checkpoints kept and pruned, resume, bad checkpoints, presets."""

from __future__ import annotations

import csv
import dataclasses
import json
from pathlib import Path

import pytest
import torch

from dexdribbler.cli import main as cli
from dexdribbler.guidance.shaping import ShapingCfg
from dexdribbler.learning.checkpoint import CheckpointError, load_checkpoint
from dexdribbler.learning.config import METHODS, TrainCfg, eval_env_cfg, stage_env, task_env_cfg
from dexdribbler.learning.runner import Trainer
from dexdribbler.tasks.env import DribbleEnv
from tests.figures import assert_figure
from tests.learning.helpers import tiny_cfg


def test_a_run_writes_curves_summary_and_checkpoints(tmp_path: Path) -> None:
    trainer = Trainer(tiny_cfg(tmp_path, iterations=4), quiet=True)
    rows = trainer.learn()
    run = trainer.run_dir
    assert len(rows) == 4 and rows[-1]["env_steps"] == 4 * 8 * 8
    assert sorted(p.name for p in run.glob("model_*.pt")) == ["model_3.pt", "model_4.pt"]  # keep_last=2
    assert (run / "last.pt").is_file() and (run / "best.pt").is_file()
    assert_figure(run / "curves.png", min_width=600)
    with open(run / "curves.csv") as f:
        table = list(csv.DictReader(f))
    assert len(table) == 4 and float(table[-1]["steps_per_s"]) > 0
    summary = json.loads((run / "summary.json").read_text())
    assert summary["iterations"] == 4 and summary["method"] == "dexdribbler"
    assert list((run / "tensorboard").iterdir())
    assert not list(run.glob(".*tmp*"))


def test_resume_restores_networks_optimiser_iteration_and_rng(tmp_path: Path) -> None:
    first = Trainer(tiny_cfg(tmp_path, iterations=2), quiet=True)
    first.learn()
    state = load_checkpoint(first.run_dir / "model_2.pt")
    resumed = Trainer(
        tiny_cfg(tmp_path, iterations=3, resume=str(first.run_dir / "model_2.pt"), run_name="r"), quiet=True
    )
    assert resumed.iteration == 2
    for key, value in state["actor"].items():
        assert torch.equal(resumed.alg.actor.state_dict()[key], value), key
    assert torch.equal(resumed.alg.actor.obs_normalizer._mean, first.alg.actor.obs_normalizer._mean)
    assert torch.equal(torch.get_rng_state(), state["rng"]["torch"])
    assert resumed.env.world.rng.bit_generator.state == state["rng"]["world"]
    assert resumed.alg.learning_rate == state["learning_rate"]
    assert (
        resumed.alg.optimizer.state_dict()["state"][0]["step"] == first.alg.optimizer.state_dict()["state"][0]["step"]
    )
    rows = resumed.learn()
    assert [r["iteration"] for r in rows] == [1, 2, 3]
    # the first resumed row is complete: every figure the run had before is there again
    import math

    before, after = rows[1], rows[2]
    missing = [k for k, v in before.items() if math.isfinite(v) and not math.isfinite(after[k])]
    assert not missing, missing
    assert after["env_steps"] == 3 * 8 * 8 and after["wall_s"] > before["wall_s"]


def test_bad_checkpoints_get_clear_errors(tmp_path: Path) -> None:
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"not a checkpoint at all")
    with pytest.raises(CheckpointError, match="corrupted or not a torch file"):
        Trainer(tiny_cfg(tmp_path, resume=str(garbage)), quiet=True)
    with pytest.raises(CheckpointError, match="does not exist"):
        Trainer(tiny_cfg(tmp_path, resume=str(tmp_path / "missing.pt")), quiet=True)
    torch.save({"something": 1}, tmp_path / "other.pt")
    with pytest.raises(CheckpointError, match="not a dexdribbler checkpoint"):
        load_checkpoint(tmp_path / "other.pt")
    trainer = Trainer(tiny_cfg(tmp_path, iterations=1), quiet=True)
    trainer.learn()
    with pytest.raises(CheckpointError, match="trained with method 'dexdribbler', not 'dribblebot'"):
        Trainer(tiny_cfg(tmp_path, method="dribblebot", resume=str(trainer.run_dir / "last.pt")), quiet=True)


def test_presets_differ_only_in_the_two_switches() -> None:
    cfgs = {m: eval_env_cfg(m) for m in METHODS}
    assert cfgs["dexdribbler"].shaping.mode == "released"
    assert cfgs["dribblebot_plus"].shaping.mode == "off" and cfgs["dribblebot"].shaping.mode == "off"
    assert cfgs["dribblebot"].observations.estimator_targets == "reduced"
    assert cfgs["dribblebot_plus"].observations.estimator_targets == "full"
    for cfg in cfgs.values():
        assert cfg.world == cfgs["dexdribbler"].world  # same DR ranges, terrain, physics
        assert cfg.rewards == cfgs["dexdribbler"].rewards
    # a training run: the stage's env with each method's switches, a concrete choice kept
    trained = {m: task_env_cfg(TrainCfg(method=m)) for m in METHODS}  # type: ignore[arg-type]
    assert {m: (c.shaping.mode, c.observations.estimator_targets) for m, c in trained.items()} == {
        m: (c.shaping.mode, c.observations.estimator_targets) for m, c in cfgs.items()
    }
    assert trained["dexdribbler"].kickoff.fraction == 1.0 and trained["dexdribbler"].guidance.max_speed_mps == 1.0
    paper = TrainCfg(method="dribblebot", env=dataclasses.replace(stage_env(), shaping=ShapingCfg(mode="paper")))
    assert (
        task_env_cfg(paper).shaping.mode == "paper" and task_env_cfg(paper).observations.estimator_targets == "reduced"
    )
    with pytest.raises(ValueError, match="must be concrete, not 'preset'"):
        DribbleEnv(stage_env(), 1, threads=1)


def test_train_config_errors_name_the_value(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="unknown method 'dribbler'"):
        TrainCfg(method="dribbler")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="--num-envs must be >= 1, got 0"):
        TrainCfg(num_envs=0)
    with pytest.raises(ValueError, match="--device must be cpu"):
        TrainCfg(device="tpu")
    with pytest.raises(SystemExit):
        cli(["train", "--method", "nope"])


def test_domain_randomisation_and_command_curricula_widen_with_the_iterations(tmp_path: Path) -> None:
    from dexdribbler.learning.build import curriculum_scale as scale

    assert scale(7, 0) == 1.0 and scale(0, 4) == 0.0 and scale(2, 4) == 0.5 and scale(9, 4) == 1.0
    assert scale(0, 4, 0.2) == pytest.approx(0.2) and scale(2, 4, 0.2) == pytest.approx(0.6) and scale(5, 4, 0.2) == 1.0
    cfg = tiny_cfg(tmp_path, iterations=3, dr_curriculum_iterations=2, command_curriculum_iterations=2,
                   command_curriculum_start=0.4)  # fmt: skip
    trainer = Trainer(cfg, quiet=True)
    rows = trainer.learn()
    assert [r["dr_scale"] for r in rows] == [0.0, 0.5, 1.0]
    assert [r["command_scale"] for r in rows] == pytest.approx([0.4, 0.7, 1.0])
    assert trainer.env.world.randomizer.scale == 1.0 and trainer.env.command_scale == 1.0
    first = Trainer(dataclasses.replace(cfg, run_name="first"), quiet=True)  # the first episodes' commands
    assert first.env.command_scale == pytest.approx(0.4) and first.env.command_w.abs().max() <= 0.4 * 1.5 + 1e-6
    first.close()
    trainer.close()
    with pytest.raises(ValueError, match="--dr-curriculum-iterations must be >= 0, got -1"):
        tiny_cfg(tmp_path, dr_curriculum_iterations=-1)
    with pytest.raises(ValueError, match="--command-curriculum-start must be in"):
        tiny_cfg(tmp_path, command_curriculum_start=0.0)


def test_the_command_scale_shrinks_every_new_command_of_both_tasks() -> None:
    from dexdribbler.tasks.commands import CommandCfg, sample_commands
    from dexdribbler.tasks.locomotion import VelocityCommandCfg, sample_velocity_commands

    full = sample_commands(4096, CommandCfg(), torch.Generator().manual_seed(3))
    half = sample_commands(4096, CommandCfg(), torch.Generator().manual_seed(3), scale=0.5)
    assert full.abs().max() > 1.4 and half.abs().max() <= 0.75 + 1e-6
    slow = half.norm(dim=-1) < 0.2  # the zero threshold applies to the scaled command
    assert (half[slow] == 0).all() and slow.sum() > (full.norm(dim=-1) < 0.2).sum()
    moving = ~slow & (full.norm(dim=-1) >= 0.2)
    assert torch.allclose(half[moving], 0.5 * full[moving])
    loco = sample_velocity_commands(4096, VelocityCommandCfg(), torch.Generator().manual_seed(3), scale=0.5)
    assert loco[:, :2].abs().max() <= 0.5 + 1e-6 and 0.45 < loco[:, 2].abs().max() <= 0.5 + 1e-6  # yaw rate too


def test_random_episode_start_spreads_the_episode_clocks(tmp_path: Path) -> None:
    synced = Trainer(tiny_cfg(tmp_path, num_envs=16, run_name="synced"), quiet=True)
    spread = Trainer(tiny_cfg(tmp_path, num_envs=16, random_episode_start=True, run_name="spread"), quiet=True)
    assert (synced.env.episode_length_buf == 0).all()
    clocks = spread.env.episode_length_buf
    assert clocks.unique().numel() >= 12 and clocks.min() >= 0 and clocks.max() < spread.env.max_episode_length
    synced.close()
    spread.close()


def test_train_config_round_trips_through_a_checkpoint(tmp_path: Path) -> None:
    from dexdribbler.guidance.feedback import GuidanceCfg
    from dexdribbler.learning.checkpoint import config_dict, train_cfg_from_state
    from dexdribbler.tasks.commands import CommandCfg, KickoffCfg
    from dexdribbler.tasks.dribbling import RewardCfg, RewardScales

    rewards = RewardCfg(scales=RewardScales(dribbling_robot_ball_vel=4.0))
    commands = CommandCfg(vel_range_mps=(-0.5, 0.5), resample_interval_s=5.0)
    env = dataclasses.replace(stage_env(), kickoff=KickoffCfg(fraction=0.5, ball_speed_fraction=1.0),
                              guidance=GuidanceCfg(max_speed_mps=2.0), rewards=rewards, commands=commands)  # fmt: skip
    cfg = tiny_cfg(tmp_path, env=env, dr_curriculum_iterations=3, command_curriculum_iterations=4,
                   command_curriculum_start=0.6, random_episode_start=True)  # fmt: skip
    rebuilt = train_cfg_from_state({"train_cfg": config_dict(cfg)}, num_envs=1)
    assert rebuilt == dataclasses.replace(cfg, num_envs=1)
    trainer = Trainer(cfg, quiet=True)  # the training options reach the env
    assert trainer.env.cfg.rewards.scales.dribbling_robot_ball_vel == 4.0
    assert trainer.env.cfg.kickoff.ball_speed_fraction == 1.0
    assert trainer.env.cfg.commands == commands and trainer.env.command_w.abs().max() <= 0.6 * 0.5 + 1e-6
    trainer.close()
    # a checkpoint from before TrainCfg.env: the env options at the top level, some missing
    older = {k: v for k, v in config_dict(cfg).items() if k != "env"}
    older |= {
        "terrain": "ramp",
        "shaping": "paper",
        "kickoff": config_dict(env.kickoff),
        "rewards": config_dict(rewards),
    }
    migrated = train_cfg_from_state({"train_cfg": older})
    assert migrated.env.world.terrain.name == "ramp" and migrated.env.shaping.mode == "paper"
    assert migrated.env.kickoff == env.kickoff and migrated.env.rewards == rewards
    assert migrated.env.guidance == stage_env().guidance != env.guidance  # what the older run trained with


def test_a_file_of_schema_1_keeps_the_ball_mass_range_its_robot_trained_with(tmp_path: Path) -> None:
    from dexdribbler.learning.checkpoint import TRAIN_CFG_SCHEMA, config_dict, train_cfg_from_state
    from dexdribbler.sim.world import World

    def saved(robot: str, ball_mass_kg: tuple[float, float] | None, schema: int | None) -> TrainCfg:
        env = stage_env()
        randomization = dataclasses.replace(env.world.randomization, ball_mass_kg=ball_mass_kg)
        world = dataclasses.replace(env.world, robot=robot, randomization=randomization)
        data = config_dict(TrainCfg(env=dataclasses.replace(env, world=world)))
        data |= {} if schema is None else {"schema": schema}
        return train_cfg_from_state({"train_cfg": data})

    old_nao = saved("nao", (0.2, 0.4), None)  # before schema 2 this range was scaled to the NAO's ball
    assert old_nao.env.world.randomization.ball_mass_kg is None
    world = World(old_nao.env.world, 2, seed=0, threads=1)
    assert world.randomizer.cfg.ball_mass_kg == pytest.approx((0.2 * 0.044 / 0.3, 0.4 * 0.044 / 0.3), rel=0.02)
    world.close()
    assert saved("nao", (0.2, 0.4), 2).env.world.randomization.ball_mass_kg == (0.2, 0.4)  # typed: as given
    assert saved("nao", (0.1, 0.2), None).env.world.randomization.ball_mass_kg == (0.1, 0.2)  # never scaled
    assert saved("go1", None, 2).env.world.randomization.ball_mass_kg is None
    trainer = Trainer(tiny_cfg(tmp_path), quiet=True)  # what a run writes now
    assert trainer.state()["train_cfg"]["schema"] == TRAIN_CFG_SCHEMA == 2
    trainer.close()
