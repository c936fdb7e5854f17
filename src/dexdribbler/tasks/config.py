"""Configuration of the dribbling task: one typed dataclass tree, one place for defaults."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from dexdribbler.guidance.feedback import GuidanceCfg
from dexdribbler.guidance.raibert import RaibertCfg
from dexdribbler.guidance.shaping import ShapingCfg
from dexdribbler.sim.world import WorldCfg
from dexdribbler.tasks.actions import ActionCfg
from dexdribbler.tasks.commands import CommandCfg, KickoffCfg
from dexdribbler.tasks.dribbling import RewardCfg
from dexdribbler.tasks.gait import GaitCfg
from dexdribbler.tasks.terminations import TerminationCfg


@dataclass(frozen=True)
class ObservationCfg:
    """Observation realism and layout.

    Attributes:
        history_length: steps of policy observation the policy and estimator see (25).
        clip: every observation value is clipped to +-clip.
        noise_level: factor on every term's noise (0 disables noise).
        vision_lag_steps: the ball position the policy sees is this many control steps old.
        estimator_targets: ``full`` (paper: DR parameters, body velocities and height, the
            ball's true relative position and velocity and its position predicted for the
            next two steps) or ``reduced`` (DribbleBot: body velocities, height, ball
            position and velocity); in a training config ``preset``: the method's own.
    """

    history_length: int = 25
    clip: float = 5.0
    noise_level: float = 1.0
    vision_lag_steps: int = 2
    estimator_targets: Literal["preset", "full", "reduced"] = "full"

    def __post_init__(self) -> None:
        if self.history_length < 1:
            raise ValueError(f"history_length must be >= 1, got {self.history_length}")
        if self.vision_lag_steps < 0:
            raise ValueError(f"vision_lag_steps must be >= 0, got {self.vision_lag_steps}")


@dataclass(frozen=True)
class DribbleEnvCfg:
    """The whole dribbling task.

    Attributes:
        world: robot, ball, terrain, physics, domain randomisation.
        episode_length_s: episode duration (40 s).
        commands: ball-velocity commands.
        kickoff: episodes that start behind the ball, facing the command.
        gait: gait timing reference.
        observations: observation realism and layout.
        actions: action scaling and lag (``tasks/actions.py``).
        rewards: DribbleBot reward set.
        terminations: termination thresholds.
        guidance: feedback controller of the dynamic supervision.
        raibert: Raibert heuristic.
        shaping: reward shaping by the guidance (``off`` for DribbleBot and DribbleBot+).
    """

    world: WorldCfg = field(default_factory=WorldCfg)
    episode_length_s: float = 40.0
    commands: CommandCfg = field(default_factory=CommandCfg)
    kickoff: KickoffCfg = field(default_factory=KickoffCfg)
    gait: GaitCfg = field(default_factory=GaitCfg)
    observations: ObservationCfg = field(default_factory=ObservationCfg)
    actions: ActionCfg = field(default_factory=ActionCfg)
    rewards: RewardCfg = field(default_factory=RewardCfg)
    terminations: TerminationCfg = field(default_factory=TerminationCfg)
    guidance: GuidanceCfg = field(default_factory=GuidanceCfg)
    raibert: RaibertCfg = field(default_factory=RaibertCfg)
    shaping: ShapingCfg = field(default_factory=ShapingCfg)

    def __post_init__(self) -> None:
        if self.episode_length_s <= 0:
            raise ValueError(f"episode_length_s must be > 0, got {self.episode_length_s}")
