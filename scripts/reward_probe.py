"""A policy's reward under the dribbling stage's own training env (defaults, C_D from a lower bound
to 0.5), per env-second over 15 s of 512 envs, seed 7; ``zero`` for standing.

    python scripts/reward_probe.py runs/distill_ff/student.pt 0.1
"""

import dataclasses
import sys
import time

import torch

from dexdribbler.learning.checkpoint import load_policy
from dexdribbler.learning.config import TrainCfg, task_env_cfg
from dexdribbler.policies import scripted_policy
from dexdribbler.tasks.env import DribbleEnv

policy_src, drag_lo = sys.argv[1], float(sys.argv[2])
cfg = TrainCfg()
env_cfg = task_env_cfg(cfg)
rnd = dataclasses.replace(env_cfg.world.randomization, ball_drag=(drag_lo, 0.5))
env_cfg = dataclasses.replace(env_cfg, world=dataclasses.replace(env_cfg.world, randomization=rnd))
env = DribbleEnv(env_cfg, 512, seed=7, threads=None)
pol = scripted_policy("zero", env, seed=7) if policy_src == "zero" else load_policy(policy_src, env)
obs = env.get_observations()
total = torch.zeros(env.num_envs)
dones, err = 0, []
t0 = time.time()
for _ in range(750):  # 15 s
    with torch.inference_mode():
        obs, rew, done, _ = env.step(pol(obs))
    total += rew
    dones += int(done.sum())
    s = env.world.snapshot()
    err.append((env.command_w[:, :2] - s.ball_vel_w[:, :2]).norm(dim=1).mean().item())
print(
    f"{policy_src} drag>={drag_lo}: reward per env-second {total.mean().item() / 15:.3f}, episode ends {dones}, "
    f"|c-v_ball| {sum(err) / len(err):.3f}, {time.time() - t0:.0f} s"
)
