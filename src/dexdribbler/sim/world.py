"""The simulated world: robot, ball and terrain in ``num_envs`` parallel copies.

:class:`World` owns the backend and the domain randomiser; it resets envs to their initial
state, steps them with joint targets, runs the interval events of the DR table (motor
resampling, drag resampling, robot pushes, ball teleports and kicks), detects and resets
unstable envs, and reads the state out as torch tensors in named frames (``_w`` world,
``_b`` body). It knows nothing of rewards or observations: that is ``tasks/``.
"""

from __future__ import annotations

import copy
import math
import time
from dataclasses import dataclass, field
from typing import Annotated

import mujoco
import numpy as np
import torch
import tyro

from dexdribbler.sim.backend import Backend, host, host_rows, make_backend
from dexdribbler.sim.ball import BallCfg, robot_ball, set_rolling
from dexdribbler.sim.dr_params import DRParams
from dexdribbler.sim.events import apply_interval_events
from dexdribbler.sim.randomization import DomainRandCfg, DomainRandomizer
from dexdribbler.sim.restitution import BounceSwitch, restitution_solref
from dexdribbler.sim.robots import RobotSpec, get_robot
from dexdribbler.sim.scene import PhysicsCfg, SceneIndex, build_scene_xml, home_qpos, index_scene
from dexdribbler.sim.state import Kinematics, Snapshot, snapshot_fields
from dexdribbler.sim.terrains import Terrain, TerrainCfg, make_terrain
from dexdribbler.utils.rotations import yaw_from_quat
from dexdribbler.utils.timing import Timers


@dataclass(frozen=True)
class WorldCfg:
    """Everything that defines the simulated world.

    Attributes:
        robot: robot registry name (``sim/robots``: go1, cassie, nao); on the command line
            also ``--robot``.
        terrain: terrain and its parameters.
        ball: ball geometry and initial state.
        physics: solver settings and substeps per control step.
        randomization: the DR table.
        init_yaw_range_rad: initial base yaw is uniform in +-this.
        max_abs_qvel: an env whose generalised velocity exceeds this (rad/s or m/s), or
            that holds a NaN, is reset and counted as unstable. High enough for a ball that
            rolls away unchecked in an evaluation without terminations (a 3 deg ramp or
            C_D < 0 for 40 s: up to about 20 m/s, 200 rad/s); diverging simulations reach
            orders of magnitude more.
    """

    robot: Annotated[str, tyro.conf.arg(aliases=("--robot",))] = "go1"
    terrain: TerrainCfg = field(default_factory=TerrainCfg)
    ball: BallCfg = field(default_factory=BallCfg)
    physics: PhysicsCfg = field(default_factory=PhysicsCfg)
    randomization: DomainRandCfg = field(default_factory=DomainRandCfg)
    init_yaw_range_rad: float = math.pi
    max_abs_qvel: float = 1000.0


def compile_scene(cfg: WorldCfg) -> tuple[RobotSpec, Terrain, mujoco.MjModel, SceneIndex]:
    """Build and compile the scene of ``cfg``."""
    robot = get_robot(cfg.robot)
    terrain = make_terrain(cfg.terrain)
    model = mujoco.MjModel.from_xml_string(build_scene_xml(robot, terrain, robot_ball(cfg.ball, robot), cfg.physics))
    return robot, terrain, model, index_scene(model, robot)


def settled_standing(
    model: mujoco.MjModel, robot: RobotSpec, index: SceneIndex, ground_m: float, seconds: float = 1.5
) -> tuple[float, np.ndarray]:
    """(trunk height in m, the robot's joint ``qpos`` block ``index.robot_qpos``) of the nominal robot after standing
    ``seconds`` at its default pose with its PD gains at the origin (ground height ``ground_m``), ball out of reach,
    contacts critically damped as at rest (``sim/restitution.py``). About 10 ms, once per world."""
    m = copy.copy(model)
    m.opt.gravity[:] = (0.0, 0.0, -float(np.linalg.norm(model.opt.gravity)))
    m.geom_solref[np.append(index.foot_geom_ids, index.ball_geom_id)] = restitution_solref(np.zeros(1), 0.02, 0.95)
    data = mujoco.MjData(m)
    b, c = index.base_qpos.start, index.ball_qpos.start
    data.qpos[b + 2] = robot.init_base_height_m + ground_m + 0.01
    data.qpos[index.robot_qpos] = home_qpos(model, robot, index)
    data.qpos[c : c + 3] = (5.0, 5.0, 1.0)
    data.ctrl[:] = robot.default_joint_pos_rad
    for _ in range(round(seconds / m.opt.timestep)):
        mujoco.mj_step(m, data)
    return float(data.qpos[b + 2] - ground_m), np.array(data.qpos[index.robot_qpos])


