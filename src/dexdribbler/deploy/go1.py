"""``--robot go1``: the real Unitree Go1 through its low-level legged SDK, cameras through OpenCV.

Install the extra (``pip install dexdribbler[go1]``: Unitree's ``unitree_legged_sdk`` 3.8 wheel,
``robot_interface``) and connect to the robot's network (the low-level controller at
192.168.123.10:8007). The Go1 must be in low-level mode (hung up, then L2+A, L2+B, L1+L2+Start
on the remote, as Unitree's examples describe) before the runtime starts.

- State: ``LowState`` (``motorState[i].q/.dq`` in Unitree's motor order, ``imu.quaternion``
  w, x, y, z and ``imu.gyroscope`` in the body frame); its time stamp is this computer's
  monotonic clock when it was read (the Go1's ``tick`` is its own millisecond counter).
- Command: ``LowCmd`` with ``levelFlag`` LOWLEVEL (0xff), each motor in servo mode (0x0A):
  ``q`` the target, ``dq`` 0, ``Kp``/``Kd`` the policy's gains, ``tau`` 0. Unitree's motor
  order FR, FL, RR, RL x hip, thigh, calf (motors 0-11) is mapped to the policy's joint order
  by name; a policy with other joints is refused.
- Cameras: two OpenCV devices (front, down), each read by its own thread; every new frame is
  resized to the detector's input; the new frames of a period go through it in one batch.

Nothing here runs in the tests against a robot: they check the mapping on the SDK's own
``LowState``/``LowCmd`` objects and send one command to a stand-in on 127.0.0.1.
"""

from __future__ import annotations

import threading
import time

import numpy as np

from dexdribbler.deploy.policy import DeployError, RobotState
from dexdribbler.deploy.robots import CameraFrame, detect_frames
from dexdribbler.perception.detector import BallDetector

UNITREE_ORDER = tuple(f"{leg}_{part}_joint" for leg in ("FR", "FL", "RR", "RL") for part in ("hip", "thigh", "calf"))
"""Unitree's motor indices 0-11 by joint name."""
LOWLEVEL = 0xFF
SERVO_MODE = 0x0A
GO1_ADDRESS = ("192.168.123.10", 8007)
LOCAL_PORT = 8080


def sdk_module():
    try:
        from unitree_legged_sdk import robot_interface
    except ImportError:
        raise DeployError("--robot go1 needs Unitree's legged SDK: pip install 'dexdribbler[go1]'") from None
    return robot_interface


def motor_indices(joint_names: tuple[str, ...]) -> np.ndarray:
    """Unitree motor index of each of the policy's joints."""
    unknown = [n for n in joint_names if n not in UNITREE_ORDER]
    if unknown or len(set(joint_names)) != len(UNITREE_ORDER) or len(joint_names) != len(UNITREE_ORDER):
        raise DeployError(f"the policy's joints {list(joint_names)} are not the Go1's 12 {list(UNITREE_ORDER)}")
    return np.array([UNITREE_ORDER.index(n) for n in joint_names])


def state_from_low(low: object, motors: np.ndarray, time_s: float) -> RobotState:
    """A ``LowState`` (or anything with its fields) -> :class:`RobotState` in the policy's order."""
    ms = low.motorState  # type: ignore[attr-defined]
    imu = low.imu  # type: ignore[attr-defined]
    return RobotState(
        time_s=time_s,
        joint_pos_rad=np.array([ms[i].q for i in motors], dtype=np.float64),
        joint_vel_radps=np.array([ms[i].dq for i in motors], dtype=np.float64),
        quat_wxyz=np.array(imu.quaternion, dtype=np.float64),
        gyro_radps=np.array(imu.gyroscope, dtype=np.float64),
    )


