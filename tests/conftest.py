"""Shared test fixtures."""

from __future__ import annotations

from pathlib import Path

import pytest

import dexdribbler  # noqa: F401  (chooses EGL for offscreen rendering before any test imports MuJoCo)

REPO_ROOT = Path(__file__).resolve().parents[1]
SHARED = REPO_ROOT.parent / "shared"
MENAGERIE_GO1 = SHARED / "reference-models" / "unitree_go1"


@pytest.fixture
def menagerie_go1() -> Path:
    """The Menagerie Go1 folder beside the checkout (comparison only), or skip."""
    if not (MENAGERIE_GO1 / "go1.xml").is_file():
        pytest.skip(f"reference model folder absent: {MENAGERIE_GO1}")
    return MENAGERIE_GO1
