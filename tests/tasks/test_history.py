"""The observation history: order, wrap-around, episode starts, and the held previous window."""

from __future__ import annotations

import pytest
import torch

from dexdribbler.tasks.history import ObservationHistory


def test_pushes_keep_the_last_steps_oldest_first_and_the_previous_window_intact() -> None:
    history = ObservationHistory(2, 5, 3, "cpu")
    pushed = []
    previous = history.flat()
    for k in range(3 * 5 + 3):  # crosses the buffer's wrap-around several times
        step = torch.full((2, 3), float(k))
        snapshot = previous.clone()
        history.push(step)
        pushed.append(step)
        torch.testing.assert_close(previous, snapshot)  # what rsl-rl still holds is intact
        if len(pushed) >= 5:
            torch.testing.assert_close(history.window, torch.stack(pushed[-5:], dim=1))
        previous = history.flat()
    assert previous.data_ptr() == history.window.data_ptr()  # a view, not a copy


def test_episode_starts_fill_their_rows_and_leave_the_previous_window_intact() -> None:
    history = ObservationHistory(3, 4, 2, "cpu")
    for k in range(6):
        history.push(torch.full((3, 2), float(k)))
    for _ in range(3):  # repeated fills switch between the two buffers
        held = history.flat()
        snapshot = held.clone()
        history.push(torch.full((3, 2), 9.0))
        history.fill(torch.full((3, 2), -1.0), torch.tensor([False, True, False]))
        torch.testing.assert_close(held, snapshot)
        torch.testing.assert_close(history.window[1], torch.full((4, 2), -1.0))
        torch.testing.assert_close(history.window[0, -1], torch.full((2,), 9.0))
        torch.testing.assert_close(history.window[0, :-1], snapshot[0].reshape(4, 2)[1:])
    before = history.flat().data_ptr()
    history.fill(torch.zeros(3, 2), torch.zeros(3, dtype=torch.bool))  # no start: no move
    assert history.flat().data_ptr() == before


def test_random_pushes_fills_and_edits_match_a_plain_history() -> None:
    """Against a naive (N, H, D) history that rolls and fills in place: the same windows after
    every step, whatever mix of episode starts and newest-step edits, and the window handed out
    one step earlier unchanged by the next step."""
    gen = torch.Generator().manual_seed(3)
    n, length, dim = 6, 4, 3
    history, plain = ObservationHistory(n, length, dim, "cpu"), torch.zeros(n, length, dim)
    for k in range(40):  # several wrap-arounds and buffer switches
        held = history.flat()
        snapshot = held.clone()
        step = torch.randn(n, dim, generator=gen)
        fresh = torch.rand(n, generator=gen) < 0.3
        history.push(step)
        history.fill(step, fresh)
        plain = torch.cat([plain[:, 1:], step[:, None]], dim=1)
        plain[fresh] = step[fresh, None].expand(-1, length, -1)
        if k % 3 == 0:  # an experiment edits the newest step of some rows
            rows = torch.rand(n, generator=gen) < 0.5
            values = torch.randn(int(rows.sum()), 2, generator=gen)
            history.set_latest(slice(1, 3), values, rows)
            plain[rows, -1, 1:3] = values
        torch.testing.assert_close(held, snapshot)
        torch.testing.assert_close(history.window, plain)


def test_bad_length_is_rejected() -> None:
    with pytest.raises(ValueError, match="history length must be >= 1, got 0"):
        ObservationHistory(2, 0, 3, "cpu")
