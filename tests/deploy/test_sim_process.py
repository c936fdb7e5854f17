"""The simulated robot as its own process: the datagrams and image slots it speaks, a run of the
runtime against it, the camera images through the detector, and the keyboard and joystick
command sources."""

from __future__ import annotations

import os
import struct
from pathlib import Path

import numpy as np
import pytest
import torch

from dexdribbler.deploy import wire
from dexdribbler.deploy.commands import JoystickCommand, KeyboardCommand
from dexdribbler.deploy.log import read_log
from dexdribbler.deploy.policy import DeployError
from dexdribbler.deploy.runtime import DeployCfg, run
from dexdribbler.deploy.safety import SafetyCfg
from dexdribbler.deploy.sim_client import SimProcessRobot
from dexdribbler.deploy.sim_server import SimServerCfg, image_shape


def test_datagrams_round_trip_and_strays_are_refused() -> None:
    rng = np.random.default_rng(0)
    p = wire.StatePacket(7, 1.25, rng.normal(size=12), rng.normal(size=12), np.array([1.0, 0, 0, 0]),
                         rng.normal(size=3), np.array([0.4, -0.1, np.nan]), np.arange(6.0))  # fmt: skip
    kind, q = wire.unpack(wire.pack_state(p))
    assert kind == "state" and q.seq == 7 and q.time_s == 1.25
    np.testing.assert_allclose(q.joint_pos_rad, p.joint_pos_rad, rtol=1e-6)  # float32 on the wire
    np.testing.assert_allclose(q.joint_vel_radps, p.joint_vel_radps, rtol=1e-6)
    np.testing.assert_allclose(q.gyro_radps, p.gyro_radps, rtol=1e-6)
    assert q.ball_truth_b[:2].tolist() == pytest.approx([0.4, -0.1]) and np.isnan(q.ball_truth_b[2])
    assert q.truth_w.tolist() == list(range(6))
    kind, (seq, targets, kp, kd) = wire.unpack(wire.pack_command(3, np.arange(12.0), 20.0, np.full(12, 0.5)))
    assert kind == "command" and seq == 3 and targets.tolist() == list(range(12))
    assert kp.tolist() == [20.0] * 12 and kd.tolist() == [0.5] * 12
    assert wire.unpack(wire.pack_box(1, 0.5, None)) == ("box", (1, 0.5, None, 0.0))
    kind, (cam, t, box, conf) = wire.unpack(wire.pack_box(0, 0.25, np.array([1.0, 2.0, 3.0, 4.0]), 0.75))
    assert (cam, t, box.tolist(), conf) == (0, 0.25, [1.0, 2.0, 3.0, 4.0], 0.75)
    assert wire.unpack(wire.QUIT) == ("quit", None)
    for stray in (b"hello", wire.pack_state(p)[:-4], b"DXC1" + bytes(10)):
        with pytest.raises(ValueError, match="not a dexdribbler datagram"):
            wire.unpack(stray)


def test_an_image_slot_hands_over_whole_frames_only() -> None:
    name = f"dxd_test_{os.getpid()}"
    reader = wire.ImageSlot(name, (4, 5, 3), create=True)
    writer = wire.ImageSlot(name, (4, 5, 3), create=False)
    # the robot side forgets the block in this process's resource tracker; here both sides are one process
    from multiprocessing import resource_tracker

    resource_tracker.register(reader.shm._name, "shared_memory")
    try:
        assert reader.read_new() is None  # nothing written yet
        image = np.arange(60, dtype=np.uint8).reshape(4, 5, 3)
        writer.write(image, 0.5)
        t, got = reader.read_new()
        assert t == 0.5 and (got == image).all()
        assert reader.read_new() is None  # the same frame is not handed over twice
        counter = wire.ImageSlot.HEADER.unpack_from(writer.shm.buf, 0)[0]
        wire.ImageSlot.HEADER.pack_into(writer.shm.buf, 0, counter + 1, 0.7)  # a writer mid-frame
        assert reader.read_new() is None
        writer.write(image + 1, 0.9)
        t, got = reader.read_new()
        assert t == 0.9 and (got == image + 1).all()
    finally:
        writer.close()
        reader.close()


@pytest.fixture(scope="module")
def onnx_policy(tmp_path_factory) -> Path:
    from dexdribbler.deploy.runtime import resolve_onnx

    return resolve_onnx("pretrained:go1_dexdribbler", tmp_path_factory.mktemp("onnx"))


