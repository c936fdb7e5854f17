"""Batched model-field writes: the same models as one numpy assignment per field and env."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from dexdribbler.sim.cpu_backend import CpuBackend
from dexdribbler.sim.world import World, WorldCfg


def _every_field(backend: CpuBackend, env: int) -> dict[str, np.ndarray]:
    model = backend.models[env]
    names = [n for n in dir(model) if not n.startswith("_")]
    arrays = {n: getattr(model, n) for n in names}
    return {n: np.array(a) for n, a in arrays.items() if isinstance(a, np.ndarray)}


def test_batched_writes_change_exactly_the_indexed_elements() -> None:
    world = World(WorldCfg(), 3, seed=0, threads=1)
    model, idx = world.model, world.index
    batched = CpuBackend(model, 3, threads=1)
    reference = CpuBackend(model, 3, threads=1)
    rng = np.random.default_rng(0)
    ids = np.array([2, 0])
    updates = [
        ("body_mass", idx.base_body_id, rng.random(2)),
        ("body_ipos", idx.base_body_id, rng.random((2, 3))),
        ("geom_friction", (idx.foot_geom_ids, 0), rng.random((2, 4))),
        ("geom_solref", idx.foot_geom_ids, rng.random((2, 4, 2))),
        ("actuator_biasprm", (slice(None), 2), rng.random((2, model.nu))),
        ("dof_damping", np.array([idx.ball_qvel.start, idx.ball_qvel.start + 1]), rng.random((2, 1))),  # broadcast
        ("geom_rgba", idx.ball_geom_id, rng.random((2, 4)).astype(np.float32)),  # float32: the per-field path
    ]
    batched.set_model_fields(torch.as_tensor(ids), updates)
    for name, index, values in updates:
        reference.set_model_field(
            name, torch.as_tensor(ids), index, np.broadcast_to(values, (2, *np.shape(getattr(model, name)[index])))
        )
    for env in range(3):
        got, want = _every_field(batched, env), _every_field(reference, env)
        assert got.keys() == want.keys()
        for name in want:
            np.testing.assert_array_equal(got[name], want[name], err_msg=f"env {env} field {name}")
    assert (
        batched.get_model_field("body_mass", 1)[idx.base_body_id] == model.body_mass[idx.base_body_id]
    )  # env 1 untouched
    np.testing.assert_array_equal(batched.get_model_field("body_mass", 2)[idx.base_body_id], updates[0][2][0])
    world.close()


def test_batched_writes_name_a_bad_field() -> None:
    world = World(WorldCfg(), 2, seed=0, threads=1)
    with pytest.raises(ValueError, match=r"set_model_fields\('body_mass'\): 3 values for 2 envs"):
        world.backend.set_model_fields(torch.arange(2), [("body_mass", 1, np.zeros(3))])
    world.close()