def fill_low_cmd(cmd: object, motors: np.ndarray, targets_rad: np.ndarray, kp: np.ndarray, kd: np.ndarray) -> None:
    """Write targets and gains (the policy's joint order) into a ``LowCmd``'s motors."""
    kp, kd = np.broadcast_to(kp, targets_rad.shape), np.broadcast_to(kd, targets_rad.shape)
    cmd.levelFlag = LOWLEVEL  # type: ignore[attr-defined]
    for j, i in enumerate(motors):
        m = cmd.motorCmd[int(i)]  # type: ignore[attr-defined]
        m.mode, m.q, m.dq, m.tau = SERVO_MODE, float(targets_rad[j]), 0.0, 0.0
        m.Kp, m.Kd = float(kp[j]), float(kd[j])


class _Camera(threading.Thread):
    """Reads one OpenCV device continuously and keeps the latest frame and its time."""

    def __init__(self, device: int | str) -> None:
        import cv2

        super().__init__(daemon=True)
        self.capture = cv2.VideoCapture(device)
        if not self.capture.isOpened():
            raise DeployError(f"--go1-cameras: camera {device!r} does not open")
        self.latest: tuple[float, np.ndarray] | None = None
        self.taken: float | None = None
        self.running = True
        self.start()

    def run(self) -> None:
        import cv2

        while self.running:
            ok, frame = self.capture.read()
            if ok:
                self.latest = (time.monotonic(), cv2.cvtColor(frame, cv2.COLOR_BGR2RGB))

    def new_frame(self) -> tuple[float, np.ndarray] | None:
        latest = self.latest
        if latest is None or latest[0] == self.taken:
            return None
        self.taken = latest[0]
        return latest

    def close(self) -> None:
        self.running = False
        self.join(timeout=1.0)
        self.capture.release()


class Go1Robot:
    """The real Go1 (module docstring).

    Args:
        joint_names: the policy's joint order.
        detector: the ball detector run on each camera frame.
        cameras: the front and down cameras' OpenCV devices.
        address: the Go1's low-level controller (IP, port).
        control_rate_hz: the policy's rate (the Go1 takes commands at any rate up to 1 kHz).
    """

    def __init__(
        self, joint_names: tuple[str, ...], detector: BallDetector, cameras: tuple[int | str, int | str],
        address: tuple[str, int] = GO1_ADDRESS, control_rate_hz: float = 50.0, local_port: int = LOCAL_PORT,
    ) -> None:  # fmt: skip
        sdk = sdk_module()
        self.joint_names, self.control_rate_hz = joint_names, control_rate_hz
        self.motors = motor_indices(joint_names)
        self.detector = detector
        self.udp = sdk.UDP(LOWLEVEL, local_port, address[0], address[1])
        self.cmd, self.low = sdk.LowCmd(), sdk.LowState()
        self.udp.InitCmdData(self.cmd)
        self.cameras = [_Camera(d) for d in cameras]
        self.read_at = time.monotonic()

    @property
    def time_s(self) -> float:
        return time.monotonic()

    def read_state(self) -> RobotState:
        self.udp.Recv()
        self.udp.GetRecv(self.low)
        self.read_at = time.monotonic()
        return state_from_low(self.low, self.motors, self.read_at)

    def send(self, targets_rad: np.ndarray, kp: np.ndarray, kd: np.ndarray) -> None:
        fill_low_cmd(self.cmd, self.motors, targets_rad, kp, kd)
        self.udp.SetSend(self.cmd)
        self.udp.Send()

    def frames(self) -> list[CameraFrame]:
        import cv2

        size = (self.detector.width, self.detector.height)
        new, scale = [], 1.0
        for k, camera in enumerate(self.cameras):
            frame = camera.new_frame()
            if frame is not None:
                scale = self.detector.width / frame[1].shape[1]  # both cameras are the same model
                new.append((k, frame[0], cv2.resize(frame[1], size, interpolation=cv2.INTER_AREA)))
        return detect_frames(self.detector, new, scale)

    def ball_truth_b(self) -> None:
        return None

    def truth_w(self) -> None:
        return None

    def close(self) -> dict[str, float]:
        for camera in self.cameras:
            camera.close()
        return {}
