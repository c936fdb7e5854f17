"""Fixtures of the evaluation tests."""

from __future__ import annotations

import pytest


@pytest.fixture
def checkpoint_reads(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """The sources ``load_checkpoint`` reads during the test, in order (it still reads them)."""
    import dexdribbler.learning.checkpoint as checkpoint

    reads: list[str] = []
    real = checkpoint.load_checkpoint
    monkeypatch.setattr(
        checkpoint, "load_checkpoint", lambda path, *a, **k: reads.append(str(path)) or real(path, *a, **k)
    )
    return reads
