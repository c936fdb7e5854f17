"""Restitution as an impact property: PhysX's bounce threshold on MuJoCo's soft contacts.

The paper randomises robot-terrain restitution in [0, 2] (the released code U[0, 1.3] per
foot, and ball restitution U[0, 1]) in Isaac Gym. There, PhysX combines the two shapes'
coefficients (default: their average; the released terrain has restitution 0) and applies
restitution only to impacts faster than a bounce-threshold velocity (legged_gym and
walk-these-ways: 0.5 m/s): a resting or walking foot does not bounce.

A MuJoCo contact is a spring-damper whose damping sets the restitution at every speed
(:func:`restitution_solref`: e -> damping ratio zeta). An under-damped foot contact held by
the PD joints chatters and skates, the more the lower its friction
(docs/experiments/2026-12-15-physics.md). So this module switches each foot's and
the ball's contact damping per control step, as PhysX's threshold does:

    bouncy <- (v_z < -v_threshold) or (bouncy and in contact)

a body approaching the ground faster than the threshold gets the damping of its combined
restitution e_c = min((e_body + e_ground) / 2, e_max) until it leaves contact; otherwise its
contact is critically damped (e = 0). A drop at 1 m/s rebounds at about e_c times it; a foot
that lands slower than the threshold, or stands, does not bounce.

From restitution to contact damping. A MuJoCo contact is a spring-damper; with the direct form
``solref = (-k, -b)`` its stiffness and damping are set independently. A linear
spring-damper released at contact separates with restitution e = exp(-zeta pi / sqrt(1 -
zeta^2)), zeta = b / (2 sqrt(k)), so zeta(e) = -ln e / sqrt(pi^2 + ln^2 e); e = 0 gives
zeta = 1 (critically damped, no bounce). The stiffness stays that of MuJoCo's default
contact (k = 1 / tc^2, tc = ``restitution_timeconst_s``) and only the damping b = 2 zeta / tc
carries the restitution. (Changing zeta in MuJoCo's default ``(tc, zeta)`` form would
instead scale the stiffness by 1 / zeta^2 and make bouncy contacts explode.) A passive
contact cannot return more energy than it took: sampled values above ``max_restitution``
(the paper's range goes to 2.0) are clipped there for the physics; the privileged state
reports the sampled value.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from dexdribbler.sim.backend import Backend
from dexdribbler.sim.dr_params import DRParams
from dexdribbler.sim.randomization import DomainRandCfg
from dexdribbler.sim.scene import SceneIndex


def restitution_solref(e: np.ndarray, timeconst_s: float, max_restitution: float) -> np.ndarray:
    """Direct-form solref (-k, -b), shape (*e.shape, 2), for restitution ``e``."""
    zeta = restitution_to_dampratio(e, max_restitution)
    k = np.full_like(zeta, 1.0 / timeconst_s**2)
    return np.stack([-k, -2.0 * zeta / timeconst_s], axis=-1)


def restitution_to_dampratio(e: np.ndarray, max_restitution: float) -> np.ndarray:
    """zeta(e) = -ln e / sqrt(pi^2 + ln^2 e), e clipped to max_restitution; e <= 0 gives 1."""
    e = np.asarray(e, dtype=float)
    log_e = np.log(np.clip(e, 1e-12, max_restitution))
    return np.where(e > 0.0, -log_e / np.sqrt(math.pi**2 + log_e**2), 1.0)


def combined_restitution(e_body: np.ndarray, cfg: DomainRandCfg) -> np.ndarray:
    """e_c = min((e_body + e_ground) / 2, e_max): PhysX's default average combine, clipped to
    what a passive MuJoCo contact can return (``DomainRandCfg.max_restitution``)."""
    return np.minimum(0.5 * (np.asarray(e_body) + cfg.ground_restitution), cfg.max_restitution)


class BounceSwitch:
    """Per env, per foot and for the ball: whether its contact currently carries its restitution.

    Attributes:
        bouncy: (N, feet + 1) bool on the backend's device, the ball last.
        switches: contact-damping changes written since construction (a count for the docs).
    """

    def __init__(self, cfg: DomainRandCfg, params: DRParams, index: SceneIndex, num_envs: int, device: torch.device):
        self.cfg = cfg
        self.params = params
        self.index = index
        self.geoms = np.append(index.foot_geom_ids, index.ball_geom_id)
        self.bouncy = torch.zeros(num_envs, len(self.geoms), dtype=torch.bool, device=device)
        self.switches = 0

    def _write(self, backend: Backend, env_ids: np.ndarray) -> None:
        e_body = np.concatenate([self.params.foot_restitution[env_ids], self.params.ball_restitution[env_ids]], axis=1)
        bouncy = self.bouncy[torch.as_tensor(env_ids, device=self.bouncy.device)].cpu().numpy()
        e = np.where(bouncy, combined_restitution(e_body, self.cfg), 0.0)
        solref = restitution_solref(e, self.cfg.restitution_timeconst_s, self.cfg.max_restitution)
        backend.set_model_fields(torch.as_tensor(env_ids), [("geom_solref", self.geoms, solref)])

    def reset(self, backend: Backend, env_ids: np.ndarray) -> None:
        """Critically damped contacts for ``env_ids`` (after a reset or a DR write)."""
        self.bouncy[torch.as_tensor(env_ids, device=self.bouncy.device)] = False
        self._write(backend, env_ids)

    def update(self, backend: Backend, vz_w: torch.Tensor, in_contact: torch.Tensor) -> None:
        """Switch after a control step. ``vz_w`` (N, feet + 1): vertical velocities (m/s) of the
        feet and the ball; ``in_contact`` (N, feet + 1) bool."""
        new = (vz_w < -self.cfg.bounce_threshold_mps) | (self.bouncy & in_contact)
        changed = torch.nonzero((new != self.bouncy).any(dim=1)).flatten()
        if len(changed) == 0:
            return
        self.bouncy.copy_(new)
        ids = changed.cpu().numpy()
        self.switches += len(ids)
        self._write(backend, ids)
