"""``dexdribbler distill``: a dribbling policy that imitates a planner-driven walker (DAgger).

A stage between locomotion and the dribbling methods: the student is the dribbling task's actor
(with its estimator), warm-started from the walker like a dribbling run (``--init``); the
teacher is ``pusher:<walker>`` (``guidance/planner.py``: the walker commanded by a hand planner
that gets behind the ball and follows it, reading the simulator's positions). Every iteration
runs ``steps_per_iteration`` control steps of ``num_envs`` envs, each env driven by the
teacher with probability beta (1 at the start, falling linearly to 0 over
``teacher_iterations``) and by the student's mean action otherwise, and records the teacher's
action at every visited state (DAgger, Ross et al. 2011). The student then takes
``updates_per_iteration`` Adam steps, each on ``batch_size`` samples drawn from the data of the
last ``buffer_iterations`` iterations (the aggregated data set, bounded), on

    L = || mu_theta(O_t, z_t) - a_teacher ||^2 + c_est || z_t - z*_t ||^2

(the estimator keeps learning its targets as in PPO, same coefficient). The result is a policy
file (actor, estimator, normalisers, layout; no critic, no optimiser): ``train --init FILE``
starts every dribbling method from it, with the critic warm-up of any warm start.

Progress is printed per iteration (loss, the student's ball-velocity error |c - v_ball|,
steps/s, ETA); ``curves.csv`` in the run folder holds it.
"""

from __future__ import annotations

import csv
import dataclasses
import time
from dataclasses import dataclass, field
from pathlib import Path

import torch
from tensordict import TensorDict

from dexdribbler.learning.build import apply_curricula
from dexdribbler.learning.config import TrainCfg
from dexdribbler.learning.policy_file import write_policy_file
from dexdribbler.learning.runner import Trainer
from dexdribbler.utils.atomic import atomic_path
from dexdribbler.utils.threads import torch_threads


def _distill_train_cfg() -> TrainCfg:
    return TrainCfg(num_envs=1024, iterations=60)


@dataclass
class DistillCfg:
    """``dexdribbler distill``.

    Attributes:
        teacher: ``pusher:<locomotion policy>`` (or ``guided:<locomotion policy>``).
        steps_per_iteration: control steps per env and iteration.
        teacher_iterations: beta falls from 1 to 0 over this many iterations.
        updates_per_iteration: Adam steps per iteration.
        batch_size: samples per step.
        buffer_iterations: the steps sample the data of this many last iterations.
        learning_rate: Adam's.
        train: everything else, as for ``train``: the method preset (env and estimator
            targets), ``init`` (the student's start: the walker), ``num_envs``, ``iterations``
            (DAgger iterations), ``seed``, networks, precision, ``log_dir``, ``run_name``
            (default ``distill_<method>_seed<seed>``), ``overwrite``. Its PPO settings are unused.
    """

    teacher: str = "pusher:pretrained:go1_locomotion"
    steps_per_iteration: int = 24
    teacher_iterations: int = 20
    updates_per_iteration: int = 50
    batch_size: int = 4096
    buffer_iterations: int = 8
    learning_rate: float = 3e-4
    train: TrainCfg = field(default_factory=_distill_train_cfg)

    def __post_init__(self) -> None:
        for name in ("steps_per_iteration", "updates_per_iteration", "batch_size", "buffer_iterations"):
            if getattr(self, name) < 1:
                raise ValueError(f"--{name.replace('_', '-')} must be >= 1, got {getattr(self, name)}")
        if self.teacher_iterations < 0:
            raise ValueError(f"--teacher-iterations must be >= 0, got {self.teacher_iterations}")
        if not self.learning_rate > 0:
            raise ValueError(f"--learning-rate must be > 0, got {self.learning_rate}")
        if not self.teacher.startswith(("pusher:", "guided:")):
            raise ValueError(f"--teacher must be pusher:<locomotion policy> or guided:<...>, got {self.teacher!r}")
        if self.train.task != "dribble":
            raise ValueError("--train.task must be dribble: the student is a dribbling policy")


def beta(iteration: int, teacher_iterations: int) -> float:
    """The teacher's share of the envs at ``iteration``: 1 -> 0 linearly."""
    return 0.0 if teacher_iterations == 0 else max(0.0, 1.0 - iteration / teacher_iterations)


