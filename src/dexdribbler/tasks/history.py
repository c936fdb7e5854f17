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
  episode's last observation. Two buffers therefore take every push in lockstep, and a step
  that starts episodes switches to the buffer that does not hold the previous window and
  fills there. The rows filled in one buffer are stale in the other until the next switch
  copies just those rows across: the cost is two pushes per step and the filled rows' windows,
  not a copy of the whole history.
- Edits of the newest step from outside (an experiment's command, a perceived ball) go
  through :meth:`ObservationHistory.set_latest`, which writes both buffers.
"""

from __future__ import annotations

import torch


class ObservationHistory:
    """(N, H, D) sliding window of step observations (see module docstring)."""

    def __init__(self, num_envs: int, length: int, step_dim: int, device: torch.device | str) -> None:
        if length < 1:
            raise ValueError(f"history length must be >= 1, got {length}")
        self.length = length
        # the two buffers are one tensor (2, N, 2H, D): a push writes both in one operation
        self._buffers = torch.zeros(2, num_envs, 2 * length, step_dim, device=device)
        # rows of each buffer that are behind the other one (filled there, not here)
        self._stale = tuple(torch.zeros(num_envs, dtype=torch.bool, device=device) for _ in range(2))
        self._active = 0
        self._start = 0

    def _window_of(self, k: int) -> torch.Tensor:
        return self._buffers[k][:, self._start : self._start + self.length]

    @property
    def window(self) -> torch.Tensor:
        """(N, H, D), oldest first: a view of the active buffer (read it; edit the newest step
        with :meth:`set_latest`)."""
        return self._window_of(self._active)

    def flat(self) -> torch.Tensor:
        """(N, H D): the window as the policy observation (a view, no copy)."""
        return self.window.reshape(self._buffers.shape[1], -1)

    def push(self, step_obs: torch.Tensor) -> None:
        """Append one step (N, D), dropping the oldest, without touching the previous window."""
        start, buffers = self._start + 1, self._buffers
        wrap = start + self.length > buffers.shape[2]
        if wrap:
            buffers[:, :, : self.length - 1] = buffers[:, :, start : start + self.length - 1]
        buffers[:, :, (0 if wrap else start) + self.length - 1] = step_obs
        self._start = 0 if wrap else start

    def fill(self, step_obs: torch.Tensor, fresh: torch.Tensor) -> None:
        """Every slot of the envs ``fresh`` (a mask (N,) or the env indices) = their step
        observation (N, D); the previous window stays intact (see module docstring)."""
        rows = fresh.nonzero().squeeze(-1) if fresh.dtype == torch.bool else fresh
        if len(rows) == 0:
            return
        held, other = self._active, 1 - self._active
        stale = self._stale[other]
        if bool(stale.any()):
            behind = stale.nonzero().squeeze(-1)
            self._window_of(other)[behind] = self._window_of(held)[behind]
            stale.zero_()
        self._active = other
        self._window_of(other)[rows] = step_obs[rows, None].expand(-1, self.length, -1)
        self._stale[held][rows] = True

    def set_latest(self, columns: slice, values: torch.Tensor, rows: torch.Tensor | slice | int = slice(None)) -> None:
        """Overwrite columns of the newest step (of ``rows``) in both buffers."""
        newest = self._start + self.length - 1
        for buffer in self._buffers:
            buffer[rows, newest, columns] = values
