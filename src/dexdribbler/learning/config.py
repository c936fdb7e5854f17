"""Training configuration and the three method presets (paper Sec. "Experiments").

- ``dexdribbler``: guidance shaping on (released form, see docs/task.md), full estimator
  targets.
- ``dribblebot_plus``: no guidance, full estimator targets ("DribbleBot+: we extend
  DribbleBot's context estimator to output all estimate-able random parameters").
- ``dribblebot``: no guidance, the reduced estimator targets (body velocities, height, ball
  position and velocity).

Networks, seeds, DR ranges and budget are identical across presets (paper: "same actor and
critic network architecture, same domain randomization range and fixed the initial random
seeds"); only the two switches above differ.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Literal

from dexdribbler.guidance.feedback import GuidanceCfg
from dexdribbler.sim.terrains import TerrainCfg
from dexdribbler.sim.world import WorldCfg
from dexdribbler.tasks.commands import KickoffCfg
from dexdribbler.tasks.config import DribbleEnvCfg
from dexdribbler.tasks.dribbling import RewardCfg, RewardScales
from dexdribbler.tasks.locomotion import LocomotionTaskCfg, locomotion_env_cfg
from dexdribbler.utils.compile import COMPILE_DEFAULT

Method = Literal["dexdribbler", "dribblebot_plus", "dribblebot"]
METHODS: tuple[str, ...] = ("dexdribbler", "dribblebot_plus", "dribblebot")


@dataclass(frozen=True)
class ModelCfg:
    """Networks (paper: actor and critic [512, 256, 128], estimator [512, 256], ELU).

    Attributes:
        actor_hidden_dims: actor MLP.
        critic_hidden_dims: critic MLP (privileged state).
        estimator_hidden_dims: context estimator MLP (25-step history).
        activation: activation of every network.
        actor_input: ``history`` (paper pi(O_t, z_t)), ``current`` (released code) or ``auto``:
            that of the checkpoint or policy a run resumes or starts from (``--resume``,
            ``--init``), ``history`` for a run from scratch.
        detach_estimate: z_t enters the actor detached (paper; the released code did not).
        init_noise_std: initial action standard deviation.
        obs_normalization: running mean/std normalisation of inputs and estimator targets.
    """

    actor_hidden_dims: tuple[int, ...] = (512, 256, 128)
    critic_hidden_dims: tuple[int, ...] = (512, 256, 128)
    estimator_hidden_dims: tuple[int, ...] = (512, 256)
    activation: str = "elu"
    actor_input: Literal["auto", "history", "current"] = "auto"
    detach_estimate: bool = True
    init_noise_std: float = 1.0
    obs_normalization: bool = True


@dataclass(frozen=True)
class PPOCfg:
    """PPO hyper-parameters (released code unless noted; every value a field).

    Attributes:
        num_steps_per_env: rollout length per iteration (24).
        num_learning_epochs: passes over each rollout (released: 5).
        num_mini_batches: mini-batches per epoch (released: 6 of 32000 samples).
        learning_rate: initial Adam step (3e-4), adapted to ``desired_kl``.
        schedule: ``adaptive`` or ``fixed``.
        desired_kl: KL target of the adaptive schedule (0.008).
        gamma: discount (0.99).
        lam: GAE lambda (0.95).
        clip_param: surrogate and value clipping (0.2).
        value_loss_coef: value-loss weight.
        entropy_coef: entropy bonus (DribbleBot: 0.01).
        max_grad_norm: gradient clipping (1.0).
        use_clipped_value_loss: clip the value loss (released: yes).
        estimator_loss_coef: weight of the estimator MSE in the same gradient step.
        symmetry_augmentation: learn from every mini-batch sample also mirrored left-right
            (rsl-rl's symmetry extension, ``learning/symmetry.py``; not in the released code).
        mirror_loss_coef: weight of the mirror loss |pi(mirror o) - mirror pi(o)|^2 (0: off).
    """

    num_steps_per_env: int = 24
    num_learning_epochs: int = 5
    num_mini_batches: int = 6
    learning_rate: float = 3e-4
    schedule: Literal["adaptive", "fixed"] = "adaptive"
    desired_kl: float = 0.008
    gamma: float = 0.99
    lam: float = 0.95
    clip_param: float = 0.2
    value_loss_coef: float = 1.0
    entropy_coef: float = 0.01
    max_grad_norm: float = 1.0
    use_clipped_value_loss: bool = True
    estimator_loss_coef: float = 1.0
    symmetry_augmentation: bool = False
    mirror_loss_coef: float = 0.0

    def __post_init__(self) -> None:
        for name in ("num_steps_per_env", "num_learning_epochs", "num_mini_batches"):
            if getattr(self, name) < 1:
                raise ValueError(f"--ppo.{name.replace('_', '-')} must be >= 1, got {getattr(self, name)}")
        for name in ("learning_rate", "desired_kl", "clip_param", "max_grad_norm"):
            if not getattr(self, name) > 0:
                raise ValueError(f"--ppo.{name.replace('_', '-')} must be > 0, got {getattr(self, name)}")
        for name in ("gamma", "lam"):
            if not 0 <= getattr(self, name) <= 1:
                raise ValueError(f"--ppo.{name} must be in [0, 1], got {getattr(self, name)}")
        for name in ("value_loss_coef", "entropy_coef", "estimator_loss_coef", "mirror_loss_coef"):
            if getattr(self, name) < 0:
                raise ValueError(f"--ppo.{name.replace('_', '-')} must be >= 0, got {getattr(self, name)}")


def cpu_ppo() -> PPOCfg:
    """The measured CPU default: two passes over each rollout in 4 mini-batches, lr 5e-4
    adapted to a KL of 0.01.

    On 2 cores the network update, not the physics, dominates an iteration; with 2048 envs two
    epochs keep training near 6k env steps/s end to end (bf16), and they are what the shipped
    locomotion and dribbling policies were trained with (docs/learning.md). The released values
    stay the ``PPOCfg`` defaults (``--ppo.num-learning-epochs 5 --ppo.num-mini-batches 6``), and
    on a GPU they are what to use.
    """
    return PPOCfg(num_learning_epochs=2, num_mini_batches=4, learning_rate=5e-4, desired_kl=0.01)


def stage_env() -> DribbleEnvCfg:
    """The dribbling stage's env (``TrainCfg.env``): the paper's task on flat ground with

    - every training episode starting behind the ball, facing the command (``kickoff.fraction``
      1: the warm-started walker then pushes it at once; later commands point anywhere);
    - the paper's feedback law with v_ref saturated at 1 m/s (``guidance.max_speed_mps``;
      unsaturated it asks for 4-6 m/s once the ball has drifted from the robot:
      docs/experiments/2026-12-15-dribbling-stage.md);
    - the DribbleBot rewards plus body-velocity tracking of the ball command at scale 2
      (``rewards.scales.tracking_lin_vel``: keeps the walker walking while the ball terms take
      over; 0 in the released set);
    - the shaping mode and estimator targets of the method (``preset``, :func:`method_env_cfg`).
    """
    stage = dataclasses.replace(
        DribbleEnvCfg(),
        kickoff=KickoffCfg(fraction=1.0),
        guidance=GuidanceCfg(max_speed_mps=1.0),
        rewards=RewardCfg(scales=RewardScales(tracking_lin_vel=2.0)),
    )
    return open_presets(stage)


def open_presets(env: DribbleEnvCfg) -> DribbleEnvCfg:
    """``env`` with the shaping mode and the estimator targets left to the method (``preset``)."""
    return dataclasses.replace(
        env,
        shaping=dataclasses.replace(env.shaping, mode="preset"),
        observations=dataclasses.replace(env.observations, estimator_targets="preset"),
    )


def method_env_cfg(method: str, env: DribbleEnvCfg) -> DribbleEnvCfg:
    """The dribbling env of a method preset: where ``env`` leaves the shaping mode or the
    estimator targets at ``preset``, the method's own (dexdribbler: the released shaping and the
    full targets; dribblebot_plus: no shaping, full targets; dribblebot: no shaping, the reduced
    targets). A concrete value in ``env`` is kept (e.g. ``--env.shaping.mode paper``)."""
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; choose one of {list(METHODS)}")
    mode = env.shaping.mode if env.shaping.mode != "preset" else ("released" if method == "dexdribbler" else "off")
    targets = env.observations.estimator_targets
    targets = targets if targets != "preset" else ("reduced" if method == "dribblebot" else "full")
    return dataclasses.replace(
        env,
        shaping=dataclasses.replace(env.shaping, mode=mode),
        observations=dataclasses.replace(env.observations, estimator_targets=targets),
    )


def eval_env_cfg(method: str, terrain: str = "flat", robot: str = "go1") -> DribbleEnvCfg:
    """The task's defaults on ``terrain`` with ``robot`` and the switches of ``method`` (what
    evaluation, viewing and tests build a method's env from)."""
    world = WorldCfg(robot=robot, terrain=TerrainCfg(name=terrain))
    return method_env_cfg(method, open_presets(DribbleEnvCfg(world=world)))


