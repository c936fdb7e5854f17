"""The training loop: rollouts, PPO + estimator updates, logging, checkpoints, resume,
multi-process training.

Built on rsl-rl-lib's pieces (models, rollout storage, GAE, PPO state) with our own loop, so
that it can print what a dribbling run needs (steps/s, ETA, reward, ball tracking error,
fall rate), keep the last K and the best checkpoints atomically, resume with RNG states, and
run torch.distributed on CPU (gloo) as well as on GPUs (NCCL, launched by ``torchrun``).
"""

from __future__ import annotations

import contextlib
import math
import os
import shutil
import signal
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from dexdribbler.learning.anchor import anchor_weight, frozen_copy
from dexdribbler.learning.build import apply_curricula, build_algorithm, make_env, resolve_actor_input
from dexdribbler.learning.checkpoint import (
    TRAIN_CFG_SCHEMA,
    CheckpointError,
    check_compatible,
    config_dict,
    load_checkpoint,
    save_checkpoint,
)
from dexdribbler.learning.config import TrainCfg
from dexdribbler.learning.precision import autocast_bodies, resolve_precision
from dexdribbler.learning.progress import IterationStats, format_progress, write_curves
from dexdribbler.learning.run_folder import RunLock, prepare_run_dir
from dexdribbler.learning.transfer import warm_start
from dexdribbler.utils.malloc import keep_freed_memory
from dexdribbler.utils.threads import torch_threads


def _distributed(cfg: TrainCfg) -> dict[str, int] | None:
    world_size = int(os.environ.get("WORLD_SIZE", "1"))
    if world_size <= 1:
        return None
    rank, local = int(os.environ.get("RANK", "0")), int(os.environ.get("LOCAL_RANK", "0"))
    backend = "nccl" if cfg.device.startswith("cuda") else "gloo"
    if not torch.distributed.is_initialized():
        torch.distributed.init_process_group(backend=backend, rank=rank, world_size=world_size)
    if cfg.device.startswith("cuda"):
        torch.cuda.set_device(local)
        cfg.device = f"cuda:{local}"
    return {"global_rank": rank, "local_rank": local, "world_size": world_size}


