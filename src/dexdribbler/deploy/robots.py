"""Robots behind the runtime's one interface: state in, joint targets with PD gains out,
camera frames as they arrive.

``SimRobot`` is the simulated Go1 and ball (one MuJoCo world: the nominal robot and ball, or
one draw of the training DR table, ``randomize``), stepped
in lock-step with the runtime: each ``send`` advances it by one control period
(``--robot sim-lockstep``: exact, repeatable, as fast as it computes). The same world run as its
own real-time process behind UDP and shared memory is ``--robot sim`` (``deploy/sim_server.py``,
``deploy/sim_client.py``). Its cameras
give the ball's exact box in each fisheye image at the camera's frame rate (the projection of
the ball's silhouette through the lens model, ``perception/camera.py``), without rendering;
a robot whose frames are images runs them through a detector before they reach the runtime.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
import torch

from dexdribbler.deploy.policy import RobotState
from dexdribbler.perception.dataset import CAMERAS
from dexdribbler.perception.detector import BallDetector
from dexdribbler.perception.observer import Detection, MountedCamera
from dexdribbler.sim.randomization import DomainRandCfg
from dexdribbler.sim.state import Kinematics
from dexdribbler.sim.world import World, WorldCfg


@dataclass
class CameraFrame:
    """One camera frame's ball: ``camera`` 0 (front) or 1 (down), its time stamp and the box
    (None: no ball in the image)."""

    camera: int
    time_s: float
    detection: Detection | None


def detect_frames(detector: BallDetector, new: list[tuple[int, float, np.ndarray]], scale: float) -> list[CameraFrame]:
    """Camera frames from the new images ``(camera, time_s, image)`` of one control period, all
    through the detector in one batch (both cameras' frames in one call cost about 0.85 of two
    calls, ``bench deploy``); ``scale``: detector image size / camera image size (boxes come back
    in camera pixels)."""
    if not new:
        return []
    found = detector.detect(np.stack([image for _, _, image in new]))
    return [CameraFrame(camera, t, None if f is None else Detection(f[0] / scale, f[1]))
            for (camera, t, _), f in zip(new, found, strict=True)]  # fmt: skip


class Robot(Protocol):
    """What the runtime needs of a robot."""

    joint_names: tuple[str, ...]
    control_rate_hz: float

    @property
    def time_s(self) -> float:
        """The robot's clock now (s): what the watchdog compares state and frame times with."""
        ...

    def read_state(self) -> RobotState: ...

    def send(self, targets_rad: np.ndarray, kp: np.ndarray, kd: np.ndarray) -> None: ...

    def frames(self) -> list[CameraFrame]: ...

    def ball_truth_b(self) -> np.ndarray | None:
        """The ball's true position (body frame) where the robot knows it (a simulator), for
        the log; None on a real robot."""
        ...

    def truth_w(self) -> np.ndarray | None:
        """(6,) the true base and ball positions (world frame) where known, for the log and the
        dribble-and-stop verdict; None on a real robot."""
        ...

    def close(self) -> dict[str, float]:
        """Stop talking to the robot; figures about the session (may be empty)."""
        ...


def silhouette_box(
    mount: MountedCamera, center_b: np.ndarray, radius_m: float, samples: int = 256
) -> np.ndarray | None:
    """The box (x_min, y_min, x_max, y_max) of a ball at ``center_b`` (body frame) in the image,
    from points on its silhouette as seen from the camera; None if no part of it is imaged."""
    center_c = mount.rot_bc.T @ (center_b - mount.pos_bc)
    distance = float(np.linalg.norm(center_c))
    if distance <= radius_m:
        return None
    axis = center_c / distance
    helper = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(axis, helper)
    u /= np.linalg.norm(u)
    v = np.cross(axis, u)
    # the silhouette: the circle of tangent points, at angle asin(r / d) from the centre ray
    half = np.arcsin(radius_m / distance)
    phi = np.linspace(0.0, 2.0 * np.pi, samples, endpoint=False)
    rays = np.cos(half) * axis + np.sin(half) * (np.cos(phi)[:, None] * u + np.sin(phi)[:, None] * v)
    pixels, visible = mount.camera.project(rays * distance * np.cos(half))
    if not visible.any():
        return None
    p = pixels[visible]
    return np.array([p[:, 0].min(), p[:, 1].min(), p[:, 0].max(), p[:, 1].max()])


