"""``eval track``: a standing robot's tracking error is the commanded speed; the JSON as documented."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from dexdribbler.cli import main as cli
from dexdribbler.eval.track import run_track
from tests.figures import assert_figure


def test_a_standing_robot_misses_by_the_commanded_speed() -> None:
    result = run_track("stand", "mid", num_runs=6, seed=3, duration_s=2.0, commands_per_run=2)
    # it does not move: |v - c| is |c| wherever it stands (a little sway)
    assert result["lin_vel_error_mps"] == pytest.approx(result["mean_command_speed_mps"], abs=0.08)
    # a share of the 6 runs; a few DR robots tip over when they only stand (the CoM row, docs/simulation.md)
    falls = result["fall_rate"] * 6
    assert falls == pytest.approx(round(falls)) and 0 <= round(falls) <= 2


def test_the_command_prints_one_json_object_and_writes_the_report(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    out = tmp_path / "report"
    args = ["eval", "track", "--policy", "zero", "--num-runs", "2", "--duration-s", "1", "--terrains", "mid", "low"]
    assert cli([*args, "--out", str(out), "--json"]) == 0
    report = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert {"lin_vel_error_mps", "yaw_rate_error_radps", "fall_rate", "settings"} <= set(report)
    assert set(report["terrains"]) == {"mid", "low"} and report["settings"]["num_runs"] == 2
    assert_figure(out / "track.png").shape[0] > 0 and "| low |" in (out / "summary.md").read_text()


def test_a_trained_walker_is_read_once_and_tracks_better_than_standing(
    tmp_path: Path, checkpoint_reads: list[str]
) -> None:
    from dexdribbler.eval.track import EvalTrackCfg, eval_track

    cfg = EvalTrackCfg(policy="pretrained:go1_locomotion", terrains=("mid", "low"), num_runs=4, duration_s=3.0,
                       commands_per_run=1, out=str(tmp_path / "walker"), json=True)  # fmt: skip
    walker = eval_track(cfg)
    assert checkpoint_reads == ["pretrained:go1_locomotion"]  # one read for its robot, its networks and both terrains
    standing = run_track("stand", "mid", num_runs=4, seed=cfg.seed, duration_s=3.0, commands_per_run=1)
    assert walker["terrains"]["mid"]["robot"] == "go1" and set(walker["terrains"]) == {"mid", "low"}
    assert walker["lin_vel_error_mps"] < 0.7 * standing["lin_vel_error_mps"]  # it walks at the command


def test_an_exported_walker_tracks_as_its_policy_file_does_and_each_task_names_its_protocol(tmp_path: Path) -> None:
    from dexdribbler.eval.common import resolve_policy_spec

    walker, dribbler = tmp_path / "walker.onnx", tmp_path / "dribbler.onnx"
    assert cli(["export", "--checkpoint", "pretrained:go1_locomotion", "--out", str(walker)]) == 0
    kwargs = dict(terrain="mid", num_runs=4, seed=5, duration_s=2.0, commands_per_run=1)
    exported = run_track(str(walker), **kwargs)
    shipped = run_track("pretrained:go1_locomotion", **kwargs)
    assert exported["robot"] == "go1" and exported["fall_rate"] == shipped["fall_rate"]
    # the same network (actions within 1e-6); 2 s leave the runs too little time to part
    for key in ("lin_vel_error_mps", "yaw_rate_error_radps"):
        assert exported[key] == pytest.approx(shipped[key], abs=2e-3)
    with pytest.raises(ValueError, match="eval track"):
        resolve_policy_spec(str(walker))  # the dribbling protocols refuse a walker, naming its own
    assert cli(["export", "--checkpoint", "pretrained:go1_dexdribbler", "--out", str(dribbler)]) == 0
    with pytest.raises(ValueError, match="eval ate"):
        run_track(str(dribbler), **kwargs)
