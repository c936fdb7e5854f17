"""Backend selection errors that need no optional extra (they run without ``[warp]``)."""

from __future__ import annotations

import importlib
import sys

import pytest

from dexdribbler.sim.backend import make_backend
from tests.sim.helpers import quiet_world


def test_missing_extra_is_a_clear_error(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "mujoco_warp", None)  # as if the package were not installed
    monkeypatch.delitem(sys.modules, "dexdribbler.sim.warp_backend", raising=False)
    with pytest.raises(ImportError, match=r"pip install 'dexdribbler\[warp\]'"):
        importlib.import_module("dexdribbler.sim.warp_backend")


def test_unknown_backend_and_device_are_rejected() -> None:
    world = quiet_world(1)
    with pytest.raises(ValueError, match=r"unknown backend 'jax'.*cpu.*warp"):
        make_backend("jax", world.model, 2)
    with pytest.raises(ValueError, match="cpu backend runs on the CPU only"):
        make_backend("cpu", world.model, 2, device="cuda")