class SimRobot:
    """The simulated Go1 with a ball (see module docstring); ``randomize``: its parameters drawn
    from the training DR table (``DomainRandCfg()``, the ball drag from ``terrain``'s range) with
    ``seed``, as in the evaluation env; otherwise the nominal ones."""

    def __init__(
        self, seed: int = 0, ball_ahead_m: float = 0.4, camera_rate_hz: float = 30.0, terrain: str = "flat",
        randomize: bool = False,
    ) -> None:  # fmt: skip
        from dexdribbler.sim.terrains import TerrainCfg

        cfg = WorldCfg(
            terrain=TerrainCfg(name=terrain), randomization=DomainRandCfg(enabled=randomize), init_yaw_range_rad=0.0
        )
        self.world = World(cfg, 1, seed=seed, threads=1)
        self.joint_names = self.world.robot.joint_names
        self.control_rate_hz = 1.0 / self.world.control_dt_s
        self.radius_m = self.world.ball.radius_m
        self.mounts = tuple(MountedCamera.from_robot(self.world.robot, name) for name in CAMERAS)
        self.camera_period_s = 1.0 / camera_rate_hz
        self.next_frame_s = np.zeros(len(CAMERAS))
        self._gains = (self.world.robot.kp_nm_per_rad, self.world.robot.kd_nms_per_rad)
        self.world.place_ball_ahead(np.zeros(1, dtype=np.int64), ball_ahead_m)
        self._snapshot: Kinematics | None = None
        """The world's kinematics since the last step (state, frames and truth read it once a step)."""

    def _kinematics(self) -> Kinematics:
        if self._snapshot is None:
            self._snapshot = self.world.kinematics(dtype=torch.float64)
        return self._snapshot

    @property
    def time_s(self) -> float:
        return float(self.world.sim_time_s[0])

    def read_state(self) -> RobotState:
        s = self._kinematics()
        return RobotState(
            time_s=self.time_s, joint_pos_rad=s.joint_pos[0].numpy(), joint_vel_radps=s.joint_vel[0].numpy(),
            quat_wxyz=s.base_quat_w[0].numpy(), gyro_radps=s.base_ang_vel_b[0].numpy(),
        )  # fmt: skip

    def send(self, targets_rad: np.ndarray, kp: np.ndarray, kd: np.ndarray) -> None:
        kp, kd = np.broadcast_to(kp, targets_rad.shape), np.broadcast_to(kd, targets_rad.shape)
        if not (np.array_equal(kp, self._gains[0]) and np.array_equal(kd, self._gains[1])):
            self.world.set_pd_gains(np.zeros(1, dtype=np.int64), kp, kd)
            self._gains = (kp.copy(), kd.copy())
        self.world.step(torch.as_tensor(targets_rad, dtype=torch.float64)[None])
        self._snapshot = None

    def ball_truth_b(self) -> np.ndarray:
        """The ball's true position in the body frame (for logs and tests; not an input)."""
        return self._kinematics().ball_pos_b[0].numpy()

    def truth_w(self) -> np.ndarray:
        s = self._kinematics()
        return torch.cat([s.base_pos_w[0], s.ball_pos_w[0]]).numpy()

    def frames(self) -> list[CameraFrame]:
        now, out = self.time_s, []
        center_b = self.ball_truth_b()
        for k, mount in enumerate(self.mounts):
            if now + 1e-9 >= self.next_frame_s[k]:
                self.next_frame_s[k] = now + self.camera_period_s
                box = silhouette_box(mount, center_b, self.radius_m)
                out.append(CameraFrame(k, now, None if box is None else Detection(box, 1.0)))
        return out

    def close(self) -> dict[str, float]:
        self.world.close()
        return {}
