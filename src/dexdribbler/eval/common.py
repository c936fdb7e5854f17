"""What every experiment shares: resolving a policy (scripted, checkpoint or ONNX), the
evaluation env, batched rollouts under a command schedule, progress output.

Evaluation env: the training task of the policy's method on the requested terrain, with the
terminations switched off (a run lasts its full duration whatever happens; the metrics
judge it), no command resampling inside the env (the experiment sets the commands), and
the ball starting at rest. Seeds fix initial states, domain randomisation and commands, so
that every policy meets the same runs.
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict

from dexdribbler.learning.config import METHODS, eval_env_cfg
from dexdribbler.policies import SCRIPTED, Policy, scripted_policy
from dexdribbler.sim.backend import BACKENDS
from dexdribbler.sim.robots import get_robot
from dexdribbler.sim.terrains import TerrainCfg, available_terrains
from dexdribbler.tasks.commands import CommandCfg
from dexdribbler.tasks.config import DribbleEnvCfg
from dexdribbler.tasks.env import DribbleEnv
from dexdribbler.tasks.terminations import TerminationCfg
from dexdribbler.utils.threads import torch_threads

PAPER_TERRAINS = ("low", "mid", "high", "ramp", "gravel")
GUIDED = "guided:"
PUSHER = "pusher:"
"""Prefix of the hierarchical baseline: a locomotion policy commanded by the guidance
(``guidance/planner.py``)."""


@dataclass
class PolicySpec:
    """A policy to evaluate: its name in reports, where it comes from, its method, the physics
    backend it is evaluated on (``warp``: MuJoCo Warp on the GPU, task and policy on the CPU)
    and the robot it drives (a trained policy's own; ``--robot`` for scripted ones)."""

    name: str
    source: str
    method: str
    backend: str = "cpu"
    robot: str = "go1"
    state: dict | None = field(default=None, repr=False, compare=False)
    """The policy file's state (checkpoint, policy file or the walker of ``guided:``/``pusher:``)
    as :func:`resolve_policy_spec` read it, so that the file is read once for every terrain and
    protocol; None for scripted and ONNX policies (or a spec made by hand: then read when used)."""


def _trained_robot(state: dict) -> str:
    from dexdribbler.learning.checkpoint import migrate_train_cfg

    return str(migrate_train_cfg(state["train_cfg"])["env"]["world"].get("robot", "go1"))


def resolve_policy_spec(source: str, name: str | None = None, backend: str = "cpu", robot: str = "go1") -> PolicySpec:
    """Check a policy argument before any work: scripted name, ``guided:<locomotion policy>``,
    ``pretrained:NAME``, checkpoint, policy file or ONNX file. Scripted policies drive ``robot``;
    a trained one its own robot, which ``robot`` must then be if it is not the default."""
    if backend not in BACKENDS:
        raise ValueError(f"--backend must be one of {list(BACKENDS)}, got {backend!r}")
    get_robot(robot)  # an unknown name: one line listing the known ones
    if source in SCRIPTED:
        return PolicySpec(name or source, source, "dexdribbler", backend, robot)
    if source.startswith((GUIDED, PUSHER)):
        prefix = GUIDED if source.startswith(GUIDED) else PUSHER
        walker = source[len(prefix) :]
        state = _load_state(walker)
        if state["train_cfg"].get("task") != "locomotion":
            raise ValueError(
                f"{source!r}: the {prefix[:-1]} baseline commands a locomotion policy; {walker!r} is not one"
            )
        label = f"{prefix}{Path(walker).stem.removeprefix('pretrained:')}"
        own = _own_robot(source, _trained_robot(state), robot)
        return PolicySpec(name or label, source, "dexdribbler", backend, own, state)
    from dexdribbler.learning.policy_file import resolve

    path = Path(resolve(source))
    if not path.is_file():
        raise ValueError(
            f"policy {source!r} is neither a scripted policy {list(SCRIPTED)}, guided:/pusher:<locomotion policy>, "
            "pretrained:NAME nor an existing file"
        )
    if path.suffix == ".onnx":
        meta = onnx_policy_metadata(str(path), robot)
        if meta["method"] == "locomotion":
            raise ValueError(f"{source!r} is a locomotion policy: evaluate it with `eval track`")
        return PolicySpec(name or path.stem, source, str(meta["method"]), backend, str(meta["robot"]))
    state = _load_state(source)
    method = state["train_cfg"]["method"]
    if method not in METHODS:
        raise ValueError(f"checkpoint {source!r} has an unknown method {method!r}")
    if state["train_cfg"].get("task") == "locomotion":
        raise ValueError(f"{source!r} is a locomotion policy: evaluate it with `eval track`, or as guided:{source}")
    shipped = source.startswith("pretrained:")
    label = source.removeprefix("pretrained:") if shipped else f"{path.parent.name}/{path.stem}"
    own = _own_robot(source, _trained_robot(state), robot)
    return PolicySpec(name or f"{method}:{label}", source, method, backend, own, state)


def _own_robot(source: str, own: str, asked: str) -> str:
    if asked not in ("go1", own):
        raise ValueError(f"policy {source!r} drives the {own}, not the {asked} (--robot)")
    return own


def trained_robot(source: str, asked: str = "go1", state: dict | None = None) -> str:
    """The robot a checkpoint or policy file (of either task) drives; ``asked`` (``--robot``)
    must be it or the default (``state``: the file's state when the caller has read it)."""
    return _own_robot(source, _trained_robot(_load_state(source) if state is None else state), asked)


def _load_state(source: str) -> dict:
    """The checkpoint or policy file's state (a ``CheckpointError``, a ValueError, names why not)."""
    from dexdribbler.learning.checkpoint import load_checkpoint

    return load_checkpoint(source)


def onnx_metadata(path: str) -> dict[str, object]:
    """The metadata of an ONNX file; a file onnx cannot parse raises a ValueError naming it."""
    import onnx

    try:
        model = onnx.load(path)
        return {p.key: json.loads(p.value) for p in model.metadata_props}
    except Exception as err:
        raise ValueError(f"{path!r} is not a readable ONNX file ({type(err).__name__})") from err


def onnx_policy_metadata(path: str, robot: str = "go1") -> dict[str, object]:
    """The metadata of an exported dexdribbler policy (``robot``, ``--robot``, must be its robot
    or the default); a ValueError names the file when it is not one."""
    meta = onnx_metadata(path)
    if meta.get("format") != "dexdribbler-policy-1":
        raise ValueError(f"{path!r} is not a dexdribbler ONNX policy (no dexdribbler metadata)")
    return {**meta, "robot": _own_robot(path, str(meta.get("robot", "go1")), robot)}


def onnx_policy(path: str, env: DribbleEnv, meta: dict[str, object] | None = None) -> Policy:
    """An exported policy run by onnxruntime on the observation history of ``env`` (either
    task), which must have the observation layout and history length the file was exported for
    (``meta``: its :func:`onnx_policy_metadata` where the caller has read it)."""
    import onnxruntime as ort

    meta = onnx_policy_metadata(path) if meta is None else meta
    expected = [[n, sl.start, sl.stop] for n, sl in env.observation_layout()["policy_step"]]
    if meta["observation_step_layout"] != expected or meta["history_length"] != env.cfg.observations.history_length:
        raise ValueError(f"ONNX policy {path!r} was exported for another observation layout than this env")
    session = ort.InferenceSession(path, providers=["CPUExecutionProvider"])

    def act(obs: TensorDict) -> torch.Tensor:
        history = obs["policy"].cpu().numpy().astype(np.float32)
        return torch.from_numpy(session.run(["actions"], {"observation_history": history})[0])

    return act


def check_terrains(terrains: list[str]) -> None:
    unknown = [t for t in terrains if t not in available_terrains()]
    if unknown:
        raise ValueError(f"unknown terrain(s) {unknown}; available: {available_terrains()}")


EditCfg = Callable[[DribbleEnvCfg], DribbleEnvCfg]
"""Changes an evaluation env's config last (``make_eval_env``): a probe's other world."""


def make_eval_env(spec: PolicySpec, terrain: str, num_envs: int, seed: int, duration_s: float,
                  edit_cfg: EditCfg | None = None) -> DribbleEnv:  # fmt: skip
    """The evaluation env of ``spec``'s method on ``terrain`` (see module docstring);
    ``edit_cfg`` changes its config last (a probe's other world: a heavier ball, another DR range)."""
    base = eval_env_cfg(spec.method, terrain, spec.robot)
    world = dataclasses.replace(
        base.world,
        terrain=TerrainCfg(name=terrain),
        ball=dataclasses.replace(base.world.ball, init_speed_range_mps=0.0),
    )
    never = TerminationCfg(contact_force_n=math.inf, max_ball_distance_m=math.inf, max_ball_speed_mps=math.inf)
    cfg = dataclasses.replace(
        base,
        world=world,
        terminations=never,
        episode_length_s=duration_s + 1.0,
        commands=CommandCfg(resample_interval_s=duration_s + 1.0),
    )
    if edit_cfg is not None:
        cfg = edit_cfg(cfg)
    return DribbleEnv(cfg, num_envs, seed=seed, threads=None, backend=spec.backend)


PolicyFactory = Callable[[DribbleEnv], Policy]
"""Builds a policy object for an evaluation env: a policy written in Python (a planner, a
network of another framework) evaluated under the protocols without a policy file. It is
called once per run batch, after the env's initial state is set, as a loaded policy is."""


def load_eval_policy(spec: PolicySpec, env: DribbleEnv, seed: int, make_policy: PolicyFactory | None = None) -> Policy:
    """``spec``'s policy for ``env``, or ``make_policy(env)`` where one is given."""
    if make_policy is not None:
        return make_policy(env)
    if spec.source in SCRIPTED:
        return scripted_policy(spec.source, env, seed=seed)
    if spec.source.startswith((GUIDED, PUSHER)):
        from dexdribbler.guidance.planner import guided_policy

        return guided_policy(spec.source, env, state=spec.state)
    if spec.source.endswith(".onnx"):
        return onnx_policy(spec.source, env)
    from dexdribbler.learning.checkpoint import load_policy

    return load_policy(spec.source, env, state=spec.state)


@dataclass
class Rollout:
    """Per-step records of a batched run (numpy, shape (steps, N, ...))."""

    command_w: np.ndarray
    ball_pos_w: np.ndarray
    ball_vel_w: np.ndarray
    base_pos_w: np.ndarray
    fallen: np.ndarray  # (steps, N) bool: trunk, hip or thigh on the ground
    unstable_resets: int


def rollout(
    env: DribbleEnv,
    policy: Policy,
    commands: Callable[[int], torch.Tensor],
    steps: int,
    label: str = "",
    progress: bool = True,
    observe: Callable[[DribbleEnv, TensorDict], TensorDict] | None = None,
) -> Rollout:
    """Run ``steps`` control steps; ``commands(t)`` gives the (N, 2) world command at step t.

    ``observe`` may replace parts of the observation before the policy acts (perception in
    the loop: ``perception/evaluation.py``)."""
    records: dict[str, list[np.ndarray]] = {k: [] for k in ("command_w", "ball_pos_w", "ball_vel_w", "base_pos_w")}
    fallen = []
    obs = env.get_observations()
    start = time.perf_counter()
    for t in range(steps):
        with torch.inference_mode():
            env.command_w[:] = commands(t)
            obs = _observe_command(env, obs)
            if observe is not None:
                obs = observe(env, obs)
            actions = policy(obs)
        with torch_threads(1), torch.inference_mode():
            obs, _, _, _ = env.step(actions)
        s = env.world.snapshot(dtype=torch.float64)
        records["command_w"].append(env.command_w.cpu().numpy().copy())
        records["ball_pos_w"].append(s.ball_pos_w.cpu().numpy()[:, :2])
        records["ball_vel_w"].append(s.ball_vel_w.cpu().numpy()[:, :2])
        records["base_pos_w"].append(s.base_pos_w.cpu().numpy()[:, :2])
        fallen.append((s.ground_contact_force > 1.0).any(dim=1).cpu().numpy())  # the terrain, not the ball
        if progress and (t + 1) % max(1, steps // 10) == 0:
            rate = (t + 1) / (time.perf_counter() - start)
            eta = (steps - t - 1) / rate
            print(f"  {label} step {t + 1}/{steps} ({rate * env.num_envs:,.0f} env steps/s, ETA {eta:.0f} s)",
                  file=sys.stderr, flush=True)  # fmt: skip
    return Rollout(
        **{k: np.stack(v) for k, v in records.items()},
        fallen=np.stack(fallen),
        unstable_resets=env.world.unstable_resets,
    )


def _observe_command(env: DribbleEnv, obs: TensorDict) -> TensorDict:
    """Put the current command into the newest step of the policy history (the env wrote
    the previous one when it produced ``obs``)."""
    env.observe_command()
    obs["policy"] = env.history.reshape(env.num_envs, -1)
    return obs


def set_ball_ahead(env: DribbleEnv, distance_m: float, speed_mps: float = 0.0) -> torch.Tensor:
    """Put every ball ``distance_m`` in front of its robot, rolling forward at ``speed_mps``
    (0: at rest); returns the headings (N, 2)."""
    heading = env.world.place_ball_ahead(env.world.all_envs(), distance_m, speed_mps)
    return torch.from_numpy(heading).float()