class Trainer:
    """One training run (see module docstring)."""

    def __init__(self, cfg: TrainCfg, quiet: bool = False) -> None:
        cfg = resolve_actor_input(cfg)
        self.cfg = cfg
        self.malloc = keep_freed_memory()
        """How glibc's malloc runs in this process (``utils/malloc.py``): ``kept``, ``user`` or ``system``."""
        self.multi_gpu = _distributed(cfg)
        self.rank = self.multi_gpu["global_rank"] if self.multi_gpu else 0
        self.quiet = quiet or self.rank != 0
        seed = cfg.seed + self.rank
        self.run_dir = Path(cfg.log_dir) / cfg.name
        self.lock: RunLock | None = None
        self._stop_signal = 0
        created = [p for p in (self.run_dir.parent, self.run_dir) if not p.exists()]  # what a failed start removes
        if self.rank == 0:  # checked before anything is built
            prepare_run_dir(self.run_dir, resume=cfg.resume is not None, overwrite=cfg.overwrite)
            self.lock = RunLock(self.run_dir)
        try:
            self._build(cfg, seed)
        except BaseException:
            self._abandon(created)  # a failing start leaves no half-made run folder
            raise

    def _abandon(self, created: list[Path]) -> None:
        if self.lock is not None:
            self.lock.release()
            self.lock = None
            for path in reversed(created):  # the run folder, then a log folder made for it
                shutil.rmtree(path, ignore_errors=True)

    def _build(self, cfg: TrainCfg, seed: int) -> None:
        torch.manual_seed(seed)
        np.random.seed(seed)
        self.env = make_env(
            cfg, cfg.num_envs, seed=seed, backend=cfg.backend, threads=cfg.threads, device=cfg.device,
            compile_math=cfg.compile,
        )  # fmt: skip
        self.alg = build_algorithm(self.env, cfg, self.multi_gpu)
        self.precision = resolve_precision(cfg.precision, cfg.device)
        """``fp32`` or ``bf16`` (autocast of the network bodies, ``learning/precision.py``)."""
        if self.precision == "bf16":
            autocast_bodies(self.alg.actor, cfg.device)
            autocast_bodies(self.alg.critic, cfg.device)
            self.alg.refresh_old_policy = True
        self.iteration = 0
        self.best_reward = -math.inf
        self.rows: list[dict[str, float]] = []
        self.stats = IterationStats(self.env.num_envs, cfg.device, self.env.dt_s)
        """Finished episodes and the env's log of the current iteration (kept in checkpoints)."""
        self.critic_warmup = 0
        """Iterations at the start that update only the critic (a warm start without a critic)."""
        self.alg.new_input_lr_factor = cfg.new_input_lr_factor
        if cfg.init_source and not cfg.resume:
            report = warm_start(self.alg, self.env, cfg.init_source)
            self.critic_warmup = 0 if report["critic"] else cfg.critic_warmup_iterations
            self.alg.fresh_updates_left = max(1, self.critic_warmup)  # the new columns' statistics
            if not self.quiet:
                print(f"networks from {cfg.init_source}: {report}", flush=True)
        if cfg.resume:
            self._resume(cfg.resume)
            if self.iteration >= cfg.iterations:
                raise ValueError(
                    f"--iterations {cfg.iterations} is not above the checkpoint's iteration {self.iteration}: "
                    "nothing to train (--iterations is the total to reach)"
                )
        if cfg.command_curriculum_iterations:  # the first episodes' commands (and DR) from the curricula too
            apply_curricula(self.env, cfg, self.iteration)
            self.env.reset_all()
        if cfg.random_episode_start:
            self.env.desynchronise_episodes()
        if self.multi_gpu:
            self.alg.broadcast_parameters()
        if cfg.anchor_coef > 0 and cfg.init_source and not cfg.resume:  # rank 0's transferred actor on every rank
            self.alg.anchor = frozen_copy(self.alg.actor)
        self.writer = None
        if self.rank == 0:
            from torch.utils.tensorboard import SummaryWriter

            self.run_dir.mkdir(parents=True, exist_ok=True)
            self.writer = SummaryWriter(str(self.run_dir / "tensorboard"), purge_step=self.iteration)

    # ------------------------------------------------------------------ checkpoints
    def state(self) -> dict[str, Any]:
        world = self.env.world
        return {
            "actor": self.alg.actor.state_dict(),
            "critic": self.alg.critic.state_dict(),
            "optimizer": self.alg.optimizer.state_dict(),
            "learning_rate": self.alg.learning_rate,
            "iteration": self.iteration,
            "best_reward": self.best_reward,
            "rows": self.rows,
            "episode_stats": self.stats.state_dict(),
            "critic_warmup": self.critic_warmup,
            "new_input_columns": None if self.alg.new_input_columns is None else self.alg.new_input_columns.tolist(),
            "anchor": None if self.alg.anchor is None else self.alg.anchor.state_dict(),
            "fresh_columns": self.alg.fresh_state(),
            "rng": {
                "torch": torch.get_rng_state(),
                "numpy_global": np.random.get_state(),
                "world": world.rng.bit_generator.state,
                "env": self.env.generator.get_state(),
                "env_noise": self.env.noise_rng.bit_generator.state,
            },
            "train_cfg": {**config_dict(self.cfg), "schema": TRAIN_CFG_SCHEMA},
            "env_cfg": config_dict(self.env.cfg),
            "layout": self.env.observation_layout(),
        }

    def _resume(self, path: str) -> None:
        state = load_checkpoint(path)
        check_compatible(state, self.cfg.method, self.env.observation_layout(), path)
        try:
            self.alg.actor.load_state_dict(state["actor"])
            self.alg.critic.load_state_dict(state["critic"])
            self.alg.optimizer.load_state_dict(state["optimizer"])
        except (RuntimeError, KeyError, ValueError) as err:
            raise CheckpointError(f"checkpoint {path!r} does not fit these networks: {err}") from err
        self.alg.learning_rate = state["learning_rate"]
        for group in self.alg.optimizer.param_groups:
            group["lr"] = self.alg.learning_rate
        self.iteration = state["iteration"]
        self.best_reward = state["best_reward"]
        self.rows = list(state["rows"])
        if "episode_stats" in state:  # checkpoints before it was kept start without them
            self.stats.load_state_dict(state["episode_stats"])
        self.critic_warmup = int(state.get("critic_warmup", 0))  # the run's own, not the command line's
        self.alg.previous_update_frozen = 0 < self.iteration <= self.critic_warmup
        if state.get("new_input_columns") is not None:
            self.alg.new_input_columns = torch.tensor(state["new_input_columns"], dtype=torch.long)
        self.alg.load_fresh_state(state.get("fresh_columns"))  # a warm-up still estimating the new columns
        if state.get("anchor") is not None:  # the run's own source policy, as it was transferred
            self.alg.anchor = frozen_copy(self.alg.actor)
            self.alg.anchor.load_state_dict(state["anchor"])
        elif self.cfg.anchor_coef > 0:
            raise ValueError(f"--anchor-coef {self.cfg.anchor_coef}: checkpoint {path!r} was trained without an "
                             "anchor (its source policy is not in it); resume without --anchor-coef")  # fmt: skip
        rng = state["rng"]
        torch.set_rng_state(rng["torch"])
        np.random.set_state(rng["numpy_global"])
        self.env.world.rng.bit_generator.state = rng["world"]
        self.env.generator.set_state(rng["env"])
        if "env_noise" in rng:  # checkpoints before the noise generator had its own stream
            self.env.noise_rng.bit_generator.state = rng["env_noise"]
        if not self.quiet:
            print(f"resumed from {path} at iteration {self.iteration}")

    def save(self, name: str) -> Path:
        path = self.run_dir / name
        save_checkpoint(path, self.state())
        return path

    def _prune(self) -> None:
        periodic = sorted(self.run_dir.glob("model_*.pt"), key=lambda p: int(p.stem.split("_")[1]))
        for old in periodic[: -self.cfg.keep_last]:
            old.unlink(missing_ok=True)

    # ------------------------------------------------------------------ loop
    def collect(self, obs: Any, stats: IterationStats) -> Any:
        cpu = self.cfg.device == "cpu"
        with torch.inference_mode():
            for _ in range(self.cfg.ppo.num_steps_per_env):
                t0 = time.perf_counter()
                actions = self.alg.act(obs)  # network inference: every core
                t1 = time.perf_counter()
                # env-side math on one thread: the cores belong to the physics (utils/threads.py)
                with torch_threads(1) if cpu else contextlib.nullcontext():
                    obs, rewards, dones, extras = self.env.step(actions.to(self.env.device))
                t2 = time.perf_counter()
                obs, rewards, dones = obs.to(self.cfg.device), rewards.to(self.cfg.device), dones.to(self.cfg.device)
                self.alg.process_env_step(obs, rewards, dones, extras)
                stats.add_step(rewards, dones, extras, inference_s=t1 - t0, env_s=t2 - t1)
            self.alg.compute_returns(obs)
        return obs

    def learn(self) -> list[dict[str, float]]:
        cfg = self.cfg
        obs = self.env.get_observations().to(cfg.device)
        self.alg.train_mode()
        stats = self.stats
        start_it, start_time = self.iteration, time.time()
        if not self.quiet:
            print(f"task {cfg.task}, precision {self.precision}, {cfg.num_envs} envs", flush=True)
        if cfg.compile and not self.quiet:
            print("compiling the env's step math at the first step (about 20 s on a fresh machine)", flush=True)
        steps_per_it = (
            cfg.ppo.num_steps_per_env * cfg.num_envs * (self.multi_gpu["world_size"] if self.multi_gpu else 1)
        )
        handlers = self._catch_stop_signals()
        while self.iteration < cfg.iterations and not self._stop_signal:
            t0 = time.perf_counter()
            apply_curricula(self.env, cfg, self.iteration)
            stats.begin()
            self.alg.actor_frozen = self.iteration < self.critic_warmup
            self.alg.anchor_coef = anchor_weight(cfg, self.iteration - self.critic_warmup)
            obs = self.collect(obs, stats)
            t1 = time.perf_counter()
            losses = self.alg.update()
            t2 = time.perf_counter()
            self.iteration += 1
            env_steps = (self.rows[-1]["env_steps"] if self.rows else 0) + steps_per_it  # cumulative across resumes
            row = stats.row(self.iteration, env_steps, losses, collect_s=t1 - t0, update_s=t2 - t1)
            row["steps_per_s"] = steps_per_it / (t2 - t0)
            row["learning_rate"] = self.alg.learning_rate
            row["action_std"] = float(self.alg.actor.output_std.detach().mean())
            row["dr_scale"] = self.env.world.dr_scale
            row["command_scale"] = self.env.command_scale
            row["wall_s"] = (self.rows[-1]["wall_s"] if self.rows else 0.0) + (t2 - t0)
            self.rows.append(row)
            if self.rank == 0:
                self._log(row, {**stats.log_means(), **{f"Loss/{k}": v for k, v in losses.items()}})
                done = self.iteration - start_it
                eta = (time.time() - start_time) / done * (cfg.iterations - self.iteration)
                if not self.quiet:
                    print(format_progress(row, cfg.iterations, eta), flush=True)
                if self.iteration % cfg.save_interval == 0 or self.iteration == cfg.iterations:
                    self._checkpoint(row)
        for signum, handler in handlers.items():
            signal.signal(signum, handler)
        if self.rank == 0:
            self.save("last.pt")
            write_curves(self.run_dir, self.rows, cfg)
            if self.writer:
                self.writer.close()
        self._release()
        if self._stop_signal:
            if not self.quiet:
                print(f"stopped by signal {self._stop_signal} after iteration {self.iteration}; resume with: "
                      f"dexdribbler train --resume {self.run_dir / 'last.pt'} ...", flush=True)  # fmt: skip
            raise SystemExit(128 + self._stop_signal)
        return self.rows

    def _catch_stop_signals(self) -> dict[int, Any]:
        """SIGINT and SIGTERM end the run after the current iteration (checkpoint, curves, exit
        130 or 143); returns the previous handlers. A second signal stops at once."""

        def stop(signum: int, _frame: object) -> None:
            if self._stop_signal:
                raise KeyboardInterrupt
            self._stop_signal = signum
            if not self.quiet:
                print(f"signal {signum}: finishing iteration {self.iteration + 1}, then saving", flush=True)

        if threading.current_thread() is not threading.main_thread():
            return {}
        return {signum: signal.signal(signum, stop) for signum in (signal.SIGINT, signal.SIGTERM)}

    def _checkpoint(self, row: dict[str, float]) -> None:
        self.save(f"model_{self.iteration}.pt")
        self._prune()
        window = [r["mean_episode_reward"] for r in self.rows[-10:] if not math.isnan(r["mean_episode_reward"])]
        smoothed = float(np.mean(window)) if window else -math.inf
        if smoothed > self.best_reward:
            self.best_reward = smoothed
            self.save("best.pt")
        write_curves(self.run_dir, self.rows, self.cfg)

    def _log(self, row: dict[str, float], env_log: dict[str, float]) -> None:
        if self.writer is None:
            return
        it = self.iteration
        for key, value in row.items():
            if key not in ("iteration",) and not math.isnan(value):
                self.writer.add_scalar(f"Train/{key}", value, it)
        for key, value in env_log.items():
            self.writer.add_scalar(key, value, it)

    def _release(self) -> None:
        if self.lock is not None:
            self.lock.release()
            self.lock = None

    def close(self) -> None:
        self.env.close()
        self._release()


def run_train(cfg: TrainCfg) -> Path:
    """Train; returns the run directory."""
    trainer = Trainer(cfg)
    try:
        trainer.learn()
    finally:
        trainer.close()
    return trainer.run_dir


def main(cfg: TrainCfg) -> None:
    run_dir = run_train(cfg)
    if int(os.environ.get("RANK", "0")) == 0:
        names = [n for n in ("curves.png", "curves.csv", "summary.md", "last.pt", "best.pt") if (run_dir / n).exists()]
        print(f"run written to {run_dir} ({', '.join(names)})")
