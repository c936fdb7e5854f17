"""GPU backend: MuJoCo Warp, every env one world of one batched model.

The same compiled ``MjModel`` as the CPU backend goes to ``mujoco_warp.put_model``; the
fields that domain randomisation writes (:data:`RANDOMIZED_FIELDS`) get a leading batch
dimension of ``num_envs`` so that each world has its own row (MuJoCo Warp indexes batched
fields by world id). State, controls, sensors and those model fields are torch views of the
Warp arrays (``warp.to_torch``: no copies), on the GPU for ``device="cuda"``.

A control step is ``substeps`` calls of ``mujoco_warp.step``, each followed by a copy of the
sensors into the (num_envs, substeps, nsensordata) buffer; on CUDA the whole loop is
captured once per substep count as a CUDA graph and replayed. Ball drag is joint damping of
the ball's horizontal dofs (``sim/ball.py``), so it acts in every substep as on the CPU.

Warp computes in float32 (the CPU backend in float64): state tensors are float32.
Worlds whose contact or constraint buffers overflowed are reported by :attr:`invalid`; the
world resets and counts them like diverged envs.

Import cost: this module imports ``warp`` and ``mujoco_warp`` (the ``warp`` extra) and is
only imported when the backend is selected. Warp compiles its kernels on first use and
caches them on disk (``~/.cache/warp``): the first run on a new machine takes about a
minute on a CPU, later runs start in seconds.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np
import torch

try:
    import mujoco_warp as mjw
    import warp as wp
except ImportError as exc:  # pragma: no cover - exercised without the extra installed
    raise ImportError(
        "the 'warp' backend needs MuJoCo Warp: pip install 'dexdribbler[warp]' "
        f"(mujoco-warp and warp-lang); import failed with: {exc}"
    ) from exc

from dexdribbler.sim.backend import CONST_SOURCE_FIELDS, Backend, FieldIndex

RANDOMIZED_FIELDS: tuple[str, ...] = (
    "body_mass",
    "body_ipos",
    "body_inertia",
    "geom_friction",
    "geom_solref",
    "actuator_gainprm",
    "actuator_biasprm",
    "dof_damping",
)
"""Model fields with one row per world (everything ``DomainRandomizer`` writes)."""

DERIVED_FIELDS: tuple[str, ...] = (
    "body_subtreemass",
    "body_invweight0",
    "dof_invweight0",
    "actuator_acc0",
    "cam_poscom0",
    "light_poscom0",
)
"""Fields ``mujoco_warp.set_const`` derives from the mass fields: one row per world too. (Of
MuJoCo's other derived fields, ``dof_length`` is unbatched in MuJoCo Warp and read only by its
sleep feature, off here; ``dof_M0`` does not exist there.)"""

FATAL_OVERFLOWS = int(
    mjw.OverflowType.NEFC
    | mjw.OverflowType.NJMAX_NNZ
    | mjw.OverflowType.BROADPHASE
    | mjw.OverflowType.NARROWPHASE
    | mjw.OverflowType.CCD
    | mjw.OverflowType.HFIELD
)
"""Overflows that make a world's step wrong (iteration limits are not among them)."""


@dataclass(frozen=True)
class WarpCfg:
    """MuJoCo Warp buffers and execution.

    Attributes:
        device: Warp device: ``cuda``, ``cuda:N`` or ``cpu`` (Warp's CPU device: for tests
            and debugging, much slower than the ``cpu`` backend).
        nconmax: contacts allocated per world (a Go1 trotting next to a ball has < 20).
        njmax: constraint rows allocated per world (pyramidal contacts: 4 rows each, plus
            joint limits).
        graph: capture the substep loop as a CUDA graph (None: on CUDA devices).
    """

    device: str = "cuda"
    nconmax: int = 48
    njmax: int = 256
    graph: bool | None = None


@wp.kernel
def _record_sensors(sensordata: wp.array2d(dtype=wp.float32), substep: int, out: wp.array3d(dtype=wp.float32)) -> None:
    world, i = wp.tid()
    out[world, substep, i] = sensordata[world, i]


def _torch_device(device: wp.context.Device) -> torch.device:
    return torch.device(f"cuda:{device.ordinal}") if device.is_cuda else torch.device("cpu")


