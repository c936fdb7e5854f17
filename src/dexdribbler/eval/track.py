"""Velocity tracking of a locomotion policy (``dexdribbler eval track``).

Protocol: per terrain, ``num_runs`` runs of ``duration_s`` (20 s) with the full DR table,
``commands_per_run`` (4) body-velocity commands each, drawn as in training (vx, vy, yaw rate
uniform in [-1, 1], a share of stand-still commands) from the evaluation seed, the same for
every policy. Terminations are off; a run falls when the trunk, a hip or a thigh touches the
ground (> 1 N), and its steps after the fall are not scored. Figures: the mean over scored
steps of |v_xy - c_xy| (yaw frame, m/s) and |w_z - c_w| (rad/s), and the share of runs that
fell. The goal of the shipped policy: 0.2 m/s, 0.3 rad/s and 5 % on ``mid``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from dexdribbler.policies import Policy
from dexdribbler.sim.terrains import available_terrains
from dexdribbler.tasks.locomotion import (
    LocomotionEnv,
    VelocityCommandCfg,
    locomotion_cfg,
    sample_velocity_commands,
    yaw_frame_velocity,
)
from dexdribbler.tasks.terminations import TerminationCfg
from dexdribbler.utils.threads import torch_threads

TRACK_TERRAINS = ("mid", "low", "high", "ramp", "gravel")


@dataclass
class EvalTrackCfg:
    """``dexdribbler eval track``.

    Attributes:
        policy: zero, stand, random, a checkpoint (.pt), a policy file, ``pretrained:NAME`` or an
            exported policy (.onnx, ``dexdribbler export``).
        terrain: the terrain of the headline figures (and of the JSON's top level).
        terrains: every terrain of the report (the headline one first if listed).
        num_runs: runs per terrain, in one batch.
        duration_s: length of a run.
        commands_per_run: commands per run, evenly spaced.
        seed: evaluation seed (initial states, DR, commands); training used seeds 0-9.
        robot: robot of a scripted policy (go1, cassie, nao); a trained policy drives its own.
        out: report folder (track.json, summary.md, track.png).
        json: print the headline figures as one JSON object on stdout.
    """

    policy: str = "pretrained:go1_locomotion"
    terrain: str = "mid"
    terrains: tuple[str, ...] = TRACK_TERRAINS
    num_runs: int = 100
    duration_s: float = 20.0
    commands_per_run: int = 4
    seed: int = 1000
    robot: str = "go1"
    out: str = "eval_track"
    json: bool = False

    def __post_init__(self) -> None:
        unknown = [t for t in (self.terrain, *self.terrains) if t not in available_terrains()]
        if unknown:
            raise ValueError(f"unknown terrain(s) {unknown}; available: {available_terrains()}")
        for name in ("num_runs", "commands_per_run"):
            if getattr(self, name) < 1:
                raise ValueError(f"--{name.replace('_', '-')} must be >= 1, got {getattr(self, name)}")
        if self.duration_s <= 0:
            raise ValueError(f"--duration-s must be > 0, got {self.duration_s}")


def make_track_env(terrain: str, num_runs: int, seed: int, duration_s: float, robot: str = "go1") -> LocomotionEnv:
    """The locomotion task of ``robot`` on ``terrain`` without terminations or command resampling."""
    base = locomotion_cfg(terrain, robot=robot)
    cfg = dataclasses.replace(
        base,
        episode_length_s=duration_s + 1.0,
        terminations=TerminationCfg(
            contact_force_n=math.inf, max_ball_distance_m=math.inf, max_ball_speed_mps=math.inf
        ),
        locomotion=dataclasses.replace(
            base.locomotion,
            velocity_commands=dataclasses.replace(
                base.locomotion.velocity_commands, resample_interval_s=duration_s + 1.0
            ),
        ),
    )
    return LocomotionEnv(cfg, num_runs, seed=seed)


def _scripted() -> tuple[str, ...]:
    from dexdribbler.policies import SCRIPTED

    return tuple(SCRIPTED)


def _trained_state(source: str) -> dict | None:
    """A trained policy's checkpoint or policy-file state, read once; None for a scripted or
    an exported (ONNX) one."""
    from dexdribbler.learning.checkpoint import load_checkpoint

    return None if source in _scripted() or source.endswith(".onnx") else load_checkpoint(source)


def _track_policy(
    source: str, robot: str, state: dict | None, seed: int
) -> tuple[str, Callable[[LocomotionEnv], Policy]]:
    """The robot ``source`` drives and a builder of its policy in a track env (scripted, ONNX or
    a checkpoint / policy file whose ``state`` was read; ``seed``: a scripted policy's)."""
    from dexdribbler.eval.common import onnx_policy, onnx_policy_metadata, trained_robot
    from dexdribbler.learning.checkpoint import load_policy
    from dexdribbler.policies import scripted_policy

    if source.endswith(".onnx"):
        meta = onnx_policy_metadata(source, robot)
        if meta["method"] != "locomotion":
            raise ValueError(f"{source!r} is a dribbling policy ({meta['method']}): evaluate it with `eval ate`")
        return str(meta["robot"]), lambda env: onnx_policy(source, env, meta)
    if state is None:
        return robot, lambda env: scripted_policy(source, env, seed=seed)
    return trained_robot(source, robot, state), lambda env: load_policy(source, env, state=state)


def run_track(source: str, terrain: str, num_runs: int, seed: int, duration_s: float = 20.0,
              commands_per_run: int = 4, robot: str = "go1",
              state: dict | None = None) -> dict[str, object]:  # fmt: skip
    """Track a command schedule on ``terrain``; the figures of the module docstring. A trained
    policy is evaluated on its own robot, a scripted one on ``robot``; the commands scale with it.
    ``state``: a trained policy's file as read by :func:`_trained_state` (read here if None)."""
    state = _trained_state(source) if state is None else state
    robot, make_policy = _track_policy(source, robot, state, seed)
    env = make_track_env(terrain, num_runs, seed, duration_s, robot)
    policy = make_policy(env)
    schedule = sample_velocity_commands(
        commands_per_run * num_runs, VelocityCommandCfg(), torch.Generator().manual_seed(seed),
        speed_scale=env.robot.speed_scale,
    ).reshape(commands_per_run, num_runs, 3)  # fmt: skip
    steps = round(duration_s / env.dt_s)
    per_command = math.ceil(steps / commands_per_run)
    command_slots = slice(env.step_obs_dim - 3, env.step_obs_dim)
    lin_err, yaw_err, fallen = [], [], []
    obs = env.get_observations()
    for t in range(steps):
        with torch.inference_mode():
            env.velocity_command[:] = schedule[t // per_command]
            env.observation_history.set_latest(command_slots, env.velocity_command)  # the command now
            obs["policy"] = env.history.reshape(env.num_envs, -1)
            actions = policy(obs)
        with torch_threads(1), torch.inference_mode():
            obs, _, _, _ = env.step(actions)
        s = env.world.snapshot()
        v_yaw = yaw_frame_velocity(s.base_lin_vel_w, s.yaw)
        lin_err.append((v_yaw - env.velocity_command[:, :2]).norm(dim=1).numpy())
        yaw_err.append((s.base_ang_vel_b[:, 2] - env.velocity_command[:, 2]).abs().numpy())
        fallen.append((s.ground_contact_force > 1.0).any(dim=1).numpy())
    env.close()
    fell = np.logical_or.accumulate(np.array(fallen), axis=0)  # (steps, N): fallen by step t
    scored = ~fell
    lin, yaw = np.array(lin_err), np.array(yaw_err)
    return {
        "terrain": terrain,
        "robot": env.robot.name,
        "lin_vel_error_mps": float(lin[scored].mean()) if scored.any() else math.nan,
        "yaw_rate_error_radps": float(yaw[scored].mean()) if scored.any() else math.nan,
        "fall_rate": float(fell[-1].mean()),
        "mean_command_speed_mps": float(schedule[..., :2].norm(dim=-1).mean()),
        "unstable_resets": int(env.world.unstable_resets),
    }


def eval_track(cfg: EvalTrackCfg) -> dict:
    import json

    from dexdribbler.utils.atomic import writable_folder, write_json_atomic, write_text_atomic

    out = writable_folder(cfg.out)
    terrains = [cfg.terrain, *[t for t in cfg.terrains if t != cfg.terrain]]
    results = {}
    state = _trained_state(cfg.policy)  # the policy file read once for all terrains
    for terrain in terrains:
        results[terrain] = run_track(
            cfg.policy, terrain, cfg.num_runs, cfg.seed, cfg.duration_s, cfg.commands_per_run, cfg.robot, state
        )
        if not cfg.json:
            r = results[terrain]
            print(f"{terrain:7s} |v-c| {r['lin_vel_error_mps']:.3f} m/s  |w-c| {r['yaw_rate_error_radps']:.3f} rad/s"
                  f"  falls {r['fall_rate']:.1%}", flush=True)  # fmt: skip
    head = results[cfg.terrain]
    settings = {k: v for k, v in dataclasses.asdict(cfg).items() if k not in ("json", "out")}
    report = {**{k: head[k] for k in ("lin_vel_error_mps", "yaw_rate_error_radps", "fall_rate")},
              "settings": settings, "terrains": results}  # fmt: skip
    write_json_atomic(out / "track.json", report)
    rows = ["| terrain | mean abs(v - c) (m/s) | mean abs(w - c) (rad/s) | falls |", "|---|---|---|---|"]
    rows += [f"| {t} | {r['lin_vel_error_mps']:.3f} | {r['yaw_rate_error_radps']:.3f} | {r['fall_rate']:.1%} |"
             for t, r in results.items()]  # fmt: skip
    write_text_atomic(out / "summary.md", f"# Velocity tracking of `{cfg.policy}`\n\n" + "\n".join(rows) + "\n")
    _plot(results, out / "track.png", cfg.policy)
    if cfg.json:
        print(json.dumps(report, sort_keys=True))
    return report


def _plot(results: dict[str, dict], path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from dexdribbler.utils.atomic import atomic_path

    names = list(results)
    fig, axes = plt.subplots(1, 3, figsize=(11, 3.2), constrained_layout=True)
    for ax, key, label in zip(axes, ("lin_vel_error_mps", "yaw_rate_error_radps", "fall_rate"),
                              ("mean |v - c| (m/s)", "mean |w - c| (rad/s)", "fall rate"), strict=True):  # fmt: skip
        ax.bar(names, [results[n][key] for n in names], color="tab:blue")
        ax.set_title(label)
    fig.suptitle(title)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)
