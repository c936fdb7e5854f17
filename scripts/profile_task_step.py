"""Where the time of one dribbling-task step goes, in the loop (caches as MuJoCo leaves them).

    python scripts/profile_task_step.py [--num-envs 1024] [--threads 2] [--steps 200] [--count-ops] [--compile]

Runs ``DribbleEnv.step`` with the benchmark's random actions (as ``dexdribbler bench sim
--task``) under inference mode and one torch thread, and prints the mean milliseconds per step
of the whole step and of its parts (the world's and the env's own timers, ``env.timers``; the
parts nest: ``Backend.step`` inside ``World.step``, ``ObservationHistory.fill`` inside the
observations). Then the same number of raw steps (``Backend.step`` with the actuator targets
of the same actions, as ``bench sim`` times it) for comparison with the rollout inside the task step. ``--count-ops``
also counts the torch operators one task step dispatches (top-level ``aten::`` calls under
``torch.profiler``, over 20 steps). ``--compile`` compiles the env's math as training does (the
snapshot, reward, guidance and terminations are timed as one part either way).
"""

from __future__ import annotations

import argparse
import time

import torch

from dexdribbler.sim.bench import task_actions
from dexdribbler.tasks.config import DribbleEnvCfg
from dexdribbler.tasks.env import DribbleEnv
from dexdribbler.utils.threads import torch_threads


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--num-envs", type=int, default=1024)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--count-ops", action="store_true", help="count the torch ops of one step")
    parser.add_argument("--compile", action="store_true", help="compile the env's math (as training)")
    args = parser.parse_args()
    env = DribbleEnv(DribbleEnvCfg(), args.num_envs, seed=0, threads=args.threads, compile_math=args.compile)
    gen = torch.Generator().manual_seed(0)
    actions = task_actions(args.num_envs, env.num_actions, gen)
    with torch_threads(1), torch.inference_mode():
        for i in range(5):  # warm-up
            env.step(actions[i % 8])
        env.timers.reset()
        resets = 0
        start = time.perf_counter()
        for i in range(args.steps):
            resets += int(env.step(actions[i % 8])[2].sum())
        whole = time.perf_counter() - start
        task_totals = dict(env.timers.seconds)  # the raw loop below is not timed by them
        # as bench sim: the backend's step with the actuator targets of the same actions, cycled
        controls = [env.world.actuator_targets(env.action.targets(env.action.clip(a))) for a in actions]
        start = time.perf_counter()
        for i in range(args.steps):
            env.world.backend.step(controls[i % 8], env.world.cfg.physics.substeps)
        raw = time.perf_counter() - start
        ops = count_ops(env, actions) if args.count_ops else None
    env.close()
    print(
        f"{args.num_envs} envs, {args.threads} physics threads, {args.steps} steps, "
        f"{resets / args.steps:.1f} resets per step"
    )
    print(f"{'DribbleEnv.step (whole)':48s} {1e3 * whole / args.steps:7.2f} ms/step")
    for name, seconds in task_totals.items():
        print(f"  {name:60s} {1e3 * seconds / args.steps:7.2f} ms/step")
    print(f"{'raw step (Backend.step alone, as bench sim)':48s} {1e3 * raw / args.steps:7.2f} ms/step")
    if ops is not None:
        print(f"{'torch ops per task step':48s} {ops:7.0f}")


def count_ops(env: DribbleEnv, actions: list[torch.Tensor], steps: int = 20) -> float:
    """Top-level ``aten::`` operators per ``env.step`` (those not called by another aten op)."""
    from torch.profiler import ProfilerActivity, profile

    with profile(activities=[ProfilerActivity.CPU]) as prof:
        for i in range(steps):
            env.step(actions[i % len(actions)])
    events = prof.events()
    top = [
        e
        for e in events
        if e.name.startswith("aten::") and not (e.cpu_parent and e.cpu_parent.name.startswith("aten::"))
    ]
    return len(top) / steps


if __name__ == "__main__":
    main()
