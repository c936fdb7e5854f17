"""Checkpoints: written atomically, validated on load, with everything a resume needs.

A checkpoint holds the actor (with estimator and normalisers), the critic, the optimiser
(with the adaptive learning rate), the iteration, the RNG states of torch, numpy (the
world) and the env's generators (torch; numpy for the observation noise), the training
config and the observation layout, and of a warm start (``train --init``) the critic warm-up's
length, the new input columns, the anchor (``learning/anchor.py``) and the new columns'
statistics while they are still gathered (``EstimatorPPO.fresh_state``). A file that is not a dexdribbler checkpoint, is
truncated, or was trained for another method or observation layout gets a clear error.
"""

from __future__ import annotations

import dataclasses
import pickle
import typing
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import torch

from dexdribbler.utils.atomic import atomic_path

FORMAT = "dexdribbler-checkpoint-1"
TRAIN_CFG_SCHEMA = 2
"""What a saved TrainCfg's values mean, kept as its ``"schema"`` key (files without it: 1).
2 (2026-12-21): a DR ball-mass range of None is the paper's scaled to the ball and a range is
used as given; under 1 the range (0.2, 0.4) kg meant the scaled one (:func:`migrate_train_cfg`)."""

SAFE_GLOBALS = [
    np._core.multiarray._reconstruct,
    np.ndarray,
    np.dtype,
    *(type(np.dtype(t)) for t in ("uint32", "uint64", "int64", "float32", "float64", "bool")),
    slice,
]
"""What a checkpoint may hold besides tensors and plain data (numpy RNG states, layout slices):
``torch.load(weights_only=True)`` refuses everything else, so loading never runs pickle code."""


class CheckpointError(ValueError):
    """A checkpoint that cannot be used, with the reason."""


def save_checkpoint(path: str | Path, state: dict[str, Any]) -> None:
    """``torch.save`` to a temporary file beside ``path``, then an atomic rename."""
    with atomic_path(path) as tmp:
        torch.save({"format": FORMAT, **state}, tmp)


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """Load and check the format; raises :class:`CheckpointError` with the reason. Accepts a
    policy file (``learning/policy_file.py``, read as plain data) and ``pretrained:NAME``
    too: their state has the actor, configs and layout, no optimiser."""
    from dexdribbler.learning.policy_file import read_policy_file, resolve

    try:
        path = Path(resolve(str(path)))
    except ValueError as err:
        raise CheckpointError(str(err)) from err
    if not path.is_file():
        raise CheckpointError(f"checkpoint {str(path)!r} does not exist")
    if not zipfile.is_zipfile(path):  # torch.save has written zip archives since torch 1.6
        raise CheckpointError(f"checkpoint {str(path)!r} is corrupted or not a torch file (not a zip archive)")
    policy = read_policy_file(path)
    if policy is not None:
        return policy
    try:
        with torch.serialization.safe_globals(SAFE_GLOBALS):
            state = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as err:
        if zipfile.is_zipfile(path) and ("Weights only load failed" in str(err) or "Unsupported" in str(err)):
            found = str(err).split("GLOBAL ", 1)[-1].split(" ", 1)[0] if "GLOBAL " in str(err) else "pickle opcodes"
            raise CheckpointError(
                f"checkpoint {str(path)!r} refused: it holds {found} outside the allow-list of tensors, numpy "
                "arrays and plain data (loading it could run code)"
            ) from err
        raise CheckpointError(f"checkpoint {str(path)!r} is corrupted or not a torch file: {err}") from err
    except (RuntimeError, EOFError, zipfile.BadZipFile, OSError) as err:
        raise CheckpointError(f"checkpoint {str(path)!r} is corrupted or not a torch file: {err}") from err
    if not isinstance(state, dict) or state.get("format") != FORMAT:
        raise CheckpointError(f"{str(path)!r} is not a dexdribbler checkpoint (format {FORMAT!r})")
    return state


def check_compatible(state: dict[str, Any], method: str, layout: dict[str, list], path: str | Path) -> None:
    """The checkpoint must be of the same method and observation layout as the env."""
    if state["train_cfg"]["method"] != method:
        raise CheckpointError(
            f"checkpoint {str(path)!r} was trained with method {state['train_cfg']['method']!r}, not {method!r}"
        )
    saved = {k: [(n, (s.start, s.stop)) for n, s in v] for k, v in state["layout"].items()}
    now = {k: [(n, (s.start, s.stop)) for n, s in v] for k, v in layout.items()}
    if saved != now:
        raise CheckpointError(f"checkpoint {str(path)!r} has another observation layout than this env")


