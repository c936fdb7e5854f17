"""The simulated Go1 as its own process: the robot a runtime talks to through the same kind of
interface as the real one (``deploy/wire.py``), never through shared Python objects.

The process owns one MuJoCo world (Go1 and ball, no domain randomisation: ``SimRobot``) and
runs it against the wall clock: every control period it takes the latest joint targets and PD
gains that arrived (a robot keeps its last command when none comes), steps the physics, sends
the state datagram and, at each camera's frame rate, the camera's frame: the ball's exact box
(``cameras="boxes"``, the silhouette through the lens model) or a rendered fisheye image in
shared memory (``cameras="images"``; the runtime runs the detector on it). Until the first
command arrives the world does not move (a robot waiting on its stand). When a step (with its
renders) takes longer than the period, the simulation falls behind the wall clock rather than
skipping physics: the state's time stamps are the simulation's, and ``achieved_rtf`` in the
exit summary says how fast it ran. A period in which no new command arrived (the runtime was late)
steps on the previous one, as the robot would: ``held_periods`` counts them,
``superseded_commands`` the commands a newer one replaced before any period applied them, and
``first_irregular_step`` gives the first period of either kind (``steps`` when every command had
its own period; the periods after the runtime's last command are not counted). It exits on a
``QUIT`` datagram or when its parent dies; it ignores SIGINT (a Ctrl-C in the terminal reaches
the whole process group: the runtime handles it and then sends QUIT).

    python -m dexdribbler.deploy.sim_server '{"client_port": 40123, ...}'   (``SimServerCfg`` as JSON)
"""

from __future__ import annotations

import json
import os
import signal
import socket
import sys
import time
from dataclasses import asdict, dataclass

import numpy as np
import torch

from dexdribbler.deploy import wire
from dexdribbler.deploy.robots import SimRobot


@dataclass(frozen=True)
class SimServerCfg:
    """The simulated robot process.

    Attributes:
        client_port: the runtime's UDP port on 127.0.0.1 (the server sends there).
        seed: world seed.
        ball_ahead_m: the ball's start, this far ahead of the robot.
        terrain: terrain name.
        randomize: draw the world from the training DR table with ``seed`` (``SimRobot``).
        camera_rate_hz: frame rate of each camera.
        cameras: ``boxes`` (exact ball boxes) or ``images`` (rendered frames in shared memory).
        shm_names: (images) the two shared-memory blocks, front then down camera.
        image_scale: (images) image size as a fraction of the camera's.
        face_px: (images) cube-map face resolution of the renderer.
    """

    client_port: int
    seed: int = 0
    ball_ahead_m: float = 0.35
    terrain: str = "flat"
    randomize: bool = False
    camera_rate_hz: float = 30.0
    cameras: str = "boxes"
    shm_names: tuple[str, ...] = ()
    image_scale: float = 0.25
    face_px: int = 128

    def to_json(self) -> str:
        return json.dumps(asdict(self))


def image_shape(scale: float) -> tuple[int, int, int]:
    """(H, W, 3) of a camera image at ``scale`` (as ``FisheyeRenderer`` makes it)."""
    from dexdribbler.perception.camera import FisheyeCamera

    cam = FisheyeCamera()
    return round(cam.height_px * scale), round(cam.width_px * scale), 3


class _Cameras:
    """Renders each camera's fisheye image into its shared-memory slot."""

    def __init__(self, robot: SimRobot, cfg: SimServerCfg) -> None:
        import mujoco

        from dexdribbler.perception.camera import FisheyeCamera
        from dexdribbler.perception.dataset import CAMERAS
        from dexdribbler.perception.observer import MountedCamera
        from dexdribbler.perception.render import FisheyeRenderer

        self.world = robot.world
        self.data = mujoco.MjData(self.world.model)
        mounts = [MountedCamera.from_robot(self.world.robot, n, FisheyeCamera()) for n in CAMERAS]
        self.renderers = [FisheyeRenderer(self.world.model, m, n, cfg.face_px, cfg.image_scale)
                          for m, n in zip(mounts, CAMERAS, strict=True)]  # fmt: skip
        shape = image_shape(cfg.image_scale)
        self.slots = [wire.ImageSlot(name, shape, create=False) for name in cfg.shm_names]

    def publish(self, camera: int, time_s: float) -> None:
        self.world.copy_state_to(self.data, 0)
        self.slots[camera].write(self.renderers[camera].render(self.data), time_s)

    def close(self) -> None:
        for r in self.renderers:
            r.close()
        for s in self.slots:
            s.close()


