"""The evaluation suite on scripted policies (so that the suite itself is checked)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from dexdribbler.cli import main as cli
from dexdribbler.eval.common import resolve_policy_spec
from dexdribbler.eval.experiments import (
    absolute_tracking_error,
    ate_commands,
    run_ate,
    run_circle,
    run_stop,
    stop_verdict,
)


def test_the_ate_is_zero_for_a_ball_that_moves_as_commanded_and_the_speed_for_one_at_rest() -> None:
    command = np.random.default_rng(0).uniform(-1, 1, (100, 3, 2))
    np.testing.assert_allclose(absolute_tracking_error(command, command), 0.0)
    lagging = command * 0.5
    np.testing.assert_allclose(
        absolute_tracking_error(command, lagging), 0.5 * np.linalg.norm(command, axis=-1).mean(0)
    )
    still = absolute_tracking_error(command, np.zeros_like(command))
    np.testing.assert_allclose(still, np.linalg.norm(command, axis=-1).mean(axis=0))


def test_zero_policy_ate_is_the_mean_command_speed_where_the_ball_stays_still() -> None:
    result = run_ate(resolve_policy_spec("zero"), "high", num_runs=16, seed=0, duration_s=4.0, interval_s=1.0)
    assert result["mean_ate_mps"] == pytest.approx(result["mean_command_speed_mps"], rel=0.03)
    assert len(result["ate_mps"]) == 16


def test_same_seeds_same_numbers_and_same_commands_for_every_policy() -> None:
    a = run_ate(resolve_policy_spec("random"), "mid", num_runs=4, seed=3, duration_s=1.0, interval_s=0.5)
    b = run_ate(resolve_policy_spec("random"), "mid", num_runs=4, seed=3, duration_s=1.0, interval_s=0.5)
    assert a["ate_mps"] == b["ate_mps"]
    c = ate_commands(8, 40.0, 10.0, seed=1)
    assert c.shape == (4, 8, 2) and c.abs().max() <= 1.0
    assert np.array_equal(c.numpy(), ate_commands(8, 40.0, 10.0, seed=1).numpy())


def test_a_policy_object_is_evaluated_as_its_named_twin_in_every_protocol() -> None:
    from dexdribbler.policies import scripted_policy

    made: list[int] = []

    def make_random(env):  # a policy written in Python, here the scripted random one
        made.append(env.num_envs)
        return scripted_policy("random", env, seed=3)

    zero, random = resolve_policy_spec("zero"), resolve_policy_spec("random")
    args = dict(num_runs=3, seed=3, duration_s=1.0, interval_s=0.5)
    built = run_ate(zero, "mid", **args, make_policy=make_random)
    assert built["ate_mps"] == run_ate(random, "mid", **args)["ate_mps"] != run_ate(zero, "mid", **args)["ate_mps"]
    stop = run_stop(zero, "mid", 3, 3, dribble_s=0.3, settle_s=0.2, make_policy=make_random)
    assert stop["max_distance_m"] == run_stop(random, "mid", 3, 3, dribble_s=0.3, settle_s=0.2)["max_distance_m"]
    circle = run_circle(zero, 0.0, 3, 3, laps=0.02, make_policy=make_random)
    assert circle["mean_drift_m"] == run_circle(random, 0.0, 3, 3, laps=0.02)["mean_drift_m"]
    assert made == [3, 3, 3]  # once per protocol, for its env


@pytest.mark.parametrize("source", ["pretrained:go1_dexdribbler", "guided:pretrained:go1_locomotion"])
def test_a_trained_policy_file_is_read_once_for_every_terrain_and_protocol(
    source: str, checkpoint_reads: list[str]
) -> None:
    import dataclasses

    spec = resolve_policy_spec(source)
    args = dict(num_runs=2, seed=5, duration_s=1.0, interval_s=0.5)
    ate = [run_ate(spec, terrain, **args)["ate_mps"] for terrain in ("mid", "low")]
    run_stop(spec, "low", num_runs=2, seed=5, dribble_s=0.5, settle_s=0.5)
    assert len(checkpoint_reads) == 1  # resolved once; the networks of both terrains and the stop test from that read
    unread = dataclasses.replace(spec, state=None)  # a spec made by hand: the file is read when used
    assert [run_ate(unread, terrain, **args)["ate_mps"] for terrain in ("mid", "low")] == ate
    assert len(checkpoint_reads) == 3


@pytest.mark.parametrize("terrain", ["low", "ramp", "gravel"])
def test_scripted_policies_never_crash_an_experiment(terrain: str) -> None:
    for policy in ("zero", "stand", "random"):
        spec = resolve_policy_spec(policy)
        assert np.isfinite(run_ate(spec, terrain, 2, 0, duration_s=0.4, interval_s=0.2)["mean_ate_mps"])
        stop = run_stop(spec, terrain, 2, 0, dribble_s=0.2, settle_s=0.2)
        assert stop["success_rate"] == 0.0  # 0.2 s of dribbling cannot carry the ball half of 0.2 m
    circle = run_circle(resolve_policy_spec("random"), 0.0, 2, 0, laps=0.02)
    assert np.isfinite(circle["mean_drift_m"]) and circle["mean_drift_m"] > 0.0


def test_stop_verdict_passes_a_dribble_and_stop_and_fails_each_fault() -> None:
    t, switch = np.linspace(0.0, 1.0, 11), 6  # the zero command at step 6 of 11
    heading = np.array([[1.0, 0.0]] * 5)
    base = np.zeros((11, 5, 2))
    base[:, :, 0] = 3.0 * t[:, None]  # the robot walks 3 m
    ball = base.copy()
    ball[:, :, 0] += 0.3  # the ball 0.3 m ahead throughout: a good run (0)
    ball[8, 1, 0] = base[8, 1, 0] + 0.6  # 0.6 m away once (1)
    ball[:, 3, 0] = np.minimum(ball[:, 3, 0], 0.3 + 1.0)  # the ball stopped after 1 m ... (3)
    base[:, 3, 0] = np.minimum(base[:, 3, 0], 1.0)  # ... with the robot: travelled 1.0 m < 0.5 x 2.5
    fallen = np.array([False, False, True, False, False])  # (2) fell
    ball[:, 4, 0], base[:, 4, 0] = 0.3 + 1.25 * t / t[switch], 1.25 * t / t[switch]  # (4) exactly half
    ball[switch + 1 :, 4, 0], base[switch + 1 :, 4, 0] = ball[switch, 4, 0], base[switch, 4, 0]
    success, distance, travelled = stop_verdict(ball, base, heading, switch, fallen, commanded_m=2.5)
    assert success.tolist() == [True, False, False, False, True]
    assert travelled.tolist() == pytest.approx([1.8, 1.8, 1.8, 1.0, 1.25])
    assert distance.max(axis=0).tolist() == pytest.approx([0.3, 0.6, 0.3, 0.3, 0.3])


def test_stop_test_fails_the_zero_policy() -> None:
    rolling = run_stop(
        resolve_policy_spec("zero"), "low", 4, 0, dribble_s=2.0, settle_s=1.0, initial_ball_speed_mps=1.0
    )
    assert rolling["success_rate"] == 0.0
    assert min(rolling["max_distance_m"]) > 0.5  # the ball rolled away
    assert rolling["mean_ball_forward_m"] > 0.5  # ... forward, by itself
    assert abs(rolling["mean_robot_forward_m"]) < 0.2  # while the robot stood
    resting = run_stop(resolve_policy_spec("zero"), "high", 4, 0, dribble_s=1.0, settle_s=0.5)
    assert resting["success_rate"] == 0.0  # never dribbled


def test_zero_policy_circle_drifts_by_the_whole_path() -> None:
    result = run_circle(resolve_policy_spec("zero"), 0.2, 2, 0, laps=0.25)
    quarter_chord = 2.5 * np.sqrt(2)  # the commanded path ends a quarter circle away
    assert result["mean_drift_m"] == pytest.approx(quarter_chord, rel=0.1)


def test_bad_input_is_rejected_before_any_work(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cases = [
        (["eval", "ate", "--terrains", "moon"], "unknown terrain(s) ['moon']"),
        (["eval", "ate", "--num-runs", "0"], "--num-runs must be > 0, got 0"),
        (["eval", "stop", "--policy", str(tmp_path / "missing.pt")], "neither a scripted policy"),
    ]
    (tmp_path / "bad.pt").write_bytes(b"junk")
    cases.append((["eval", "all", "--policies", f"zero,{tmp_path / 'bad.pt'}"], "corrupted"))
    for argv, text in cases:
        assert cli([*argv, "--out", str(tmp_path)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and text in err[0], err
    assert not (tmp_path / "results.json").exists()


@pytest.mark.slow
def test_eval_all_writes_one_report(tmp_path: Path) -> None:
    out = tmp_path / "report"
    args = ["eval", "all", "--policies", "zero,stand", "--names", "zero,stand", "--terrains", "high", "mid",
            "--ate-runs", "2", "--stop-runs", "2", "--circle-runs", "1", "--out", str(out)]  # fmt: skip
    assert cli(args) == 0
    for name in ("summary.md", "results.json", "ate.csv", "stop.csv", "ate_boxplot.png", "circle_paths.png"):
        assert (out / name).is_file(), name
    results = json.loads((out / "results.json").read_text())
    assert set(results["ate"]) == {"zero", "stand"}
    summary = (out / "summary.md").read_text()
    assert "| zero |" in summary and "Terrain definitions" in summary and "`high`" in summary
