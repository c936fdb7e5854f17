"""Where one PPO update of the fp32 locomotion recipe spends its time (docs/experiments/2026-12-21-malloc.md).

Builds the recipe's trainer (2048 envs x 24 steps, one mirrored epoch of 4 mini-batches, the
current-step actor), collects one rollout, and times one update with the page faults and the
kernel time it cost; ``--profile`` adds torch.profiler's table of operators. First a
micro-benchmark: ``x + 1`` on a 24,576 x 512 fp32 tensor (50 MB) into a new tensor and into an
existing one. Run it as glibc comes with ``DEXDRIBBLER_SYSTEM_MALLOC=1`` in front.

    python scripts/update_profile.py [--profile]
"""

from __future__ import annotations

import dataclasses
import json
import resource
import sys
import tempfile
import time

import torch

from dexdribbler.learning.config import TrainCfg
from dexdribbler.learning.runner import Trainer


def _ms(f, n: int = 10) -> float:
    f()
    start = time.perf_counter()
    for _ in range(n):
        f()
    return (time.perf_counter() - start) / n * 1e3


def main(profile: bool) -> dict[str, object]:
    with tempfile.TemporaryDirectory() as tmp:
        base = TrainCfg()
        ppo = dataclasses.replace(base.ppo, num_learning_epochs=1, num_mini_batches=4, symmetry_augmentation=True)
        model = dataclasses.replace(base.model, actor_input="current", init_noise_std=0.5)
        cfg = dataclasses.replace(base, task="locomotion", num_envs=2048, iterations=1, log_dir=tmp, ppo=ppo,
                                  model=model, save_interval=10**6, init="none", precision="fp32")  # fmt: skip
        trainer = Trainer(cfg, quiet=True)  # decides the malloc setting of this process
        x, out = torch.ones(24576, 512), torch.empty(24576, 512)
        add_new, add_into = _ms(lambda: x + 1), _ms(lambda: torch.add(x, 1, out=out))
        trainer.alg.train_mode()
        trainer.stats.begin()
        trainer.collect(trainer.env.get_observations(), trainer.stats)
        before, start = resource.getrusage(resource.RUSAGE_SELF), time.perf_counter()
        if profile:
            from torch.profiler import ProfilerActivity
            from torch.profiler import profile as torch_profile

            with torch_profile(activities=[ProfilerActivity.CPU]) as prof:
                trainer.alg.update()
        else:
            trainer.alg.update()
        wall, after = time.perf_counter() - start, resource.getrusage(resource.RUSAGE_SELF)
        malloc = trainer.malloc
        trainer.close()
    if profile:
        print(prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=15))
    return {
        "malloc": malloc,
        "add_into_new_tensor_ms": add_new,
        "add_into_existing_tensor_ms": add_into,
        "update_s": wall,
        "update_page_faults": after.ru_minflt - before.ru_minflt,
        "update_kernel_s": after.ru_stime - before.ru_stime,
    }


if __name__ == "__main__":
    print(json.dumps(main("--profile" in sys.argv[1:])))
