"""How much the task's own work per step depends on what ran just before it.

    python scripts/cold_step_cost.py [--num-envs 1024] [--threads 2] [--reps 6] [--compile]

Steps ``DribbleEnv`` with the benchmark's random actions (one torch thread, inference mode) and
prints the median time per step spent outside ``World.step`` (the task's own work) when the
physics call inside the step is

- ``back to back``: replaced by a copy that only advances the state's time (no physics), so
  the task's steps follow each other directly;
- ``after a 45 ms spin``: the same copy followed by 45 ms of a pure-Python busy loop, which
  touches almost no memory;
- ``after the rollout``: the real ``mujoco.rollout`` (about 45-60 ms here).

The modes alternate in blocks of 10 steps. On the 2-core machine of docs/task.md the task's
work takes far longer after either pause than back to back: the cost of its small torch ops
grows with the time since they last ran, whatever ran in between.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np
import torch

from dexdribbler.bench.sim import task_actions
from dexdribbler.sim.cpu_backend import CpuBackend
from dexdribbler.tasks.config import DribbleEnvCfg
from dexdribbler.tasks.env import DribbleEnv
from dexdribbler.utils.threads import torch_threads


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--num-envs", type=int, default=1024)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--reps", type=int, default=6, help="blocks of 10 steps per mode")
    parser.add_argument("--compile", action="store_true", help="compile the env's step math (as training)")
    args = parser.parse_args()
    env = DribbleEnv(DribbleEnvCfg(), args.num_envs, seed=0, threads=args.threads, compile_math=args.compile)
    backend = env.world.backend
    if not isinstance(backend, CpuBackend):  # pragma: no cover - the script builds a CPU env
        raise SystemExit("this script measures the CPU backend")
    rollout = backend._rollout

    def no_physics() -> None:  # the last substep's state = the current one, one control step later
        backend._out_state[:, -1] = backend._state
        backend._out_state[:, -1, backend._time.start] += env.dt_s

    def spin() -> None:
        no_physics()
        start = time.perf_counter()
        while time.perf_counter() - start < 0.045:
            pass

    modes: dict[str, Callable[[], None]] = {
        "back to back": no_physics,
        "after a 45 ms spin": spin,
        "after the rollout": rollout,
    }
    world_step, inside = env.world.step, {"s": 0.0}

    def timed_world_step(targets: torch.Tensor) -> np.ndarray:
        start = time.perf_counter()
        out = world_step(targets)
        inside["s"] = time.perf_counter() - start
        return out

    env.world.step = timed_world_step  # type: ignore[method-assign]
    gen = torch.Generator().manual_seed(0)
    actions = task_actions(args.num_envs, env.num_actions, gen)
    outside: dict[str, list[float]] = {name: [] for name in modes}
    with torch_threads(1), torch.inference_mode():
        for i in range(10):  # warm-up
            env.step(actions[i % 8])
        for _ in range(args.reps):
            for name, physics in modes.items():
                backend._rollout = physics  # type: ignore[method-assign]
                for i in range(10):
                    start = time.perf_counter()
                    env.step(actions[i % 8])
                    outside[name].append(time.perf_counter() - start - inside["s"])
    backend._rollout = rollout  # type: ignore[method-assign]
    env.close()
    print(f"{args.num_envs} envs, {args.threads} physics threads; the task's own work per step (median):")
    for name, values in outside.items():
        print(f"  {name:20s} {1e3 * float(np.median(values)):6.2f} ms")


if __name__ == "__main__":
    main()
