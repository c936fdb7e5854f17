"""play: a headless MP4 of a scripted policy; scripted policies."""

from __future__ import annotations

from pathlib import Path

import imageio.v2 as imageio
import numpy as np
import pytest
import torch

from dexdribbler.play import PlayCfg, run_play
from dexdribbler.policies import scripted_policy
from dexdribbler.tasks.config import DribbleEnvCfg
from dexdribbler.tasks.env import DribbleEnv


def test_headless_video_has_one_frame_per_control_step(tmp_path: Path) -> None:
    out = tmp_path / "zero.mp4"
    assert run_play(PlayCfg(policy="zero", seconds=0.2, video=str(out), width=96, height=64)) == out
    reader = imageio.get_reader(out)
    frames = [frame for frame in reader]
    assert len(frames) == 10 and frames[0].shape == (64, 96, 3)
    assert frames[-1].std() > 5  # a rendered scene, not a blank image
    assert not list(tmp_path.glob(".*tmp*"))  # the temporary file was renamed


def test_play_rejects_bad_input(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="--seconds must be > 0"):
        run_play(PlayCfg(seconds=0, video=str(tmp_path / "x.mp4")))
    with pytest.raises(ValueError, match="--command takes vx vy"):
        run_play(PlayCfg(command=(1.0,), video=str(tmp_path / "x.mp4")))


def test_scripted_policies() -> None:
    env = DribbleEnv(DribbleEnvCfg(), 3, threads=1)
    obs = env.get_observations()
    assert torch.equal(scripted_policy("zero", env)(obs), torch.zeros(3, 12))
    stand = scripted_policy("stand", env)(obs)
    calibration = torch.as_tensor(env.world.randomizer.params.joint_calibration_rad, dtype=torch.float32)
    torch.testing.assert_close(stand * env.action.scale, -calibration)
    random = scripted_policy("random", env, seed=1)(obs)
    assert random.abs().max() <= 1.0 and random.std() > 0.3
    with pytest.raises(ValueError, match="unknown scripted policy 'dance'"):
        scripted_policy("dance", env)


def test_play_a_checkpoint_of_any_preset(tmp_path: Path) -> None:
    from dexdribbler.learning.runner import Trainer
    from tests.learning.helpers import tiny_cfg

    trainer = Trainer(tiny_cfg(tmp_path, method="dribblebot", iterations=1), quiet=True)
    trainer.learn()
    out = tmp_path / "dribblebot.mp4"
    cfg = PlayCfg(checkpoint=str(trainer.run_dir / "last.pt"), seconds=0.1, video=str(out), width=64, height=48)
    assert run_play(cfg) == out
    import imageio.v2 as imageio

    frames = [frame for frame in imageio.get_reader(out, format="FFMPEG")]
    assert len(frames) == round(0.1 / trainer.env.dt_s) and frames[0].shape[:2] == (48, 64)
    # a rendered scene (floor, robot, sky), not a blank frame
    assert np.std(frames[-1]) > 5.0


def test_dribble_and_stop_plays_the_stop_script_and_refuses_a_walker(tmp_path: Path) -> None:
    out = tmp_path / "stop.mp4"
    cfg = PlayCfg(policy="zero", seconds=0.1, video=str(out), width=64, height=48, dribble_and_stop=True)
    assert run_play(cfg) == out
    assert len([frame for frame in imageio.get_reader(out)]) == 5
    with pytest.raises(ValueError, match="--dribble-and-stop needs a dribbling policy"):
        run_play(PlayCfg(policy="pretrained:go1_locomotion", seconds=0.1, video=str(tmp_path / "w.mp4"),
                         dribble_and_stop=True))  # fmt: skip
