"""Mixed precision for the networks: bf16 autocast with fp32 master weights.

On CPUs with AVX-512 BF16 / AMX (and on CUDA GPUs with bf16) the matrix products of the
actor, estimator and critic run in bfloat16 under ``torch.autocast``; the weights, the
optimiser state, the action distribution (log-probabilities and PPO ratios) and every loss
stay float32. Only the MLP bodies are autocast (forward hooks on the ``mlp`` and
``estimator`` modules, outputs cast back to float32), so a checkpoint is the same in either
precision. Measured on 2 cores: the whole PPO update 1.91x faster in bf16 with AMX and 1.92x
with AVX-512 BF16 alone, where its matrix products gain about 2x and the rest nothing
(docs/learning.md, ``dexdribbler bench train --precision compare --profile-update``).
"""

from __future__ import annotations

from typing import Literal

import torch
from torch import nn

Precision = Literal["auto", "fp32", "bf16"]


def bf16_supported(device: str) -> bool:
    """Whether ``device`` computes bf16 matrix products natively."""
    if device.startswith("cuda"):
        return torch.cuda.is_available() and torch.cuda.is_bf16_supported()
    return bool(torch.cpu._is_avx512_bf16_supported() or torch.cpu._is_amx_tile_supported())


def resolve_precision(precision: str, device: str) -> Literal["fp32", "bf16"]:
    """``auto`` -> bf16 where :func:`bf16_supported`, else fp32; ``bf16`` needs support."""
    if precision not in ("auto", "fp32", "bf16"):
        raise ValueError(f"--precision must be auto, fp32 or bf16, got {precision!r}")
    if precision == "auto":
        return "bf16" if bf16_supported(device) else "fp32"
    if precision == "bf16" and not bf16_supported(device):
        raise ValueError(f"--precision bf16: device {device!r} has no native bf16 (use auto or fp32)")
    return precision  # type: ignore[return-value]


def autocast_bodies(model: nn.Module, device: str) -> list[torch.utils.hooks.RemovableHandle]:
    """Run the ``mlp`` and ``estimator`` submodules of ``model`` under bf16 autocast, their
    outputs float32. Returns the hook handles (``handle.remove()`` restores fp32)."""
    device_type = "cuda" if device.startswith("cuda") else "cpu"
    handles = []
    for name in ("mlp", "estimator"):
        module = getattr(model, name, None)
        if module is None:
            continue
        contexts: list[torch.autocast] = []

        def enter(_module: nn.Module, _inputs: object, contexts: list = contexts) -> None:
            context = torch.autocast(device_type, dtype=torch.bfloat16)
            context.__enter__()
            contexts.append(context)

        def leave(_module: nn.Module, _inputs: object, output: torch.Tensor, contexts: list = contexts) -> torch.Tensor:
            contexts.pop().__exit__(None, None, None)
            return output.float()

        handles += [module.register_forward_pre_hook(enter), module.register_forward_hook(leave)]
    return handles