def test_the_runtime_drives_the_sim_process_in_real_time_as_it_drives_the_lockstep_sim(
    onnx_policy: Path, tmp_path: Path
) -> None:
    logs = {}
    for robot in ("sim", "sim-lockstep"):
        logs[robot] = tmp_path / f"{robot}.npz"
        cfg = DeployCfg(policy=str(onnx_policy), robot=robot, seconds=0.5, log=str(logs[robot]),
                        safety=SafetyCfg(soft_start_s=0.5))  # fmt: skip
        summary = run(cfg)
        assert summary["steps"] == 50 and summary["stop_reason"] == ""
    assert 0.7 < summary_of(logs["sim"])["robot_achieved_rtf"] < 1.1  # it ran against the wall clock
    assert summary_of(logs["sim"])["ball_rmse_m"] < 0.05  # boxes over the wire, fused
    _, process = read_log(logs["sim"])
    _, lockstep = read_log(logs["sim-lockstep"])
    # the soft start is the same command sequence: every command applied in its own period gives the
    # same motion, up to the first period that a late command (a busy host) left to its predecessor
    in_time = int(summary_of(logs["sim"])["robot_first_irregular_step"])
    assert in_time >= 10, in_time
    rows = min(25, in_time)
    np.testing.assert_allclose(process["joint_pos_rad"][:rows], lockstep["joint_pos_rad"][:rows], atol=1e-4)
    assert np.diff(process["time_s"]).max() < 0.03  # one state per control period, none lost


def summary_of(log: Path) -> dict:
    return read_log(log)[0]["summary"]


def test_a_dead_robot_process_is_one_clear_error(tmp_path: Path) -> None:
    robot = SimProcessRobot(SimServerCfg(client_port=0))
    try:
        robot.read_state()
        robot.process.kill()
        robot.process.wait()
        with pytest.raises(DeployError, match="process ended"):
            robot.read_state()
    finally:
        robot.close()
    with pytest.raises(DeployError, match="needs a ball detector"):
        SimProcessRobot(SimServerCfg(client_port=0, cameras="images"))


def test_rendered_frames_reach_the_detector_inside_the_loop(onnx_policy: Path, tmp_path: Path) -> None:
    from dexdribbler.perception.detector import FORMAT, BallNet

    height, width, _ = image_shape(0.25)
    detector = tmp_path / "detector.pt"
    torch.manual_seed(0)
    net = BallNet(width=8)
    torch.save({"format": FORMAT, "state_dict": net.state_dict(), "width": 8, "image_size": [width, height]}, detector)
    log = tmp_path / "images.npz"
    # software rendering here takes about half a second a frame: a slow camera and a patient watchdog
    cfg = DeployCfg(policy=str(onnx_policy), robot="sim", seconds=0.2, cameras="images", detector=str(detector),
                    camera_rate_hz=4.0, log=str(log),
                    safety=SafetyCfg(soft_start_s=0.3, state_timeout_s=10.0, camera_timeout_s=None))  # fmt: skip
    summary = run(cfg)
    assert summary["steps"] == 25
    a = read_log(log)[1]
    # the detector's time is the frames' (several ms a call), in the few steps whose frames arrived
    assert a["frames_ms"].max() > 1.0 and np.median(a["frames_ms"]) < 0.5
    assert summary["period_ms_p99"] == pytest.approx(np.percentile(a["compute_ms"] + a["frames_ms"], 99))
    with pytest.raises(ValueError, match="needs --robot sim and --detector"):
        DeployCfg(cameras="images")


def test_keyboard_arrows_step_the_command_and_space_stops_it() -> None:
    r, w = os.pipe()
    keys = KeyboardCommand(fd=r, step_mps=0.25, max_mps=0.5)
    try:
        assert keys(0.0).tolist() == [0.0, 0.0]
        os.write(w, b"\x1b[A\x1b[A\x1b[A\x1b[D")  # up x3 (capped at 0.5), left
        assert keys(0.1).tolist() == [0.5, 0.25]
        os.write(w, b"\x1b[B\x1b")  # down, and the first byte of a key still on its way
        assert keys(0.2).tolist() == [0.25, 0.25]
        os.write(w, b"[Cq ")  # ...right; an unknown key; space
        assert keys(0.3).tolist() == [0.0, 0.0]
    finally:
        keys.close()
        os.close(r)
        os.close(w)


def test_the_joystick_left_stick_sets_the_command(tmp_path: Path) -> None:
    fifo = tmp_path / "js0"
    os.mkfifo(fifo)
    w = os.open(fifo, os.O_RDWR | os.O_NONBLOCK)
    stick = JoystickCommand(str(fifo), max_mps=1.0)
    try:
        event = struct.Struct("<IhBB")
        os.write(w, event.pack(10, -32767, 0x02, 1) + event.pack(11, 16384, 0x02, 0) + event.pack(12, 1, 0x01, 0))
        np.testing.assert_allclose(stick(0.0), [1.0, -0.5], atol=1e-4)  # forward and right; a button ignored
        os.write(w, event.pack(13, 1000, 0x02, 1)[:5])  # half an event: nothing yet
        np.testing.assert_allclose(stick(0.1), [1.0, -0.5], atol=1e-4)
        os.write(w, event.pack(13, 1000, 0x02, 1)[5:])  # the rest: inside the dead zone
        np.testing.assert_allclose(stick(0.2), [0.0, -0.5], atol=1e-4)
    finally:
        stick.close()
        os.close(w)
    with pytest.raises(DeployError, match="cannot open"):
        JoystickCommand(str(tmp_path / "no_such_js"))


