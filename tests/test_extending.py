"""docs/extending.md stays true: its Python blocks run, in order, in one namespace."""

from __future__ import annotations

import re
from pathlib import Path

from dexdribbler.sim.terrains import TERRAINS

PAGE = Path(__file__).resolve().parents[1] / "docs" / "extending.md"


def test_every_example_of_the_extending_page_runs() -> None:
    blocks = re.findall(r"```python\n(.*?)```", PAGE.read_text(), flags=re.S)
    assert len(blocks) >= 5
    namespace: dict[str, object] = {}
    try:
        for k, block in enumerate(blocks):
            exec(compile(block, f"{PAGE.name} block {k + 1}", "exec"), namespace)  # the docs' own code
    finally:
        TERRAINS.pop("wet_turf", None)  # the example registers a terrain; other tests list them
