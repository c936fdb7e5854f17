"""Raibert-heuristic foot targets for a reference body velocity (Raibert 1986; as in
walk-these-ways, and in the released DexDribbler code).

In the yaw frame (x forward, y left, origin at the base), foot i's target is its nominal
stance position plus an offset that grows with the phase of its gait cycle:

    phase_i = |1 - 2 f_i| - 0.5               (f_i: the foot's gait index in [0, 1))
    x_i = x_nom_i + phase_i v_ref_x T_half
    y_i = y_nom_i + phase_i (v_ref_y + s_i w_z l / 2) T_half

with T_half = duration / frequency (half a gait period for duration 0.5), l the nominal
stance length, w_z the yaw rate and s_i = +1 front, -1 rear. The released code used only
the yaw-rate term for y; the lateral reference velocity is added here because v_ref is a
2-D body velocity (``use_lateral_velocity`` restores the released form).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch


@dataclass(frozen=True)
class RaibertCfg:
    """Nominal stance and gait timing.

    Attributes:
        stance_length_m: front-rear distance of the nominal footholds (x = +-l/2).
        stance_width_m: left-right distance of the nominal footholds (y = +-w/2).
        use_lateral_velocity: add v_ref_y to the y offsets (False: released code).
    """

    stance_length_m: float = 0.45
    stance_width_m: float = 0.30
    use_lateral_velocity: bool = True


def nominal_footholds(foot_signs: torch.Tensor, cfg: RaibertCfg) -> torch.Tensor:
    """(feet, 2) nominal (x, y) from per-foot signs (front +1 / rear -1, left +1 / right -1)."""
    return torch.stack([foot_signs[:, 0] * cfg.stance_length_m / 2, foot_signs[:, 1] * cfg.stance_width_m / 2], dim=-1)


def raibert_foot_targets_yaw(
    v_ref_yaw: torch.Tensor,
    yaw_rate: torch.Tensor,
    foot_indices: torch.Tensor,
    foot_signs: torch.Tensor,
    frequency_hz: float,
    duration: float,
    cfg: RaibertCfg,
) -> torch.Tensor:
    """Foot targets (N, feet, 2) in the yaw frame relative to the base (see module docstring).

    Args:
        v_ref_yaw: (N, 2) reference velocity in the yaw frame.
        yaw_rate: (N,) base yaw rate (rad/s).
        foot_indices: (N, feet) gait index of each foot in [0, 1).
        foot_signs: (feet, 2) (front +1 / rear -1, left +1 / right -1).
    """
    phase = torch.abs(1.0 - 2.0 * foot_indices) - 0.5
    t_half = duration / frequency_hz
    nominal = nominal_footholds(foot_signs, cfg)
    x = nominal[:, 0] + phase * v_ref_yaw[:, :1] * t_half
    lateral = foot_signs[:, 0] * yaw_rate[:, None] * cfg.stance_length_m / 2
    if cfg.use_lateral_velocity:
        lateral = lateral + v_ref_yaw[:, 1:2]
    y = nominal[:, 1] + phase * lateral * t_half
    return torch.stack([x, y], dim=-1)