def test_ctrl_c_in_the_terminal_stops_the_runtime_cleanly_and_the_robot_process_with_it(
    onnx_policy: Path, tmp_path: Path
) -> None:
    import signal
    import subprocess
    import sys
    import time

    log = tmp_path / "log.npz"
    cmd = [sys.executable, "-m", "dexdribbler", "deploy", "--policy", str(onnx_policy), "--robot", "sim",
           "--seconds", "30", "--log", str(log)]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True)
    seen = []  # the runtime says when the robot process answered (its startup time varies with the load)
    while not (seen and seen[-1].startswith(b"deploy: robot sim connected")):
        seen.append(proc.stdout.readline())
        assert seen[-1], b"".join(seen)  # the process ended before connecting
    time.sleep(3.0)  # the soft start and some policy steps
    os.killpg(proc.pid, signal.SIGINT)  # as a terminal does: the whole process group, the robot process too
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 130, out.decode()[-2000:]
    header, a = read_log(log)
    assert header["summary"]["stop_reason"] == "Ctrl-C" and a["mode"][-1] == 2
    # the robot process outlived the signal and quit on the runtime's word, with its summary
    assert header["summary"]["robot_steps"] >= len(a["mode"])


def test_the_deploy_benchmark_reports_loop_and_detector_times(capsys) -> None:
    from dexdribbler.bench.deploy import BenchDeployCfg, main

    out = main(BenchDeployCfg(steps=20, repeats=1, frames=3))
    assert 0 < out["loop_ms_p50"] <= out["loop_ms_p99"] and 0 < out["detector_ms_p50"] <= out["detector_ms_p99"]
    assert out["period_with_two_frames_ms"] == pytest.approx(out["loop_ms_p99"] + out["detector_two_ms_p99"])
    assert out["detector_two_ms_p50"] > out["detector_ms_p50"]  # two frames cost more than one
    assert "| detector per frame (232 x 200 px, onnxruntime" in capsys.readouterr().out  # the runtime's engine


def test_the_dribble_and_stop_verdict_of_a_log_is_eval_stops() -> None:
    from dexdribbler.deploy.runtime import dribble_and_stop_verdict

    dt, soft, steps = 0.02, 10, 500  # 10 s of policy: 5 s dribbling at 1 m/s, then the stop
    t = np.arange(steps) * dt
    base_x = np.minimum(t, 5.0)  # the robot walks 5 m, then stands
    truth = np.zeros((soft + steps, 6))
    truth[soft:, 0], truth[soft:, 3] = base_x, base_x + 0.3  # the ball 0.3 m ahead all the way
    log = {"mode": np.array([0] * soft + [1] * steps), "truth_w": truth,
           "quat_wxyz": np.tile([1.0, 0.0, 0.0, 0.0], (soft + steps, 1))}  # fmt: skip
    good = dribble_and_stop_verdict(log, dt)
    assert good["stop_success"] == 1.0 and good["ball_forward_m"] == pytest.approx(5.0, abs=0.03)
    far = {**log, "truth_w": truth.copy()}
    far["truth_w"][soft + 300 :, 3] += 0.4  # the ball 0.7 m away after 6 s
    assert dribble_and_stop_verdict(far, dt)["stop_success"] == 0.0
    fault = {**log, "mode": log["mode"].copy()}
    fault["mode"][-5:] = 2  # a damping stop counts as a fall
    assert dribble_and_stop_verdict(fault, dt)["stop_success"] == 0.0
    standing = {**log, "truth_w": np.tile([0.0, 0.0, 0.0, 0.3, 0.0, 0.0], (soft + steps, 1))}
    assert dribble_and_stop_verdict(standing, dt) == {"stop_success": 0.0, "ball_forward_m": 0.0,
                                                      "max_ball_distance_m": pytest.approx(0.3)}  # fmt: skip
    assert dribble_and_stop_verdict({**log, "truth_w": np.full_like(truth, np.nan)}, dt) == {}  # a real robot
    # a fall (damping stop) 2 s into the dribble ends the run 1 s later: judged where it ended
    ended = {k: v[: soft + 150].copy() for k, v in log.items()}
    ended["mode"][soft + 100 :] = 2
    verdict = dribble_and_stop_verdict(ended, dt)
    assert verdict["stop_success"] == 0.0 and verdict["ball_forward_m"] == pytest.approx(149 * dt, abs=1e-9)
    short = {k: v[: soft + 150] for k, v in log.items()}  # too short for the script, no fault: no verdict
    assert dribble_and_stop_verdict(short, dt) == {}


def test_the_sim_process_tells_held_and_superseded_commands_from_regular_ones() -> None:
    from dexdribbler.deploy.sim_server import CommandRegularity

    r = CommandRegularity()
    for step, arrived in enumerate([0, 1, 2, -1, 3, 5, 6, -1, -1]):  # late at 3, 4 replaced at 5, stopped
        r.period(step, arrived)
    assert (r.held, r.superseded, r.first) == (1, 1, 3)
    regular = CommandRegularity()
    for step in range(5):
        regular.period(step, step)
    regular.period(5, -1)  # the runtime stopped: not counted
    assert (regular.held, regular.superseded, regular.first) == (0, 0, -1)