AUTO_INIT = {("dribble", "go1"): "pretrained:go1_locomotion_v1"}
"""What ``--init auto`` starts a (task, robot) from: the shipped walker of the staged recipe;
any other pair starts from scratch (no walker of it is shipped)."""


@dataclass
class TrainCfg:
    """``dexdribbler train``.

    Attributes:
        task: ``dribble`` (the paper's task) or ``locomotion`` (velocity tracking, the first
            stage: ``tasks/locomotion.py``; ``method`` is then ignored).
        method: dexdribbler, dribblebot_plus or dribblebot.
        num_envs: parallel envs.
        iterations: PPO iterations (each ``num_steps_per_env`` x ``num_envs`` env steps).
        seed: seed of envs, networks and sampling.
        device: torch device of the networks (cpu or cuda).
        backend: physics backend: cpu (MuJoCo C on all cores) or warp (MuJoCo Warp on the
            training device's GPU; needs ``--device cuda`` and the ``warp`` extra).
        threads: physics threads (default: all cores).
        compile: compile the env's per-step math (``utils/compile.py``: the same values up to
            float rounding, a faster env step; about 20 s at the first step of a fresh machine,
            a few seconds once Inductor's on-disk cache holds the kernels).
        resume: checkpoint to continue from (model, optimiser, normalisers, iteration, RNG);
            ``--iterations`` is the total to reach, counted from the first iteration.
        init: start the networks from a trained policy of this or another task (a checkpoint,
            a policy file or ``pretrained:NAME``): matching inputs and outputs by name, new
            inputs at zero weight (``learning/transfer.py``); the optimiser starts fresh.
            ``auto``: the Go1's dribbling task starts from ``pretrained:go1_locomotion_v1`` (the
            staged recipe), the locomotion task and other robots from scratch; ``none``: from scratch.
        critic_warmup_iterations: with ``init`` from a source without a critic (a shipped
            policy file), the first this many iterations update only the critic; the actor and
            estimator act as transferred (``EstimatorPPO.actor_frozen``).
        new_input_lr_factor: with ``init``, the actor's first-layer weights of the inputs the
            source did not have (the ball terms, the new estimator targets; they start at zero)
            move this many times as far per update as the rest (``EstimatorPPO``).
        anchor_coef: with ``init``, add beta KL(pi_init || pi) to every policy update, pi_init
            the actor as transferred (frozen; ``EstimatorPPO.anchor``): fine-tuning that stays
            near the source policy where the reward does not pay for leaving it; 0: off.
        anchor_iterations: beta falls linearly from ``anchor_coef`` to 0 over this many policy
            updates after the critic warm-up; 0: constant.
        overwrite: empty a run folder that already holds a run before training into it (without
            it, or ``--resume``, such a folder is refused).
        log_dir: runs are written to ``log_dir/run_name``.
        run_name: default: ``<method>_seed<seed>``.
        save_interval: checkpoint every this many iterations.
        keep_last: keep this many periodic checkpoints (plus ``best.pt`` and ``last.pt``).
        env: the dribbling task's env, every option a flag (``--env.world.terrain.name ramp``,
            ``--env.kickoff.fraction 0.5``, ``--env.rewards.scales.tracking-lin-vel 0``,
            ``--env.shaping.mode paper``, ...; :func:`stage_env`); the locomotion task uses its
            shared fields (world, observations, actions, gait, terminations).
        locomotion: the locomotion task's own commands, rewards and episode length.
        command_curriculum_iterations: the command ranges widen linearly from
            ``command_curriculum_start`` times their size to the full ranges over this many
            iterations (``DribbleEnv.command_scale``; both tasks); 0: the full ranges throughout.
        command_curriculum_start: the ranges' factor at the first iteration of a command curriculum.
        random_episode_start: at the start (and at a resume) every env's episode clock starts at a
            uniform step of its episode (``DribbleEnv.desynchronise_episodes``), so that episode
            ends and command resamples do not come for every env at once.
        dr_curriculum_iterations: the domain randomisation ranges and perturbations widen
            linearly from their nominal values to the full ranges over this many iterations
            (``DomainRandomizer.scale``); 0: the full ranges from the first iteration.
        precision: network arithmetic: ``auto`` (bf16 autocast where the CPU or GPU has native
            bf16, else fp32), ``fp32`` or ``bf16`` (``learning/precision.py``).
        model: networks.
        ppo: PPO hyper-parameters (default: the measured CPU profile, ``cpu_ppo``).
    """

    task: Literal["dribble", "locomotion"] = "dribble"
    method: Method = "dexdribbler"
    num_envs: int = 2048
    iterations: int = 120
    seed: int = 0
    device: str = "cpu"
    backend: Literal["cpu", "warp"] = "cpu"
    threads: int | None = None
    compile: bool = COMPILE_DEFAULT
    resume: str | None = None
    init: str | None = "auto"
    critic_warmup_iterations: int = 20
    new_input_lr_factor: float = 1.0
    anchor_coef: float = 0.0
    anchor_iterations: int = 0
    overwrite: bool = False
    log_dir: str = "runs"
    run_name: str | None = None
    save_interval: int = 25
    keep_last: int = 3
    env: DribbleEnvCfg = field(default_factory=stage_env)
    locomotion: LocomotionTaskCfg = field(default_factory=LocomotionTaskCfg)
    command_curriculum_iterations: int = 0
    command_curriculum_start: float = 0.3
    random_episode_start: bool = False
    dr_curriculum_iterations: int = 0
    precision: Literal["auto", "fp32", "bf16"] = "auto"
    model: ModelCfg = field(default_factory=ModelCfg)
    ppo: PPOCfg = field(default_factory=cpu_ppo)

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"unknown method {self.method!r}; choose one of {list(METHODS)}")
        if self.task not in ("dribble", "locomotion"):
            raise ValueError(f"--task must be dribble or locomotion, got {self.task!r}")
        if self.precision not in ("auto", "fp32", "bf16"):
            raise ValueError(f"--precision must be auto, fp32 or bf16, got {self.precision!r}")
        for name in ("num_envs", "iterations", "save_interval", "keep_last"):
            if getattr(self, name) < 1:
                raise ValueError(f"--{name.replace('_', '-')} must be >= 1, got {getattr(self, name)}")
        if not self.new_input_lr_factor > 0:
            raise ValueError(f"--new-input-lr-factor must be > 0, got {self.new_input_lr_factor}")
        if self.anchor_coef < 0:
            raise ValueError(f"--anchor-coef must be >= 0, got {self.anchor_coef}")
        if self.anchor_iterations < 0:
            raise ValueError(f"--anchor-iterations must be >= 0, got {self.anchor_iterations}")
        if self.anchor_coef > 0 and self.init_source is None and self.resume is None:
            raise ValueError(f"--anchor-coef {self.anchor_coef} anchors to the warm start's source: give --init P")
        if self.critic_warmup_iterations < 0:
            raise ValueError(f"--critic-warmup-iterations must be >= 0, got {self.critic_warmup_iterations}")
        if self.command_curriculum_iterations < 0:
            raise ValueError(f"--command-curriculum-iterations must be >= 0, got {self.command_curriculum_iterations}")
        if not 0 < self.command_curriculum_start <= 1:
            raise ValueError(f"--command-curriculum-start must be in (0, 1], got {self.command_curriculum_start}")
        if self.dr_curriculum_iterations < 0:
            raise ValueError(f"--dr-curriculum-iterations must be >= 0, got {self.dr_curriculum_iterations}")
        if self.backend not in ("cpu", "warp"):
            raise ValueError(f"--backend must be cpu or warp, got {self.backend!r}")
        if self.device not in ("cpu", "cuda") and not self.device.startswith("cuda:"):
            raise ValueError(f"--device must be cpu, cuda or cuda:N, got {self.device!r}")
        if self.device.startswith("cuda"):
            import torch

            if not torch.cuda.is_available():
                raise ValueError(f"--device {self.device}: this machine has no CUDA device for torch; use --device cpu")

    @property
    def init_source(self) -> str | None:
        """The policy the networks start from (``init`` with ``auto`` and ``none`` resolved)."""
        if self.init == "auto":
            return AUTO_INIT.get((self.task, self.env.world.robot))
        return None if self.init in (None, "none") else self.init

    @property
    def name(self) -> str:
        return self.run_name or f"{'locomotion' if self.task == 'locomotion' else self.method}_seed{self.seed}"


def task_env_cfg(cfg: TrainCfg) -> DribbleEnvCfg:
    """The env config a training run builds: the locomotion task on the shared fields of
    ``cfg.env``, or the dribbling task of ``cfg.method``."""
    if cfg.task == "locomotion":
        return locomotion_env_cfg(method_env_cfg("dexdribbler", cfg.env), cfg.locomotion)
    return method_env_cfg(cfg.method, cfg.env)


def on_robot(env: DribbleEnvCfg, robot: str) -> DribbleEnvCfg:
    """``env`` with ``robot`` (``--robot``): its ball, command scale, gait groups and stance follow
    from the robot definition (``sim/robots``)."""
    return dataclasses.replace(env, world=dataclasses.replace(env.world, robot=robot))


def on_terrain(cfg: TrainCfg, terrain: str) -> TrainCfg:
    """``cfg`` with its env on ``terrain`` (e.g. to view or evaluate a run elsewhere)."""
    world = dataclasses.replace(cfg.env.world, terrain=TerrainCfg(name=terrain))
    return dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, world=world))
