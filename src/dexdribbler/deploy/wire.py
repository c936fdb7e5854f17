"""What the runtime and a robot process exchange: UDP datagrams on the loopback interface for
state, joint targets and ball boxes, shared memory for camera images.

Datagrams (little-endian ``struct`` formats, float32 joint data as on the Go1's low-level
interface, float64 time stamps in the robot's clock, seconds):

==========  ======================================================================================
``STATE``   ``b"DXS1"``, seq u32, time_s f64, q (12) rad, dq (12) rad/s, quat wxyz (4), gyro body
            rad/s (3), true ball position body frame m (3), true base and ball positions world
            frame m (6) (the last two NaN where the robot does not know them)
``COMMAND`` ``b"DXC1"``, seq u32, q* (12) rad, kp (12) N m/rad, kd (12) N m s/rad
``BOX``     ``b"DXB1"``, camera u8, has_box u8, time_s f64, box x0 y0 x1 y1 (4) px, confidence
``QUIT``    ``b"DXQ1"``: the robot process stops
==========  ======================================================================================

Images (``ImageSlot``): one shared-memory block per camera holding a counter (u64), the frame's
time stamp (f64) and the RGB image (H x W x 3 u8). The writer makes the counter odd while it
writes and even when the frame is whole (a sequence lock); a reader keeps a copy only when the
counter was the same even number before and after it copied.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from multiprocessing import resource_tracker, shared_memory

import numpy as np

JOINTS = 12
STATE = struct.Struct(f"<4sId{JOINTS}f{JOINTS}f4f3f3f6f")
COMMAND = struct.Struct(f"<4sI{JOINTS}f{JOINTS}f{JOINTS}f")
BOX = struct.Struct("<4sBBd5f")
QUIT = b"DXQ1"


@dataclass
class StatePacket:
    """One state datagram."""

    seq: int
    time_s: float
    joint_pos_rad: np.ndarray
    joint_vel_radps: np.ndarray
    quat_wxyz: np.ndarray
    gyro_radps: np.ndarray
    ball_truth_b: np.ndarray
    truth_w: np.ndarray  # (6,) base xyz, ball xyz


def pack_state(p: StatePacket) -> bytes:
    return STATE.pack(b"DXS1", p.seq, p.time_s, *p.joint_pos_rad, *p.joint_vel_radps, *p.quat_wxyz, *p.gyro_radps,
                      *p.ball_truth_b, *p.truth_w)  # fmt: skip


def pack_command(seq: int, targets_rad: np.ndarray, kp: np.ndarray, kd: np.ndarray) -> bytes:
    kp, kd = np.broadcast_to(kp, (JOINTS,)), np.broadcast_to(kd, (JOINTS,))
    return COMMAND.pack(b"DXC1", seq, *targets_rad, *kp, *kd)


def pack_box(camera: int, time_s: float, box: np.ndarray | None, confidence: float = 1.0) -> bytes:
    values = (0.0,) * 5 if box is None else (*box, confidence)
    return BOX.pack(b"DXB1", camera, box is not None, time_s, *values)


def unpack(datagram: bytes) -> tuple[str, object]:
    """``(kind, content)``: ``("state", StatePacket)``, ``("command", (seq, q*, kp, kd))``,
    ``("box", (camera, time_s, box or None, confidence))``, ``("quit", None)``; raises
    ``ValueError`` for anything else (a stray or truncated datagram)."""
    magic = datagram[:4]
    if magic == b"DXS1" and len(datagram) == STATE.size:
        v = STATE.unpack(datagram)
        a = np.asarray(v[3:], dtype=np.float64)
        n = JOINTS
        return "state", StatePacket(v[1], v[2], a[:n], a[n : 2 * n], a[2 * n : 2 * n + 4], a[2 * n + 4 : 2 * n + 7],
                                    a[2 * n + 7 : 2 * n + 10], a[2 * n + 10 :])  # fmt: skip
    if magic == b"DXC1" and len(datagram) == COMMAND.size:
        v = COMMAND.unpack(datagram)
        a = np.asarray(v[2:], dtype=np.float64)
        return "command", (v[1], a[:JOINTS], a[JOINTS : 2 * JOINTS], a[2 * JOINTS :])
    if magic == b"DXB1" and len(datagram) == BOX.size:
        v = BOX.unpack(datagram)
        box = np.asarray(v[4:8], dtype=np.float64) if v[2] else None
        return "box", (v[1], v[3], box, v[8])
    if datagram == QUIT:
        return "quit", None
    raise ValueError(f"not a dexdribbler datagram ({len(datagram)} bytes starting {bytes(magic)!r})")


class ImageSlot:
    """One camera's latest frame in shared memory (module docstring).

    Args:
        name: the block's name (the creator's; an attaching process passes the same).
        shape: (H, W, 3) of the images.
        create: make the block (the reader side); otherwise attach to it (the robot side).
    """

    HEADER = struct.Struct("<Qd")

    def __init__(self, name: str, shape: tuple[int, int, int], create: bool) -> None:
        self.shape = shape
        size = self.HEADER.size + int(np.prod(shape))
        self.shm = shared_memory.SharedMemory(name=name, create=create, size=size if create else 0)
        if not create:  # the creator owns the block: this process must not unlink it at exit
            resource_tracker.unregister(self.shm._name, "shared_memory")  # type: ignore[attr-defined]
        if self.shm.size < size:
            raise ValueError(f"shared memory {name!r} holds {self.shm.size} bytes, {shape} images need {size}")
        self.creator = create
        self.image = np.ndarray(shape, dtype=np.uint8, buffer=self.shm.buf, offset=self.HEADER.size)
        if create:
            self.HEADER.pack_into(self.shm.buf, 0, 0, 0.0)
        self.last_counter = 0

    def write(self, image: np.ndarray, time_s: float) -> None:
        counter = self.HEADER.unpack_from(self.shm.buf, 0)[0]
        counter += counter % 2  # a write cut short (odd) is superseded by this one
        self.HEADER.pack_into(self.shm.buf, 0, counter + 1, time_s)  # odd: being written
        self.image[:] = image
        self.HEADER.pack_into(self.shm.buf, 0, counter + 2, time_s)

    def read_new(self) -> tuple[float, np.ndarray] | None:
        """The frame written since the last call that returned one, or None (none new, or torn)."""
        counter, time_s = self.HEADER.unpack_from(self.shm.buf, 0)
        if counter == self.last_counter or counter % 2:
            return None
        image = self.image.copy()
        if self.HEADER.unpack_from(self.shm.buf, 0)[0] != counter:
            return None
        self.last_counter = counter
        return time_s, image

    def close(self) -> None:
        del self.image
        self.shm.close()
        if self.creator:
            self.shm.unlink()
