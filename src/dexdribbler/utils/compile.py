"""Optional ``torch.compile`` of the env's per-step tensor math, with a fallback to eager.

The env's step is a few hundred small tensor operations per call (docs/task.md, throughput).
Compiled, the snapshot, the reward terms, the guidance and the terminations become a few fused
kernels with the same values up to float rounding (``tests/tasks/test_compiled.py``). Shapes
are static (the whole batch), so each function compiles once per process (seconds to tens of
seconds on a laptop CPU; Inductor keeps its kernels in an on-disk cache for the next run).

Calls with gradients enabled run eagerly: the env's math never needs them, rsl-rl steps the env
under ``torch.inference_mode()``, and a compile per grad mode would only cost time (the env's
first observation, at construction, is such a call).

Compiled kernels run on one thread (``cpp.threads``): the cores belong to the physics threads
while the env steps (``utils/threads.py``). Where compiling fails (no C++ compiler, an
unsupported platform), the function warns once and stays eager; an error raised after a
successful compile is a real error and propagates. Each env compiles its own copy (Dynamo guards
on the instance); past Dynamo's recompile limit (8) in one process, later envs warn and run eagerly
(a test suite meets this, a training run does not).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from typing import Any, Generic, TypeVar

import torch

COMPILE_DEFAULT = True
"""Whether training and ``bench sim --task`` compile the env's math (``--compile``/``--no-compile``)."""

R = TypeVar("R")


class MaybeCompiled(Generic[R]):
    """``fn`` through ``torch.compile`` (static shapes, whole graph) when ``enabled`` and gradients
    are off, else eager."""

    def __init__(self, fn: Callable[..., R], enabled: bool, name: str | None = None) -> None:
        self.fn = fn
        self.name = name or getattr(fn, "__qualname__", repr(fn))
        self._compiled: Callable[..., R] | None = None
        self._proven = False  # one compiled call has succeeded
        if enabled:
            self._compiled = torch.compile(fn, dynamic=False, fullgraph=True, options={"cpp.threads": 1})

    @property
    def compiled(self) -> bool:
        """Whether calls go through the compiled function (false once it has fallen back)."""
        return self._compiled is not None

    def __call__(self, *args: Any, **kwargs: Any) -> R:
        if self._compiled is None or torch.is_grad_enabled():
            return self.fn(*args, **kwargs)
        if self._proven:
            return self._compiled(*args, **kwargs)
        try:
            out = self._compiled(*args, **kwargs)
        except Exception as err:  # any compile failure: stay correct, eagerly
            warnings.warn(
                f"torch.compile of {self.name} failed ({type(err).__name__}: {str(err)[:300]}); running it eagerly",
                RuntimeWarning,
                stacklevel=2,
            )
            self._compiled = None
            return self.fn(*args, **kwargs)
        self._proven = True
        return out
