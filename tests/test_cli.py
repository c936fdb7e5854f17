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


def _one_line_error(capsys: pytest.CaptureFixture[str], argv: list[str], text: str) -> None:
    """The command exits 2 with one line on stderr that names the value, no traceback."""
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and text in err[0] and "Traceback" not in err[0], err


def test_bench_sim_rejects_bad_input(capsys: pytest.CaptureFixture[str]) -> None:
    _one_line_error(capsys, ["bench", "sim", "--num-envs", "0"], "--num-envs must be >= 1, got 0")
    _one_line_error(capsys, ["bench", "sim", "--blocks", "0"], "--blocks must be >= 1, got 0")
    with pytest.raises(ValueError, match="--num-envs must be >= 1"):  # --debug: the exception itself
        main(["bench", "sim", "--num-envs", "0", "--debug"])
    with pytest.raises(SystemExit):
        main(["bench", "sim", "--num-envs", "many"])


def test_describe_prints_joints_terrains_and_ranges(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["describe"]) == 0
    out = capsys.readouterr().out
    assert "FR_calf_joint" in out and "35.55" in out
    assert "gravel" in out and "ramp" in out
    assert "payload_kg" in out and "(-1.0, 2.0)" in out
