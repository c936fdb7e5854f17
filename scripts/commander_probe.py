"""Probe: can PPO learn a high-level policy that commands the frozen walker to dribble?

    python scripts/commander_probe.py train runs/commander --iterations 200      # ~75 min on 2 cores
    python scripts/commander_probe.py eval runs/commander/last.pt --terrains mid low --runs 32 --seed 0

Hierarchical RL over ``pretrained:go1_locomotion_v2`` (``GuidedPolicy.act``, the walker of the
``guided:`` and ``pusher:`` baselines): a small actor-critic (2 x 128, ELU) chooses the walker's
command a = (vx, vy yaw frame, yaw rate), clipped to [-1, 1], held for ``--repeat`` control steps
(0.1 s at 5), from the simulator's state in the yaw frame (privileged: a teacher's view):
ball position and velocity relative to the body, the ball command c, the body velocity and
yaw rate, c - v_ball and the previous command (14 values, running-normalised). PPO (clip 0.2,
5 epochs x 4 mini-batches, lr 3e-4, GAE gamma 0.97 per decision (``--gamma``), lambda 0.95, entropy 0.003)
on the reward, summed over the held steps (x dt):

    r = 2 (|c| - |c - v_ball|)                            (a resting ball scores 0)
      + s [0.5 n + 0.5 n exp(-|v_base - c|^2 / 0.25)],    n = exp(-|p_base - p*|^2 / 0.05)

with p* = p_ball - 0.3 c_hat (behind the ball along c; n = 0 for |c| < 0.1) and s = ``--shape``;
-1 on a fall or a lost ball. The env: the dribbling training env (``TrainCfg()``'s, DexDribbler)
with the evaluation's command range U[-1, 1]^2, half the episodes kicked off behind the ball,
ball contacts not ending episodes. ``eval`` runs the ATE protocol (``eval/experiments.run_ate``)
with the trained commander. Outside the package: an experiment (docs/experiments/2026-12-20-commander.md).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import time
from pathlib import Path

import torch
from torch import nn

from dexdribbler.eval.common import PolicySpec
from dexdribbler.guidance.planner import GuidedPolicy
from dexdribbler.learning.config import TrainCfg, task_env_cfg
from dexdribbler.tasks.commands import CommandCfg
from dexdribbler.tasks.env import DribbleEnv
from dexdribbler.utils.rotations import rotate_yaw_inverse

WALKER = "pretrained:go1_locomotion_v2"


def probe_env_cfg():
    base = task_env_cfg(TrainCfg())
    return dataclasses.replace(
        base,
        commands=CommandCfg(vel_range_mps=(-1.0, 1.0), resample_interval_s=10.0),
        terminations=dataclasses.replace(base.terminations, ball_contact_ends=False),
        kickoff=dataclasses.replace(base.kickoff, fraction=0.5),
    )


def observe(env: DribbleEnv, previous: torch.Tensor):
    """(N, 14) observation in the yaw frame (module docstring) and the kinematics it came from."""
    s = env.world.kinematics(env.device)
    ball_rel_yaw = rotate_yaw_inverse(s.yaw, s.ball_pos_w[:, :2] - s.base_pos_w[:, :2])
    ball_vel_yaw = rotate_yaw_inverse(s.yaw, s.ball_vel_w[:, :2])
    command_yaw = rotate_yaw_inverse(s.yaw, env.command_w)
    base_vel_yaw = rotate_yaw_inverse(s.yaw, s.base_lin_vel_w[:, :2])
    parts = [ball_rel_yaw, ball_vel_yaw, command_yaw, base_vel_yaw, s.base_ang_vel_b[:, 2:3]]
    return torch.cat([*parts, command_yaw - ball_vel_yaw, previous], dim=1), s


def reward(env: DribbleEnv, s, shape: float) -> torch.Tensor:
    """One control step's reward (module docstring), x dt."""
    c, v_ball = env.command_w, s.ball_vel_w[:, :2]
    speed = c.norm(dim=1)
    tracking = 2.0 * (speed - (c - v_ball).norm(dim=1))
    target = s.ball_pos_w[:, :2] - 0.3 * c / speed[:, None].clamp_min(1e-3)
    near = torch.exp(-(s.base_pos_w[:, :2] - target).pow(2).sum(1) / 0.05) * (speed > 0.1).float()
    follow = torch.exp(-(s.base_lin_vel_w[:, :2] - c).pow(2).sum(1) / 0.25)
    return (tracking + shape * (0.5 * near + 0.5 * near * follow)) * env.dt_s


