"""The dribbling environment, in the interface rsl-rl-lib expects (``rsl_rl.env.VecEnv``).

``step(actions)`` returns (observations, rewards, dones, extras): observations a TensorDict
of the groups ``policy`` (25-step history of the 49-value step observation), ``critic``
(step observation without noise + privileged state) and ``estimator`` (the estimator's
targets); ``extras["time_outs"]`` marks timeouts; ``extras["log"]`` carries every reward
term, the guidance and shaping figures and the termination causes. Envs reset themselves
inside ``step``.
"""

from __future__ import annotations

import math
from functools import partial

import torch
from rsl_rl.env import VecEnv
from tensordict import TensorDict

from dexdribbler.sim.scene import column_selector, foot_signs
from dexdribbler.sim.state import Kinematics, Snapshot
from dexdribbler.sim.world import World
from dexdribbler.tasks import dribbling as D
from dexdribbler.tasks import rewards as R
from dexdribbler.tasks.actions import JointPositionAction
from dexdribbler.tasks.commands import kickoff, sample_commands
from dexdribbler.tasks.config import DribbleEnvCfg
from dexdribbler.tasks.gait import desired_contact_states, foot_indices
from dexdribbler.tasks.observation_groups import ObservationGroups
from dexdribbler.tasks.observations import PrivilegedParams
from dexdribbler.tasks.step import after_physics
from dexdribbler.tasks.task_state import TaskState
from dexdribbler.tasks.terms import ObsTerm, RewardTable, StepContext
from dexdribbler.utils.compile import MaybeCompiled
from dexdribbler.utils.rotations import rotate_yaw, rotate_yaw_inverse

Tensors = dict[str, torch.Tensor]


