"""The task's own work per step, this checkout against another one, in one process.

    git worktree add /tmp/base <rev>
    python scripts/ab_task_step.py --base-src /tmp/base/src [--steps 300] [--num-envs 1024]

Copies the other checkout's package to a temporary folder under another name, builds one env
from each (same seed and settings) and steps them alternately with the benchmark's random
actions (one torch thread, inference mode; which env goes first alternates per step). Prints
the median and mean time per step outside ``World.step`` (the task's own work) and inside it.
Both envs see the same machine state at every moment, so differences of 0.2 ms show through
the machine's drift, which moves single ``bench sim`` runs by more than that. Also prints on how
many steps the two envs' episode ends (``dones``) differ: 0 when both checkouts simulate the
same physics for the same actions.
"""

from __future__ import annotations

import argparse
import importlib
import re
import shutil
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

import dexdribbler.tasks.config as config_new
import dexdribbler.tasks.env as env_new
from dexdribbler.bench.sim import task_actions
from dexdribbler.utils.threads import torch_threads


def import_renamed(src: Path, folder: Path) -> tuple[Any, Any]:
    """The other checkout's ``tasks.env`` and ``tasks.config`` as package ``dexdribbler_base``."""
    target = folder / "dexdribbler_base"
    shutil.copytree(src / "dexdribbler", target)
    for path in target.rglob("*.py"):
        text = path.read_text()
        text = re.sub(r"\bdexdribbler\.", "dexdribbler_base.", text)
        text = re.sub(r"\bfrom dexdribbler import\b", "from dexdribbler_base import", text)
        path.write_text(text)
    sys.path.insert(0, str(folder))
    return tuple(importlib.import_module(f"dexdribbler_base.tasks.{m}") for m in ("env", "config"))  # type: ignore[return-value]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--base-src", type=Path, required=True, help="the other checkout's src folder")
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--num-envs", type=int, default=1024)
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    if not (args.base_src / "dexdribbler" / "tasks" / "env.py").is_file():
        raise SystemExit(f"--base-src {args.base_src}: no dexdribbler/tasks/env.py there")
    with tempfile.TemporaryDirectory() as folder:
        env_base, config_base = import_renamed(args.base_src, Path(folder))
        envs = {
            "base": env_base.DribbleEnv(config_base.DribbleEnvCfg(), args.num_envs, seed=0, threads=args.threads),
            "this": env_new.DribbleEnv(config_new.DribbleEnvCfg(), args.num_envs, seed=0, threads=args.threads),
        }
        times: dict[str, dict[str, list[float]]] = {k: {"whole": [], "world": []} for k in envs}
        dones: dict[str, list[torch.Tensor]] = {k: [] for k in envs}
        for name, env in envs.items():
            world_step = env.world.step

            def timed(targets: torch.Tensor, world_step: Any = world_step, name: str = name) -> np.ndarray:
                start = time.perf_counter()
                out = world_step(targets)
                times[name]["world"].append(time.perf_counter() - start)
                return out

            env.world.step = timed
        gen = torch.Generator().manual_seed(0)
        actions = task_actions(args.num_envs, envs["this"].num_actions, gen)
        with torch_threads(1), torch.inference_mode():
            for i in range(args.steps + 10):
                for name in ("base", "this") if i % 2 else ("this", "base"):
                    start = time.perf_counter()
                    _, _, done, _ = envs[name].step(actions[i % 8])
                    times[name]["whole"].append(time.perf_counter() - start)
                    dones[name].append(done.clone())
        for env in envs.values():
            env.close()
    for name, t in times.items():
        whole, world = np.array(t["whole"][10:]), np.array(t["world"][10:])
        outside = 1e3 * (whole - world)
        print(
            f"{name}: outside World.step median {np.median(outside):.2f} ms, mean {outside.mean():.2f} ms; "
            f"World.step median {1e3 * np.median(world):.2f} ms"
        )
    differ = sum(not torch.equal(a, b) for a, b in zip(dones["base"], dones["this"], strict=True))
    print(f"episode ends differ on {differ} of {len(dones['this'])} steps")


if __name__ == "__main__":
    main()
