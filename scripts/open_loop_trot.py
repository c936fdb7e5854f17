"""Can the simulated Go1 walk at all with its PD gains? An open-loop trot, no learning.

    python scripts/open_loop_trot.py [--seconds 5] [--envs 8]

Drives the joint targets of the default pose with a 3 Hz trot (diagonal pairs FR+RL and FL+RR in
antiphase): thigh q0 + A sin(phi), calf q0 - B max(0, sin(phi +- pi/2)), so that the foot lifts
during one half of the thigh swing (sign +) or the other (sign -). DR is off. Prints how far the
base moved in the plane, its height and whether it stayed upright. A robot that cannot step
forward under this would point to the actuation, not to the learning (docs/learning.md).
"""

from __future__ import annotations

import argparse
import math

import torch

from dexdribbler.sim.randomization import DomainRandCfg
from dexdribbler.sim.world import World, WorldCfg

LEG_PHASE_RAD = {"FR": 0.0, "RL": 0.0, "FL": math.pi, "RR": math.pi}


def trot_targets(default: torch.Tensor, names: tuple[str, ...], t_s: float, sign: float) -> torch.Tensor:
    """(J,) joint targets of the open-loop trot at time t (see module docstring)."""
    q = default.clone()
    for j, name in enumerate(names):
        phase = 2.0 * math.pi * 3.0 * t_s + LEG_PHASE_RAD[name[:2]]
        if "thigh" in name:
            q[j] += 0.25 * math.sin(phase)
        elif "calf" in name:
            q[j] -= 0.35 * max(0.0, math.sin(phase + sign * math.pi / 2.0))
    return q


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=5.0)
    parser.add_argument("--envs", type=int, default=8)
    args = parser.parse_args()
    world = World(WorldCfg(randomization=DomainRandCfg(enabled=False)), args.envs, seed=0, threads=1)
    default = torch.tensor(world.robot.default_joint_pos_rad, dtype=torch.float64)
    print(f"{'sign':>5} {'planar travel (m)':>18} {'speed (m/s)':>12} {'base height (m)':>16} {'upright g_z':>12}")
    for sign in (1.0, -1.0):
        world.reset()
        start_xy = world.snapshot().base_pos_w[:, :2].clone()
        steps = round(args.seconds / world.control_dt_s)
        for k in range(steps):
            world.step(
                trot_targets(default, world.robot.joint_names, k * world.control_dt_s, sign).repeat(args.envs, 1)
            )
        travel = (world.snapshot().base_pos_w[:, :2] - start_xy).norm(dim=1)
        s = world.snapshot()
        print(
            f"{sign:>5.0f} {travel.mean():>18.2f} {travel.mean() / args.seconds:>12.2f} "
            f"{s.base_pos_w[:, 2].mean():>16.2f} {s.projected_gravity_b[:, 2].mean():>12.2f}"
        )
    world.close()


if __name__ == "__main__":
    main()
