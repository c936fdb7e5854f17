"""Norms of many small vectors by elementwise operations.

On the CPU a reduction over a last dimension of 2 or 3 (``Tensor.norm(dim=-1)``) costs several
times an elementwise operation on the same tensors; the env computes a dozen such norms per
step for every env, so these forms matter for its throughput (docs/task.md).
"""

from __future__ import annotations

import torch


def planar_norm(vec_xy: torch.Tensor, keepdim: bool = False) -> torch.Tensor:
    """|v| of the xy vectors (..., 2) (only the first two values of the last dim are read):
    hypot(x, y), (...) or (..., 1) with ``keepdim``."""
    norm = torch.hypot(vec_xy[..., 0], vec_xy[..., 1])
    return norm[..., None] if keepdim else norm


def vector_norms(packed_xyz: torch.Tensor) -> torch.Tensor:
    """(..., 3 K) packed x, y, z of K vectors -> (..., K) |v|: the squares summed by three
    strided adds."""
    sq = packed_xyz.square()
    return (sq[..., 0::3] + sq[..., 1::3] + sq[..., 2::3]).sqrt()
