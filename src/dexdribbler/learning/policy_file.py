"""Policy files: what a trained policy needs to act, small, loaded without running code.

A policy file holds the actor (networks, the estimator and every normaliser), the training
and env configs and the observation layout: tensors and plain data only, so ``torch.load``
reads it with ``weights_only=True`` (no pickle code runs). No critic, no optimiser state.
Weight matrices are stored in float16 and read back as float32 (3 MB instead of 6 MB for the
paper's actor and estimator); normalisers, biases and the action std stay float32; actions agree
with the checkpoint's within 2e-3 (``tests/learning/test_policy_file.py``).
Shipped files live in ``dexdribbler/pretrained/`` beside ``manifest.json``, which gives each
file's SHA-256 (checked on every load), the command that trained it and its evaluation
figures; ``pretrained:NAME`` names them wherever a policy or a checkpoint is accepted.
"""

from __future__ import annotations

import hashlib
import json
from importlib import resources
from pathlib import Path
from typing import Any

import torch

from dexdribbler.utils.atomic import atomic_path

FORMAT = "dexdribbler-policy-1"
PREFIX = "pretrained:"


def _plain_layout(layout: dict[str, list]) -> dict[str, list[list]]:
    return {group: [[name, sl.start, sl.stop] for name, sl in blocks] for group, blocks in layout.items()}


def layout_slices(layout: dict[str, list]) -> dict[str, list[tuple[str, slice]]]:
    """The layout with slices (policy files store [name, start, stop])."""
    return {group: [(b[0], slice(b[1], b[2])) for b in blocks] for group, blocks in layout.items()}


def write_policy_file(checkpoint: dict[str, Any], out: str | Path) -> str:
    """Write the acting part of a checkpoint state to ``out``; returns its SHA-256."""
    state = {
        "format": FORMAT,
        "actor": {k: _compact(k, v) for k, v in checkpoint["actor"].items()},
        "train_cfg": checkpoint["train_cfg"],
        "env_cfg": checkpoint["env_cfg"],
        "layout": _plain_layout(checkpoint["layout"]),
        "iteration": int(checkpoint["iteration"]),
    }
    with atomic_path(out) as tmp:
        torch.save(state, tmp)
    return sha256(out)


def _compact(name: str, value: torch.Tensor) -> torch.Tensor:
    """float16 for weight matrices, float32 for everything else."""
    value = value.detach().cpu().clone()
    if value.dtype == torch.float32 and value.dim() == 2 and "normalizer" not in name:
        return value.half()
    return value


def sha256(path: str | Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def manifest() -> dict[str, dict[str, Any]]:
    """The shipped policies: name -> {file, sha256, command, figures}."""
    text = resources.files("dexdribbler.pretrained").joinpath("manifest.json").read_text()
    return json.loads(text)


def resolve(source: str) -> str:
    """A ``pretrained:NAME`` source -> the verified file's path; any other source unchanged."""
    if not source.startswith(PREFIX):
        return source
    name = source[len(PREFIX) :]
    shipped = manifest()
    if name not in shipped:
        raise ValueError(f"unknown pretrained policy {name!r}; shipped: {sorted(shipped)}")
    path = Path(str(resources.files("dexdribbler.pretrained").joinpath(shipped[name]["file"])))
    if not path.is_file():
        raise ValueError(f"pretrained policy {name!r}: file {path} is missing from the package")
    digest = sha256(path)
    if digest != shipped[name]["sha256"]:
        raise ValueError(f"pretrained policy {name!r}: checksum {digest[:12]}... does not match the manifest")
    return str(path)


def read_policy_file(path: str | Path) -> dict[str, Any] | None:
    """The state of a policy file (layout with slices), or None when ``path`` is not one."""
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception:
        return None
    if not isinstance(state, dict) or state.get("format") != FORMAT:
        return None
    actor = {k: v.float() if v.dtype == torch.float16 else v for k, v in state["actor"].items()}
    return {**state, "actor": actor, "layout": layout_slices(state["layout"])}