def config_dict(cfg: object) -> dict[str, Any]:
    """A dataclass config as plain data (for checkpoints and summaries)."""
    return dataclasses.asdict(cfg)  # type: ignore[call-overload]


def dataclass_from_dict(cls: type, data: dict[str, Any]) -> Any:
    """Rebuild a (nested) config dataclass from :func:`config_dict` output: nested dataclass
    fields from their dicts, lists back to tuples; keys this version does not know are
    dropped, fields an older file lacks keep their defaults."""
    hints = typing.get_type_hints(cls)
    kwargs = {}
    for f in dataclasses.fields(cls):
        if f.name not in data:
            continue
        value, kind = data[f.name], hints[f.name]
        if dataclasses.is_dataclass(kind) and isinstance(value, dict):
            value = dataclass_from_dict(kind, value)  # type: ignore[arg-type]
        elif isinstance(value, list):
            value = tuple(value)
        kwargs[f.name] = value
    return cls(**kwargs)


_TOP_LEVEL_ENV_KEYS = ("kickoff", "guidance", "rewards", "terminations", "commands")


def migrate_train_cfg(data: dict[str, Any]) -> dict[str, Any]:
    """A saved TrainCfg in today's layout and meaning. Checkpoints and policy files written
    before ``TrainCfg.env`` (2026-12-20) kept the dribbling env's options at the top level
    (``terrain``, ``shaping``, ``kickoff``, ``guidance``, ``rewards``, ``terminations``,
    ``commands``) on top of the stage's defaults; they move into ``env`` unchanged. In files of
    schema 1 (:data:`TRAIN_CFG_SCHEMA`) a DR ball-mass range of (0.2, 0.4) kg was scaled to the
    robot's ball; it becomes None, which means that now (the NAO's ball: [0.029, 0.059] kg)."""
    data = _env_layout(data)
    randomization = data["env"].get("world", {}).get("randomization", {})
    if data.get("schema", 1) < 2 and tuple(randomization.get("ball_mass_kg") or ()) == (0.2, 0.4):
        world = {**data["env"]["world"], "randomization": {**randomization, "ball_mass_kg": None}}
        data = {**data, "env": {**data["env"], "world": world}}
    return {**data, "schema": TRAIN_CFG_SCHEMA}


def _env_layout(data: dict[str, Any]) -> dict[str, Any]:
    if "env" in data:
        return data
    from dexdribbler.learning.config import stage_env

    env = config_dict(stage_env())
    env.update({key: data[key] for key in _TOP_LEVEL_ENV_KEYS if key in data})
    env["world"]["terrain"]["name"] = data.get("terrain", "flat")
    env["shaping"]["mode"] = data.get("shaping", "preset")
    kept = {k: v for k, v in data.items() if k not in (*_TOP_LEVEL_ENV_KEYS, "terrain", "shaping")}
    return {**kept, "env": env}


def train_cfg_from_state(state: dict[str, Any], **overrides: Any):
    """The TrainCfg a checkpoint was trained with, with ``overrides`` applied."""
    from dexdribbler.learning.config import TrainCfg

    saved = migrate_train_cfg(state["train_cfg"])
    return dataclasses.replace(dataclass_from_dict(TrainCfg, saved), **{"resume": None, **overrides})


def restore_actor(state: dict[str, Any], env: Any, path: str | Path, device: str = "cpu"):
    """The checkpoint's actor (with estimator and normalisers), built for ``env``, in eval mode."""
    from dexdribbler.learning.build import build_algorithm

    cfg = train_cfg_from_state(state, num_envs=env.num_envs, device=device)
    check_compatible(state, cfg.method, env.observation_layout(), path)
    actor = build_algorithm(env, cfg, multi_gpu=None).actor
    try:
        actor.load_state_dict(state["actor"])
    except RuntimeError as err:
        raise CheckpointError(f"checkpoint {str(path)!r} does not fit these networks: {err}") from err
    return actor.eval()


def load_policy(path: str | Path, env: Any, device: str = "cpu", state: dict[str, Any] | None = None):
    """A deterministic policy from a checkpoint, for play and evaluation (``state``: the file's
    :func:`load_checkpoint` state when the caller has read it already)."""
    actor = restore_actor(load_checkpoint(path) if state is None else state, env, path, device)

    def policy(obs: Any) -> torch.Tensor:
        with torch.inference_mode():
            return actor(obs.to(device))

    return policy
