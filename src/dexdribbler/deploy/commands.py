"""Where the ball command comes from: a constant, a built-in script, a CSV file, the keyboard or
a joystick. Each source answers ``source(t_s)`` with the (vx, vy) command in m/s (the body frame
at the start, which the runtime takes as its world frame) for the time since the policy took over.

- Scripts and files: ``(t_s, vx, vy)`` rows, each holding from its time on.
- ``KeyboardCommand``: arrow keys step the command by ``step_mps`` (up/down: vx, left/right:
  vy, +x forward and +y left as in the body frame), space sets it to zero; the terminal is put
  in cbreak mode while it runs and restored at close.
- ``JoystickCommand``: a Linux joystick device (``/dev/input/jsN``, the kernel's 8-byte event
  records: time u32 ms, value i16, type u8, axis number u8); the left stick's vertical axis
  (1, up negative) gives vx, its horizontal axis (0, right positive) gives -vy, each scaled
  so that full deflection is ``max_mps``; a dead zone of 5 % of the travel.
"""

from __future__ import annotations

import csv
import math
import os
import select
import struct
import sys
from pathlib import Path
from typing import ClassVar

import numpy as np

from dexdribbler.deploy.policy import DeployError

SCRIPTS = {"dribble-and-stop": ((0.0, 1.0, 0.0), (5.0, 0.0, 0.0))}
"""Built-in command scripts: (t_s, vx, vy) rows, each holding from its time on."""


def read_command_file(path: str) -> tuple[tuple[float, float, float], ...]:
    """``t_s,vx_mps,vy_mps`` rows (a header line is allowed), times increasing from 0."""
    if not Path(path).is_file():
        raise DeployError(f"--command-file {path!r} does not exist")
    rows: list[tuple[float, float, float]] = []
    with open(path, newline="") as f:
        for n, row in enumerate(csv.reader(f), start=1):
            if not row or (n == 1 and not row[0].strip().lstrip("-").replace(".", "", 1).isdigit()):
                continue
            try:
                t, vx, vy = (float(v) for v in row)
            except ValueError:
                raise DeployError(f"--command-file {path}: line {n} {row} is not t_s,vx_mps,vy_mps") from None
            if not all(math.isfinite(v) for v in (t, vx, vy)) or (rows and t <= rows[-1][0]) or t < 0:
                raise DeployError(f"--command-file {path}: line {n}: times must be finite, >= 0 and increasing")
            rows.append((t, vx, vy))
    if not rows:
        raise DeployError(f"--command-file {path}: no command rows")
    return tuple(rows)


def command_at(schedule: tuple[tuple[float, float, float], ...], t_s: float) -> np.ndarray:
    current = (0.0, 0.0)
    for t, vx, vy in schedule:
        if t_s + 1e-9 >= t:
            current = (vx, vy)
    return np.array(current)


class Schedule:
    """A fixed schedule of ``(t_s, vx, vy)`` rows."""

    def __init__(self, rows: tuple[tuple[float, float, float], ...]) -> None:
        self.rows = rows

    def __call__(self, t_s: float) -> np.ndarray:
        return command_at(self.rows, t_s)

    def close(self) -> None:
        pass


class _StreamCommand:
    """A command read from a byte stream without blocking (the keyboard, a joystick)."""

    def __init__(self, fd: int, max_mps: float) -> None:
        if not max_mps > 0:
            raise DeployError(f"--max-command-mps must be > 0, got {max_mps}")
        self.fd, self.max_mps = fd, max_mps
        self.command = np.zeros(2)
        self.pending = b""

    def _read(self) -> bytes:
        data = b""
        while select.select([self.fd], [], [], 0)[0]:
            chunk = os.read(self.fd, 4096)
            if not chunk:
                break
            data += chunk
        return data

    def __call__(self, t_s: float) -> np.ndarray:
        self.pending = self._consume(self.pending + self._read())
        return self.command.copy()

    def _consume(self, data: bytes) -> bytes:
        raise NotImplementedError


class KeyboardCommand(_StreamCommand):
    """Arrow keys and space (module docstring), read from ``fd`` (the terminal by default)."""

    KEYS: ClassVar[dict[bytes, tuple[int, float]]] = {
        b"\x1b[A": (0, 1.0), b"\x1b[B": (0, -1.0), b"\x1b[D": (1, 1.0), b"\x1b[C": (1, -1.0)
    }  # fmt: skip

    def __init__(self, fd: int | None = None, step_mps: float = 0.25, max_mps: float = 1.5) -> None:
        super().__init__(sys.stdin.fileno() if fd is None else fd, max_mps)
        self.step_mps = step_mps
        self._saved = None
        if os.isatty(self.fd):
            import termios
            import tty

            self._saved = termios.tcgetattr(self.fd)
            tty.setcbreak(self.fd)

    def _consume(self, data: bytes) -> bytes:
        while data:
            if data[:1] == b" ":
                self.command[:] = 0.0
                data = data[1:]
            elif data[:1] == b"\x1b":
                if len(data) < 3:
                    return data  # the rest of the key has not arrived yet
                key = self.KEYS.get(data[:3])
                if key is not None:
                    axis, sign = key
                    self.command[axis] = np.clip(self.command[axis] + sign * self.step_mps, -self.max_mps, self.max_mps)
                data = data[3:]
            else:
                data = data[1:]  # any other key: ignored
        return b""

    def close(self) -> None:
        if self._saved is not None:
            import termios

            termios.tcsetattr(self.fd, termios.TCSADRAIN, self._saved)


class JoystickCommand(_StreamCommand):
    """A Linux joystick device (module docstring)."""

    EVENT = struct.Struct("<IhBB")
    AXIS = 0x02
    DEAD_ZONE = 0.05

    def __init__(self, device: str, max_mps: float = 1.5) -> None:
        try:
            fd = os.open(device, os.O_RDONLY | os.O_NONBLOCK)
        except OSError as exc:
            raise DeployError(f"--joystick {device}: cannot open it ({exc.strerror})") from None
        super().__init__(fd, max_mps)

    def _consume(self, data: bytes) -> bytes:
        size = self.EVENT.size
        for k in range(0, len(data) - size + 1, size):
            _, value, kind, number = self.EVENT.unpack_from(data, k)
            if kind & self.AXIS and number in (0, 1):  # the init flag (0x80) is kept: the start position
                x = value / 32767.0
                x = 0.0 if abs(x) < self.DEAD_ZONE else x
                self.command[0 if number == 1 else 1] = -x * self.max_mps
        return data[len(data) - len(data) % size :]

    def close(self) -> None:
        os.close(self.fd)
