"""The sampled domain-randomisation parameters of every env, and their privileged layout.

One (N, P) float64 matrix whose column blocks are the parameters (``DomainRandomizer``
samples them, ``sim/randomization.py``); the first blocks, in the released code's order, are
the DR part of the critic's and the estimator's privileged state.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from dexdribbler.sim.randomization import DomainRandCfg

Range = tuple[float, float]


@dataclass
class DRParams:
    """Sampled parameters, one row per env (numpy float64).

    Every field is a column block (a view) of one (N, P) matrix, :attr:`matrix`, in field
    order: a reset writes all of them in one assignment and the privileged block is one slice.
    Edit values in place (``params.ball_drag[:] = ...``), never rebind a field.
    """

    motor_stiffness_scale: np.ndarray  # (N, joints)
    motor_damping_scale: np.ndarray  # (N, joints)
    joint_calibration_rad: np.ndarray  # (N, joints)
    payload_kg: np.ndarray  # (N, 1)
    com_displacement_m: np.ndarray  # (N, 3)
    foot_friction: np.ndarray  # (N, feet)
    foot_restitution: np.ndarray  # (N, feet)
    ball_mass_kg: np.ndarray  # (N, 1)
    ball_restitution: np.ndarray  # (N, 1)
    ball_drag: np.ndarray  # (N, 1)
    camera_frame_rate: np.ndarray  # (N, 1)

    PRIVILEGED = (
        "motor_stiffness_scale",
        "motor_damping_scale",
        "joint_calibration_rad",
        "payload_kg",
        "com_displacement_m",
        "foot_friction",
        "foot_restitution",
        "ball_mass_kg",
        "ball_restitution",
        "ball_drag",
    )
    """Order of the DR block of the privileged state (released code)."""

    def __post_init__(self) -> None:
        blocks = [np.asarray(getattr(self, f.name), dtype=np.float64) for f in fields(self)]
        self.matrix = np.concatenate([b.reshape(len(b), -1) for b in blocks], axis=1)
        """(N, P) every parameter, fields in order; the fields are views of it."""
        self.columns: dict[str, slice] = {}
        start = 0
        for f, block in zip(fields(self), blocks, strict=True):
            width = block.reshape(len(block), -1).shape[1]
            self.columns[f.name] = slice(start, start + width)
            setattr(self, f.name, self.matrix[:, start : start + width])
            start += width
        if list(self.columns)[: len(self.PRIVILEGED)] != list(self.PRIVILEGED):  # pragma: no cover
            raise TypeError("the privileged fields must come first, in field order")
        self._privileged = slice(0, self.columns[self.PRIVILEGED[-1]].stop)
        self._normalisation: dict[tuple[DomainRandCfg, Range], tuple[np.ndarray, np.ndarray]] = {}

    def layout(self) -> list[tuple[str, int]]:
        """(name, width) of each privileged block."""
        return [(name, getattr(self, name).shape[1]) for name in self.PRIVILEGED]

    def privileged(self, cfg: DomainRandCfg, drag_range: Range, rows: np.ndarray | None = None) -> np.ndarray:
        """(N, 51 for Go1), or (len(rows), 51): DR parameters normalised to [0, 1] by their
        configured ranges, (x - low) / (high - low) (0 for an empty range); the drag is physical.
        ``cfg`` has every range resolved (the randomizer's: the ball-mass range set for its ball)."""
        key = (cfg, tuple(drag_range))
        norm = self._normalisation.get(key)
        if norm is None:
            low, span = [], []
            for name in self.PRIVILEGED:
                bounds = (0.0, 1.0) if name == "ball_drag" else getattr(cfg, name)  # x - 0 / 1 = x exactly
                if bounds is None:
                    raise ValueError(
                        f"DomainRandCfg.{name} is None here: the privileged state is normalised by resolved "
                        "ranges; pass the randomizer's cfg (DomainRandCfg.ball_mass_range_kg(nominal_mass_kg))"
                    )
                lo, hi = bounds
                width = getattr(self, name).shape[1]
                low += [lo] * width
                span += [hi - lo if hi > lo else np.inf] * width  # (x - lo) / inf = 0
            norm = self._normalisation[key] = (np.array(low), np.array(span))
        block = self.matrix[:, self._privileged] if rows is None else self.matrix[rows, self._privileged]
        return (block - norm[0]) / norm[1]
