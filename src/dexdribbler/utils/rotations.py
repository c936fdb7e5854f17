"""Rotations and angles, the one place for the frame math (world, yaw and body frames).

Quaternions are (w, x, y, z) as MuJoCo stores them; the yaw frame is the world frame turned by
the body's heading; xy helpers act on (N, ..., 2) batches.
"""

from __future__ import annotations

import math

import torch


def quat_rotate_inverse(quat_wxyz: torch.Tensor, vec_w: torch.Tensor) -> torch.Tensor:
    """Rotate world vectors into the frame of unit quaternions (w, x, y, z): R^T v."""
    w, xyz = quat_wxyz[..., :1], quat_wxyz[..., 1:]
    t = 2.0 * torch.cross(xyz, vec_w, dim=-1)
    return vec_w - w * t + torch.cross(xyz, t, dim=-1)


def yaw_from_quat(quat_wxyz: torch.Tensor) -> torch.Tensor:
    """Heading (rad) of unit quaternions (w, x, y, z)."""
    w, x, y, z = quat_wxyz.unbind(-1)
    return torch.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def rotate_xy(angle: torch.Tensor, vec_xy: torch.Tensor) -> torch.Tensor:
    """xy vectors (N, ..., 2) turned by ``angle`` (N,) or (N, 1, ...) rad: x' + i y' = e^(i angle) (x + i y),
    one complex product (fewer operations than the cos/sin form on the CPU, eagerly); compiled
    (``utils/compile.py``), x' = x cos - y sin, y' = x sin + y cos, which fuses."""
    if torch.compiler.is_compiling():
        angle = angle.reshape(*angle.shape, *([1] * (vec_xy.dim() - 1 - angle.dim())))
        cos, sin = torch.cos(angle), torch.sin(angle)
        x, y = vec_xy[..., 0], vec_xy[..., 1]
        return torch.stack([x * cos - y * sin, x * sin + y * cos], dim=-1)
    turn = torch.polar(torch.ones_like(angle), angle)
    turn = turn.reshape(*turn.shape, *([1] * (vec_xy.dim() - 1 - turn.dim())))
    if not vec_xy.is_contiguous() or vec_xy.storage_offset() % 2:  # a complex view needs aligned pairs
        vec_xy = vec_xy.clone(memory_format=torch.contiguous_format)
    return torch.view_as_real(torch.view_as_complex(vec_xy) * turn)


def rotate_yaw_inverse(yaw: torch.Tensor, vec_xy: torch.Tensor) -> torch.Tensor:
    """World xy vectors into the yaw frame, R(-yaw) v; vec_xy (N, ..., 2), yaw (N,)."""
    return rotate_xy(-yaw, vec_xy)


def rotate_yaw(yaw: torch.Tensor, vec_xy: torch.Tensor) -> torch.Tensor:
    """Yaw-frame xy vectors (N, ..., 2) into the world frame, R(yaw) v."""
    return rotate_xy(yaw, vec_xy)


def wrap_to_pi(angle: torch.Tensor) -> torch.Tensor:
    return torch.remainder(angle + math.pi, 2 * math.pi) - math.pi
