"""Domain randomisation: the paper's DR table, per env, in one typed config.

Paper, Sec. "Training Phase in Simulator", DR table; intervals where the paper is silent
follow the released code (see ``docs/simulation.md``). Sampled values live in
:class:`~dexdribbler.sim.dr_params.DRParams` (numpy arrays, one row per env) so that the task's privileged state and
the estimator can read them; :func:`apply_params` writes them into the backend's per-env
models.

Restitution: ``sim/restitution.py`` (sampled e -> contact damping; when a contact carries it).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, fields

import numpy as np
import torch

from dexdribbler.sim.backend import Backend
from dexdribbler.sim.ball import BallCfg, drag_damping, inertia_ratio
from dexdribbler.sim.dr_params import DRParams, Range
from dexdribbler.sim.robots import RobotSpec
from dexdribbler.sim.scene import SceneIndex

PAPER_BALL_MASS_KG = 0.3
"""Nominal mass of the paper's size-3 ball, the centre of its DR range."""
PAPER_BALL_MASS_RANGE_KG = (0.2, 0.4)
"""The paper's DR range of the ball's mass (kg); a robot with another ball scales it by that
ball's mass over ``PAPER_BALL_MASS_KG``."""


@dataclass(frozen=True)
class DomainRandCfg:
    """Ranges (uniform, inclusive) and resampling intervals.

    Attributes:
        enabled: False samples every parameter at its nominal value.
        extremes: every value at one end of its range, each end with probability 1/2 (the
            soak command, ``scripts/soak.py``); False: uniform in the range.
        payload_kg: mass added to the trunk (paper: [-1, 2] kg).
        motor_stiffness_scale: factor on kp per joint (paper: 95-105 %).
        motor_damping_scale: factor on kd per joint (paper: 90-110 %).
        joint_calibration_rad: offset added to every joint target (paper: +-0.02 rad).
        foot_friction: robot-terrain sliding friction per foot (paper: [0.1, 2.0]).
        foot_restitution: robot-terrain restitution per foot (paper: [0, 2.0]).
        com_displacement_m: trunk centre-of-mass shift in x, y and z (paper: +-0.15 m).
        ball_mass_kg: a range set by hand is used as given; None (the default): the paper's
            [0.2, 0.4] kg for its 0.3 kg ball, scaled by the ball's nominal mass over 0.3
            (``BallCfg.nominal_mass_kg``, by default the robot's ball: the Go1's 0.3 kg,
            [0.2, 0.4] kg; the NAO's 0.044 kg, [0.029, 0.059] kg; :meth:`ball_mass_range_kg`).
        ball_restitution: ball-terrain restitution (released code: [0, 1]).
        ball_drag: C_D of a = -C_D v (paper: [-0.1, 0.5]); a terrain may narrow it.
        camera_frame_rate: probability that a new ball detection arrives in a control
            step (paper: [0.3, 0.7]).
        ball_teleport_m: distance of a random ball teleport (paper: [0, 1] m).
        ball_perturb_velocity_mps: magnitude of a random ball velocity kick (paper:
            [0, 0.3] m/s).
        robot_push_velocity_mps: max horizontal push added to the base velocity
            (released code: 0.5 m/s every 7 s).
        motor_resample_interval_steps: kp, kd and calibration are resampled this often
            (released code: 450 control steps).
        drag_resample_interval_s: ball drag resampled this often (released code: 19 s).
        push_interval_s: robot push interval (released code: 7 s).
        ball_teleport_interval_s: mean interval between ball teleports (ours: 10 s;
            paper and released code silent). Each env draws its events independently.
        ball_perturb_interval_s: mean interval between ball velocity kicks (ours: 7 s).
        restitution_timeconst_s: contact time constant used with the restitution damping.
        max_restitution: restitution clip for the physics (see module docstring).
        ground_restitution: the terrain's own restitution, averaged with a foot's or the
            ball's (PhysX's default combine; the released terrain: 0).
        bounce_threshold_mps: impacts slower than this do not bounce (PhysX's bounce
            threshold; legged_gym and walk-these-ways: 0.5 m/s).
    """

    enabled: bool = True
    extremes: bool = False
    payload_kg: Range = (-1.0, 2.0)
    motor_stiffness_scale: Range = (0.95, 1.05)
    motor_damping_scale: Range = (0.9, 1.1)
    joint_calibration_rad: Range = (-0.02, 0.02)
    foot_friction: Range = (0.1, 2.0)
    foot_restitution: Range = (0.0, 2.0)
    com_displacement_m: Range = (-0.15, 0.15)
    ball_mass_kg: Range | None = None
    ball_restitution: Range = (0.0, 1.0)
    ball_drag: Range = (-0.1, 0.5)
    camera_frame_rate: Range = (0.3, 0.7)
    ball_teleport_m: Range = (0.0, 1.0)
    ball_perturb_velocity_mps: Range = (0.0, 0.3)
    robot_push_velocity_mps: Range = (0.0, 0.5)
    motor_resample_interval_steps: int = 450
    drag_resample_interval_s: float = 19.0
    push_interval_s: float = 7.0
    ball_teleport_interval_s: float = 10.0
    ball_perturb_interval_s: float = 7.0
    restitution_timeconst_s: float = 0.02
    max_restitution: float = 0.95
    ground_restitution: float = 0.0
    bounce_threshold_mps: float = 0.5

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, tuple) and not value[0] <= value[1]:  # ball_mass_kg may be None
                raise ValueError(f"domain randomisation range {f.name}={value}: low must be <= high")
        if self.motor_resample_interval_steps < 1:
            raise ValueError(f"motor_resample_interval_steps must be >= 1, got {self.motor_resample_interval_steps}")
        if not 0.0 <= self.max_restitution < 1.0:
            raise ValueError(f"max_restitution must be in [0, 1), got {self.max_restitution}")
        physical = {
            "foot_friction": "> 0",
            "ball_mass_kg": "> 0",
            "foot_restitution": ">= 0",
            "ball_restitution": ">= 0",
            "motor_stiffness_scale": "> 0",
            "motor_damping_scale": ">= 0",
        }
        for name, allowed in physical.items():
            if getattr(self, name) is None:
                continue
            low = getattr(self, name)[0]
            if (low <= 0) if allowed == "> 0" else (low < 0):
                raise ValueError(f"domain randomisation range {name}={getattr(self, name)}: values must be {allowed}")
        if self.bounce_threshold_mps < 0 or self.ground_restitution < 0:
            raise ValueError(
                f"bounce_threshold_mps={self.bounce_threshold_mps} and ground_restitution={self.ground_restitution} "
                "must be >= 0"
            )

    def ball_mass_range_kg(self, nominal_mass_kg: float) -> Range:
        """The ball-mass range for a ball of ``nominal_mass_kg``: :attr:`ball_mass_kg` when set,
        else the paper's range times nominal / 0.3 kg."""
        if self.ball_mass_kg is not None:
            return self.ball_mass_kg
        factor = nominal_mass_kg / PAPER_BALL_MASS_KG
        return (PAPER_BALL_MASS_RANGE_KG[0] * factor, PAPER_BALL_MASS_RANGE_KG[1] * factor)


