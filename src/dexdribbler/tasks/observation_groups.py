"""The three observation groups of a task, computed from its term lists (mjlab's observation
manager): ``policy`` (the noisy step observation, pushed into a 25-step history), ``critic``
(the same step without noise, then the privileged state) and ``estimator`` (the estimator's
regression targets). Paper Sec. "State Definition" and "Environment Design".
"""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDict

from dexdribbler.tasks.config import ObservationCfg
from dexdribbler.tasks.history import ObservationHistory
from dexdribbler.tasks.terms import ObsTerm, StepContext, concat, layout, scale_vector, without_noise


class ObservationGroups:
    """Scales, noise, clipping and the policy history of a task's observation terms.

    ``critic`` must start with the policy step without noise (its first ``len(policy)`` terms).
    Noise: uniform in [-n, n] per value, ``n`` the term's noise times ``noise_level``, drawn from
    numpy's PCG64 (float32 uniforms faster than torch's generator on the CPU; docs/task.md).
    """

    def __init__(
        self,
        policy: tuple[ObsTerm, ...],
        critic: tuple[ObsTerm, ...],
        estimator: tuple[ObsTerm, ...],
        cfg: ObservationCfg,
        num_envs: int,
        seed: int,
        device: torch.device,
    ) -> None:
        if critic[: len(policy)] != without_noise(policy):
            raise ValueError("the critic group must start with the policy step without noise")
        self.policy, self.estimator = policy, estimator
        self.privileged = critic[len(policy) :]
        """The critic's terms after the clean policy step."""
        self.clip = cfg.clip
        self.num_envs, self.device = num_envs, device
        self.scale = scale_vector(policy, "scale", device)
        """(step_obs_dim,) each policy value's scale."""
        self.noise = scale_vector(policy, "noise", device) * cfg.noise_level
        """(step_obs_dim,) each policy value's noise half-width (after scaling)."""
        self._noise_span = 2.0 * self.noise  # uniform noise in [-n, n] = u 2n - n
        self.step_obs_dim = self.scale.numel()
        self.history = ObservationHistory(num_envs, cfg.history_length, self.step_obs_dim, device)
        """The policy group: the last ``history_length`` noisy step observations."""
        self.noise_rng = np.random.default_rng([seed, 1])

    def compute(self, ctx: StepContext, add_to_history: bool, started: torch.Tensor) -> TensorDict:
        """The groups for the state in ``ctx``: the noisy step enters the history (``add_to_history``);
        the envs ``started`` (bool or ids) get their whole history filled with it. With neither, the
        history is read as it is and no noise is drawn: the call changes nothing (``get_observations``)."""
        clean = concat(self.policy, ctx) * self.scale
        critic = torch.cat([clean, concat(self.privileged, ctx)], dim=-1).clamp_(-self.clip, self.clip)
        # a step always draws (no check of ``started`` on the step's path); a read draws only to fill
        if add_to_history or (bool(started.any()) if started.dtype == torch.bool else started.numel() > 0):
            uniform = torch.from_numpy(self.noise_rng.random((self.num_envs, self.step_obs_dim), dtype=np.float32))
            # clean + (2 u - 1) n = (clean - n) + u 2n
            noisy = torch.addcmul(clean - self.noise, uniform.to(self.device), self._noise_span)
            noisy = noisy.clamp_(-self.clip, self.clip)
            if add_to_history:
                self.history.push(noisy)
            self.history.fill(noisy, started)
        return TensorDict(
            {"policy": self.history.flat(), "critic": critic, "estimator": concat(self.estimator, ctx)},
            batch_size=[self.num_envs],
            device=self.device,
        )

    def layout(self) -> dict[str, list[tuple[str, slice]]]:
        """Named slices of every group (one step of ``policy``)."""
        return {
            "policy_step": [(n, sl) for n, sl, _ in layout(self.policy)],
            "critic": [(n, sl) for n, sl, _ in layout((*self.policy, *self.privileged))],
            "estimator": [(n, sl) for n, sl, _ in layout(self.estimator)],
        }
