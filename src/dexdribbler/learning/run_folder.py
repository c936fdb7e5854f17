"""Run folders: never silently overwritten, one writer at a time, no stale temporaries.

- A fresh run into a folder that already holds files is refused, unless ``--resume`` is
  given (the run continues there) or ``--overwrite`` (the folder is emptied first).
- :class:`RunLock` holds an exclusive ``flock`` on ``<run>/.lock`` while a run writes; a
  second writer is refused with the first one's pid. The kernel drops the lock when the
  process ends, however it ends, so a crashed run leaves no stale lock.
- Temporary files of atomic writes that a killed run left behind (``.*.tmp*``) are removed
  when a run starts.
"""

from __future__ import annotations

import fcntl
import os
import shutil
from pathlib import Path

from dexdribbler.utils.atomic import writable_folder

LOCK_NAME = ".lock"


def prepare_run_dir(run_dir: Path, resume: bool, overwrite: bool) -> None:
    """Check (and with ``overwrite`` empty) ``run_dir`` before a run writes into it."""
    held = [p for p in run_dir.iterdir() if p.name != LOCK_NAME] if run_dir.is_dir() else []
    if held and not resume and not overwrite:
        raise ValueError(
            f"run folder {str(run_dir)!r} already holds a run ({len(held)} entries); continue it with "
            f"--resume {run_dir / 'last.pt'}, choose another --run-name, or clear it with --overwrite"
        )
    if overwrite and held:
        for path in held:
            shutil.rmtree(path) if path.is_dir() and not path.is_symlink() else path.unlink()
    for stale in run_dir.glob(".*.tmp*") if run_dir.is_dir() else []:
        stale.unlink(missing_ok=True)


class RunLock:
    """An exclusive lock on a run folder (see module docstring)."""

    def __init__(self, run_dir: Path) -> None:
        writable_folder(run_dir, "--log-dir/--run-name")
        self.path = run_dir / LOCK_NAME
        self._fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            owner = os.pread(self._fd, 32, 0).decode(errors="replace").strip() or "?"
            os.close(self._fd)
            raise ValueError(
                f"run folder {str(run_dir)!r} is in use by another training (pid {owner}); wait for it or "
                "choose another --run-name"
            ) from None
        os.ftruncate(self._fd, 0)
        os.pwrite(self._fd, str(os.getpid()).encode(), 0)

    def release(self) -> None:
        if self._fd >= 0:
            fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = -1
