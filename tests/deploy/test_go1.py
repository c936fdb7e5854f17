"""The Go1 adapter without a robot: joint order, state and command mapping (on stand-ins of the
SDK's structures, and on the SDK's own where it is installed), and one command sent through the
SDK to a stand-in on 127.0.0.1."""

from __future__ import annotations

import socket
import struct
from types import SimpleNamespace

import numpy as np
import pytest

from dexdribbler.deploy.go1 import LOWLEVEL, SERVO_MODE, UNITREE_ORDER, fill_low_cmd, motor_indices, state_from_low
from dexdribbler.deploy.policy import DeployError
from dexdribbler.deploy.runtime import DeployCfg
from dexdribbler.sim.robots import get_robot


def test_the_policy_joints_map_to_unitree_motors_by_name() -> None:
    assert motor_indices(get_robot("go1").joint_names).tolist() == list(range(12))  # the same order
    shuffled = tuple(UNITREE_ORDER[i] for i in (3, 4, 5, 0, 1, 2, 9, 10, 11, 6, 7, 8))  # FL, FR, RL, RR
    assert motor_indices(shuffled).tolist() == [3, 4, 5, 0, 1, 2, 9, 10, 11, 6, 7, 8]
    with pytest.raises(DeployError, match="not the Go1's 12"):
        motor_indices(("FR_hip_joint",) * 12)
    with pytest.raises(ValueError, match="needs --detector"):
        DeployCfg(robot="go1")


def _fake_low_state() -> SimpleNamespace:
    motors = [SimpleNamespace(q=0.1 * i, dq=-0.01 * i) for i in range(20)]
    imu = SimpleNamespace(quaternion=[0.9, 0.1, 0.2, 0.3], gyroscope=[0.5, -0.5, 0.25])
    return SimpleNamespace(motorState=motors, imu=imu)


def test_state_and_command_follow_the_joint_order() -> None:
    shuffled = tuple(UNITREE_ORDER[i] for i in (3, 4, 5, 0, 1, 2, 9, 10, 11, 6, 7, 8))
    motors = motor_indices(shuffled)
    state = state_from_low(_fake_low_state(), motors, 2.5)
    np.testing.assert_allclose(state.joint_pos_rad, 0.1 * motors)
    np.testing.assert_allclose(state.joint_vel_radps, -0.01 * motors)
    assert state.quat_wxyz.tolist() == [0.9, 0.1, 0.2, 0.3] and state.gyro_radps.tolist() == [0.5, -0.5, 0.25]
    assert state.time_s == 2.5
    cmd = SimpleNamespace(levelFlag=0, motorCmd=[SimpleNamespace() for _ in range(20)])
    fill_low_cmd(cmd, motors, np.arange(12.0), 20.0, np.full(12, 0.5))
    assert cmd.levelFlag == LOWLEVEL
    assert [cmd.motorCmd[i].q for i in motors] == list(range(12))  # joint j's target on its motor
    assert cmd.motorCmd[3].q == 0.0 and cmd.motorCmd[0].q == 3.0
    assert all(cmd.motorCmd[i].mode == SERVO_MODE and cmd.motorCmd[i].Kp == 20.0 and cmd.motorCmd[i].Kd == 0.5
               and cmd.motorCmd[i].tau == 0.0 and cmd.motorCmd[i].dq == 0.0 for i in range(12))  # fmt: skip


def test_a_command_through_the_sdk_reaches_a_stand_in_on_loopback() -> None:
    sdk = pytest.importorskip("unitree_legged_sdk.robot_interface", reason="the go1 extra is not installed")
    stand_in = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    stand_in.bind(("127.0.0.1", 0))
    stand_in.settimeout(5.0)
    udp = sdk.UDP(LOWLEVEL, 0, "127.0.0.1", stand_in.getsockname()[1])
    cmd = sdk.LowCmd()
    udp.InitCmdData(cmd)
    motors = motor_indices(get_robot("go1").joint_names)
    targets = np.linspace(-0.5, 0.5, 12)
    fill_low_cmd(cmd, motors, targets, 20.0, 0.5)
    udp.SetSend(cmd)
    udp.Send()
    data = stand_in.recv(4096)
    stand_in.close()
    # the SDK's wire format (measured on this wheel): 614 bytes, head 0xFE 0xEF, levelFlag, then
    # from byte 22 one 27-byte record per motor: mode u8, q f32, dq f32, tau i16 x256, Kp u16 x32, Kd u16 x16
    assert len(data) == 614 and data[:3] == bytes([0xFE, 0xEF, LOWLEVEL])
    for i in range(12):
        mode, q, dq, tau, kp, kd = struct.unpack_from("<BffhHH", data, 22 + 27 * i)
        assert (mode, dq, tau) == (SERVO_MODE, 0.0, 0) and q == pytest.approx(targets[i], abs=1e-6)
        assert (kp / 32, kd / 16) == (20.0, 0.5)
    state = sdk.LowState()
    for i in range(12):
        state.motorState[i].q = 0.05 * i
    np.testing.assert_allclose(state_from_low(state, motors, 0.0).joint_pos_rad, 0.05 * np.arange(12), atol=1e-6)


