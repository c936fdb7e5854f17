"""``dexdribbler bench train``: end-to-end training throughput, broken down.

Runs a few PPO iterations of the chosen preset and reports env steps per second including
learning, and where the time goes: physics (the world's batched MuJoCo step), env logic
(observations, rewards, guidance, resets: the rest of ``env.step``), inference (actor and
critic forward passes during the rollout) and update (PPO + estimator epochs). With
``--profile-update`` one more iteration follows the measured ones, its update under the torch
profiler, and that update's CPU time is split into matrix products (``aten::mm``/``addmm``/``bmm``,
forward and backward), the activations (ELU and its gradient) and the rest (mini-batch gathering,
distributions, losses, Adam, normalisers, bf16's casts): what bf16 speeds up and what it does not.
"""

from __future__ import annotations

import json
import tempfile
import time
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, Literal

from dexdribbler.learning.config import ModelCfg, PPOCfg, TrainCfg, cpu_ppo, on_robot, stage_env
from dexdribbler.utils.compile import COMPILE_DEFAULT

if TYPE_CHECKING:
    from dexdribbler.learning.runner import Trainer


@dataclass
class BenchTrainCfg:
    """Options of ``dexdribbler bench train``.

    Attributes:
        task: ``dribble`` or ``locomotion``.
        method: preset (dribbling).
        robot: robot (go1, cassie, nao).
        num_envs: parallel envs.
        iterations: measured iterations (after one warm-up iteration).
        threads: physics threads (default: all cores).
        device: network device.
        backend: physics backend (cpu or warp; warp needs ``--device cuda``).
        ppo: PPO settings (default: the CPU profile).
        model: network settings, as in training (``--model.actor-input current``: the locomotion
            recipe's actor; ``auto`` is ``history`` here, where nothing is warm-started).
        compile: compile the env's step math, as training does (the compile falls in the warm-up).
        precision: network arithmetic as in training (``auto``, ``fp32``, ``bf16``), or
            ``compare``: fp32 and bf16 one after the other in this process, with the update's
            speed-up.
        profile_update: after the measured iterations, run one more whose update runs under the
            torch profiler, and split its CPU time by operator class (:func:`update_profile_s`;
            the measured iterations' times are not profiled; CPU only: on a GPU the CPU times
            are kernel launches).
        json: print one JSON object.
    """

    task: Literal["dribble", "locomotion"] = "dribble"
    method: str = "dexdribbler"
    robot: str = "go1"
    num_envs: int = 1024
    iterations: int = 3
    threads: int | None = None
    device: str = "cpu"
    backend: Literal["cpu", "warp"] = "cpu"
    ppo: PPOCfg = field(default_factory=cpu_ppo)
    model: ModelCfg = field(default_factory=ModelCfg)
    compile: bool = COMPILE_DEFAULT
    precision: Literal["auto", "fp32", "bf16", "compare"] = "auto"
    profile_update: bool = False
    json: bool = False

    def __post_init__(self) -> None:
        if self.profile_update and (self.device != "cpu" or self.backend != "cpu"):
            raise ValueError(
                f"--profile-update splits CPU time: it needs --device cpu --backend cpu, got {self.device!r}, "
                f"{self.backend!r}"
            )


MATMUL_OPS = ("aten::mm", "aten::addmm", "aten::bmm", "aten::baddbmm")
ACTIVATION_OPS = tuple(
    f"aten::{name}"
    for act in ("elu", "relu", "tanh", "silu", "gelu", "sigmoid", "leaky_relu", "selu")
    for name in (act, f"{act}_backward")
) + ("aten::threshold_backward",)  # (ReLU's gradient)


def update_profile_s(events: list[tuple[str, float]]) -> dict[str, float]:
    """(operator name, self CPU time in s) pairs -> the seconds in ``matmul`` (:data:`MATMUL_OPS`),
    ``activation`` (:data:`ACTIVATION_OPS`) and ``other`` (the rest), and their ``total`` (self
    times: no operator counted twice)."""
    split = {"matmul": 0.0, "activation": 0.0, "other": 0.0}
    for name, seconds in events:
        split["matmul" if name in MATMUL_OPS else "activation" if name in ACTIVATION_OPS else "other"] += seconds
    return {**split, "total": sum(split.values())}


def _profile_one_update(trainer: Trainer) -> dict[str, float]:
    """:func:`update_profile_s` of the update of one more training iteration of ``trainer``, with
    ``profiled_update_s``: that update's wall time under the profiler."""
    from torch.profiler import ProfilerActivity, profile

    alg, profiles, wall = trainer.alg, [], []
    update = alg.update

    def profiled() -> dict:
        with profile(activities=[ProfilerActivity.CPU]) as prof:
            start = time.perf_counter()
            result = update()
            wall.append(time.perf_counter() - start)
        profiles.append(prof)
        return result

    alg.update = profiled  # type: ignore[method-assign]
    try:
        trainer.cfg.iterations += 1
        trainer.learn()
    finally:
        alg.update = update  # type: ignore[method-assign]
    split = update_profile_s([(e.key, e.self_cpu_time_total / 1e6) for p in profiles for e in p.key_averages()])
    return {**split, "profiled_update_s": sum(wall)}


