"""CPU backend: MuJoCo's C engine, batched over a persistent thread pool.

Stepping goes through ``mujoco.rollout`` (one call per control step: every env advances
``substeps`` physics steps with its own ``MjModel`` copy, which is how per-env domain
randomisation reaches the engine). The state buffer is one float64 array (num_envs, nstate)
in MuJoCo's ``mjSTATE_FULLPHYSICS`` layout; ``qpos``, ``qvel`` and ``sim_time`` are torch
views of it, so reading state costs no copy.
"""

from __future__ import annotations

import copy
import os
from collections.abc import Sequence

import mujoco
import numpy as np
import torch
from mujoco import rollout

from dexdribbler.sim.backend import CONST_SOURCE_FIELDS, Backend, FieldIndex
from dexdribbler.sim.model_writes import FlatModelWriter

STATE_SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS


def state_offsets(model: mujoco.MjModel, spec: int = STATE_SPEC) -> dict[str, slice]:
    """Where time, qpos and qvel sit in a state vector of ``spec`` (MuJoCo's bit order)."""
    offsets: dict[str, slice] = {}
    start = 0
    for bit in range(mujoco.mjtState.mjNSTATE.value):
        element = 1 << bit
        if not spec & element:
            continue
        size = mujoco.mj_stateSize(model, element)
        offsets[mujoco.mjtState(element).name] = slice(start, start + size)
        start += size
    return offsets


def default_threads() -> int:
    """All cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


class CpuBackend(Backend):
    """Batched MuJoCo (C) on CPU threads; see the module docstring."""

    def __init__(self, model: mujoco.MjModel, num_envs: int, threads: int | None = None) -> None:
        threads = default_threads() if threads is None else threads
        if threads < 1:
            raise ValueError(f"threads must be >= 1, got {threads}")
        self.model = model
        self.num_envs = num_envs
        self.threads = threads
        self.device = torch.device("cpu")
        self.models = [copy.copy(model) for _ in range(num_envs)]
        self._views: dict[str, list[np.ndarray]] = {}
        self._writer = FlatModelWriter(self.models)
        self._datas = [mujoco.MjData(model) for _ in range(threads)]
        self._pool = rollout.Rollout(nthread=threads if threads > 1 else 0)
        self.nstate = mujoco.mj_stateSize(model, STATE_SPEC)
        offsets = state_offsets(model)
        self._time = offsets["mjSTATE_TIME"]
        self._qpos = offsets["mjSTATE_QPOS"]
        self._qvel = offsets["mjSTATE_QVEL"]
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        self._template = np.empty(self.nstate)
        mujoco.mj_getState(model, data, self._template, STATE_SPEC)
        self._state = np.tile(self._template, (num_envs, 1))
        self._state_t = torch.from_numpy(self._state)
        self._substeps = 0
        self._out_state = np.empty((num_envs, 0, self.nstate))
        self._out_sensor = np.zeros((num_envs, 1, model.nsensordata))  # replaced at the first step
        self._sensor_t = torch.from_numpy(self._out_sensor)
        self._ctrl = np.zeros((num_envs, 0, model.nu))
        self._chunk = max(1, num_envs // (threads * 10))

    @property
    def qpos(self) -> torch.Tensor:
        return self._state_t[:, self._qpos]

    @property
    def qvel(self) -> torch.Tensor:
        return self._state_t[:, self._qvel]

    @property
    def sim_time(self) -> torch.Tensor:
        return self._state_t[:, self._time.start]

    @property
    def sensordata(self) -> torch.Tensor:
        return self._sensor_t

    def set_state(
        self, env_ids: torch.Tensor, qpos: torch.Tensor, qvel: torch.Tensor, time: torch.Tensor | None = None
    ) -> None:
        ids = np.asarray(env_ids.cpu(), dtype=np.int64)
        self._state[ids] = self._template
        self._state[ids, self._qpos] = np.asarray(qpos.cpu(), dtype=np.float64)
        self._state[ids, self._qvel] = np.asarray(qvel.cpu(), dtype=np.float64)
        self._state[ids, self._time.start] = 0.0 if time is None else np.asarray(time.cpu(), dtype=np.float64)

    def set_model_field(self, name: str, env_ids: torch.Tensor, index: FieldIndex, values: np.ndarray) -> None:
        ids = np.asarray(env_ids.cpu(), dtype=np.int64)
        values = np.asarray(values)
        if len(values) != len(ids):
            raise ValueError(f"set_model_field({name!r}): {len(values)} values for {len(ids)} envs")
        views = self._field_views(name)
        for value, env in zip(values, ids, strict=True):
            views[env][index] = value
        if name in CONST_SOURCE_FIELDS:
            self._set_const(ids)

    def set_model_fields(self, env_ids: torch.Tensor, updates: Sequence[tuple[str, FieldIndex, np.ndarray]]) -> None:
        """One fancy assignment per env for all float64 fields (``sim/model_writes.py``); other
        fields one assignment per field and env."""
        ids = np.asarray(env_ids.cpu(), dtype=np.int64)
        for name, _, values in updates:
            if len(values) != len(ids):
                raise ValueError(f"set_model_fields({name!r}): {len(values)} values for {len(ids)} envs")
        batched, single = [], []
        for update in updates:
            (batched if self._writer.supports(update[0]) else single).append(update)
        if batched:
            self._writer.write(ids, batched)
            if any(name in CONST_SOURCE_FIELDS for name, _, _ in batched):
                self._set_const(ids)
        for name, index, values in single:
            self.set_model_field(name, env_ids, index, values)

    def _set_const(self, ids: np.ndarray) -> None:
        """``mj_setConst`` on the models of ``ids`` (about 30 us an env; the scratch data of the
        first thread, which the next rollout overwrites)."""
        data = self._datas[0]
        for env in ids:
            mujoco.mj_setConst(self.models[env], data)

    def _field_views(self, name: str) -> list[np.ndarray]:
        """Every env's array ``name`` (views into the models' memory, which lives as long as
        the models), looked up once: the attribute lookup costs as much as the write."""
        views = self._views.get(name)
        if views is None:
            views = self._views[name] = [getattr(m, name) for m in self.models]
        return views

    def get_model_field(self, name: str, env_id: int) -> np.ndarray:
        return np.array(getattr(self.models[env_id], name))

    def _buffers(self, substeps: int) -> None:
        if substeps != self._substeps:
            self._substeps = substeps
            self._out_state = np.empty((self.num_envs, substeps, self.nstate))
            self._out_sensor = np.zeros((self.num_envs, substeps, self.model.nsensordata))
            self._sensor_t = torch.from_numpy(self._out_sensor)
            last = self._ctrl[:, -1:] if self._ctrl.shape[1] else np.zeros((self.num_envs, 1, self.model.nu))
            self._ctrl = np.ascontiguousarray(np.repeat(last, substeps, axis=1))

    def _rollout(self) -> None:
        self._pool.rollout(
            self.models,
            self._datas,
            self._state,
            self._ctrl,
            nstep=self._substeps,
            state=self._out_state,
            sensordata=self._out_sensor,
            skip_checks=True,
            chunk_size=self._chunk,
        )

    def step(self, ctrl: torch.Tensor, substeps: int) -> None:
        if ctrl.shape != (self.num_envs, self.model.nu):
            raise ValueError(f"ctrl must have shape {(self.num_envs, self.model.nu)}, got {tuple(ctrl.shape)}")
        self._buffers(substeps)
        self._ctrl[:] = ctrl.detach().cpu().numpy()[:, None, :]
        self._rollout()
        np.copyto(self._state, self._out_state[:, -1])

    def close(self) -> None:
        self._pool.close()
