"""Large CPU tensors without page faults: glibc's malloc told to keep the memory it frees.

glibc serves an allocation above its mmap threshold (128 kB at first, adapting up to 32 MB)
with fresh pages from the kernel and returns it on free; below that, memory freed at the top
of the heap goes back to the kernel beyond the trim threshold (128 kB). A PPO mini-batch
allocates and frees tensors of tens of MB at every layer (24,576 x 512 fp32 is 50 MB), so
each one was fresh memory: one page fault per 4 kB page, about 12,000 for that tensor, before
a single value is written. Measured on 2 AVX2 cores (``docs/experiments/2026-12-21-malloc.md``):
``x + 1`` on that tensor 30-33 ms, 4.7 ms with both thresholds raised (as into a tensor that
exists; ``scripts/update_profile.py``); the fp32 locomotion recipe's PPO update (one mirrored epoch) 10.6 s, 7.6 s, its
iteration 18.2 s, 15.1 s (medians of 3; page faults 5.5 M, 0.7 M).

:func:`keep_freed_memory` raises both thresholds (``mallopt``) for the rest of the process,
so freed blocks are reused: the process keeps its peak memory (a training run reaches it in
every iteration anyway). It does nothing where the C library is not glibc, where the user
set glibc's own malloc variables, or with ``DEXDRIBBLER_SYSTEM_MALLOC=1``.
"""

from __future__ import annotations

import ctypes
import os
import platform

M_TRIM_THRESHOLD = -1
"""``mallopt`` parameter: free memory at the heap's top kept below this many bytes."""
M_MMAP_THRESHOLD = -3
"""``mallopt`` parameter: allocations at least this large get their own mmap."""
MMAP_THRESHOLD_BYTES = 1 << 30
"""Only allocations of 1 GiB and more get their own pages (and give them back when freed)."""
TRIM_THRESHOLD_BYTES = (1 << 31) - 1
"""Up to 2 GiB of freed memory stays in the heap (``mallopt`` takes a C int)."""
OPT_OUT = "DEXDRIBBLER_SYSTEM_MALLOC"
"""Set to 1 to leave glibc's malloc as it is."""
USER_SETTINGS = ("MALLOC_MMAP_THRESHOLD_", "MALLOC_TRIM_THRESHOLD_", "MALLOC_TOP_PAD_", "GLIBC_TUNABLES")
"""glibc's own variables: a user who set one of them has chosen, and is left alone."""

_state: str | None = None


def keep_freed_memory() -> str:
    """Tune glibc's malloc as the module docstring says (once per process) and return what
    holds: ``"kept"`` (tuned here), ``"user"`` (glibc variables set by the user), ``"system"``
    (opted out, or not glibc)."""
    global _state
    if _state is not None:
        return _state
    if os.environ.get(OPT_OUT, "") not in ("", "0"):
        _state = "system"
    elif any(name in os.environ for name in USER_SETTINGS):
        _state = "user"
    elif platform.system() != "Linux" or platform.libc_ver()[0] != "glibc":
        _state = "system"
    else:
        libc = ctypes.CDLL(None)
        ok = libc.mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES) == 1
        ok = libc.mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES) == 1 and ok
        _state = "kept" if ok else "system"
    return _state
