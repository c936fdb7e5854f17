"""Interval events of the domain randomisation (released code): what happens to running
episodes between resets, each a function of the world.

mjlab's ``EventTerm`` (mode ``interval``) is the anchor; here the intervals and magnitudes are
the fields of ``DomainRandCfg`` and the state edits go through the world's verbs.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from dexdribbler.sim.backend import host_rows

if TYPE_CHECKING:
    from dexdribbler.sim.world import World


def periodic(world: World, interval_s: float, active: np.ndarray) -> np.ndarray:
    """Mask of envs whose step count is a positive multiple of the interval."""
    every = max(1, round(interval_s / world.control_dt_s))
    return active & (world.step_count % every == 0)


def apply_interval_events(world: World) -> None:
    """Before each control step (released code's intervals): motor gains and calibration
    resampled every ``motor_resample_interval_steps``, the ball drag every
    ``drag_resample_interval_s``, robot pushes every ``push_interval_s``; ball teleports and
    kicks as Poisson events with the mean intervals ``ball_teleport_interval_s`` and
    ``ball_perturb_interval_s``. Magnitudes follow the DR scale (``event_magnitude``)."""
    dr, cfg = world.randomizer, world.cfg.randomization
    if not cfg.enabled:
        return
    active = world.step_count > 0
    motors = np.flatnonzero(active & (world.step_count % cfg.motor_resample_interval_steps == 0))
    if len(motors):
        dr.sample(motors, ("motor_stiffness_scale", "motor_damping_scale", "joint_calibration_rad"))
        dr.apply_motors(world.backend, motors)
    drag = np.flatnonzero(periodic(world, cfg.drag_resample_interval_s, active))
    if len(drag):
        dr.sample(drag, ("ball_drag",))
        dr.apply_drag(world.backend, drag)
    push = periodic(world, cfg.push_interval_s, active)
    # Poisson events (mean intervals; 0 disables): one draw per env and event
    rates = np.array([cfg.ball_teleport_interval_s, cfg.ball_perturb_interval_s])
    prob = np.where(rates > 0, world.control_dt_s / np.where(rates > 0, rates, 1.0), 0.0)
    teleport, kick = world.rng.random((2, world.num_envs)) < prob[:, None]
    ids = np.flatnonzero(push | teleport | kick)
    if len(ids) == 0:
        return
    qpos, qvel = host_rows(world.backend.qpos, ids), host_rows(world.backend.qvel, ids)
    b, c, v = world.index.base_qvel.start, world.index.ball_qpos.start, world.index.ball_qvel.start
    # an event kind without envs this step draws nothing (a draw of size 0 leaves the RNG as it is)
    rows = push[ids]
    if rows.any():
        push_mps = dr.event_magnitude(cfg.robot_push_velocity_mps)
        qvel[rows, b : b + 2] += random_planar(world.rng, rows.sum(), push_mps)
    rows = teleport[ids]
    if rows.any():
        qpos[rows, c : c + 2] += random_planar(world.rng, rows.sum(), dr.event_magnitude(cfg.ball_teleport_m))
        qpos[rows, c + 2] = np.maximum(qpos[rows, c + 2], world.ball_rest_height(qpos[rows, c : c + 2]))
    rows = kick[ids]
    if rows.any():
        qvel[rows, v : v + 2] += random_planar(world.rng, rows.sum(), dr.event_magnitude(cfg.ball_perturb_velocity_mps))
    world.modify_state(ids, qpos, qvel)


def random_planar(rng: np.random.Generator, n: int, magnitude: tuple[float, float]) -> np.ndarray:
    """n planar vectors, uniform direction, magnitude uniform in ``magnitude``."""
    angle = rng.uniform(-np.pi, np.pi, size=n)
    size = rng.uniform(*magnitude, size=n)
    return np.stack([np.cos(angle), np.sin(angle)], axis=1) * size[:, None]
