"""Soak: the dribbling task at the DR extremes on every terrain, for many env steps.

Every DR row is sampled at one end of its range (``DomainRandCfg.extremes``: each value low or
high with probability 1/2, at every reset and interval resample), the policy is the seeded
``random`` one (joint targets all over their range: the harshest contacts), and the terrains
take turns chunk by chunk. It reports, per chunk and in total, the unstable resets (an env
whose state went NaN or blew up, reset by the world and counted), non-finite observations or
rewards handed to the learner (must be 0), and whether the batch ever raised.

    python scripts/soak.py                         # 2e7 env steps, about half an hour on 2 cores
    python scripts/soak.py --env-steps 2e6 --out soak.json

Not a CI test: a command whose figures go into docs/simulation.md.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time

import torch

from dexdribbler.learning.config import eval_env_cfg
from dexdribbler.policies import scripted_policy
from dexdribbler.sim.terrains import TerrainCfg
from dexdribbler.tasks.env import DribbleEnv
from dexdribbler.utils.atomic import write_json_atomic
from dexdribbler.utils.threads import torch_threads

TERRAINS = ("flat", "low", "mid", "high", "ramp", "gravel")


def soak_chunk(terrain: str, num_envs: int, steps: int, seed: int) -> dict[str, object]:
    """``steps`` control steps of ``num_envs`` envs on ``terrain`` at the DR extremes."""
    base = eval_env_cfg("dexdribbler", terrain)
    world = dataclasses.replace(
        base.world,
        terrain=TerrainCfg(name=terrain),
        randomization=dataclasses.replace(base.world.randomization, extremes=True),
    )
    env = DribbleEnv(dataclasses.replace(base, world=world), num_envs, seed=seed)
    policy = scripted_policy("random", env, seed=seed)
    obs = env.get_observations()
    nonfinite, error, start = 0, None, time.perf_counter()
    done_steps = 0
    try:
        for _ in range(steps):
            with torch.inference_mode(), torch_threads(1):
                obs, reward, _, _ = env.step(policy(obs))
            nonfinite += int((~torch.isfinite(obs["policy"])).any(dim=1).sum() + (~torch.isfinite(reward)).sum())
            done_steps += 1
    except Exception as err:  # the soak reports any failure instead of stopping
        error = f"{type(err).__name__}: {err}"
    wall = time.perf_counter() - start
    unstable = int(env.world.unstable_resets)
    env.close()
    env_steps = done_steps * num_envs
    return {
        "terrain": terrain,
        "env_steps": env_steps,
        "unstable_resets": unstable,
        "unstable_per_1e6_steps": unstable / max(env_steps, 1) * 1e6,
        "nonfinite_values_to_learner": nonfinite,
        "error": error,
        "steps_per_s": env_steps / wall,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--env-steps", type=float, default=2e7)
    parser.add_argument("--num-envs", type=int, default=1024)
    parser.add_argument("--chunk-env-steps", type=float, default=1e6)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=None, help="JSON report (written atomically)")
    args = parser.parse_args()
    if args.env_steps <= 0 or args.num_envs < 1 or args.chunk_env_steps < args.num_envs:
        sys.exit(f"soak: need --env-steps > 0, --num-envs >= 1, --chunk-env-steps >= --num-envs; got {vars(args)}")
    chunk_steps = round(args.chunk_env_steps / args.num_envs)
    chunks = max(1, round(args.env_steps / (chunk_steps * args.num_envs)))
    rows, start = [], time.perf_counter()
    print("| chunk | terrain | env steps | unstable resets | per 1e6 steps | non-finite to learner | error | steps/s |")
    print("|---|---|---|---|---|---|---|---|")
    for k in range(chunks):
        row = soak_chunk(TERRAINS[k % len(TERRAINS)], args.num_envs, chunk_steps, args.seed + k)
        rows.append(row)
        eta = (time.perf_counter() - start) / (k + 1) * (chunks - k - 1)
        print(f"| {k + 1}/{chunks} | {row['terrain']} | {row['env_steps']:,} | {row['unstable_resets']} | "
              f"{row['unstable_per_1e6_steps']:.2f} | {row['nonfinite_values_to_learner']} | {row['error'] or '-'} | "
              f"{row['steps_per_s']:,.0f} |  (ETA {eta / 60:.0f} min)", flush=True)  # fmt: skip
    total_steps = sum(r["env_steps"] for r in rows)
    total = {
        "env_steps": total_steps,
        "unstable_resets": sum(r["unstable_resets"] for r in rows),
        "unstable_per_1e6_steps": sum(r["unstable_resets"] for r in rows) / max(total_steps, 1) * 1e6,
        "nonfinite_values_to_learner": sum(r["nonfinite_values_to_learner"] for r in rows),
        "crashed_chunks": sum(r["error"] is not None for r in rows),
        "wall_s": time.perf_counter() - start,
    }
    print(json.dumps(total))
    if args.out:
        write_json_atomic(args.out, {"total": total, "chunks": rows, "settings": vars(args)})
    sys.exit(1 if total["crashed_chunks"] or total["nonfinite_values_to_learner"] else 0)


if __name__ == "__main__":
    main()
