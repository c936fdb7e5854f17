"""Batched writes of model fields into per-env ``MjModel`` copies.

Each env of the CPU backend has its own ``MjModel`` (that is how per-env domain
randomisation reaches ``mujoco.rollout``). A reset writes a dozen fields of every reset env;
one numpy assignment per field and env costs more than the values are worth. MuJoCo keeps all
arrays of a model in one buffer, and copies of a model share its layout, so every field element
sits at the same offset from a reference element in every copy. :class:`FlatModelWriter` keeps,
per env, one float64 view over the part of that buffer that holds the written fields and turns
a list of ``(name, index, values)`` updates into one fancy assignment per env.

Only float64 (``mjtNum``) fields take this path; :meth:`FlatModelWriter.supports` says which.
The layout is checked for every env when a view is built (a copy with another layout raises).
"""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np

from dexdribbler.sim.backend import FieldIndex

Update = tuple[str, FieldIndex, np.ndarray]


def _index_key(index: object) -> object:
    """A hashable stand-in for a field index (ints, slices, index arrays and tuples of them)."""
    if isinstance(index, np.ndarray):
        return ("array", index.shape, index.tobytes())
    if isinstance(index, slice):
        return ("slice", index.start, index.stop, index.step)
    if isinstance(index, tuple):
        return tuple(_index_key(i) for i in index)
    return index


def _address(array: np.ndarray) -> int:
    return int(array.__array_interface__["data"][0])


class FlatModelWriter:
    """One flat float64 view per env model over the span of the fields written so far."""

    def __init__(self, models: Sequence[mujoco.MjModel]) -> None:
        self.models = models
        self._names: set[str] = set()
        self._supported: dict[str, bool] = {}
        self._views: list[np.ndarray] = []
        self._field_offsets: dict[str, int] = {}  # element offset of each field from the view's start
        self._plans: dict[tuple, tuple[np.ndarray, list[tuple[int, ...]]]] = {}  # updates -> offsets, shapes

    def supports(self, name: str) -> bool:
        """True for a C-contiguous float64 field (the fields this writer can batch); looked up once
        per name."""
        known = self._supported.get(name)
        if known is None:
            array = getattr(self.models[0], name, None)
            ok = isinstance(array, np.ndarray) and array.dtype == np.float64 and array.flags.c_contiguous
            known = self._supported[name] = bool(ok)
        return known

    def write(self, env_ids: np.ndarray, updates: Sequence[Update]) -> None:
        """``model.<name>[index] = values[row]`` for every update and every env ``env_ids[row]``
        (values broadcast to the indexed shape, as numpy assignment would)."""
        n = len(env_ids)
        key = tuple((name, _index_key(index)) for name, index, _ in updates)
        plan = self._plans.get(key)
        if plan is None:
            self._cover({name for name, _, _ in updates})
            elements = [self._elements(name, index) for name, index, _ in updates]
            plan = self._plans[key] = (np.concatenate([e.reshape(-1) for e in elements]), [e.shape for e in elements])
        flat_offsets, shapes = plan
        rows = np.concatenate(
            [
                np.broadcast_to(np.asarray(values, dtype=np.float64), (n, *shape)).reshape(n, -1)
                for (_, _, values), shape in zip(updates, shapes, strict=True)
            ],
            axis=1,
        )
        for row, env in enumerate(env_ids):
            self._views[env][flat_offsets] = rows[row]

    def _elements(self, name: str, index: FieldIndex) -> np.ndarray:
        """Offsets (in the view) of the elements ``model.<name>[index]``, in its shape."""
        field = getattr(self.models[0], name)
        positions = np.arange(field.size, dtype=np.int64).reshape(field.shape)[index]
        return self._field_offsets[name] + np.asarray(positions)

    def _cover(self, names: set[str]) -> None:
        """(Re)build the views when ``names`` adds fields outside the current span."""
        if names <= self._names:
            return
        for name in names:
            if not self.supports(name):
                raise ValueError(f"model field {name!r} is not a contiguous float64 array; use set_model_field")
        self._names |= names
        first = self.models[0]
        start = min(_address(getattr(first, n)) for n in self._names)
        end = max(_address(getattr(first, n)) + getattr(first, n).nbytes for n in self._names)
        base_name = min(self._names, key=lambda n: _address(getattr(first, n)))
        relative = {n: _address(getattr(first, n)) - start for n in self._names}
        if any(r % 8 for r in relative.values()):
            raise RuntimeError(f"model fields {sorted(self._names)} are not 8-byte aligned against each other")
        self._field_offsets = {n: r // 8 for n, r in relative.items()}
        self._plans.clear()
        count = (end - start) // 8
        views = []
        for env, model in enumerate(self.models):
            base = getattr(model, base_name)
            origin = _address(base)
            for n in self._names:
                if _address(getattr(model, n)) - origin != relative[n]:
                    raise RuntimeError(f"model of env {env} has another memory layout than env 0 (field {n!r})")
            views.append(np.lib.stride_tricks.as_strided(base.reshape(-1), shape=(count,), strides=(8,)))
        self._views = views
