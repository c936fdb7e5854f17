"""Turning and side-stepping of a locomotion policy to either side (the mirror-symmetry check).

    python scripts/turn_check.py pretrained:go1_locomotion      # about 20 s on 2 cores

64 robots per command (yaw rate +1, -1 rad/s; vy +0.8, -0.8 m/s) in the locomotion task's flat
training env (the full DR table, seed 11), 5 s; prints the mean yaw rate and lateral velocity
over the last 4 s. A symmetric policy gives mirrored figures for the mirrored commands.
"""

from __future__ import annotations

import argparse

import torch

from dexdribbler.learning.checkpoint import load_checkpoint, restore_actor
from dexdribbler.tasks.locomotion import LocomotionEnv, locomotion_cfg

COMMANDS = {
    "yaw +1": (0.0, 0.0, 1.0),
    "yaw -1": (0.0, 0.0, -1.0),
    "vy +0.8": (0.0, 0.8, 0.0),
    "vy -0.8": (0.0, -0.8, 0.0),
}
"""(vx, vy, yaw rate) commands, each given to ``--robots`` robots."""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("policy", help="a locomotion checkpoint, policy file or pretrained:NAME")
    parser.add_argument("--robots", type=int, default=64, help="robots per command")
    args = parser.parse_args()
    state = load_checkpoint(args.policy)
    commands = torch.tensor(list(COMMANDS.values())).repeat_interleave(args.robots, 0)
    env = LocomotionEnv(locomotion_cfg("flat"), len(commands), seed=11, threads=1)
    actor = restore_actor(state, env, args.policy, "cpu")
    obs = env.get_observations()
    yaw_rates, lateral = [], []
    for step in range(250):
        env.velocity_command[:] = commands
        with torch.inference_mode():
            obs, *_ = env.step(actor(obs))
        if step >= 50:
            yaw_rates.append(env.world.snapshot().base_ang_vel_b[:, 2].clone())
            lateral.append(env.world.snapshot().base_lin_vel_b[:, 1].clone())
    yaw_rate, vy = torch.stack(yaw_rates).mean(0), torch.stack(lateral).mean(0)
    for i, name in enumerate(COMMANDS):
        rows = slice(i * args.robots, (i + 1) * args.robots)
        print(f"{name}: yaw rate {yaw_rate[rows].mean():+.2f} rad/s, vy {vy[rows].mean():+.2f} m/s")
    env.close()


if __name__ == "__main__":
    main()