def _crc32_core(words: tuple[int, ...]) -> int:
    """Unitree's CRC (CRC-32, polynomial 0x04C11DB7, MSB first, over 32-bit words, no final xor)."""
    crc = 0xFFFFFFFF
    for data in words:
        for bit in range(31, -1, -1):
            crc = ((crc << 1) & 0xFFFFFFFF) ^ 0x04C11DB7 if crc & 0x80000000 else (crc << 1) & 0xFFFFFFFF
            if data >> bit & 1:
                crc ^= 0x04C11DB7
    return crc


def _low_state_datagram(q: np.ndarray, dq: np.ndarray, quat: np.ndarray, gyro: np.ndarray, size: int = 800) -> bytes:
    """A LowState datagram as the SDK reads it (offsets measured on its 3.8 wheel): head, IMU
    quaternion at 22 and gyroscope at 38, motor i's mode/q/dq at 75 + 32 i, the CRC last."""
    body = bytearray(size)
    body[:3] = bytes([0xFE, 0xEF, LOWLEVEL])
    struct.pack_into("<4f3f", body, 22, *quat, *gyro)
    for i in range(12):
        struct.pack_into("<Bff", body, 75 + 32 * i, SERVO_MODE, q[i], dq[i])
    words = struct.unpack(f"<{size // 4 - 1}I", bytes(body[: (size // 4 - 1) * 4]))
    struct.pack_into("<I", body, size - 4, _crc32_core(words))
    return bytes(body)


def test_the_go1_robot_talks_to_a_stand_in_on_loopback_both_ways(tmp_path) -> None:
    pytest.importorskip("unitree_legged_sdk.robot_interface", reason="the go1 extra is not installed")
    import time

    from dexdribbler.deploy.go1 import Go1Robot
    from dexdribbler.perception.detector import BallDetector, BallNet

    stand_in = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    stand_in.bind(("127.0.0.1", 0))
    stand_in.settimeout(5.0)
    free = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    free.bind(("127.0.0.1", 0))
    local_port = free.getsockname()[1]
    free.close()
    names = get_robot("go1").joint_names
    robot = Go1Robot(names, BallDetector(BallNet(width=8), (232, 200)), cameras=(),
                     address=("127.0.0.1", stand_in.getsockname()[1]), local_port=local_port)  # fmt: skip
    targets = np.linspace(-0.3, 0.3, 12)
    robot.send(targets, np.full(12, 20.0), np.full(12, 0.5))
    command, sdk_address = stand_in.recvfrom(4096)
    sent = [struct.unpack_from("<Bf", command, 22 + 27 * i)[1] for i in range(12)]
    np.testing.assert_allclose(sent, targets, atol=1e-6)  # the robot side gets the targets in motor order
    q, dq = np.linspace(0.1, 1.2, 12), np.linspace(-1.0, 1.0, 12)
    quat, gyro = np.array([0.9, 0.1, -0.2, 0.3]), np.array([0.25, -0.5, 0.75])
    stand_in.sendto(_low_state_datagram(q, dq, quat, gyro), sdk_address)
    time.sleep(0.05)
    state = robot.read_state()
    robot.close()
    stand_in.close()
    np.testing.assert_allclose(state.joint_pos_rad, q, atol=1e-6)
    np.testing.assert_allclose(state.joint_vel_radps, dq, atol=1e-6)
    np.testing.assert_allclose(state.quat_wxyz, quat, atol=1e-6)
    np.testing.assert_allclose(state.gyro_radps, gyro, atol=1e-6)
    assert robot.frames() == [] and robot.truth_w() is None  # no cameras here; a real robot knows no truth
