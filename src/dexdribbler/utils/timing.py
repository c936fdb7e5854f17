"""Wall-clock totals of named sections of the step, always on (each costs well under a microsecond).

The world and the env time their own parts into one :class:`Timers` (``World.timers``, shared
by the env), which ``bench sim``, ``bench train`` and ``scripts/profile_task_step.py`` read:
no wrapping of methods from outside. Code that ``torch.compile`` traces is timed as a whole
by its eager caller (a timer inside would break the graph).
"""

from __future__ import annotations

import time
from collections import defaultdict
from collections.abc import Iterator
from contextlib import contextmanager


class Timers:
    """Seconds and calls per section name since the last :meth:`reset`."""

    def __init__(self) -> None:
        self.seconds: defaultdict[str, float] = defaultdict(float)
        """Total wall-clock seconds per section."""
        self.calls: defaultdict[str, int] = defaultdict(int)
        """Number of times each section ran."""

    def add(self, name: str, seconds: float) -> None:
        self.seconds[name] += seconds
        self.calls[name] += 1

    @contextmanager
    def section(self, name: str) -> Iterator[None]:
        start = time.perf_counter()
        try:
            yield
        finally:
            self.add(name, time.perf_counter() - start)

    def reset(self) -> None:
        self.seconds.clear()
        self.calls.clear()
