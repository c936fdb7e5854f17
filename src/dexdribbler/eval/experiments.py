"""The experiments (paper Sec. "Simulation Performance" and the dribble-and-stop test).

- ATE (absolute tracking error): per terrain, N runs of 40 s, commands U[-1, 1]^2 m/s
  resampled every 10 s; ATE of a run = time mean of |c - v_ball| (world, horizontal).
- Circle: velocity command (-v sin wt, v cos wt), v = 1 m/s, w = v / R with R = 2.5 m (a
  5 m circle in position space), on C_D = 0.2 and C_D = 0. Drift = distance between the
  ball and the commanded path (integrated from the ball's start) at the end; also the mean
  distance, and the fraction of time the ball stays within 0.5 m of the robot.
- Stop: 1.0 m/s along the robot's initial heading for 5 s, then 0; the ball starts 0.35 m
  in front of the robot. Success (paper): robot-ball distance never over 0.5 m and no fall;
  added here: the ball must have been dribbled at least half the commanded distance (2.5 m)
  before the stop, so that standing still next to a resting ball is no success. Time to
  stop: from the zero command until the ball stays below 0.1 m/s.
- On a robot other than the Go1, every protocol speed (and the circle's radius, so its period
  stays) is multiplied by the robot's ``speed_scale`` (``sim/robots``), as the training
  commands are; the stop's distances follow its speed.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import torch
from tensordict import TensorDict

from dexdribbler.eval.common import (
    EditCfg,
    PolicyFactory,
    PolicySpec,
    Rollout,
    load_eval_policy,
    make_eval_env,
    rollout,
    set_ball_ahead,
)
from dexdribbler.tasks.env import DribbleEnv

Observe = Callable[[DribbleEnv, TensorDict], TensorDict]


def ate_commands(num_runs: int, duration_s: float, interval_s: float, seed: int, speed: float = 1.0) -> torch.Tensor:
    """(segments, N, 2) commands U[-speed, speed]^2, the same for every policy (seeded)."""
    gen = torch.Generator().manual_seed(seed)
    segments = math.ceil(duration_s / interval_s)
    return (2.0 * torch.rand(segments, num_runs, 2, generator=gen) - 1.0) * speed


def absolute_tracking_error(command_w: np.ndarray, ball_vel_w: np.ndarray) -> np.ndarray:
    """ATE of each run, (N,): the time mean of |c - v_ball| (world, horizontal) over the
    (steps, N, 2) records."""
    return np.linalg.norm(command_w - ball_vel_w, axis=-1).mean(axis=0)


def ate_rollout(spec: PolicySpec, terrain: str, num_runs: int, seed: int, duration_s: float = 40.0,
                interval_s: float = 10.0, observe: Callable[[DribbleEnv], Observe] | None = None,
                make_policy: PolicyFactory | None = None, edit_cfg: EditCfg | None = None,
                progress: bool = True) -> tuple[Rollout, float]:  # fmt: skip
    """The ATE protocol's rollout of ``num_runs`` runs on ``terrain`` (batched: all runs at once)
    and the control period (s): the records :func:`run_ate` scores, for a probe that looks further.

    ``observe(env)`` builds an observation hook for the rollout (perception in the loop);
    ``make_policy(env)`` a policy object to evaluate instead of ``spec.source`` (``spec``
    still names it and picks the env's method); ``edit_cfg`` changes the env's config
    (``make_eval_env``)."""
    env = make_eval_env(spec, terrain, num_runs, seed, duration_s, edit_cfg)
    policy = load_eval_policy(spec, env, seed, make_policy)
    schedule = ate_commands(num_runs, duration_s, interval_s, seed, speed=env.robot.speed_scale)
    per_segment = round(interval_s / env.dt_s)
    steps = round(duration_s / env.dt_s)
    hook = observe(env) if observe is not None else None
    out = rollout(env, policy, lambda t: schedule[min(t // per_segment, len(schedule) - 1)], steps, f"ate {terrain}",
                  progress=progress, observe=hook)  # fmt: skip
    dt_s = env.dt_s
    env.close()
    return out, dt_s


def run_ate(spec: PolicySpec, terrain: str, num_runs: int, seed: int, duration_s: float = 40.0,
            interval_s: float = 10.0, observe: Callable[[DribbleEnv], Observe] | None = None,
            make_policy: PolicyFactory | None = None,
            edit_cfg: EditCfg | None = None) -> dict[str, object]:  # fmt: skip
    """ATE of ``num_runs`` runs on ``terrain``; the arguments as in :func:`ate_rollout`."""
    out, _ = ate_rollout(spec, terrain, num_runs, seed, duration_s, interval_s, observe, make_policy, edit_cfg)
    ate = absolute_tracking_error(out.command_w, out.ball_vel_w)
    return {
        "terrain": terrain,
        "ate_mps": ate.tolist(),
        "mean_ate_mps": float(ate.mean()),
        "median_ate_mps": float(np.median(ate)),
        "mean_command_speed_mps": float(np.linalg.norm(out.command_w, axis=-1).mean()),
        "fall_fraction": float(out.fallen.any(axis=0).mean()),
        "unstable_resets": out.unstable_resets,
    }


def run_circle(spec: PolicySpec, drag: float, num_runs: int, seed: int, laps: float = 1.0,
               speed_mps: float = 1.0, radius_m: float = 2.5,
               make_policy: PolicyFactory | None = None) -> dict[str, object]:  # fmt: skip
    """Follow a circle in velocity space on a floor with ball drag ``drag`` (``make_policy``:
    as in :func:`run_ate`)."""
    omega = speed_mps / radius_m
    duration = laps * 2 * math.pi / omega
    env = make_eval_env(spec, "flat", num_runs, seed, duration)
    env.world.set_ball_drag(env.world.all_envs(), drag)
    speed_mps = speed_mps * env.robot.speed_scale  # the Go1's circle scaled with the robot (same period)
    set_ball_ahead(env, 0.35)
    env.reset_history()
    policy = load_eval_policy(spec, env, seed, make_policy)
    dt = env.dt_s
    steps = round(duration / dt)

    def command(t: int) -> torch.Tensor:
        phase = omega * t * dt
        return torch.tensor([-speed_mps * math.sin(phase), speed_mps * math.cos(phase)]).expand(num_runs, 2)

    out = rollout(env, policy, command, steps, f"circle C_D={drag:g}")
    env.close()
    start = out.ball_pos_w[0]
    path = start + np.cumsum(out.command_w * dt, axis=0)  # commanded ball path
    deviation = np.linalg.norm(out.ball_pos_w - path, axis=-1)
    close = np.linalg.norm(out.ball_pos_w - out.base_pos_w, axis=-1) < 0.5
    return {
        "drag": drag,
        "drift_m": deviation[-1].tolist(),
        "mean_drift_m": float(deviation[-1].mean()),
        "mean_deviation_m": float(deviation.mean()),
        "ball_within_0p5m_fraction": float(close.mean()),
        "paths": {
            "commanded": path[:, 0].tolist(),
            "ball": out.ball_pos_w[:, 0].tolist(),
            "robot": out.base_pos_w[:, 0].tolist(),
        },
    }


def stop_verdict(
    ball_pos_w: np.ndarray, base_pos_w: np.ndarray, heading_w: np.ndarray, switch: int, fallen: np.ndarray,
    commanded_m: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    """The dribble-and-stop success of each run (module docstring): ``(success, distance,
    travelled)`` from the horizontal ball and base positions (T, N, 2), the command's direction
    (N, 2), the step of the zero command, whether each run fell (N,) and the commanded distance
    (m); distance (T, N) robot-ball, travelled (N,) the ball's forward distance at the switch."""
    distance = np.linalg.norm(ball_pos_w - base_pos_w, axis=-1)
    travelled = ((ball_pos_w[switch] - ball_pos_w[0]) * heading_w).sum(axis=-1)
    success = (distance.max(axis=0) <= 0.5) & ~fallen & (travelled >= 0.5 * commanded_m)
    return success, distance, travelled


def run_stop(spec: PolicySpec, terrain: str, num_runs: int, seed: int, dribble_s: float = 5.0,
             settle_s: float = 5.0, speed_mps: float = 1.0, initial_ball_speed_mps: float = 0.0,
             make_policy: PolicyFactory | None = None) -> dict[str, object]:  # fmt: skip
    """Dribble forward, then stop (see module docstring); the ball may start rolling forward
    (``make_policy``: as in :func:`run_ate`)."""
    duration = dribble_s + settle_s
    env = make_eval_env(spec, terrain, num_runs, seed, duration)
    speed_mps = speed_mps * env.robot.speed_scale  # the protocol's speeds are the Go1's
    heading = set_ball_ahead(env, 0.35, initial_ball_speed_mps * env.robot.speed_scale)
    env.reset_history()
    policy = load_eval_policy(spec, env, seed, make_policy)
    switch = round(dribble_s / env.dt_s)
    forward = speed_mps * heading
    out = rollout(env, policy, lambda t: forward if t < switch else torch.zeros_like(forward),
                  round(duration / env.dt_s), f"stop {terrain}")  # fmt: skip
    env.close()
    success, distance, travelled = stop_verdict(out.ball_pos_w, out.base_pos_w, heading.numpy(), switch,
                                                out.fallen.any(axis=0), speed_mps * dribble_s)  # fmt: skip
    walked = ((out.base_pos_w[switch] - out.base_pos_w[0]) * heading.numpy()).sum(axis=-1)  # robot, forward
    speed = np.linalg.norm(out.ball_vel_w, axis=-1)[switch:]
    stopped = speed < 0.1
    # first step after the switch from which the ball stays below 0.1 m/s
    still_after = np.flip(np.logical_and.accumulate(np.flip(stopped, axis=0), axis=0), axis=0)
    first = np.where(still_after.any(axis=0), still_after.argmax(axis=0), -1)
    time_to_stop = np.where(first >= 0, first * env.dt_s, np.nan)
    return {
        "terrain": terrain,
        "success": success.tolist(),
        "success_rate": float(success.mean()),
        "time_to_stop_s": time_to_stop.tolist(),
        "mean_time_to_stop_s": float(np.nanmean(time_to_stop)) if np.isfinite(time_to_stop).any() else None,
        "max_distance_m": distance.max(axis=0).tolist(),
        "ball_forward_m": travelled.tolist(),
        "mean_ball_forward_m": float(travelled.mean()),
        "mean_robot_forward_m": float(walked.mean()),
        "fall_fraction": float(out.fallen.any(axis=0).mean()),
    }