def serve(cfg: SimServerCfg) -> dict[str, float]:
    """Run the robot until QUIT or the parent's exit (module docstring); returns a summary."""
    torch.set_num_threads(1)
    robot = SimRobot(seed=cfg.seed, ball_ahead_m=cfg.ball_ahead_m, camera_rate_hz=cfg.camera_rate_hz,
                     terrain=cfg.terrain, randomize=cfg.randomize)  # fmt: skip
    cameras = _Cameras(robot, cfg) if cfg.cameras == "images" else None
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.setblocking(False)
    client = ("127.0.0.1", cfg.client_port)
    parent = os.getppid()
    dt_s = 1.0 / robot.control_rate_hz
    command: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
    seq, steps, started, quit_ = 0, 0, None, False
    regularity = CommandRegularity()
    try:
        while not quit_ and os.getppid() == parent:
            arrived = -1  # the sequence number of the newest command that arrived this period
            while True:  # the newest command wins (an older one arriving late is dropped)
                try:
                    kind, content = wire.unpack(sock.recv(4096))
                except BlockingIOError:
                    break
                except ValueError:
                    continue  # a stray datagram: ignored, as the robot would
                if kind == "quit":
                    quit_ = True
                elif kind == "command" and content[0] > max(arrived, regularity.applied):  # type: ignore[index]
                    command, arrived = content[1:], content[0]  # type: ignore[index]
            if command is not None:
                regularity.period(steps, arrived)
                started = time.monotonic() if started is None else started
                robot.send(*command)
                steps += 1
            state = robot.read_state()
            sock.sendto(wire.pack_state(wire.StatePacket(seq, state.time_s, state.joint_pos_rad,
                                                         state.joint_vel_radps, state.quat_wxyz, state.gyro_radps,
                                                         robot.ball_truth_b(), robot.truth_w())), client)  # fmt: skip
            seq += 1
            if command is not None:
                for frame in robot.frames():
                    if cameras is not None:
                        cameras.publish(frame.camera, frame.time_s)
                    else:
                        box = None if frame.detection is None else frame.detection.box
                        sock.sendto(wire.pack_box(frame.camera, frame.time_s, box), client)
            wake = started + steps * dt_s if started is not None else time.monotonic() + dt_s
            time.sleep(max(0.0, wake - time.monotonic()))
    finally:
        wall = time.monotonic() - started if started else 0.0
        sock.close()
        if cameras is not None:
            cameras.close()
        robot.close()
    return {
        "steps": float(steps),
        "achieved_rtf": steps * dt_s / wall if wall > 0 else 0.0,
        "held_periods": float(regularity.held),
        "superseded_commands": float(regularity.superseded),
        "first_irregular_step": float(regularity.first if regularity.first >= 0 else steps),
    }


class CommandRegularity:
    """Whether every command was applied in its own period: a period that steps on the previous
    command (none arrived: the runtime was late) is *held*, a command that a newer one replaced
    before any period applied it is *superseded*. The periods after the last command (the runtime
    stopping) are not counted."""

    def __init__(self) -> None:
        self.applied = -1
        """Sequence number of the command applied last (-1: none yet)."""
        self.held = 0
        """Periods that stepped on a command applied before, with a newer one still to come."""
        self.superseded = 0
        """Commands never applied."""
        self.first = -1
        """The first period (0-based) that was held or applied a command after a superseded one."""
        self._pending: list[int] = []

    def period(self, step: int, arrived: int) -> None:
        """Period ``step`` applies command ``arrived`` (-1: none arrived, the previous one stands)."""
        if arrived < 0:
            self._pending.append(step)
            return
        if self._pending:  # held periods, now that a later command came
            self.held += len(self._pending)
            self._mark(self._pending[0])
            self._pending = []
        if self.applied >= 0 and arrived > self.applied + 1:
            self.superseded += arrived - self.applied - 1
            self._mark(step)
        self.applied = arrived

    def _mark(self, step: int) -> None:
        self.first = step if self.first < 0 else min(self.first, step)


if __name__ == "__main__":
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C in the terminal is the runtime's: it stops us by QUIT
    raw = json.loads(sys.argv[1])
    raw["shm_names"] = tuple(raw.get("shm_names", ()))
    summary = serve(SimServerCfg(**raw))
    print(json.dumps(summary), flush=True)