class RunningNorm:
    """Running mean and variance of the observation (Chan's parallel update); clipped at 5 sigma."""

    def __init__(self, dim: int) -> None:
        self.mean, self.var, self.count = torch.zeros(dim), torch.ones(dim), 1e-4

    def update(self, x: torch.Tensor) -> None:
        batch_mean, batch_var, n = x.mean(0), x.var(0), x.shape[0]
        delta, total = batch_mean - self.mean, self.count + n
        self.mean = self.mean + delta * n / total
        self.var = (self.var * self.count + batch_var * n + delta**2 * self.count * n / total) / total
        self.count = total

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        return ((x - self.mean) / (self.var.sqrt() + 1e-6)).clamp(-5.0, 5.0)


def mlp(inputs: int, outputs: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(inputs, 128), nn.ELU(), nn.Linear(128, 128), nn.ELU(), nn.Linear(128, outputs))


class Commander(nn.Module):
    """Gaussian actor (mean starts at the zero command) and critic."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.actor, self.critic = mlp(dim, 3), mlp(dim, 1)
        self.log_std = nn.Parameter(torch.full((3,), math.log(0.4)))
        nn.init.zeros_(self.actor[-1].weight)
        nn.init.zeros_(self.actor[-1].bias)

    def distribution(self, x: torch.Tensor) -> torch.distributions.Normal:
        return torch.distributions.Normal(self.actor(x), self.log_std.exp())


def save(path: Path, state: dict) -> None:
    tmp = path.with_suffix(".tmp")
    torch.save(state, tmp)
    os.replace(tmp, path)


def train(args: argparse.Namespace) -> None:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(args.seed)
    n, steps, repeat = args.num_envs, args.steps, args.repeat
    env = DribbleEnv(probe_env_cfg(), n, seed=args.seed, threads=2)
    env.desynchronise_episodes()
    walker = GuidedPolicy(WALKER, env)
    x, s = observe(env, torch.zeros(n, 3))
    norm = RunningNorm(x.shape[1])
    norm.update(x)
    model = Commander(x.shape[1])
    optimizer = torch.optim.Adam(model.parameters(), lr=3e-4)
    start = 0
    if (out / "last.pt").exists():  # resume
        state = torch.load(out / "last.pt", weights_only=False)
        model.load_state_dict(state["model"])
        optimizer.load_state_dict(state["optimizer"])
        norm.__dict__.update(state["norm"])
        start = state["iteration"] + 1
    gamma, lam = args.gamma, 0.95
    t0 = time.time()
    with open(out / "curves.jsonl", "a") as curves:
        for it in range(start, args.iterations):
            raw, obs, acts, logps, values, rewards, dones, timeouts = ([] for _ in range(8))
            error = speed = 0.0
            falls = 0
            for _ in range(steps):
                xn = norm(x)
                with torch.no_grad():
                    dist = model.distribution(xn)
                    a = dist.sample()
                    logp, value = dist.log_prob(a).sum(1), model.critic(xn).squeeze(1)
                command = a.clamp(-1.0, 1.0)
                r, alive = torch.zeros(n), torch.ones(n, dtype=torch.bool)
                ended, timed_out = torch.zeros(n, dtype=torch.bool), torch.zeros(n, dtype=torch.bool)
                for _ in range(repeat):  # the command held; what follows an episode's end is not counted
                    _, _, done, extras = env.step(walker.act(command))
                    done = done.bool()
                    time_out = extras["time_outs"].bool() & done
                    x_next, s = observe(env, torch.where((ended | done)[:, None], 0.0, command))
                    r += torch.where(alive, reward(env, s, args.shape) - (done & ~time_out).float(), 0.0)
                    falls += int((done & ~time_out & alive).sum())
                    timed_out |= time_out & alive
                    ended |= done & alive
                    alive &= ~done
                    error += (env.command_w - s.ball_vel_w[:, :2]).norm(dim=1).mean().item() / repeat
                    speed += env.command_w.norm(dim=1).mean().item() / repeat
                for buf, item in zip((raw, obs, acts, logps, values, rewards), (x, xn, a, logp, value, r), strict=True):
                    buf.append(item)
                dones.append(ended.float())
                timeouts.append(timed_out.float())
                x = x_next
            with torch.no_grad():
                next_value = model.critic(norm(x)).squeeze(1)
            advantage, gae = torch.zeros(steps, n), torch.zeros(n)
            for t in reversed(range(steps)):  # GAE; a time-out bootstraps with the decision's value
                following = next_value if t == steps - 1 else values[t + 1]
                r_t = rewards[t] + gamma * values[t] * timeouts[t]
                delta = r_t + gamma * following * (1 - dones[t]) - values[t]
                gae = delta + gamma * lam * (1 - dones[t]) * gae
                advantage[t] = gae
            o, a_all = torch.stack(obs).flatten(0, 1), torch.stack(acts).flatten(0, 1)
            old_logp, v_all = torch.stack(logps).flatten(), torch.stack(values).flatten()
            adv = advantage.flatten()
            returns = adv + v_all
            adv = (adv - adv.mean()) / (adv.std() + 1e-8)
            norm.update(torch.stack(raw).flatten(0, 1))
            for _ in range(5):
                for mb in torch.randperm(len(o)).chunk(4):
                    dist = model.distribution(o[mb])
                    ratio = (dist.log_prob(a_all[mb]).sum(1) - old_logp[mb]).exp()
                    surrogate = torch.min(ratio * adv[mb], ratio.clamp(0.8, 1.2) * adv[mb]).mean()
                    value_loss = (model.critic(o[mb]).squeeze(1) - returns[mb]).pow(2).mean()
                    loss = -surrogate + 0.5 * value_loss - 0.003 * dist.entropy().sum(1).mean()
                    optimizer.zero_grad()
                    loss.backward()
                    nn.utils.clip_grad_norm_(model.parameters(), 1.0)
                    optimizer.step()
            wall = time.time() - t0
            row = {
                "iteration": it, "ball_vel_error_mps": error / steps, "command_speed_mps": speed / steps,
                "return_per_env": torch.stack(rewards).sum(0).mean().item(), "falls": falls,
                "std": model.log_std.exp().mean().item(), "wall_s": wall,
            }  # fmt: skip
            curves.write(json.dumps(row) + "\n")
            curves.flush()
            rate = (it - start + 1) * steps * repeat * n / wall
            eta = (args.iterations - it - 1) * wall / (it - start + 1)
            print(f"it {it}: |c - v_ball| / |c| {error / speed:.3f}, return {row['return_per_env']:.4f}, "
                  f"falls {falls}, {rate:.0f} env steps/s, ETA {eta / 60:.0f} min", flush=True)  # fmt: skip
            state = {"model": model.state_dict(), "norm": norm.__dict__, "iteration": it}
            if it % 10 == 9 or it == args.iterations - 1:
                save(out / "last.pt", {**state, "optimizer": optimizer.state_dict()})
            if it % 50 == 49:
                save(out / f"model_{it + 1}.pt", state)


class CommanderPolicy:
    """A trained commander over the walker, as an evaluation policy (deterministic: the mean)."""

    def __init__(self, checkpoint: str, env: DribbleEnv) -> None:
        state = torch.load(checkpoint, weights_only=False)
        self.env, self.walker = env, GuidedPolicy(WALKER, env)
        self.previous = torch.zeros(env.num_envs, 3)
        dim = observe(env, self.previous)[0].shape[1]
        self.model, self.norm = Commander(dim), RunningNorm(dim)
        self.model.load_state_dict(state["model"])
        self.norm.__dict__.update(state["norm"])

    def __call__(self, obs) -> torch.Tensor:
        with torch.no_grad():
            self.previous = self.model.actor(self.norm(observe(self.env, self.previous)[0])).clamp(-1.0, 1.0)
        return self.walker.act(self.previous)


def evaluate(args: argparse.Namespace) -> None:
    from dexdribbler.eval.experiments import run_ate

    spec = PolicySpec("commander", "zero", "dexdribbler")  # names it; the policy object is the commander's
    for terrain in args.terrains:
        result = run_ate(
            spec, terrain, args.runs, args.seed, make_policy=lambda env: CommanderPolicy(args.checkpoint, env)
        )
        print(f"{terrain}: ATE {result['mean_ate_mps']:.3f} m/s (mean command {result['mean_command_speed_mps']:.3f}), "
              f"falls {result['fall_fraction']:.2f}", flush=True)  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    t = sub.add_parser("train")
    t.add_argument("out")
    t.add_argument("--iterations", type=int, default=200)
    t.add_argument("--num-envs", type=int, default=2048)
    t.add_argument("--steps", type=int, default=16, help="decisions per env and iteration")
    t.add_argument("--repeat", type=int, default=5, help="control steps a command is held")
    t.add_argument("--shape", type=float, default=1.0, help="weight of the behind-the-ball shaping")
    t.add_argument("--gamma", type=float, default=0.97, help="discount per decision")
    t.add_argument("--seed", type=int, default=0)
    e = sub.add_parser("eval")
    e.add_argument("checkpoint")
    e.add_argument("--terrains", nargs="+", default=["mid", "low"])
    e.add_argument("--runs", type=int, default=32)
    e.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    train(args) if args.command == "train" else evaluate(args)


if __name__ == "__main__":
    main()