def run_bench_train(cfg: BenchTrainCfg) -> dict[str, object]:
    if cfg.precision == "compare":
        results = {p: _run(cfg, p) for p in ("fp32", "bf16")}
        speedup = (
            results["fp32"]["breakdown_s_per_iteration"]["update"]
            / results["bf16"]["breakdown_s_per_iteration"]["update"]
        )  # type: ignore[index]
        result = {**results["bf16"], "precision": "compare", "fp32": results["fp32"], "update_speedup_bf16": speedup}
        if cfg.profile_update:
            fp32, bf16 = (results[p]["update_profile"] for p in ("fp32", "bf16"))
            classes = ("matmul", "activation", "other")  # the profiled iteration's operator classes
            result["profile_speedup_bf16"] = {k: fp32[k] / bf16[k] for k in classes if bf16[k] > 0}  # type: ignore[index]
        return result
    return _run(cfg, cfg.precision)


def _run(cfg: BenchTrainCfg, precision: str) -> dict[str, object]:
    from dexdribbler.learning.runner import Trainer

    if cfg.iterations < 1:
        raise ValueError(f"--iterations must be >= 1, got {cfg.iterations}")
    with tempfile.TemporaryDirectory() as tmp:
        train = TrainCfg(
            task=cfg.task, method=cfg.method, num_envs=cfg.num_envs, iterations=cfg.iterations + 1,
            threads=cfg.threads, device=cfg.device, backend=cfg.backend, log_dir=tmp, ppo=cfg.ppo, model=cfg.model,
            save_interval=10**6, compile=cfg.compile, precision=precision, init="none",  # type: ignore[arg-type]
            env=on_robot(stage_env(), cfg.robot),
        )  # fmt: skip
        trainer = Trainer(train, quiet=True)
        timers = trainer.env.timers
        trainer.cfg.iterations = 1
        trainer.learn()  # warm-up
        timers.reset()
        trainer.cfg.iterations = cfg.iterations + 1
        start = time.perf_counter()
        rows = trainer.learn()[1:]
        wall = time.perf_counter() - start
        physics_s = timers.seconds["World.step (physics + world bookkeeping)"]
        profile = _profile_one_update(trainer) if cfg.profile_update else None
        compiled = trainer.env.math_compiled
        resolved = trainer.precision
        malloc = trainer.malloc
        trainer.close()
    steps = cfg.iterations * cfg.num_envs * cfg.ppo.num_steps_per_env
    env_s = sum(r["env_s"] for r in rows)
    return {
        "env_steps_per_s": steps / wall,
        "seconds_per_iteration": wall / cfg.iterations,
        "breakdown_s_per_iteration": {
            "physics": physics_s / cfg.iterations,
            "env_logic": (env_s - physics_s) / cfg.iterations,
            "inference": sum(r["inference_s"] for r in rows) / cfg.iterations,
            "update": sum(r["update_s"] for r in rows) / cfg.iterations,
        },
        "compiled": compiled,
        "precision": resolved,
        "malloc": malloc,
        "update_s_per_iteration": sum(r["update_s"] for r in rows) / cfg.iterations,
        "update_profile": profile,
        "settings": asdict(cfg),
    }


def main(cfg: BenchTrainCfg) -> dict[str, object]:
    result = run_bench_train(cfg)
    if cfg.json:
        print(json.dumps(result))
    else:
        compare = "update_speedup_bf16" in result
        runs = {"fp32": result["fp32"], "bf16": result} if compare else {result["precision"]: result}
        for precision, run in runs.items():
            b = run["breakdown_s_per_iteration"]  # type: ignore[index]
            print(f"{run['env_steps_per_s']:.0f} env steps/s end to end ({precision}); per iteration (s): "
                  + ", ".join(f"{k} {v:.2f}" for k, v in b.items()))  # type: ignore[union-attr]  # fmt: skip
        for precision, run in runs.items() if cfg.profile_update else ():
            split = run["update_profile"]  # type: ignore[index]
            print(f"profiled update ({precision}), operators' CPU time (s): "
                  + ", ".join(f"{k} {v:.2f}" for k, v in split.items()))  # type: ignore[union-attr]  # fmt: skip
        if compare:
            print(f"update {result['update_speedup_bf16']:.2f}x faster in bf16 than fp32")
        if "profile_speedup_bf16" in result:
            print("bf16 speed-up by operator class: "
                  + ", ".join(f"{k} {v:.2f}x" for k, v in result["profile_speedup_bf16"].items()))  # type: ignore[union-attr]  # fmt: skip
    return result
