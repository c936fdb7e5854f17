"""The backend interface: the only thing that touches a physics engine.

Task code, the world and the evaluation talk to a :class:`Backend`; the CPU backend
(MuJoCo's C engine, batched over threads) and the GPU backend (MuJoCo Warp) implement it
from the same compiled ``MjModel``. Arrays are torch tensors on ``backend.device``; state
tensors are views of the backend's own buffers (no copies), valid until the next call that
changes them.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence

import mujoco
import numpy as np
import torch

FieldIndex = int | slice | tuple[int | slice | Sequence[int] | np.ndarray, ...] | np.ndarray

CONST_SOURCE_FIELDS: frozenset[str] = frozenset(
    {"body_mass", "body_inertia", "body_ipos", "body_iquat", "dof_armature", "qpos0"}
)
"""Model fields from which MuJoCo's compiler derives others (``mj_setConst``: ``body_subtreemass``,
``dof_M0``, ``dof_invweight0``, ``body_invweight0``, ...). After a write to any of them a backend
recomputes the derived fields of the written envs, so that each env's model is the one its
parameters would compile to (contact softness is scaled by the inverse weights: left at the
nominal values, a heavier ball slips instead of rolling)."""


class Backend(ABC):
    """Batched physics over ``num_envs`` copies of one model.

    Attributes:
        model: the compiled base model (read-only template of every env's model).
        num_envs: batch size.
        device: torch device of every tensor this backend returns.
    """

    model: mujoco.MjModel
    num_envs: int
    device: torch.device

    @property
    @abstractmethod
    def qpos(self) -> torch.Tensor:
        """(num_envs, nq) generalised positions after the last step."""

    @property
    @abstractmethod
    def qvel(self) -> torch.Tensor:
        """(num_envs, nv) generalised velocities after the last step."""

    @property
    @abstractmethod
    def sensordata(self) -> torch.Tensor:
        """(num_envs, substeps, nsensordata): sensors at every substep of the last step."""

    @property
    @abstractmethod
    def sim_time(self) -> torch.Tensor:
        """(num_envs,) simulated time since each env's last reset (s)."""

    @abstractmethod
    def set_state(
        self, env_ids: torch.Tensor, qpos: torch.Tensor, qvel: torch.Tensor, time: torch.Tensor | None = None
    ) -> None:
        """Set positions and velocities of a subset of envs; ``time`` None resets it to 0.

        Everything else in the physics state (actuator activations, mocap) returns to the
        model's defaults.
        """

    @abstractmethod
    def set_model_field(self, name: str, env_ids: torch.Tensor, index: FieldIndex, values: np.ndarray) -> None:
        """Set ``model.<name>[index]`` of each env in ``env_ids`` to ``values[i]``.

        ``values`` has shape (len(env_ids), *model.<name>[index].shape). A write to one of
        :data:`CONST_SOURCE_FIELDS` also recomputes the fields derived from it.
        """

    def set_model_fields(self, env_ids: torch.Tensor, updates: Sequence[tuple[str, FieldIndex, np.ndarray]]) -> None:
        """Several :meth:`set_model_field` writes for the same envs (backends may batch them)."""
        for name, index, values in updates:
            self.set_model_field(name, env_ids, index, values)

    @abstractmethod
    def get_model_field(self, name: str, env_id: int) -> np.ndarray:
        """A copy of ``model.<name>`` of one env."""

    @abstractmethod
    def step(self, ctrl: torch.Tensor, substeps: int) -> None:
        """Advance every env by ``substeps`` physics steps holding ``ctrl`` (num_envs, nu)."""

    @property
    def invalid(self) -> torch.Tensor | None:
        """(num_envs,) bool of envs the engine itself flagged in the last step (e.g. buffer
        overflows), or None where the engine flags nothing; the world resets them."""
        return None

    def synchronize(self) -> None:  # noqa: B027 - optional hook
        """Wait for queued device work (timing on asynchronous devices)."""

    def close(self) -> None:  # noqa: B027 - optional hook
        """Release threads or device memory."""

    def __enter__(self) -> Backend:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


BACKENDS: tuple[str, ...] = ("cpu", "warp")


def make_backend(
    name: str,
    model: mujoco.MjModel,
    num_envs: int,
    threads: int | None = None,
    device: str | None = None,
) -> Backend:
    """Create a backend by name.

    Args:
        name: ``cpu`` (MuJoCo's C engine on ``threads`` cores) or ``warp`` (MuJoCo Warp; the
            ``warp`` extra).
        device: the warp backend's Warp device (default ``cuda``; ``cpu`` runs Warp's CPU
            device, for tests). The cpu backend accepts only None or ``cpu``.
    """
    if num_envs < 1:
        raise ValueError(f"num_envs must be >= 1, got {num_envs}")
    if name == "cpu":
        if device not in (None, "cpu"):
            raise ValueError(f"the cpu backend runs on the CPU only, got device {device!r}; use --backend warp")
        from dexdribbler.sim.cpu_backend import CpuBackend

        return CpuBackend(model, num_envs, threads=threads)
    if name == "warp":
        from dexdribbler.sim.warp_backend import WarpBackend, WarpCfg

        return WarpBackend(model, num_envs, WarpCfg(device=device or "cuda"))
    raise ValueError(f"unknown backend {name!r}; available: {list(BACKENDS)}")


def host(tensor: torch.Tensor) -> np.ndarray:
    """A numpy view (CPU) or copy (GPU) of a backend tensor, in float64."""
    return tensor.detach().cpu().numpy().astype(np.float64, copy=False)


def host_rows(tensor: torch.Tensor, ids: np.ndarray) -> np.ndarray:
    """A float64 numpy copy of rows ``ids`` of a backend tensor (only those rows leave a GPU)."""
    if tensor.device.type == "cpu":
        return tensor.numpy()[ids].astype(np.float64)
    return host(tensor[torch.as_tensor(ids, device=tensor.device)])
