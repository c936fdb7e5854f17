"""The deployment runtime: the observation it assembles equals the training env's, each safety
rule, the log and its replay, bad input, Ctrl-C."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from tests.figures import assert_figure

from dexdribbler.deploy.log import ReplayCfg, read_log, replay
from dexdribbler.deploy.policy import DeployError, ObservationBuilder, OnnxPolicy, PolicyMeta, RobotState
from dexdribbler.deploy.robots import SimRobot, silhouette_box
from dexdribbler.deploy.runtime import DeployCfg, read_command_file, run
from dexdribbler.deploy.safety import BallLoss, SafetyCfg, SoftStart, TargetLimiter, Watchdog
from dexdribbler.learning.export import policy_metadata
from dexdribbler.perception.observer import MountedCamera, viewing_angle_position
from dexdribbler.sim.randomization import DomainRandCfg
from dexdribbler.sim.robots import get_robot
from dexdribbler.sim.world import WorldCfg
from dexdribbler.tasks.config import DribbleEnvCfg, ObservationCfg
from dexdribbler.tasks.env import DribbleEnv


def _state(env: DribbleEnv) -> RobotState:
    s = env.world.kinematics(dtype=torch.float64)
    return RobotState(float(env.world.sim_time_s[0]), s.joint_pos[0].numpy(), s.joint_vel[0].numpy(),
                      s.base_quat_w[0].numpy(), s.base_ang_vel_b[0].numpy())  # fmt: skip


def test_the_assembled_observation_is_the_training_envs() -> None:
    cfg = DribbleEnvCfg(world=WorldCfg(randomization=DomainRandCfg(enabled=False)),
                        observations=ObservationCfg(noise_level=0.0))  # fmt: skip
    env = DribbleEnv(cfg, 1, seed=3, threads=1)
    props = {k: v for k, v in policy_metadata(env, "dexdribbler").items()}
    builder = ObservationBuilder(PolicyMeta.from_props(props, "test"))
    gen = torch.Generator().manual_seed(0)
    last = np.zeros(12)
    for step in range(40):
        expected = env.history[0, -1].double().numpy()
        got = builder.step_observation(_state(env), last, env.state.ball_observed_b[0].double().numpy(),
                                       env.command_w[0].double().numpy())  # fmt: skip
        np.testing.assert_allclose(got, expected, atol=2e-5, err_msg=f"step {step}")
        builder.advance_clock()
        actions = 0.5 * torch.randn(1, 12, generator=gen)
        env.step(actions)
        last = actions[0].double().numpy()
    env.close()


def test_the_silhouette_box_gives_the_ball_position_back() -> None:
    mount = MountedCamera.from_robot(get_robot("go1"), "front_fisheye")
    ball_b = np.array([0.6, 0.1, -0.21])
    box = silhouette_box(mount, ball_b, 0.09)
    assert box is not None
    position = viewing_angle_position(box, mount.camera, mount.rot_bc, mount.pos_bc, 0.18)
    assert np.linalg.norm(position[:2] - ball_b[:2]) < 0.02
    assert silhouette_box(mount, np.array([-1.0, 0.0, -0.2]), 0.09) is None  # behind the front camera


def test_soft_start_and_target_limits() -> None:
    start, default = np.zeros(3), np.array([1.0, -1.0, 0.5])
    soft = SoftStart(default, duration_s=1.0)
    targets = [soft.target(start, 0.25) for _ in range(5)]
    np.testing.assert_allclose(targets[0], 0.25 * default)
    np.testing.assert_allclose(targets[3], default)
    assert soft.done
    limiter = TargetLimiter(np.full(3, -0.8), np.full(3, 0.8), max_rate_radps=1.0)
    np.testing.assert_allclose(limiter(np.array([2.0, -2.0, 0.1]), 0.1), [0.8, -0.8, 0.1])
    np.testing.assert_allclose(limiter(np.array([-2.0, 0.8, 0.1]), 0.1), [0.7, -0.7, 0.1])  # 0.1 rad per step


LEVEL = np.array([1.0, 0.0, 0.0, 0.0])


@pytest.mark.parametrize(
    ("now", "state_t", "frame_t", "quat", "values", "reason"),
    [
        (1.0, 0.95, 0.9, LEVEL, (np.zeros(3),), None),
        (1.0, 0.8, 0.9, LEVEL, (np.zeros(3),), "robot state"),
        (1.0, 0.95, 0.2, LEVEL, (np.zeros(3),), "camera frame"),
        (1.0, 0.95, 0.9, np.array([math.cos(0.6), math.sin(0.6), 0.0, 0.0]), (np.zeros(3),), "tilt"),
        (1.0, 0.95, 0.9, LEVEL, (np.array([0.0, np.nan]),), "NaN"),
    ],
)
def test_the_watchdog_stops_on_each_fault(now, state_t, frame_t, quat, values, reason) -> None:
    dog = Watchdog(SafetyCfg(state_timeout_s=0.1, camera_timeout_s=0.5, max_tilt_rad=1.0))
    got = dog.check(now, state_t, frame_t, quat, *values)
    if reason is None:
        assert got is None
    else:
        assert got is not None and reason in got
        assert dog.check(now, now, now, LEVEL) == got  # it stays tripped


def test_the_watchdog_waits_for_the_first_camera_frame_only_as_long_as_the_timeout() -> None:
    dog = Watchdog(SafetyCfg(state_timeout_s=0.1, camera_timeout_s=0.5))
    assert dog.check(2.0, 2.0, None, LEVEL) is None  # the first step: no frame yet
    assert dog.check(2.45, 2.45, None, LEVEL) is None
    got = dog.check(2.55, 2.55, None, LEVEL)
    assert got is not None and "camera frame never" in got


def test_a_lost_ball_gets_the_prediction_then_a_stand_command() -> None:
    loss = BallLoss(SafetyCfg(ball_lost_std_m=0.3, ball_lost_stand_s=0.1))
    assert not loss.update(np.eye(2) * 0.01, 0.02)
    command = np.array([1.0, 0.0])
    assert loss.update(np.eye(2) * 0.2, 0.02) and loss.command(command).tolist() == [1.0, 0.0]
    for _ in range(5):
        loss.update(None, 0.02)
    assert loss.command(command).tolist() == [0.0, 0.0]


@pytest.fixture(scope="module")
def onnx_policy(tmp_path_factory) -> Path:
    from dexdribbler.deploy.runtime import resolve_onnx

    return resolve_onnx("pretrained:go1_dexdribbler", tmp_path_factory.mktemp("onnx"))


def test_a_sim_run_soft_starts_logs_every_step_and_replays_exactly(onnx_policy: Path, tmp_path: Path) -> None:
    log = tmp_path / "log.npz"
    cfg = DeployCfg(policy=str(onnx_policy), robot="sim-lockstep", seconds=1.0, script="dribble-and-stop",
                    log=str(log), safety=SafetyCfg(soft_start_s=0.5))  # fmt: skip
    summary = run(cfg)
    header, a = read_log(log)
    assert summary["steps"] == 75 and header["summary"]["policy_steps"] == 50
    assert a["mode"][:25].tolist() == [0] * 25 and a["mode"][25:].tolist() == [1] * 50
    meta = OnnxPolicy(onnx_policy).meta
    # the soft start ends at the default pose; the dribble-and-stop command starts with the policy
    np.testing.assert_allclose(a["targets_sent_rad"][24], meta.default_joint_pos_rad, atol=1e-9)
    assert a["command_w"][24].tolist() == [0.0, 0.0] and a["command_w"][25].tolist() == [1.0, 0.0]
    assert summary["ball_rmse_m"] < 0.05  # the filter on both cameras' boxes
    assert (np.diff(a["targets_sent_rad"], axis=0).__abs__() <= 20.0 * 0.02 + 1e-9).all()  # rate limit
    result = replay(ReplayCfg(log=str(log), policy=str(onnx_policy), out=str(tmp_path / "replay.png")))
    assert result["max_action_difference"] < 1e-6
    assert_figure(tmp_path / "replay.png")
    # the log is never overwritten silently
    before = log.read_bytes()
    with pytest.raises(DeployError, match="exists"):
        run(cfg)
    assert log.read_bytes() == before


def test_the_sim_robot_draws_its_world_like_the_evaluation_env_when_asked() -> None:
    """``--randomize``: one draw of the training DR table per seed (the terrain's drag range), the
    same draw for the same seed; otherwise the nominal world (the terrain's nominal drag)."""

    def draw(seed: int, terrain: str, randomize: bool) -> tuple[float, float]:
        robot = SimRobot(seed=seed, terrain=terrain, randomize=randomize)
        p = robot.world.randomizer.params
        out = float(p.ball_drag[0, 0]), float(p.foot_friction[0, 0])
        robot.close()
        return out

    drags = [draw(seed, "low", True) for seed in range(4)]
    assert all(-0.1 <= d < 0.1 for d, _ in drags) and len(set(drags)) == 4
    assert draw(2, "low", True) == drags[2]
    assert draw(0, "low", False)[0] == 0.0 and draw(0, "flat", False)[0] == pytest.approx(0.2)
    assert draw(0, "low", False)[1] == draw(1, "low", False)[1]  # nominal friction whatever the seed


def test_bad_input_is_refused_before_the_robot_moves(onnx_policy: Path, tmp_path: Path) -> None:
    bad = tmp_path / "bad.csv"
    bad.write_text("t_s,vx,vy\n0,1,0\n1,fast,0\n")
    with pytest.raises(DeployError, match="line 3"):
        read_command_file(str(bad))
    bad.write_text("0,1,0\n0,0,0\n")
    with pytest.raises(DeployError, match="increasing"):
        read_command_file(str(bad))
    with pytest.raises(DeployError, match="not an ONNX graph"):
        OnnxPolicy(bad)
    with pytest.raises(ValueError, match="--robot must be one of"):
        DeployCfg(robot="go2")
    with pytest.raises(ValueError, match=r"--terrain must be one of .* got 'ice'"):
        DeployCfg(terrain="ice")
    with pytest.raises(ValueError, match="--terrain and --randomize set the simulated world"):
        DeployCfg(robot="go1", detector="d.pt", randomize=True)
    from dexdribbler.deploy.runtime import Runtime

    robot = SimRobot()
    robot.joint_names = tuple(reversed(robot.joint_names))
    with pytest.raises(DeployError, match="robot joints"):
        Runtime(OnnxPolicy(onnx_policy), robot, SafetyCfg())
    robot.close()


def test_ctrl_c_ends_in_a_damping_stop_and_a_written_log(onnx_policy: Path, tmp_path: Path) -> None:
    log = tmp_path / "log.npz"
    cmd = [sys.executable, "-m", "dexdribbler", "deploy", "--policy", str(onnx_policy), "--seconds", "20",
           "--robot", "sim-lockstep", "--realtime", "--log", str(log)]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env={**os.environ})
    seen = []  # the runtime says when the robot is ready (a cold start of a fresh environment is slow)
    while not (seen and seen[-1].startswith(b"deploy: robot sim-lockstep connected")):
        seen.append(proc.stdout.readline())
        assert seen[-1], b"".join(seen)  # the process ended before the robot was ready
    time.sleep(3.0)  # the soft start and some policy steps
    proc.send_signal(signal.SIGINT)
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 130, out.decode()[-2000:]  # (the sim process robot ignores SIGINT: test_sim_process)
    header, a = read_log(log)
    assert header["summary"]["stop_reason"] == "Ctrl-C" and a["mode"][-1] == 2
    assert (a["targets_sent_rad"][-1] == a["joint_pos_rad"][-1]).all()  # damping: hold where it is, kp 0


def test_the_runtime_runs_the_detector_as_an_onnx_graph_and_refuses_a_bad_file(tmp_path: Path) -> None:
    from dexdribbler.deploy.runtime import load_detector
    from dexdribbler.perception.detector import FORMAT, BallNet

    path = tmp_path / "detector.pt"
    torch.manual_seed(0)
    net = BallNet(width=8)
    torch.save({"format": FORMAT, "state_dict": net.state_dict(), "width": 8, "image_size": [96, 64]}, path)
    detector = load_detector(str(path))
    assert detector.engine == "onnxruntime" and detector._session is not None  # built before the first frame
    images = np.random.default_rng(0).integers(0, 255, size=(2, 64, 96, 3), dtype=np.uint8)
    with torch.inference_mode():
        expected = detector.net(torch.from_numpy(images).permute(0, 3, 1, 2).float() / 255.0)
    assert detector.head(images).shape == expected.shape
    (tmp_path / "junk.pt").write_text("not a checkpoint")
    with pytest.raises(DeployError, match=r"--detector .*junk\.pt.*not a dexdribbler detector checkpoint"):
        load_detector(str(tmp_path / "junk.pt"))
