"""``--robot sim``: the runtime's side of the simulated robot process (``deploy/sim_server.py``).

The runtime sees a :class:`~dexdribbler.deploy.robots.Robot`: ``read_state`` waits for the
next state datagram (up to ``state_wait_s``; the watchdog decides what a late one means),
``send`` sends the joint targets and gains, ``frames`` returns the camera frames that arrived:
the ball boxes the process sent, or, with rendered images, the detector's box on each new image
(the new frames of a period in one detector call; the runtime logs its time, ``frames_ms``).
Everything crosses 127.0.0.1 or shared memory; nothing of the process's world is visible here.
"""

from __future__ import annotations

import json
import os
import secrets
import socket
import subprocess
import sys
import tempfile
import time

import numpy as np

from dexdribbler.deploy import wire
from dexdribbler.deploy.policy import DeployError, RobotState
from dexdribbler.deploy.robots import CameraFrame, detect_frames
from dexdribbler.deploy.sim_server import SimServerCfg, image_shape
from dexdribbler.perception.detector import BallDetector
from dexdribbler.perception.observer import Detection
from dexdribbler.sim.robots import get_robot
from dexdribbler.sim.world import WorldCfg

STARTUP_S = 120.0
"""How long the process may take to start (imports and model compilation) before it is
declared failed."""


class SimProcessRobot:
    """The simulated Go1 in its own process (module docstring).

    Args:
        cfg: the process's settings (``client_port`` is filled in here).
        detector: with ``cfg.cameras == "images"``, the detector run on every frame.
        state_wait_s: how long ``read_state`` waits for a new state before returning the last.
    """

    def __init__(self, cfg: SimServerCfg, detector: BallDetector | None = None, state_wait_s: float = 0.1) -> None:
        if cfg.cameras not in ("boxes", "images"):
            raise DeployError(f"--cameras must be boxes or images, got {cfg.cameras!r}")
        if cfg.cameras == "images" and detector is None:
            raise DeployError("--cameras images needs a ball detector: pass --detector PATH (`perception train`)")
        self.joint_names = get_robot("go1").joint_names
        self.control_rate_hz = 1.0 / WorldCfg().physics.control_dt_s
        self.detector, self.state_wait_s = detector, state_wait_s
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.slots: list[wire.ImageSlot] = []
        if cfg.cameras == "images":
            assert detector is not None
            shape = image_shape(cfg.image_scale)
            if (shape[1], shape[0]) != (detector.width, detector.height):
                raise DeployError(f"the detector takes {detector.width} x {detector.height} images, "
                                  f"--image-scale {cfg.image_scale} makes {shape[1]} x {shape[0]}")  # fmt: skip
            token = secrets.token_hex(4)
            self.slots = [wire.ImageSlot(f"dxd_{os.getpid()}_{token}_{k}", shape, create=True) for k in range(2)]
            cfg = SimServerCfg(**{**cfg.__dict__, "shm_names": tuple(s.shm.name for s in self.slots)})
        self.image_scale = cfg.image_scale
        cfg = SimServerCfg(**{**cfg.__dict__, "client_port": self.sock.getsockname()[1]})
        self.stderr = tempfile.TemporaryFile()  # noqa: SIM115 (read when the process fails; closed in close())
        self.process = subprocess.Popen([sys.executable, "-m", "dexdribbler.deploy.sim_server", cfg.to_json()],
                                        stdout=subprocess.PIPE, stderr=self.stderr)  # fmt: skip
        self.server: tuple[str, int] | None = None
        self.boxes: list[CameraFrame] = []
        self.seq, self.last_seq = 0, -1
        self.state: wire.StatePacket | None = None
        self.arrived = 0.0
        if not self._receive(STARTUP_S):
            self.close()
            raise DeployError(f"the simulated robot process did not start within {STARTUP_S:.0f} s: {self._errors()}")

    def _errors(self) -> str:
        self.stderr.seek(0)
        lines = self.stderr.read().decode(errors="replace").strip().splitlines()
        return lines[-1] if lines else f"exit code {self.process.poll()}"

    def _receive(self, wait_s: float) -> bool:
        """Take datagrams until a new state arrives or ``wait_s`` passes; True if one did."""
        deadline = time.monotonic() + wait_s
        while True:
            self.sock.settimeout(max(1e-4, deadline - time.monotonic()))
            try:
                datagram, address = self.sock.recvfrom(4096)
            except TimeoutError:
                return False
            try:
                kind, content = wire.unpack(datagram)
            except ValueError:
                continue
            self.server = address
            if kind == "box":
                camera, t, box, confidence = content  # type: ignore[misc]
                self.boxes.append(CameraFrame(camera, t, None if box is None else Detection(box, confidence)))
            elif kind == "state" and content.seq > self.last_seq:  # type: ignore[union-attr]
                self.state, self.arrived = content, time.monotonic()  # type: ignore[assignment]
                self.last_seq = content.seq  # type: ignore[union-attr]
                return True
            if time.monotonic() >= deadline:
                return False

    @property
    def time_s(self) -> float:
        """The robot's clock now: the last state's time plus the wall time since it came."""
        assert self.state is not None
        return self.state.time_s + (time.monotonic() - self.arrived)

    def read_state(self) -> RobotState:
        if self.process.poll() is not None:
            raise DeployError(f"the simulated robot process ended: {self._errors()}")
        self._receive(self.state_wait_s)
        s = self.state
        assert s is not None
        return RobotState(s.time_s, s.joint_pos_rad, s.joint_vel_radps, s.quat_wxyz, s.gyro_radps)

    def send(self, targets_rad: np.ndarray, kp: np.ndarray, kd: np.ndarray) -> None:
        assert self.server is not None
        self.sock.sendto(wire.pack_command(self.seq, targets_rad, kp, kd), self.server)
        self.seq += 1

    def frames(self) -> list[CameraFrame]:
        out, self.boxes = self.boxes, []
        new = [(k, *frame) for k, slot in enumerate(self.slots) if (frame := slot.read_new()) is not None]
        if new:
            assert self.detector is not None
            out += detect_frames(self.detector, new, self.image_scale)
        return out

    def ball_truth_b(self) -> np.ndarray | None:
        return None if self.state is None else self.state.ball_truth_b

    def truth_w(self) -> np.ndarray | None:
        return None if self.state is None else self.state.truth_w

    def close(self) -> dict[str, float]:
        """Stop the process; its summary (steps, achieved real-time factor) when it gave one."""
        summary: dict[str, float] = {}
        if self.server is not None and self.process.poll() is None:
            self.sock.sendto(wire.QUIT, self.server)
        try:
            out, _ = self.process.communicate(timeout=10)
            summary = json.loads(out.decode().strip().splitlines()[-1]) if out.strip() else {}
        except (subprocess.TimeoutExpired, ValueError, IndexError):
            self.process.kill()
            self.process.wait()
        self.sock.close()
        for slot in self.slots:
            slot.close()
        self.stderr.close()
        return summary
