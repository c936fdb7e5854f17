"""bf16 autocast of the network bodies: resolution, and an update that matches fp32."""

from __future__ import annotations

import copy
from pathlib import Path

import pytest
import torch

from dexdribbler.learning.precision import bf16_supported, resolve_precision
from dexdribbler.learning.progress import IterationStats
from dexdribbler.learning.runner import Trainer
from tests.learning.helpers import tiny_cfg


def test_precision_resolves_by_what_the_device_has() -> None:
    assert resolve_precision("fp32", "cpu") == "fp32"
    assert resolve_precision("auto", "cpu") == ("bf16" if bf16_supported("cpu") else "fp32")
    with pytest.raises(ValueError, match="--precision"):
        resolve_precision("fp16", "cpu")


@pytest.mark.skipif(not bf16_supported("cpu"), reason="this CPU has no native bf16")
def test_one_bf16_update_matches_fp32_on_a_fixed_batch(tmp_path: Path) -> None:
    trainer = Trainer(tiny_cfg(tmp_path, task="locomotion", precision="fp32", num_envs=32), quiet=True)
    alg = trainer.alg
    alg.train_mode()
    stats = IterationStats(trainer.env.num_envs, "cpu", trainer.env.dt_s)
    stats.begin()
    trainer.collect(trainer.env.get_observations(), stats)
    storage, weights = copy.deepcopy(alg.storage), copy.deepcopy((alg.actor.state_dict(), alg.critic.state_dict()))
    optimiser = copy.deepcopy(alg.optimizer.state_dict())
    fp32 = alg.update()
    after_fp32 = [p.detach().clone() for p in alg.actor.parameters()]
    # the same batch, weights and optimiser, in bf16
    alg.storage = storage
    alg.actor.load_state_dict(weights[0])
    alg.critic.load_state_dict(weights[1])
    alg.optimizer.load_state_dict(optimiser)
    alg.learning_rate = trainer.cfg.ppo.learning_rate
    from dexdribbler.learning.precision import autocast_bodies

    handles = autocast_bodies(alg.actor, "cpu") + autocast_bodies(alg.critic, "cpu")
    alg.refresh_old_policy = True
    bf16 = alg.update()
    for handle in handles:
        handle.remove()
    for name in ("value", "estimator"):
        assert bf16[name] == pytest.approx(fp32[name], rel=0.01), name
    assert abs(bf16["surrogate"] - fp32["surrogate"]) < 0.01
    before = [weights[0][name] for name, _ in alg.actor.named_parameters()]
    moved = torch.cat([(a - b).flatten() for a, b in zip(after_fp32, before, strict=True)])
    moved_bf16 = torch.cat([(a.detach() - b).flatten() for a, b in zip(alg.actor.parameters(), before, strict=True)])
    # both updates move the weights the same way (Adam's normalised steps of tiny gradients
    # differ most; the same direction within about 25 degrees)
    assert torch.nn.functional.cosine_similarity(moved, moved_bf16, dim=0) > 0.9
    assert moved_bf16.norm() == pytest.approx(moved.norm().item(), rel=0.2)
    trainer.close()


def test_the_update_profile_splits_matrix_products_from_activations_and_the_rest() -> None:
    from torch.profiler import ProfilerActivity, profile

    from dexdribbler.bench.train import update_profile_s

    net = torch.nn.Sequential(torch.nn.Linear(64, 256), torch.nn.ELU(), torch.nn.Linear(256, 8))
    x = torch.randn(4096, 64)
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        net(x).pow(2).mean().backward()
    events = [(e.key, e.self_cpu_time_total / 1e6) for e in prof.key_averages()]
    split = update_profile_s(events)
    assert split["matmul"] > 0 and split["activation"] > 0 and split["other"] > 0
    assert split["total"] == pytest.approx(sum(seconds for _, seconds in events))
    assert split["matmul"] + split["activation"] + split["other"] == pytest.approx(split["total"])
    assert update_profile_s([("aten::mm", 2.0), ("aten::elu_backward", 1.0), ("aten::index", 0.5)]) == {
        "matmul": 2.0, "activation": 1.0, "other": 0.5, "total": 3.5,
    }  # fmt: skip


@pytest.mark.slow
def test_bench_train_profiles_one_more_update_after_the_measured_ones() -> None:
    from dexdribbler.bench.train import BenchTrainCfg, run_bench_train

    result = run_bench_train(
        BenchTrainCfg(task="locomotion", num_envs=16, iterations=1, threads=1, compile=False, precision="fp32",
                      profile_update=True)
    )  # fmt: skip
    split = result["update_profile"]
    # self times: no operator counted twice (their sum stays within the profiled update's wall time; the
    # operators' total times, nested, would add up to more)
    assert split["matmul"] > 0 and 0.3 * split["profiled_update_s"] < split["total"] <= 1.1 * split["profiled_update_s"]
    with pytest.raises(ValueError, match="--profile-update splits CPU time"):
        BenchTrainCfg(device="cuda", profile_update=True)