def _check_device(name: str) -> wp.context.Device:
    if name.startswith("cuda") and not wp.is_cuda_available():
        raise RuntimeError(
            f"the 'warp' backend on device {name!r} needs an NVIDIA GPU with a CUDA driver, and Warp found "
            "none; use --backend cpu (MuJoCo's C engine on all cores) on this machine"
        )
    try:
        return wp.get_device(name)
    except (RuntimeError, ValueError) as exc:
        raise ValueError(f"unknown Warp device {name!r}; use cuda, cuda:N or cpu ({exc})") from exc


class WarpBackend(Backend):
    """Batched MuJoCo Warp worlds; see the module docstring."""

    def __init__(self, model: mujoco.MjModel, num_envs: int, cfg: WarpCfg | None = None) -> None:
        cfg = cfg or WarpCfg()
        for name in ("nconmax", "njmax"):
            if getattr(cfg, name) < 1:
                raise ValueError(f"WarpCfg.{name} must be >= 1, got {getattr(cfg, name)}")
        self.cfg = cfg
        self.model = model
        self.num_envs = num_envs
        self.wp_device = _check_device(cfg.device)
        self.device = _torch_device(self.wp_device)
        self.use_graph = self.wp_device.is_cuda if cfg.graph is None else (cfg.graph and self.wp_device.is_cuda)
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        with wp.ScopedDevice(self.wp_device):
            batched = dict.fromkeys(RANDOMIZED_FIELDS + DERIVED_FIELDS, num_envs)
            self.m = mjw.put_model(model, batch_sizes=batched)
            self.d = mjw.put_data(model, data, nworld=num_envs, nconmax=cfg.nconmax, njmax=cfg.njmax)
        self.fields = {name: wp.to_torch(getattr(self.m, name)) for name in RANDOMIZED_FIELDS + DERIVED_FIELDS}
        self._qpos = wp.to_torch(self.d.qpos)
        self._qvel = wp.to_torch(self.d.qvel)
        self._time = wp.to_torch(self.d.time)
        self._ctrl = wp.to_torch(self.d.ctrl)
        self._overflow = wp.to_torch(self.d.overflow)
        self._reset_rows = {
            name: wp.to_torch(getattr(self.d, name))
            for name in ("act", "qacc_warmstart", "qfrc_applied", "xfrc_applied", "mocap_pos", "mocap_quat")
            if getattr(self.d, name).size
        }
        # as mj_resetData: zero activations, warm start and applied forces; mocap bodies at the model's pose
        self._defaults = {
            name: rows[0].clone() if name.startswith("mocap") else torch.zeros_like(rows[0])
            for name, rows in self._reset_rows.items()
        }
        self._substeps = 0
        self._sensor_wp = wp.zeros((num_envs, 1, model.nsensordata), dtype=wp.float32, device=self.wp_device)
        self._sensor_t = wp.to_torch(self._sensor_wp)
        self._graphs: dict[int, object] = {}

    # ------------------------------------------------------------------ state views
    @property
    def qpos(self) -> torch.Tensor:
        return self._qpos

    @property
    def qvel(self) -> torch.Tensor:
        return self._qvel

    @property
    def sim_time(self) -> torch.Tensor:
        return self._time

    @property
    def sensordata(self) -> torch.Tensor:
        return self._sensor_t

    @property
    def invalid(self) -> torch.Tensor:
        """(num_envs,) bool: worlds whose buffers overflowed since their last reset."""
        return (self._overflow & FATAL_OVERFLOWS) != 0

    # ------------------------------------------------------------------ writes
    def _ids(self, env_ids: torch.Tensor) -> torch.Tensor:
        return torch.as_tensor(env_ids, dtype=torch.long).to(self.device)

    def set_state(
        self, env_ids: torch.Tensor, qpos: torch.Tensor, qvel: torch.Tensor, time: torch.Tensor | None = None
    ) -> None:
        ids = self._ids(env_ids)
        self._qpos[ids] = qpos.to(self.device, torch.float32)
        self._qvel[ids] = qvel.to(self.device, torch.float32)
        self._time[ids] = 0.0 if time is None else time.to(self.device, torch.float32)
        for name, rows in self._reset_rows.items():
            rows[ids] = self._defaults[name]
        self._overflow[ids] = 0

    def _field(self, name: str) -> torch.Tensor:
        if name not in self.fields:
            raise ValueError(
                f"model field {name!r} is not batched in the warp backend; batched fields: {list(RANDOMIZED_FIELDS)}"
            )
        return self.fields[name]

    @staticmethod
    def _index(index: FieldIndex, device: torch.device) -> tuple[object, ...]:
        parts = index if isinstance(index, tuple) else (index,)
        return tuple(
            torch.as_tensor(p, dtype=torch.long, device=device) if isinstance(p, np.ndarray) else p for p in parts
        )

    def set_model_field(self, name: str, env_ids: torch.Tensor, index: FieldIndex, values: np.ndarray) -> None:
        self.set_model_fields(env_ids, [(name, index, values)])

    def set_model_fields(self, env_ids: torch.Tensor, updates: Sequence[tuple[str, FieldIndex, np.ndarray]]) -> None:
        ids = self._ids(env_ids)
        rows: dict[str, torch.Tensor] = {}
        for name, index, values in updates:
            if len(values) != len(ids):
                raise ValueError(f"set_model_fields({name!r}): {len(values)} values for {len(ids)} envs")
            if name not in rows:
                rows[name] = self._field(name)[ids]
            value = torch.as_tensor(np.asarray(values), dtype=torch.float32, device=self.device)
            rows[name][(slice(None), *self._index(index, self.device))] = value
        for name, block in rows.items():
            self.fields[name][ids] = block
        if CONST_SOURCE_FIELDS.intersection(rows):
            # every world at once (the others recompute to the values they have)
            with wp.ScopedDevice(self.wp_device):
                mjw.set_const(self.m, self.d)

    def get_model_field(self, name: str, env_id: int) -> np.ndarray:
        if name in self.fields:
            return self.fields[name][env_id].cpu().numpy().astype(np.float64)
        return np.array(getattr(self.model, name))

    # ------------------------------------------------------------------ stepping
    def _buffers(self, substeps: int) -> None:
        if substeps != self._substeps:
            self._substeps = substeps
            shape = (self.num_envs, substeps, self.model.nsensordata)
            self._sensor_wp = wp.zeros(shape, dtype=wp.float32, device=self.wp_device)
            self._sensor_t = wp.to_torch(self._sensor_wp)
            self._graphs.clear()

    def _substep_loop(self) -> None:
        for k in range(self._substeps):
            mjw.step(self.m, self.d)
            wp.launch(
                _record_sensors,
                dim=(self.num_envs, self.model.nsensordata),
                inputs=[self.d.sensordata, k],
                outputs=[self._sensor_wp],
                device=self.wp_device,
            )

    def _advance(self) -> None:
        with wp.ScopedDevice(self.wp_device):
            if not self.wp_device.is_cuda:
                self._substep_loop()
                return
            # torch writes controls and resets on its stream, Warp steps on its own: order them
            torch_stream = wp.stream_from_torch(torch.cuda.current_stream(self.device))
            warp_stream = wp.get_stream(self.wp_device)
            warp_stream.wait_stream(torch_stream)
            graph = self._graphs.get(self._substeps)
            if not self.use_graph:
                self._substep_loop()
            elif graph is None:
                self._substep_loop()  # this step, run eagerly: it also compiles every kernel
                with wp.ScopedCapture() as capture:  # records the loop, runs nothing
                    self._substep_loop()
                self._graphs[self._substeps] = capture.graph
            else:
                wp.capture_launch(graph)
            torch_stream.wait_stream(warp_stream)

    def step(self, ctrl: torch.Tensor, substeps: int) -> None:
        if ctrl.shape != (self.num_envs, self.model.nu):
            raise ValueError(f"ctrl must have shape {(self.num_envs, self.model.nu)}, got {tuple(ctrl.shape)}")
        if substeps < 1:
            raise ValueError(f"substeps must be >= 1, got {substeps}")
        self._buffers(substeps)
        self._ctrl.copy_(ctrl.detach().to(self.device, torch.float32))
        self._advance()

    def synchronize(self) -> None:
        wp.synchronize_device(self.wp_device)
        if self.device.type == "cuda":
            torch.cuda.synchronize(self.device)
