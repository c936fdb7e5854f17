"""Thread budgets on CPU: physics threads and torch's intra-op threads must not fight.

MuJoCo's rollout pool uses every core while it steps. Torch's OpenMP workers spin for a
while after each parallel region; on a small machine they then steal the cores the physics
threads need (measured on 2 cores: env step / raw MuJoCo 0.84 with torch on 2 threads, 0.98
on 1). Env-side tensor math on small batches gains nothing from intra-op threads, so it
runs on one; the network update gets them back.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import torch


@contextmanager
def torch_threads(n: int) -> Iterator[None]:
    """Run the block with ``n`` torch intra-op threads, then restore the previous count."""
    if n < 1:
        raise ValueError(f"torch thread count must be >= 1, got {n}")
    previous = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(previous)
