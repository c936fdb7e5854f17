"""The command line: commands exist, options come from the dataclasses, bad input is named."""

from __future__ import annotations

import json

import pytest

from dexdribbler.cli import main


def test_help_lists_commands(capsys: pytest.CaptureFixture[str]) -> None:
    assert main([]) == 0
    out = capsys.readouterr().out
    assert "bench sim" in out and "describe" in out


def test_unknown_command_is_an_error(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["fly"]) == 2
    assert "unknown command 'fly'" in capsys.readouterr().err


def test_bench_sim_json(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bench", "sim", "--num-envs", "8", "--threads", "1", "--seconds", "0.4", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["num_envs"] == 8 and result["threads"] == 1
    assert result["env_steps_per_s"] > 0 and result["raw_env_steps_per_s"] > 0
    assert 0.1 < result["ratio"] < 10


def test_bench_sim_rejects_bad_input() -> None:
    with pytest.raises(ValueError, match="--num-envs must be >= 1, got 0"):
        main(["bench", "sim", "--num-envs", "0"])
    with pytest.raises(ValueError, match="--env-threads must be >= 1, got 0"):
        main(["bench", "sim", "--env-threads", "0"])
    with pytest.raises(SystemExit):
        main(["bench", "sim", "--num-envs", "many"])


def test_describe_prints_joints_terrains_and_ranges(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["describe"]) == 0
    out = capsys.readouterr().out
    assert "FR_calf_joint" in out and "35.55" in out
    assert "gravel" in out and "ramp" in out
    assert "payload_kg" in out and "(-1.0, 2.0)" in out