class World:
    """``num_envs`` copies of the world on one backend (see module docstring)."""

    def __init__(
        self,
        cfg: WorldCfg,
        num_envs: int,
        seed: int = 0,
        backend: str = "cpu",
        threads: int | None = None,
        backend_device: str | None = None,
    ) -> None:
        self.cfg = cfg
        self.num_envs = num_envs
        self.robot, self.terrain, self.model, self.index = compile_scene(cfg)
        self.ball = robot_ball(cfg.ball, self.robot)
        """The ball (``cfg.ball`` with the robot's radius and mass where it leaves them unset)."""
        self.backend: Backend = make_backend(backend, self.model, num_envs, threads=threads, device=backend_device)
        self.device = self.backend.device
        self.rng = np.random.default_rng(seed)
        self.randomizer = DomainRandomizer(
            cfg.randomization, self.robot, self.ball, self.index, num_envs, self.terrain.drag_range, self.rng
        )
        self.randomizer.check_robot(float(self.model.body_mass[self.index.base_body_id]))
        self.bounce = BounceSwitch(cfg.randomization, self.randomizer.params, self.index, num_envs, self.device)
        """When each foot's and the ball's contact carries its restitution (``sim/restitution.py``)."""
        self.standing_base_height_m, self.standing_robot_qpos = settled_standing(
            self.model, self.robot, self.index, float(self.terrain.height_at(np.zeros(1), np.zeros(1))[0])
        )
        """Trunk height (m) over the ground and joint ``qpos`` (rad; passive joints too) at which
        the nominal robot stands still with its PD gains aiming at the default pose (the knees sag
        under its weight); resets start there (no drop)."""
        self.control_dt_s = cfg.physics.control_dt_s
        self.step_count = np.zeros(num_envs, dtype=np.int64)
        """Control steps since each env's last reset."""
        self.origin_offset_w = np.zeros((num_envs, 3))
        """Horizontal shift of each env's frame (periodic terrains wrap the world)."""
        self.unstable_resets = 0
        """Envs reset because of NaN or exploding state, since construction."""
        self.last_unstable = np.zeros(0, dtype=np.int64)
        self._default_qpos = torch.as_tensor(self.robot.default_joint_pos_rad, dtype=torch.float64)
        self._offset_t = torch.from_numpy(self.origin_offset_w).to(self.device)
        gravity = torch.tensor(self.model.opt.gravity / np.linalg.norm(self.model.opt.gravity))
        self.timers = Timers()
        """Wall-clock totals of the world's and the env's step parts (``utils/timing.py``)."""
        self.gravity_direction_w = gravity.to(self.device)
        """(3,) unit vector of gravity in the world frame (tilted on ramps)."""
        self.reset()

    # ------------------------------------------------------------------ the state, in named frames
    def snapshot_inputs(
        self,
        device: torch.device | str = "cpu",
        env_ids: torch.Tensor | np.ndarray | None = None,
        sensors: bool = True,
        dtype: torch.dtype = torch.float32,
    ) -> tuple:
        """The arguments of :func:`~dexdribbler.sim.state.snapshot_fields` for the rows ``env_ids``
        (default all): the backend's arrays, the envs' origin offsets and the terrain height under
        the base (what the env passes to its compiled step math)."""
        device = torch.device(device)
        rows = slice(None) if env_ids is None else torch.as_tensor(env_ids).cpu()
        offset = self.origin_offset_w if env_ids is None else self.origin_offset_w[np.asarray(rows)]
        offset_t = torch.from_numpy(offset).to(device=device, dtype=dtype) if offset.any() else None
        ground = None if self.terrain_is_flat else self._ground_height_at_base().to(device=device, dtype=dtype)[rows]
        readings = self.backend.sensordata[rows, -1] if sensors else None
        qpos, qvel = self.backend.qpos[rows], self.backend.qvel[rows]
        return (qpos, qvel, readings, offset_t, ground, self.gravity_direction_w, self.index, device, dtype)

    def snapshot(
        self,
        device: torch.device | str = "cpu",
        env_ids: torch.Tensor | np.ndarray | None = None,
        dtype: torch.dtype = torch.float32,
    ) -> Snapshot:
        """The state of the envs ``env_ids`` (default all) and what the sensors read at the end of
        the last physics step, in named frames (``sim/state.py``); a copy."""
        return Snapshot(**snapshot_fields(*self.snapshot_inputs(device, env_ids, True, dtype)))

    def kinematics(
        self,
        device: torch.device | str = "cpu",
        env_ids: torch.Tensor | np.ndarray | None = None,
        dtype: torch.dtype = torch.float32,
    ) -> Kinematics:
        """The fields that follow from qpos and qvel alone (what envs just reset need, whose
        sensors still hold the last physics step's readings); a copy."""
        return Kinematics(**snapshot_fields(*self.snapshot_inputs(device, env_ids, False, dtype)))

    @property
    def terrain_is_flat(self) -> bool:
        """The ground is the plane z = 0 everywhere (no height field, no periodic shape)."""
        return self.terrain.flat

    def _ground_height_at_base(self) -> torch.Tensor:
        """(N,) terrain height under the base (m), float64."""
        xy = host(self.backend.qpos)[:, self.index.base_qpos.start : self.index.base_qpos.start + 2]
        heights = np.asarray(self.terrain.height_at(xy[:, 0], xy[:, 1]), dtype=np.float64)
        return torch.from_numpy(heights).to(self.device)

    @property
    def sim_time_s(self) -> torch.Tensor:
        return self.backend.sim_time

    # ------------------------------------------------------------------ verbs for other modules
    @property
    def dr_params(self) -> DRParams:
        """Every env's sampled DR parameters (read them; change them through the verbs here)."""
        return self.randomizer.params

    @property
    def dr_scale(self) -> float:
        """Width of the DR ranges and perturbations (a curriculum's factor; 1: the full ranges)."""
        return self.randomizer.scale

    @dr_scale.setter
    def dr_scale(self, value: float) -> None:
        self.randomizer.scale = value

    def set_ball_drag(self, env_ids: np.ndarray, drag: float | np.ndarray) -> None:
        """Give the balls of ``env_ids`` the drag coefficient C_D (1/s) until their next reset."""
        ids = np.asarray(env_ids, dtype=np.int64)
        self.randomizer.params.ball_drag[ids] = np.asarray(drag, dtype=np.float64).reshape(-1, 1)
        self.randomizer.apply_drag(self.backend, ids)
        self.randomizer.mark_changed(ids)

    def set_pd_gains(self, env_ids: np.ndarray, kp: np.ndarray, kd: np.ndarray) -> None:
        """PD gains (joints,) or (len(env_ids), joints) that a controller commands of ``env_ids``:
        their actuators get them times the envs' DR motor scales, now and at every reset and motor
        resample (``DomainRandomizer.command_gains``; without DR the scales are 1)."""
        self.randomizer.command_gains(self.backend, np.asarray(env_ids, dtype=np.int64), kp, kd)

    def copy_state_to(self, data: mujoco.MjData, env_id: int) -> None:
        """Env ``env_id``'s positions and velocities into ``data`` (a viewer's or a renderer's),
        with its kinematics recomputed (``mj_forward``)."""
        data.qpos[:] = self.backend.qpos[env_id].cpu().numpy()
        data.qvel[:] = self.backend.qvel[env_id].cpu().numpy()
        mujoco.mj_forward(self.model, data)

    # ------------------------------------------------------------------ reset
    def all_envs(self) -> np.ndarray:
        return np.arange(self.num_envs)

    def reset(self, env_ids: np.ndarray | None = None) -> None:
        """Resample every DR parameter of ``env_ids`` and put them in their initial state."""
        ids = self.all_envs() if env_ids is None else np.asarray(env_ids, dtype=np.int64)
        if len(ids) == 0:
            return
        with self.timers.section("World.reset"):
            self._reset(ids)

    def _reset(self, ids: np.ndarray) -> None:
        self.randomizer.sample(ids)
        self.randomizer.apply(self.backend, ids)
        self.bounce.reset(self.backend, ids)
        self.step_count[ids] = 0
        self.origin_offset_w[ids] = 0.0
        self._sync_offset()
        qpos, qvel = self.initial_state(ids)
        self.backend.set_state(torch.as_tensor(ids), qpos, qvel)

    def initial_state(self, ids: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        """Robot at the default pose with a random heading, ball at a random offset."""
        n, rng, idx, ball = len(ids), self.rng, self.index, self.ball
        qpos = np.tile(self.model.qpos0, (n, 1))
        qvel = np.zeros((n, self.model.nv))
        period = self.terrain.period_m
        base_xy = rng.uniform(-period / 2, period / 2, size=(n, 2)) if period else np.zeros((n, 2))
        yaw = rng.uniform(-self.cfg.init_yaw_range_rad, self.cfg.init_yaw_range_rad, size=n)
        ground = self.terrain.height_at(base_xy[:, 0], base_xy[:, 1])
        b = idx.base_qpos.start
        qpos[:, b : b + 2] = base_xy
        qpos[:, b + 2] = self.standing_base_height_m + ground
        qpos[:, b + 3 : b + 7] = _level_quat(yaw)
        qpos[:, idx.robot_qpos] = self.standing_robot_qpos
        offset = rng.uniform(-ball.init_offset_range_m, ball.init_offset_range_m, size=(n, 2))
        inside = (np.abs(offset[:, 0]) < 0.3 + ball.radius_m) & (np.abs(offset[:, 1]) < 0.15 + ball.radius_m)
        offset[inside, 0] = np.where(offset[inside, 0] >= 0, 1.0, -1.0) * (0.3 + ball.radius_m)
        cos, sin = np.cos(yaw), np.sin(yaw)
        ball_xy = base_xy + np.stack(
            [cos * offset[:, 0] - sin * offset[:, 1], sin * offset[:, 0] + cos * offset[:, 1]], 1
        )
        c = idx.ball_qpos.start
        qpos[:, c : c + 2] = ball_xy
        qpos[:, c + 2] = self.ball_rest_height(ball_xy)
        qpos[:, c + 3 : c + 7] = [1.0, 0.0, 0.0, 0.0]
        v = idx.ball_qvel.start
        set_rolling(qvel, v, rng.uniform(-ball.init_speed_range_mps, ball.init_speed_range_mps, size=(n, 2)),
                     ball.radius_m)  # fmt: skip
        return torch.from_numpy(qpos), torch.from_numpy(qvel)

    def ball_rest_height(self, ball_xy: np.ndarray) -> np.ndarray:
        """Height (n,) of a ball centre resting just above the terrain at ``ball_xy`` (n, 2)."""
        return self.ball.radius_m + self.terrain.height_at(ball_xy[:, 0], ball_xy[:, 1]) + 0.005

    def place_ball_ahead(
        self, env_ids: np.ndarray, distance_m: np.ndarray | float, speed_mps: np.ndarray | float = 0.0,
        yaw_rad: np.ndarray | None = None,
    ) -> np.ndarray:  # fmt: skip
        """Put the ball of each env ``distance_m`` in front of its robot, rolling forward at
        ``speed_mps`` (one value, or one per env); with ``yaw_rad``, first turn the robot (level,
        as after a reset) to that heading. Returns the headings (n, 2) in the world frame."""
        ids = np.asarray(env_ids, dtype=np.int64)
        qpos, qvel = host_rows(self.backend.qpos, ids), host_rows(self.backend.qvel, ids)
        b, c, v = self.index.base_qpos.start, self.index.ball_qpos.start, self.index.ball_qvel.start
        if yaw_rad is not None:
            yaw = np.asarray(yaw_rad, dtype=np.float64)
            qpos[:, b + 3 : b + 7] = _level_quat(yaw)
        yaw = yaw_from_quat(torch.from_numpy(qpos[:, b + 3 : b + 7])).numpy()
        heading = np.stack([np.cos(yaw), np.sin(yaw)], axis=1)
        qpos[:, c : c + 2] = qpos[:, b : b + 2] + np.asarray(distance_m, dtype=np.float64).reshape(-1, 1) * heading
        qpos[:, c + 2] = self.ball_rest_height(qpos[:, c : c + 2])
        qpos[:, c + 3 : c + 7] = (1.0, 0.0, 0.0, 0.0)  # a free joint's spin is in its body frame: make it the world's
        qvel[:, v : v + 6] = 0.0
        set_rolling(qvel, v, np.asarray(speed_mps, dtype=np.float64).reshape(-1, 1) * heading, self.ball.radius_m)
        self.modify_state(ids, qpos, qvel)
        return heading

    # ------------------------------------------------------------------ step
    def step(self, joint_targets_rad: torch.Tensor) -> np.ndarray:
        """Advance all envs by one control step with the given joint targets.

        The per-env joint calibration offset is added to the targets (released code).
        Returns the ids of envs that were unstable and have been reset.
        """
        start = time.perf_counter()
        apply_interval_events(self)
        expected_time = self.backend.sim_time + self.cfg.physics.substeps * self.cfg.physics.timestep_s
        controls = self.actuator_targets(joint_targets_rad)
        physics_start = time.perf_counter()
        self.backend.step(controls, self.cfg.physics.substeps)
        self.timers.add("Backend.step (the physics)", time.perf_counter() - physics_start)
        self.step_count += 1
        self._switch_bounces()
        bad = self._unstable(expected_time)
        if len(bad):
            self.unstable_resets += len(bad)
            self.reset(bad)
        self.last_unstable = bad
        if self.terrain.period_m:
            self._wrap(self.terrain.period_m)
        self.timers.add("World.step (physics + world bookkeeping)", time.perf_counter() - start)
        return bad

    def actuator_targets(self, joint_targets_rad: torch.Tensor) -> torch.Tensor:
        """The backend's controls (N, joints) for joint targets: q* + the env's calibration offset
        (released code), float64 on the backend's device."""
        calibration = torch.from_numpy(self.randomizer.params.joint_calibration_rad).to(self.device)
        return joint_targets_rad.to(self.device, torch.float64) + calibration

    def _switch_bounces(self) -> None:
        """Feet and ball: vertical velocity and contact after the step, to :attr:`bounce`."""
        sensors = self.backend.sensordata[:, -1]
        feet = sensors[:, self.index.foot_vel].reshape(self.num_envs, -1, 3)[:, :, 2]
        vz_w = torch.cat([feet, self.backend.qvel[:, self.index.ball_qvel][:, 2:3]], dim=1)
        force = sensors[:, self.index.foot_force].reshape(self.num_envs, -1, 3).abs().sum(dim=2)
        in_contact = torch.cat([force, sensors[:, self.index.ball_contact]], dim=1) > 0
        self.bounce.update(self.backend, vz_w, in_contact)

    def _unstable(self, expected_time: torch.Tensor) -> np.ndarray:
        b = self.backend
        # NaN compares false and inf exceeds the bound: one reduction covers both for qvel
        ok = b.qvel.abs().amax(dim=1) <= self.cfg.max_abs_qvel
        ok &= torch.isfinite(b.qpos.sum(dim=1))
        # MuJoCo resets a diverging env itself (time back to 0): catch that too
        ok &= (b.sim_time - expected_time).abs() < 0.5 * self.cfg.physics.timestep_s
        invalid = b.invalid
        if invalid is not None:
            ok &= ~invalid
        return torch.nonzero(~ok).flatten().cpu().numpy()

    def _sync_offset(self) -> None:
        if self._offset_t.device.type != "cpu":  # on the CPU the tensor shares the array's memory
            self._offset_t.copy_(torch.from_numpy(self.origin_offset_w))

    def modify_state(self, ids: np.ndarray, qpos: np.ndarray, qvel: np.ndarray) -> None:
        t = torch.as_tensor(ids)
        time = self.backend.sim_time[t.to(self.device)].clone()
        self.backend.set_state(t, torch.from_numpy(qpos), torch.from_numpy(qvel), time=time)

    def _wrap(self, period: float) -> None:
        """Shift robot and ball back by whole periods once the robot leaves the centre one."""
        b, c = self.index.base_qpos.start, self.index.ball_qpos.start
        shift = period * np.round(host(self.backend.qpos[:, b : b + 2]) / period)
        ids = np.flatnonzero(np.any(shift != 0, axis=1))
        if len(ids) == 0:
            return
        new_qpos = host_rows(self.backend.qpos, ids)
        new_qpos[:, b : b + 2] -= shift[ids]
        new_qpos[:, c : c + 2] -= shift[ids]
        self.origin_offset_w[ids, :2] += shift[ids]
        self._sync_offset()
        self.modify_state(ids, new_qpos, host_rows(self.backend.qvel, ids))

    def close(self) -> None:
        self.backend.close()


def _level_quat(yaw: np.ndarray) -> np.ndarray:
    """(n, 4) w x y z quaternions of a level body with heading ``yaw`` (n,)."""
    return np.stack([np.cos(yaw / 2), 0 * yaw, 0 * yaw, np.sin(yaw / 2)], axis=1)
