"""The policy's observation history: the last H step observations per env, oldest first.

The policy and the estimator see the last H = 25 step observations (paper Sec. "State
Definition"). The history is handed to rsl-rl as a view, without copying, and that view must
stay valid for one more step: rsl-rl copies the observation it acted on into its rollout
storage only after the next ``step`` returns.

- A push moves the window one slot along a buffer of 2H steps and writes the new step; once
  in H pushes the newest H - 1 steps move to the front. Neither write touches the previous
  window (the move writes slots [0, H - 1) while the previous window lies in [H, 2H)).
- An episode start fills that env's history with its first step observation. The new window
  shares H - 1 slots with the previous one, so filling in place would overwrite the ended
  episode's last observation; the window first moves to a second buffer (one copy of the
  window, only on steps that start episodes).
"""

from __future__ import annotations

import torch


class ObservationHistory:
    """(N, H, D) sliding window of step observations (see module docstring)."""

    def __init__(self, num_envs: int, length: int, step_dim: int, device: torch.device | str) -> None:
        if length < 1:
            raise ValueError(f"history length must be >= 1, got {length}")
        self.length = length
        self._buffers = tuple(torch.zeros(num_envs, 2 * length, step_dim, device=device) for _ in range(2))
        self._buffer = self._buffers[0]
        self._start = 0

    @property
    def window(self) -> torch.Tensor:
        """(N, H, D), oldest first: a view of the current buffer."""
        return self._buffer[:, self._start : self._start + self.length]

    def flat(self) -> torch.Tensor:
        """(N, H D): the window as the policy observation (a view, no copy)."""
        return self.window.reshape(self._buffer.shape[0], -1)

    def push(self, step_obs: torch.Tensor) -> None:
        """Append one step (N, D), dropping the oldest, without touching the previous window."""
        start = self._start + 1
        if start + self.length > self._buffer.shape[1]:
            self._buffer[:, : self.length - 1] = self._buffer[:, start : start + self.length - 1]
            start = 0
        self._start = start
        self._buffer[:, start + self.length - 1] = step_obs

    def fill(self, step_obs: torch.Tensor, fresh: torch.Tensor) -> None:
        """Every slot of the envs in the mask ``fresh`` (N,) = their step observation (N, D);
        the previous window stays intact (see module docstring)."""
        if not bool(fresh.any()):
            return
        window = self.window
        first, second = self._buffers
        other = second if self._buffer is first else first
        other[:, : self.length] = window
        self._buffer, self._start = other, 0
        self.window[fresh] = step_obs[fresh, None].expand(-1, self.length, -1)