NOMINAL = {
    "payload_kg": 0.0,
    "motor_stiffness_scale": 1.0,
    "motor_damping_scale": 1.0,
    "joint_calibration_rad": 0.0,
    "foot_friction": 1.0,
    "foot_restitution": 0.0,
    "com_displacement_m": 0.0,
    "ball_mass_kg": 0.3,
    "ball_restitution": 0.5,
    "ball_drag": 0.0,
    "camera_frame_rate": 1.0,
}
"""Values used when randomisation is disabled (the ball's mass: the ball's nominal mass)."""


@dataclass(frozen=True)
class _SamplePlan:
    """Where each sampled column of :attr:`DRParams.matrix` takes its uniform number from."""

    columns: slice | np.ndarray  # (C,) matrix columns, fields in field order (a slice when contiguous)
    draw_width: int  # numbers drawn per env
    field_start: np.ndarray  # (C,) start of the column's field in the draw, per env
    field_width: np.ndarray  # (C,)
    place: np.ndarray  # (C,) the column's place in its field
    low: np.ndarray  # (C,) sampling range
    span: np.ndarray  # (C,) high - low
    nominal: np.ndarray  # (C,) values without randomisation


class DomainRandomizer:
    """Samples :class:`DRParams` for subsets of envs and writes them to the backend."""

    def __init__(
        self,
        cfg: DomainRandCfg,
        robot: RobotSpec,
        ball: BallCfg,
        index: SceneIndex,
        num_envs: int,
        drag_range: Range | None,
        rng: np.random.Generator,
    ) -> None:
        cfg = dataclasses.replace(cfg, ball_mass_kg=cfg.ball_mass_range_kg(float(ball.nominal_mass_kg)))  # type: ignore[arg-type]
        self.cfg = cfg
        """The DR table with its ball-mass range resolved (:meth:`DomainRandCfg.ball_mass_range_kg`)."""
        self.robot = robot
        self.ball = ball
        self._nominal = {**NOMINAL, "ball_mass_kg": float(ball.nominal_mass_kg)}  # type: ignore[arg-type]
        self.index = index
        self.rng = rng
        self.drag_range = drag_range if drag_range is not None else cfg.ball_drag
        nj, nf = robot.num_joints, robot.num_feet
        widths = {
            "motor_stiffness_scale": nj,
            "motor_damping_scale": nj,
            "joint_calibration_rad": nj,
            "payload_kg": 1,
            "com_displacement_m": 3,
            "foot_friction": nf,
            "foot_restitution": nf,
            "ball_mass_kg": 1,
            "ball_restitution": 1,
            "ball_drag": 1,
            "camera_frame_rate": 1,
        }
        self.params = DRParams(**{k: np.full((num_envs, w), self._nominal[k]) for k, w in widths.items()})
        self._plans: dict[tuple[tuple[str, ...] | None, float], _SamplePlan] = {}
        joints = (num_envs, widths["motor_stiffness_scale"])
        self.commanded_gains = tuple(
            np.broadcast_to(np.asarray(g, dtype=np.float64), joints).copy()
            for g in (robot.kp_nm_per_rad, robot.kd_nms_per_rad)
        )
        """(kp, kd), each (N, joints): what the controller asks of each env's actuators (the robot's
        nominal gains unless a deploy runtime commands others, :meth:`command_gains`); the actuators
        get them times the env's motor scales, at every reset and motor resample."""
        self.privileged_f32 = self.params.privileged(cfg, self.drag_range).astype(np.float32)
        """(N, 51) :meth:`DRParams.privileged` in float32, kept current by :meth:`mark_changed` (the
        privileged state and estimator targets read it; on the CPU without a copy)."""
        self.version = 0
        """Incremented whenever any parameter changes (lets readers cache derived arrays)."""
        self.row_version = np.zeros(num_envs, dtype=np.int64)
        """The version at which each env's parameters last changed (readers update only those rows)."""
        self._scale = 1.0

    @property
    def scale(self) -> float:
        """Width of the sampled ranges as a fraction of the configured ones (a training
        curriculum, ``learning/config.py``): 1 samples the full ranges, 0 only the easiest value."""
        return self._scale

    @scale.setter
    def scale(self, value: float) -> None:
        if not 0.0 <= value <= 1.0:
            raise ValueError(f"domain randomisation scale must be in [0, 1], got {value}")
        self._scale = float(value)

    def _range(self, name: str) -> Range:
        return self.drag_range if name == "ball_drag" else getattr(self.cfg, name)

    def nominal(self, name: str) -> float:
        """The value of ``name`` without randomisation (the drag: the middle of its range)."""
        return float(np.mean(self.drag_range)) if name == "ball_drag" else self._nominal[name]

    def sampling_range(self, name: str) -> Range:
        """The configured range of ``name`` narrowed by :attr:`scale` towards its nominal value
        (clipped into the range): low' = c + s (low - c), high' = c + s (high - c).

        Only sampling narrows; the privileged state is still normalised by the full range.
        """
        low, high = self._range(name)
        if self._scale >= 1.0:
            return low, high
        centre = float(np.clip(self.nominal(name), low, high))
        return centre + self._scale * (low - centre), centre + self._scale * (high - centre)

    def event_magnitude(self, magnitude: Range) -> Range:
        """A perturbation's magnitude range (pushes, teleports, ball kicks) times :attr:`scale`."""
        return magnitude[0] * self._scale, magnitude[1] * self._scale

    def sample(self, env_ids: np.ndarray, names: tuple[str, ...] | None = None) -> None:
        """Resample ``names`` (default: all) for ``env_ids``.

        One uniform draw serves every parameter, split in field order: the same values as one
        ``uniform(low, high)`` draw per field (numpy forms both as low + (high - low) u), written
        in one assignment."""
        env_ids = np.asarray(env_ids, dtype=np.int64)
        plan = self._plan(names)
        n = len(env_ids)
        rows = (env_ids, plan.columns) if isinstance(plan.columns, slice) else (env_ids[:, None], plan.columns)
        if not self.cfg.enabled:
            self.params.matrix[rows] = plan.nominal
        else:
            u = self.rng.random(n * plan.draw_width)
            if self.cfg.extremes:
                u = (u < 0.5).astype(u.dtype)
            # value (env i, column j) = u[n * (start of j's field in the draw) + i * (field width) + (j's place in it)]
            draw = n * plan.field_start + np.arange(n)[:, None] * plan.field_width + plan.place
            self.params.matrix[rows] = plan.low + plan.span * u[draw]
        self.mark_changed(env_ids)

    def mark_changed(self, env_ids: np.ndarray) -> None:
        """Record that the parameters of ``env_ids`` changed (after an edit from outside too):
        refreshes their rows of :attr:`privileged_f32` and the versions readers cache by."""
        self.privileged_f32[env_ids] = self.params.privileged(self.cfg, self.drag_range, env_ids)
        self.version += 1
        self.row_version[env_ids] = self.version

    def _plan(self, names: tuple[str, ...] | None) -> _SamplePlan:
        key = (names, self._scale)
        plan = self._plans.get(key)
        if plan is None:
            if len(self._plans) > 16:  # scales of a curriculum: keep only recent ones
                self._plans.clear()
            chosen = [f.name for f in fields(self.params) if names is None or f.name in names]
            unknown = sorted(set(names or ()) - set(self.params.columns))
            if unknown or not chosen:
                raise ValueError(f"unknown DR parameters {unknown or names}; known: {list(self.params.columns)}")
            columns, field_start, field_width, place, low, span, nominal = [], [], [], [], [], [], []
            start = 0
            for name in chosen:
                sl = self.params.columns[name]
                width = sl.stop - sl.start
                lo, hi = self.sampling_range(name)
                columns += range(sl.start, sl.stop)
                field_start += [start] * width
                field_width += [width] * width
                place += range(width)
                low += [lo] * width
                span += [hi - lo] * width
                nominal += [self.nominal(name)] * width
                start += width
            contiguous = columns == list(range(columns[0], columns[-1] + 1))
            plan = self._plans[key] = _SamplePlan(
                slice(columns[0], columns[-1] + 1) if contiguous else np.array(columns),
                start,
                *(np.array(v) for v in (field_start, field_width, place, low, span, nominal)),
            )
        return plan

    def _motor_updates(self, env_ids: np.ndarray) -> list[tuple[str, object, np.ndarray]]:
        p, (kp_cmd, kd_cmd) = self.params, self.commanded_gains
        kp = kp_cmd[env_ids] * p.motor_stiffness_scale[env_ids]
        kd = kd_cmd[env_ids] * p.motor_damping_scale[env_ids]
        return [
            ("actuator_gainprm", (slice(None), 0), kp),
            ("actuator_biasprm", (slice(None), 1), -kp),
            ("actuator_biasprm", (slice(None), 2), -kd),
        ]

    def _drag_updates(self, env_ids: np.ndarray) -> list[tuple[str, object, np.ndarray]]:
        damping = drag_damping(
            self.params.ball_drag[env_ids, 0], self.params.ball_mass_kg[env_ids, 0], inertia_ratio(self.ball)
        )
        dofs = np.arange(self.index.ball_qvel.start, self.index.ball_qvel.start + 2)
        return [("dof_damping", dofs, np.repeat(damping[:, None], 2, axis=1))]

    def check_robot(self, trunk_mass_kg: float) -> None:
        """Reject a payload range that would make the trunk's mass <= 0."""
        if trunk_mass_kg + self.cfg.payload_kg[0] <= 0:
            raise ValueError(
                f"domain randomisation range payload_kg={self.cfg.payload_kg}: the trunk ({trunk_mass_kg:.3f} kg) "
                f"would weigh <= 0; allowed: low > {-trunk_mass_kg:.3f}"
            )

    def apply(self, backend: Backend, env_ids: np.ndarray) -> None:
        """Write the sampled parameters of ``env_ids`` into the backend's models (restitution
        reaches the contacts through ``sim/restitution.py``)."""
        p, idx, model = self.params, self.index, backend.model
        base, ball_id = idx.base_body_id, idx.ball_body_id
        mass = p.ball_mass_kg[env_ids, 0]
        inertia = inertia_ratio(self.ball) * mass * self.ball.radius_m**2
        updates = [
            ("body_mass", base, model.body_mass[base] + p.payload_kg[env_ids, 0]),
            ("body_ipos", base, model.body_ipos[base] + p.com_displacement_m[env_ids]),
            ("geom_friction", (idx.foot_geom_ids, 0), p.foot_friction[env_ids]),
            ("body_mass", ball_id, mass),
            ("body_inertia", ball_id, np.repeat(inertia[:, None], 3, axis=1)),
            *self._motor_updates(env_ids),
            *self._drag_updates(env_ids),
        ]
        backend.set_model_fields(torch.as_tensor(env_ids), updates)

    def apply_drag(self, backend: Backend, env_ids: np.ndarray) -> None:
        """Ball drag as damping of the ball's horizontal dofs (see ``sim/ball.py``)."""
        backend.set_model_fields(torch.as_tensor(env_ids), self._drag_updates(env_ids))

    def apply_motors(self, backend: Backend, env_ids: np.ndarray) -> None:
        """Write only kp and kd (interval resampling, commanded gains)."""
        backend.set_model_fields(torch.as_tensor(env_ids), self._motor_updates(env_ids))

    def command_gains(self, backend: Backend, env_ids: np.ndarray, kp: np.ndarray, kd: np.ndarray) -> None:
        """Set :attr:`commanded_gains` of ``env_ids`` (each (joints,) or (len(env_ids), joints)) and
        write them with the envs' motor scales: a damping stop (kp 0) stays one across a resample."""
        for commanded, gain in zip(self.commanded_gains, (kp, kd), strict=True):
            commanded[env_ids] = gain
        self.apply_motors(backend, env_ids)
