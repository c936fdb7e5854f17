"""The actor with the context estimator (paper Sec. "Neural Network Architecture and
Optimization").

    z_t = phi(O_t)                 estimator, MLP [512, 256] ELU on the 25-step history O_t
    a_t ~ pi(O_t, sg(z_t))         actor, MLP [512, 256, 128] ELU, z_t detached (sg)

It is an rsl-rl-lib ``MLPModel`` (same distribution, normalisation, export hooks), extended
by the estimator. The estimator regresses *normalised* targets (a running mean and standard
deviation per target value, so that no unit dominates the MSE); z_t is the normalised
estimate. Every forward pass that sees the ``estimator`` observation group keeps the
estimate and the normalised targets, and :class:`EstimatorPPO` adds their MSE to the PPO
loss in the same gradient step.

``actor_input``: ``history`` (paper: pi(O_t, z_t), the default) or ``current`` (released
code: the latest step observation and z_t). The paper is the specification; the current-only
variant is kept to reproduce the released code.
"""

from __future__ import annotations

from typing import Literal

import torch
from rsl_rl.models import MLPModel
from rsl_rl.modules import MLP, EmpiricalNormalization
from tensordict import TensorDict


class EstimatorActor(MLPModel):
    """Actor pi(O_t, z_t) with the context estimator phi (see module docstring)."""

    def __init__(
        self,
        obs: TensorDict,
        obs_groups: dict[str, list[str]],
        obs_set: str,
        output_dim: int,
        hidden_dims: tuple[int, ...] | list[int] = (512, 256, 128),
        activation: str = "elu",
        obs_normalization: bool = True,
        distribution_cfg: dict | None = None,
        estimator_hidden_dims: tuple[int, ...] | list[int] = (512, 256),
        estimator_group: str = "estimator",
        step_obs_dim: int = 49,
        actor_input: Literal["history", "current"] = "history",
        detach_estimate: bool = True,
    ) -> None:
        if actor_input not in ("history", "current"):
            raise ValueError(f"actor_input must be 'history' or 'current', got {actor_input!r}")
        self.estimator_group = estimator_group
        self.target_dim = obs[estimator_group].shape[-1]
        self.step_obs_dim = step_obs_dim
        self.actor_input = actor_input
        self.detach_estimate = detach_estimate
        super().__init__(
            obs, obs_groups, obs_set, output_dim, hidden_dims, activation, obs_normalization, distribution_cfg
        )
        self.estimator = MLP(self.obs_dim, self.target_dim, estimator_hidden_dims, activation)
        self.target_normalizer = EmpiricalNormalization(self.target_dim)
        self.estimate: torch.Tensor | None = None
        self.estimate_target: torch.Tensor | None = None

    def _get_latent_dim(self) -> int:
        obs_part = self.obs_dim if self.actor_input == "history" else self.step_obs_dim
        return obs_part + self.target_dim

    def encode(self, history_normalised: torch.Tensor) -> torch.Tensor:
        """z_t = phi(O_t) (normalised target units)."""
        return self.estimator(history_normalised)

    def actor_latent(self, history_normalised: torch.Tensor, estimate: torch.Tensor) -> torch.Tensor:
        """[O_t or o_t, sg(z_t)]: the actor's input."""
        z = estimate.detach() if self.detach_estimate else estimate
        obs_part = history_normalised if self.actor_input == "history" else history_normalised[:, -self.step_obs_dim :]
        return torch.cat([obs_part, z], dim=-1)

    def get_latent(
        self, obs: TensorDict, masks: torch.Tensor | None = None, hidden_state: object = None
    ) -> torch.Tensor:
        history = super().get_latent(obs, masks, hidden_state)  # concatenated and normalised
        estimate = self.encode(history)
        self.estimate = estimate
        if self.estimator_group in obs.keys():  # noqa: SIM118 - older TensorDicts reject `in`
            self.estimate_target = self.target_normalizer(obs[self.estimator_group])
        return self.actor_latent(history, estimate)

    def estimator_losses(self, slices: dict[str, slice]) -> tuple[torch.Tensor, dict[str, float]]:
        """MSE of the last forward's estimate against its normalised targets, overall and
        per named target group."""
        if self.estimate is None or self.estimate_target is None:
            raise RuntimeError("estimator_losses needs a forward pass that saw the estimator targets")
        error = (self.estimate - self.estimate_target).square()
        per_group = {name: float(error[:, sl].detach().mean()) for name, sl in slices.items()}
        return error.mean(), per_group

    def update_normalization(self, obs: TensorDict) -> None:
        super().update_normalization(obs)
        if self.obs_normalization:
            self.target_normalizer.update(obs[self.estimator_group])  # type: ignore[arg-type]

    def denormalize_estimate(self, estimate: torch.Tensor) -> torch.Tensor:
        """z_t in physical units (for the observer and for logging)."""
        return self.target_normalizer.inverse(estimate)