class DribbleEnv(VecEnv):
    """Batched dribbling MDP on a :class:`World` (see module docstring).

    The task itself is declared in ``tasks/dribbling.py`` (reward terms, observation groups,
    the dynamic supervision). A task that shares the world, actions, gait clock and
    observation machinery (e.g. ``tasks/locomotion.py``) subclasses it with its own
    declarations (:attr:`reward_terms`, :attr:`step_terms`, :meth:`critic_terms`,
    :meth:`estimator_terms`, :meth:`_reward_scales`) and the hooks it changes
    (:meth:`_reward`, :attr:`termination_terms`, :meth:`_metrics`, :meth:`_resample_commands`).
    """

    reward_terms = D.REWARD_TERMS
    """The reward terms, in row order (scales from :meth:`_reward_scales`)."""
    step_terms = staticmethod(D.policy_terms)
    """(joints, feet) -> the step observation's blocks, in order (:attr:`policy_terms` for this robot)."""
    termination_terms = D.TERMINATION_TERMS
    """The failure causes (the env adds ``unstable`` and ``time_out``)."""
    _metrics = D.metrics
    """(env, snapshot, stacked terms, guidance) -> whole-batch figures of the step (compiled math)."""
    _step_log = D.step_log
    """(env, snapshot) -> figures of the step outside the compiled math."""

    def __init__(
        self,
        cfg: DribbleEnvCfg,
        num_envs: int,
        seed: int = 0,
        backend: str = "cpu",
        threads: int | None = None,
        device: str = "cpu",
        backend_device: str | None = None,
        compile_math: bool = False,
    ) -> None:
        """``compile_math``: run the step's math after the physics (snapshot, reward terms,
        guidance, shaping, terminations: :meth:`_after_physics`) through ``torch.compile``
        (``utils/compile.py``; the same values up to float rounding, faster per step, seconds to
        compile at the first step). The observation groups stay eager: mostly concatenations,
        they were slower compiled (docs/task.md, throughput)."""
        if "preset" in (cfg.shaping.mode, cfg.observations.estimator_targets):
            raise ValueError("the env's shaping mode and estimator targets must be concrete, not 'preset' (a training "
                             "config resolves them by its method: learning/config.method_env_cfg)")  # fmt: skip
        self.cfg = cfg
        self.num_envs = num_envs
        self.device = torch.device(device)
        if backend == "warp" and backend_device is None:  # the GPU of this process (one per torchrun rank)
            backend_device = device if self.device.type == "cuda" else "cuda"
        self.world = World(
            cfg.world, num_envs, seed=seed, backend=backend, threads=threads, backend_device=backend_device
        )
        self.robot = self.world.robot
        self.timers = self.world.timers
        """Wall-clock totals of the step's parts, the world's and the env's (``utils/timing.py``)."""
        self.dt_s = self.world.control_dt_s
        self.num_actions = self.robot.num_joints
        self.max_episode_length = math.ceil(cfg.episode_length_s / self.dt_s)
        self.command_interval = max(1, round(cfg.commands.resample_interval_s / self.dt_s))
        self.generator = torch.Generator().manual_seed(seed)
        dev = self.device
        self.action = JointPositionAction(cfg.actions, self.robot, dev)
        """The action mapping (``tasks/actions.py``)."""
        self.default_joint_pos = self.action.default_joint_pos
        low, high = self.action.joint_low, self.action.joint_high
        mid, half = (low + high) / 2, (high - low) / 2
        self.soft_low = mid - cfg.rewards.soft_joint_limit * half
        self.soft_high = mid + cfg.rewards.soft_joint_limit * half
        self.foot_signs = torch.from_numpy(foot_signs(self.world.model, self.world.index, self.robot)).to(dev)
        """(feet, 2) (front +1 / rear -1, left +1 / right -1) of each foot at the default pose."""
        # contact columns as slices where they are evenly spaced (a view, not a gather, per step)
        self.penalty_idx = column_selector(self.world.index.penalty_contact_idx, dev)
        self.termination_idx = column_selector(self.world.index.termination_contact_idx, dev)
        self.policy_terms = self.step_terms(self.robot.num_joints, len(self.robot.foot_sites))
        """The step observation's blocks for this robot."""
        dr_layout = self.world.dr_params.layout()
        self.observations = ObservationGroups(
            self.policy_terms, self.critic_terms(dr_layout), self.estimator_terms(dr_layout), cfg.observations,
            num_envs, seed, dev,
        )  # fmt: skip
        """The observation groups (``tasks/observation_groups.py``)."""
        self.obs_scale, self.step_obs_dim = self.observations.scale, self.observations.step_obs_dim
        self.observation_history, self.noise_rng = self.observations.history, self.observations.noise_rng
        n = num_envs
        z = lambda *shape: torch.zeros(*shape, device=dev)  # noqa: E731
        self.episode_length_buf = torch.zeros(n, dtype=torch.long, device=dev)
        self.command_w = z(n, 2)
        self.frame_rate = z(n)
        self.command_scale = 1.0
        """Factor on the command ranges of new commands (a command curriculum sets it; 1: the full ranges)."""
        self._none_unstable = torch.zeros(n, dtype=torch.bool, device=dev)  # read only
        self._no_envs = torch.zeros(n, dtype=torch.bool, device=dev)  # read only: no history to fill
        self.reward_table = RewardTable(
            self.reward_terms, self._reward_scales(), self.dt_s, dev, always=(self.tracking_term,)
        )
        """The computed reward terms (scale not 0) and their weights."""
        self.tracking_row = self.reward_table.row(self.tracking_term)
        """The row of :attr:`tracking_term` among the stacked terms."""
        self.state = TaskState.zeros(
            n, self.default_joint_pos, cfg.observations.vision_lag_steps, len(self.reward_table.names) + 2
        )
        """What the task carries from step to step (``tasks/task_state.py``)."""
        self.extras: dict[str, object] = {}
        self._latest: dict[str, torch.Tensor] = {}
        self.privileged = PrivilegedParams(self.world, self.dt_s, dev)
        """The DR parameters as the privileged observation, with the ball prediction gains of each env's drag."""
        self._after_physics_math = MaybeCompiled(partial(after_physics, self), compile_math, "tasks.step.after_physics")
        self.reset_all()

    tracking_term = "dribbling_ball_vel"
    """The reward term that measures the task (logged as ``Metrics/tracking_per_s``)."""

    def _reward_scales(self) -> D.RewardScales:  # type: ignore[valid-type]
        """The scale of each of :attr:`reward_terms`."""
        return self.cfg.rewards.scales

    def critic_terms(self, dr_layout: list[tuple[str, int]]) -> tuple[ObsTerm, ...]:
        """The critic group's blocks: the policy step without noise, then the privileged state."""
        return D.critic_terms(self.policy_terms, self.cfg.observations.vision_lag_steps + 1, dr_layout)

    def estimator_terms(self, dr_layout: list[tuple[str, int]]) -> tuple[ObsTerm, ...]:
        """The estimator's regression targets."""
        return D.estimator_terms(self.cfg.observations.estimator_targets, dr_layout)

    # ------------------------------------------------------------------ setup helpers
    @property
    def math_compiled(self) -> bool:
        """Whether the per-step math runs compiled (asked for, and no function fell back to eager)."""
        return self._after_physics_math.compiled

    @property
    def unwrapped(self) -> DribbleEnv:
        return self

    # ------------------------------------------------------------------ rsl-rl interface
    def get_observations(self) -> TensorDict:
        """The current observation groups, a pure read: the policy's history as the last reset or
        step left it (no noise drawn), the critic and estimator groups from the current state.
        Calling it any number of times changes nothing, so every policy meets the same runs."""
        return self._observations(self.world.kinematics(self.device), add_to_history=False, started=self._no_envs)

    def reset_all(self) -> TensorDict:
        ids = torch.arange(self.num_envs, device=self.device)
        self.world.reset()
        self._start_episodes(ids)
        kinematics = self.world.kinematics(self.device)
        self._reset_buffers(ids, kinematics)
        return self._observations(kinematics, add_to_history=False, started=ids)  # every history filled

    def step(self, actions: torch.Tensor) -> tuple[TensorDict, torch.Tensor, torch.Tensor, dict]:
        cfg = self.cfg
        actions = self.action.clip(actions)
        target = self.action.targets(self.state.last_action if cfg.actions.lag_steps else actions)
        unstable_np = self.world.step(target.to(self.world.device, torch.float64))
        self.episode_length_buf += 1
        unstable = self._none_unstable
        if len(unstable_np):
            unstable = torch.zeros_like(unstable)
            unstable[torch.as_tensor(unstable_np, device=self.device, dtype=torch.long)] = True
        # a new camera frame arrives with the env's frame rate (drawn here: no generator in compiled code)
        arrived = torch.rand(self.num_envs, generator=self.generator).to(self.device) < self.frame_rate
        with self.timers.section("tasks.step.after_physics (state, reward, guidance, ends)"):
            fields_now, feet_idx, reward, dones, causes, metrics = self._after_physics_math(
                self.world.snapshot_inputs(self.device), actions, target, unstable, arrived
            )
        s = Snapshot(**fields_now)
        time_out = causes["time_out"]
        if not cfg.terminations.ball_too_far_is_failure:  # a restart that PPO bootstraps
            time_out = time_out | causes.get("ball_too_far", torch.zeros_like(time_out))
        self.state.record_step(actions, target, s.joint_vel)
        resample = (self.episode_length_buf % self.command_interval == 0) & ~dones
        if resample.any():
            self._resample_commands(resample.nonzero().squeeze(-1))
        log = {
            **self._step_log(s),
            **metrics,
            "Metrics/unstable_resets_total": float(self.world.unstable_resets),
        }
        reset_ids = dones.nonzero().squeeze(-1)
        if len(reset_ids):
            log.update(self._episode_log(reset_ids, causes))
            world_ids = reset_ids[~unstable[reset_ids]].cpu().numpy()  # the world reset unstable envs itself
            self.world.reset(world_ids)
            self._start_episodes(reset_ids)
            # the rest of the step reads only kinematic fields of the reset envs (their sensor
            # fields keep the readings of the physics step that ended their episodes)
            with self.timers.section("World.kinematics (reset envs)"):
                s.update_rows(reset_ids, self.world.kinematics(self.device, reset_ids))
            self._reset_buffers(reset_ids, s)
        with self.timers.section("DribbleEnv._observations"):
            obs = self._observations(s, add_to_history=True, feet_idx=feet_idx, started=reset_ids)
        self.extras = {"time_outs": time_out, "log": log}
        return obs, reward, dones, self.extras

    def _resample_commands(self, ids: torch.Tensor) -> None:
        """New commands for ``ids`` (every ``commands.resample_interval_s`` and at episode starts)."""
        commands = sample_commands(
            len(ids), self.cfg.commands, self.generator, self.command_scale, self.robot.speed_scale
        )
        self.command_w[ids] = commands.to(self.device)

    def desynchronise_episodes(self) -> None:
        """Every env's episode clock jumps to a uniform step of its episode (legged_gym's random
        initial episode lengths), so that timeouts and command resamples are spread over time
        instead of hitting every env at once after a start or resume."""
        self.episode_length_buf.copy_(
            torch.randint(0, self.max_episode_length, (self.num_envs,), generator=self.generator).to(self.device)
        )

    # ------------------------------------------------------------------ rewards and guidance
    def _reward(
        self, s: Snapshot, actions: torch.Tensor, target: torch.Tensor, feet_idx: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, dict[str, torch.Tensor]]:
        """(shaped reward, stacked terms (T, N), guidance figures incl. ``unshaped``) of this step:
        the declared terms combined (``tasks/dribbling.py``), then the dynamic supervision."""
        rc = self.cfg.rewards
        desired = desired_contact_states(feet_idx, self.cfg.gait.kappa)
        table = self.reward_table
        stacked = table.stack(StepContext(self, s, feet_idx, actions, target, desired))  # (T, N)
        reward = R.combine_stacked(stacked, table.positive_w, table.negative_w, rc.negative_sigma,
                                   rc.combination == "additive")  # fmt: skip
        shaped, guidance, self._latest = D.supervise(self, s, reward, feet_idx)
        self.state.integral_w.copy_(guidance.pop("integral_w"))
        return shaped, stacked, {**guidance, "unshaped": reward}

    # ------------------------------------------------------------------ observations
    def observe_command(self) -> None:
        """Write the current command into the newest step of the policy history (an experiment
        or a viewer that sets ``command_w`` between steps: the env wrote the previous one)."""
        yaw = self.world.kinematics(self.device).yaw
        columns = slice(self.step_obs_dim - 2, self.step_obs_dim)
        command_yaw = rotate_yaw_inverse(yaw, self.command_w) * self.obs_scale[columns]
        self.observation_history.set_latest(columns, command_yaw)

    def _observations(
        self,
        s: Kinematics,
        add_to_history: bool,
        feet_idx: torch.Tensor | None = None,
        started: torch.Tensor | None = None,
    ) -> TensorDict:
        """The observation groups; ``started``: the envs whose episodes start now (default:
        those at episode step 0), whose history is filled with this observation."""
        feet_idx = (
            foot_indices(self.state.gait_index, self.cfg.gait, self.robot.gait_groups) if feet_idx is None else feet_idx
        )
        ctx = StepContext(self, s, feet_idx, params=self.privileged.read())
        started = self.episode_length_buf == 0 if started is None else started
        return self.observations.compute(ctx, add_to_history, started)

    # ------------------------------------------------------------------ resets
    def _start_episodes(self, ids: torch.Tensor) -> None:
        """First commands of new episodes, and the kick-offs among them (``tasks/commands.py``)."""
        cfg = self.cfg
        self._resample_commands(ids)
        kickoff(self.world, ids, self.command_w, cfg.kickoff, self.generator)

    def _reset_buffers(self, ids: torch.Tensor, s: Kinematics) -> None:
        self.episode_length_buf[ids] = 0
        self.state.reset(ids, self.default_joint_pos)
        rate = self.world.randomizer.params.camera_frame_rate[:, 0]
        self.frame_rate.copy_(torch.from_numpy(rate))
        self.state.fill_ball(ids, s.ball_pos_b, s.ball_vel_b)

    def _episode_log(self, ids: torch.Tensor, causes: dict[str, torch.Tensor]) -> dict[str, float]:
        seconds = (self.episode_length_buf[ids].float() * self.dt_s).clamp_min(self.dt_s)
        names = [*self.reward_table.names, "unshaped_reward", "total_reward"]
        means = (self.state.episode_sums[:, ids] / seconds).mean(dim=1).tolist()
        log = {f"Episode_Reward/{k}": v for k, v in zip(names, means, strict=True)}
        log["Episode/length_s"] = float(seconds.mean())
        # every cause ends the episode: its envs are all among ``ids``, so count over all envs
        counts = torch.stack(list(causes.values())).sum(dim=1).tolist()
        log.update({f"Episode_Termination/{k}": float(v) for k, v in zip(causes, counts, strict=True)})
        return log

    @property
    def history(self) -> torch.Tensor:
        """(N, history_length, step_obs_dim), oldest first: a read-only view (``tasks/history.py``;
        edit the newest step with ``observation_history.set_latest``)."""
        return self.observation_history.window

    def reset_history(self) -> None:
        """Re-read the state into the ball buffers and fill the history with the current
        observation (after an external edit of the world state, e.g. by an experiment)."""
        s = self.world.kinematics(self.device)
        ids = torch.arange(self.num_envs, device=self.device)
        self.state.fill_ball(ids, s.ball_pos_b, s.ball_vel_b)
        saved = self.episode_length_buf.clone()
        self.episode_length_buf[ids] = 0
        self._observations(s, add_to_history=False)
        self.episode_length_buf.copy_(saved)

    # ------------------------------------------------------------------ introspection
    def observation_layout(self) -> dict[str, list[tuple[str, slice]]]:
        """Named slices of every observation group (one step of ``policy``), from the declarations."""
        return self.observations.layout()

    @property
    def guidance_state(self) -> dict[str, torch.Tensor]:
        """Reference velocity and Raibert foot targets (world frame) of the last step (empty
        before the first step)."""
        latest = self._latest
        if not latest:
            return {}
        foot_targets_w = latest["base_pos_w"][:, None] + rotate_yaw(latest["yaw"][:, None], latest["targets_yaw"])
        return {"v_ref_w": latest["v_ref_w"], "foot_targets_w": foot_targets_w}

    def close(self) -> None:
        self.world.close()
