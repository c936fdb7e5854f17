"""Interval events of the domain randomisation (released code): what happens to running
episodes between resets, declared as a list of :class:`EventTerm`.

mjlab's ``EventTerm`` (mode ``interval``) is the anchor. An event fires in an env when its
schedule says so: every ``interval`` control steps (``steps``), every ``interval`` seconds
rounded to control steps (``seconds``), or as a Poisson process with that mean interval
(``poisson``: one uniform number per env and step; 0 disables). ``model`` events change per-env
model parameters through the randomiser; ``state`` events edit the positions and velocities of
the envs they fire in, all of one step's state events in one write. The intervals and
magnitudes are fields of ``DomainRandCfg`` (``--env.world.randomization.*``); magnitudes
follow the DR scale (``DomainRandomizer.event_magnitude``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

import numpy as np

from dexdribbler.sim.backend import host_rows

if TYPE_CHECKING:
    from dexdribbler.sim.world import World


@dataclass(frozen=True)
class EventTerm:
    """One interval event.

    Attributes:
        name: the event's name.
        kind: ``model`` (``apply(world, ids)``) or ``state`` (``apply(world, rows, qpos, qvel)``
            on float64 copies of the firing envs' state, ``rows`` the mask of those it fires in).
        schedule: ``steps``, ``seconds`` or ``poisson`` (module docstring).
        interval: the ``DomainRandCfg`` field that holds the interval.
        apply: what the event does.
    """

    name: str
    kind: Literal["model", "state"]
    schedule: Literal["steps", "seconds", "poisson"]
    interval: str
    apply: Callable[..., None]


def _resample_motors(world: World, ids: np.ndarray) -> None:
    world.randomizer.sample(ids, ("motor_stiffness_scale", "motor_damping_scale", "joint_calibration_rad"))
    world.randomizer.apply_motors(world.backend, ids)


def _resample_drag(world: World, ids: np.ndarray) -> None:
    world.randomizer.sample(ids, ("ball_drag",))
    world.randomizer.apply_drag(world.backend, ids)


def _push_robot(world: World, rows: np.ndarray, qpos: np.ndarray, qvel: np.ndarray) -> None:
    """The base gets a planar velocity kick (``robot_push_velocity_mps``)."""
    b, cfg = world.index.base_qvel.start, world.cfg.randomization
    qvel[rows, b : b + 2] += random_planar(
        world.rng, rows.sum(), world.randomizer.event_magnitude(cfg.robot_push_velocity_mps)
    )


def _teleport_ball(world: World, rows: np.ndarray, qpos: np.ndarray, qvel: np.ndarray) -> None:
    """The ball jumps by up to ``ball_teleport_m`` in the plane, resting on the terrain or above."""
    c, cfg = world.index.ball_qpos.start, world.cfg.randomization
    qpos[rows, c : c + 2] += random_planar(world.rng, rows.sum(), world.randomizer.event_magnitude(cfg.ball_teleport_m))
    qpos[rows, c + 2] = np.maximum(qpos[rows, c + 2], world.ball_rest_height(qpos[rows, c : c + 2]))


def _kick_ball(world: World, rows: np.ndarray, qpos: np.ndarray, qvel: np.ndarray) -> None:
    """The ball gets a planar velocity kick (``ball_perturb_velocity_mps``)."""
    v, cfg = world.index.ball_qvel.start, world.cfg.randomization
    magnitude = world.randomizer.event_magnitude(cfg.ball_perturb_velocity_mps)
    qvel[rows, v : v + 2] += random_planar(world.rng, rows.sum(), magnitude)


EVENTS = (
    EventTerm("motor_resample", "model", "steps", "motor_resample_interval_steps", _resample_motors),
    EventTerm("drag_resample", "model", "seconds", "drag_resample_interval_s", _resample_drag),
    EventTerm("robot_push", "state", "seconds", "push_interval_s", _push_robot),
    EventTerm("ball_teleport", "state", "poisson", "ball_teleport_interval_s", _teleport_ball),
    EventTerm("ball_kick", "state", "poisson", "ball_perturb_interval_s", _kick_ball),
)
"""The released code's interval events (and the ball's, ours), in the order they are drawn."""


def apply_interval_events(world: World, events: tuple[EventTerm, ...] = EVENTS) -> None:
    """Before each control step, with DR enabled: every event that fires in some env, ``model``
    events at once, ``state`` events on one copy of the firing envs' state, written back once.
    The Poisson numbers of all Poisson events are drawn together, one per env and event; an
    event without envs this step draws nothing (a draw of size 0 leaves the RNG as it is)."""
    cfg = world.cfg.randomization
    if not cfg.enabled:
        return
    active = world.step_count > 0
    poisson = [e for e in events if e.schedule == "poisson"]
    fired: dict[str, np.ndarray] = {}
    for event in events:
        if event.schedule == "poisson":
            if event.name not in fired:  # the first Poisson event draws for all of them, in order
                rates = np.array([getattr(cfg, e.interval) for e in poisson], dtype=np.float64)
                prob = np.where(rates > 0, world.control_dt_s / np.where(rates > 0, rates, 1.0), 0.0)
                draws = world.rng.random((len(poisson), world.num_envs)) < prob[:, None]
                fired.update({e.name: d for e, d in zip(poisson, draws, strict=True)})
            continue
        interval = getattr(cfg, event.interval)
        every = interval if event.schedule == "steps" else round(interval / world.control_dt_s)
        mask = active & (world.step_count % max(1, every) == 0)
        if event.kind == "model":
            ids = np.flatnonzero(mask)
            if len(ids):
                event.apply(world, ids)
        else:
            fired[event.name] = mask
    states = [e for e in events if e.kind == "state"]
    any_fired = np.zeros(world.num_envs, dtype=bool)
    for event in states:
        any_fired |= fired[event.name]
    ids = np.flatnonzero(any_fired)
    if len(ids) == 0:
        return
    qpos, qvel = host_rows(world.backend.qpos, ids), host_rows(world.backend.qvel, ids)
    for event in states:
        rows = fired[event.name][ids]
        if rows.any():
            event.apply(world, rows, qpos, qvel)
    world.modify_state(ids, qpos, qvel)


def random_planar(rng: np.random.Generator, n: int, magnitude: tuple[float, float]) -> np.ndarray:
    """n planar vectors, uniform direction, magnitude uniform in ``magnitude``."""
    angle = rng.uniform(-np.pi, np.pi, size=n)
    size = rng.uniform(*magnitude, size=n)
    return np.stack([np.cos(angle), np.sin(angle)], axis=1) * size[:, None]