def imitation_update(
    actor: torch.nn.Module, optimizer: torch.optim.Optimizer, obs: TensorDict, actions: torch.Tensor, coef: float,
    slices: dict[str, slice], updates: int, batch_size: int, generator: torch.Generator,
) -> list[float]:  # fmt: skip
    """``updates`` Adam steps on ||mu(O) - a_teacher||^2 + coef L_est (module docstring), each on
    ``batch_size`` samples drawn from ``obs``/``actions``; returns the imitation term of each."""
    losses = []
    for _ in range(updates):
        idx = torch.randint(actions.shape[0], (min(batch_size, actions.shape[0]),), generator=generator)
        imitation = (actor(obs[idx]) - actions[idx]).square().mean()
        estimator, _ = actor.estimator_losses(slices)  # type: ignore[operator]
        optimizer.zero_grad()
        (imitation + coef * estimator).backward()
        optimizer.step()
        losses.append(imitation.item())
    return losses


def run_distill(cfg: DistillCfg) -> Path:
    """Run the stage (module docstring); returns the run folder."""
    from dexdribbler.guidance.planner import guided_policy

    train = cfg.train
    name = train.run_name or f"distill_{train.method}_seed{train.seed}"
    trainer = Trainer(dataclasses.replace(train, run_name=name))
    env, actor = trainer.env, trainer.alg.actor
    iterations, num_envs = train.iterations, train.num_envs
    coef = trainer.alg.estimator_loss_coef
    try:
        teacher = guided_policy(cfg.teacher, env)
        optimizer = torch.optim.Adam(actor.parameters(), lr=cfg.learning_rate)
        generator = torch.Generator().manual_seed(train.seed)
        rows: list[dict[str, float]] = []
        buffer_obs: list[TensorDict] = []
        buffer_act: list[torch.Tensor] = []
        obs = env.get_observations()
        start = time.time()
        for it in range(iterations):
            t0, share = time.time(), beta(it, cfg.teacher_iterations)
            apply_curricula(env, train, it)  # those of --train.*, as in training
            error = 0.0
            actor.eval()
            with torch.no_grad():  # not inference mode: the recorded tensors feed the update
                for _ in range(cfg.steps_per_iteration):
                    a_teacher = teacher(obs)
                    actor.update_normalization(obs)
                    a_student = actor(obs)
                    use_teacher = torch.rand(env.num_envs, 1, generator=generator) < share
                    buffer_obs.append(obs.select("policy", actor.estimator_group).clone())
                    buffer_act.append(a_teacher.clone())
                    with torch_threads(1):
                        obs, _, _, extras = env.step(torch.where(use_teacher, a_teacher, a_student))
                    error += float(extras["log"]["Metrics/ball_vel_error_mps"]) / cfg.steps_per_iteration
            keep = cfg.buffer_iterations * cfg.steps_per_iteration
            del buffer_obs[:-keep], buffer_act[:-keep]
            actor.train()
            losses = imitation_update(actor, optimizer, torch.cat(buffer_obs), torch.cat(buffer_act), coef,
                                      trainer.alg.estimator_slices, cfg.updates_per_iteration, cfg.batch_size,
                                      generator)  # fmt: skip
            steps = cfg.steps_per_iteration * num_envs
            row = {"iteration": it + 1, "env_steps": steps * (it + 1), "beta": share,
                   "bc_loss": sum(losses) / len(losses), "ball_vel_error_mps": error,
                   "steps_per_s": steps / (time.time() - t0)}  # fmt: skip
            rows.append(row)
            eta = (time.time() - start) / (it + 1) * (iterations - it - 1)
            print(f"[distill {it + 1}/{iterations}] beta {share:.2f} bc {row['bc_loss']:.4f} "
                  f"|c - v_ball| {error:.3f} m/s, {row['steps_per_s']:.0f} steps/s, ETA {eta / 60:.1f} min",
                  flush=True)  # fmt: skip
            _write_curves(trainer.run_dir / "curves.csv", rows)
        out = trainer.run_dir / "student.pt"
        write_policy_file(trainer.state(), out)
        print(f"student written to {out} (train --init {out})")
    finally:
        trainer.close()
    return trainer.run_dir


def _write_curves(path: Path, rows: list[dict[str, float]]) -> None:
    with atomic_path(path) as tmp, open(tmp, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


def main(cfg: DistillCfg) -> None:
    run_distill(cfg)
