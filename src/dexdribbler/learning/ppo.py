"""PPO with the estimator loss in the same gradient step (paper: "the parameter sets can be
jointly optimized within one gradient descent step").

rsl-rl-lib's PPO, extended: :meth:`EstimatorPPO.update` is rsl-rl's clipped-surrogate /
clipped-value / entropy update for feed-forward models, plus ``estimator_loss_coef`` times
the estimator's MSE on normalised targets (the loss of each target group is returned for
logging), plus, with a warm start's anchor, beta KL(pi_init || pi) (``learning/anchor.py``).
Everything else (storage, GAE, adaptive learning rate, multi-process gradient averaging,
checkpoint state) is rsl-rl's.
"""

from __future__ import annotations

from collections import defaultdict
from typing import Any

import torch
from rsl_rl.algorithms import PPO
from rsl_rl.modules import EmpiricalNormalization
from tensordict import TensorDict
from torch import nn

from dexdribbler.learning.models import EstimatorActor


class EstimatorPPO(PPO):
    """PPO + estimator MSE (see module docstring)."""

    actor: EstimatorActor
    MIN_LEARNING_RATE = 1e-5
    """Floor of the adaptive schedule (rsl-rl's); also where the first update after a critic
    warm-up starts."""
    MAX_LEARNING_RATE = 1e-2
    """Ceiling of the adaptive schedule (rsl-rl's)."""

    def __init__(self, *args: object, estimator_loss_coef: float = 1.0, **kwargs: object) -> None:
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]
        self.estimator_loss_coef = estimator_loss_coef
        self.estimator_slices: dict[str, slice] = {}
        self.actor_frozen = False
        """Update the critic and the estimator only (value and estimator losses; the policy head
        and the action std keep their weights): the first iterations of a warm start whose source
        has no critic (``TrainCfg.critic_warmup_iterations``), so that the first policy updates
        see advantages from a value function of the transferred policy, not a random one, and
        an estimator already fitted to the new targets. The learning rate is not adapted
        meanwhile (the KL is 0). The policy head's gradients still pass through the optimiser,
        whose step is then undone: Adam's moments warm up, so that the first real update steps
        by Adam's normalised size instead of the lr-sized sign step of an empty Adam state. With
        the adaptive schedule the first update after the warm-up also starts from its floor
        (``MIN_LEARNING_RATE``) and the schedule raises it. The walker's first update had a KL
        of 0.41 at the warm-up's rate, 0.062 with the warmed moments, 0.005 with both
        (docs/experiments/2026-12-15-dribbling-incentives.md)."""
        self.previous_update_frozen = False
        """Whether the last update ran with ``actor_frozen`` (the runner restores it on resume)."""
        self.new_input_columns: torch.Tensor | None = None
        """Columns of the actor's first layer that a warm start added at zero weight (inputs the
        source policy did not have: the ball terms, the new estimator targets)."""
        self.new_input_lr_factor = 1.0
        """Those columns move this many times as far as Adam's step per update (a larger
        learning rate for the new inputs only; ``TrainCfg.new_input_lr_factor``)."""
        self.anchor: EstimatorActor | None = None
        """A frozen copy of the actor as the warm start made it (``TrainCfg.anchor_coef``), or None."""
        self.anchor_coef = 0.0
        """Weight beta of the anchor term beta KL(pi_init(.|o) || pi(.|o)) on each mini-batch's
        recorded samples (kickstarting-style regularisation towards the source policy; the runner
        sets it every iteration, 0 during a critic warm-up)."""
        self.fresh_columns: list[tuple[object, list[int]]] = []
        """(normaliser, columns) of a warm start whose statistics the source did not have (the ball
        terms, the new estimator targets): for the first ``fresh_updates_left`` updates they are
        the mean and variance of this run's rollouts so far, with their own count; afterwards the
        normaliser's running update goes on as for every column. (Each normaliser carries the
        source's count, tens of millions of samples, so its own update would leave them at mean
        0, variance 1.) They enter the networks at zero weight, so this changes no output."""
        self.fresh_updates_left = 0
        self._fresh_stats: list[EmpiricalNormalization] = []
        self.refresh_old_policy = False
        """Recompute the rollout's log-probabilities and distribution parameters at the start
        of each update, in mini-batches of the update's size. With bf16 autocast the rollout
        (batches of num_envs) and the update (mini-batches) round the same weights differently;
        the difference alone gave a KL of about 0.016 at a learning rate of 1e-5, which the
        adaptive schedule then held at its floor (docs/experiments/2026-12-15-locomotion.md)."""

    def _adapt_learning_rate(self, kl_mean: torch.Tensor) -> None:
        if self.is_multi_gpu:
            torch.distributed.all_reduce(kl_mean, op=torch.distributed.ReduceOp.SUM)
            kl_mean /= self.gpu_world_size
        if self.gpu_global_rank == 0:
            if kl_mean > self.desired_kl * 2.0:
                self.learning_rate = max(self.MIN_LEARNING_RATE, self.learning_rate / 1.5)
            elif 0.0 < kl_mean < self.desired_kl / 2.0:
                self.learning_rate = min(self.MAX_LEARNING_RATE, self.learning_rate * 1.5)
        if self.is_multi_gpu:
            lr = torch.tensor(self.learning_rate, device=self.device)
            torch.distributed.broadcast(lr, src=0)
            self.learning_rate = lr.item()
        for group in self.optimizer.param_groups:
            group["lr"] = self.learning_rate

    @torch.inference_mode()  # the rollout stored inference tensors
    def _refresh_old_policy(self) -> None:
        """See :attr:`refresh_old_policy`: the storage's ``actions_log_prob`` and
        ``distribution_params`` from the current weights, as the update will compute them."""
        st = self.storage
        obs, actions = st.observations.flatten(0, 1), st.actions.flatten(0, 1)
        log_prob = st.actions_log_prob.view(-1, *st.actions_log_prob.shape[2:])
        params = [p.view(-1, *p.shape[2:]) for p in st.distribution_params]
        size = max(1, len(actions) // self.num_mini_batches)
        for start in range(0, len(actions), size):
            rows = slice(start, start + size)
            self.actor(obs[rows], stochastic_output=True)
            log_prob[rows] = self.actor.get_output_log_prob(actions[rows]).view_as(log_prob[rows])
            for target, value in zip(params, self.actor.output_distribution_params, strict=True):
                target[rows] = value

    @torch.no_grad()
    def _estimate_fresh_columns(self, obs: TensorDict) -> None:
        """See :attr:`fresh_columns`."""
        if self.fresh_updates_left <= 0:
            return
        self.fresh_updates_left -= 1
        if not self._fresh_stats:
            self._fresh_stats = [EmpiricalNormalization(len(cols)).to(self.device) for _, cols in self.fresh_columns]
        for (normalizer, cols), stats in zip(self.fresh_columns, self._fresh_stats, strict=True):
            if normalizer is self.actor.target_normalizer:
                values = obs[self.actor.estimator_group]
            else:
                model = self.actor if normalizer is self.actor.obs_normalizer else self.critic
                values = torch.cat([obs[group] for group in model.obs_groups], dim=-1)
            stats.update(values[:, cols])
            for name in ("_mean", "_var", "_std"):
                getattr(normalizer, name)[:, cols] = getattr(stats, name)

    def _normalizers(self) -> dict[str, object]:
        return {
            "actor.obs": self.actor.obs_normalizer,
            "actor.target": self.actor.target_normalizer,
            "critic.obs": self.critic.obs_normalizer,
        }

    def fresh_state(self) -> dict[str, Any] | None:
        """What a checkpoint keeps of :attr:`fresh_columns` while they are still being estimated
        (None after that: the normalisers' own state holds them), so that a resumed warm-up goes on
        estimating them from the same statistics."""
        if self.fresh_updates_left <= 0 or not self.fresh_columns:
            return None
        names = {id(normalizer): name for name, normalizer in self._normalizers().items()}
        stats = [s.state_dict() for s in self._fresh_stats] or [None] * len(self.fresh_columns)
        return {
            "updates_left": self.fresh_updates_left,
            "columns": [(names[id(n)], cols, s) for (n, cols), s in zip(self.fresh_columns, stats, strict=True)],
        }

    def load_fresh_state(self, state: dict[str, Any] | None) -> None:
        """Restore :meth:`fresh_state` (None: nothing left to estimate)."""
        if state is None:
            self.fresh_updates_left, self.fresh_columns, self._fresh_stats = 0, [], []
            return
        normalizers = self._normalizers()
        self.fresh_updates_left = int(state["updates_left"])
        self.fresh_columns = [(normalizers[name], list(cols)) for name, cols, _ in state["columns"]]
        self._fresh_stats = []
        if all(stats is not None for _, _, stats in state["columns"]):
            for _, cols, stats in state["columns"]:
                self._fresh_stats.append(EmpiricalNormalization(len(cols)).to(self.device))
                self._fresh_stats[-1].load_state_dict(stats)

    def update(self) -> dict[str, float]:
        if self.actor.is_recurrent or self.critic.is_recurrent:
            raise ValueError("EstimatorPPO supports feed-forward models only")
        sums: dict[str, float] = defaultdict(float)
        updates, mirror_error, anchor_kls = 0, float("nan"), []
        if self.previous_update_frozen and not self.actor_frozen and self.schedule == "adaptive" and self.desired_kl:
            self.learning_rate = self.MIN_LEARNING_RATE
            for group in self.optimizer.param_groups:
                group["lr"] = self.learning_rate
        self.previous_update_frozen = self.actor_frozen
        if self.refresh_old_policy:
            self._refresh_old_policy()
        head = [p for name, p in self.actor.named_parameters() if "estimator." not in name]  # policy MLP, std
        for batch in self.storage.mini_batch_generator(self.num_mini_batches, self.num_learning_epochs):
            n = batch.observations.batch_size[0]
            if self.normalize_advantage_per_mini_batch:
                with torch.no_grad():
                    batch.advantages = (batch.advantages - batch.advantages.mean()) / (batch.advantages.std() + 1e-8)
            if self.symmetry:  # [recorded; mirrored] samples, the mirrored ones with the recorded ratios' targets
                self.symmetry.augment_batch(batch, n)
            self.actor(batch.observations, stochastic_output=True)
            log_prob = self.actor.get_output_log_prob(batch.actions)  # type: ignore[arg-type]
            values = self.critic(batch.observations)
            params = tuple(p[:n] for p in self.actor.output_distribution_params)  # KL on the recorded samples
            entropy = self.actor.output_entropy[:n]
            kl_mean = torch.zeros(())
            with torch.no_grad():
                kl_mean = self.actor.get_kl_divergence(batch.old_distribution_params, params).mean()  # type: ignore[arg-type]
            if self.desired_kl is not None and self.schedule == "adaptive" and not self.actor_frozen:
                self._adapt_learning_rate(kl_mean.clone())
            ratio = torch.exp(log_prob - torch.squeeze(batch.old_actions_log_prob))  # type: ignore[arg-type]
            advantages = torch.squeeze(batch.advantages)  # type: ignore[arg-type]
            surrogate = torch.max(
                -advantages * ratio, -advantages * ratio.clamp(1.0 - self.clip_param, 1.0 + self.clip_param)
            ).mean()
            if self.use_clipped_value_loss:
                clipped = batch.values + (values - batch.values).clamp(-self.clip_param, self.clip_param)
                value_loss = torch.max((values - batch.returns).pow(2), (clipped - batch.returns).pow(2)).mean()
            else:
                value_loss = (batch.returns - values).pow(2).mean()
            estimator_loss, per_group = self.actor.estimator_losses(self.estimator_slices)
            loss = (
                surrogate
                + self.value_loss_coef * value_loss
                - self.entropy_coef * entropy.mean()
                + self.estimator_loss_coef * estimator_loss
            )
            if self.anchor is not None and not self.actor_frozen and (self.anchor_coef > 0 or updates == 0):
                with torch.no_grad():  # once beta reached 0: logged on the first mini-batch only
                    self.anchor(batch.observations[:n], stochastic_output=True)
                    anchor_params = tuple(p.detach() for p in self.anchor.output_distribution_params)
                with torch.set_grad_enabled(self.anchor_coef > 0):
                    anchor_kl = self.actor.get_kl_divergence(anchor_params, params).mean()  # type: ignore[arg-type]
                if self.anchor_coef > 0:
                    loss = loss + self.anchor_coef * anchor_kl
                anchor_kls.append(anchor_kl.item())  # logged: the mean over the mini-batches it ran on
            if self.symmetry and self.symmetry.use_mirror_loss:
                mirror_loss = self.symmetry.compute_loss(self.actor, batch, n)
                loss = loss + self.symmetry.mirror_loss_coeff * mirror_loss
                sums["symmetry"] += mirror_loss.item()
            elif self.symmetry and updates == 0:  # logged only, on the first mini-batch of each update
                with torch.no_grad():
                    mirror_error = self.symmetry.compute_loss(self.actor, batch, n).item()
            self.optimizer.zero_grad()
            loss.backward()
            if self.is_multi_gpu:
                self.reduce_parameters()
            nn.utils.clip_grad_norm_(self.actor.parameters(), self.max_grad_norm)
            nn.utils.clip_grad_norm_(self.critic.parameters(), self.max_grad_norm)
            kept = [p.detach().clone() for p in head] if self.actor_frozen else None
            boost = self.new_input_columns is not None and self.new_input_lr_factor != 1.0 and kept is None
            first = self.actor.mlp[0].weight
            before = first.detach()[:, self.new_input_columns].clone() if boost else None
            self.optimizer.step()
            if before is not None:
                with torch.no_grad():
                    moved = first[:, self.new_input_columns] - before
                    first[:, self.new_input_columns] = before + self.new_input_lr_factor * moved
            if kept is not None:  # the frozen policy head: Adam's moments moved, its weights not
                with torch.no_grad():
                    for p, k in zip(head, kept, strict=True):
                        p.copy_(k)
            updates += 1
            sums["value"] += value_loss.item()
            sums["surrogate"] += surrogate.item()
            sums["entropy"] += entropy.mean().item()
            sums["estimator"] += estimator_loss.item()
            sums["kl"] += kl_mean.item()
            for name, value in per_group.items():
                sums[f"estimator/{name}"] += value
        obs = self.storage.observations.flatten(0, 1)
        self.actor.update_normalization(obs)  # type: ignore[arg-type]
        self.critic.update_normalization(obs)  # type: ignore[arg-type]
        self._estimate_fresh_columns(obs)
        self.storage.clear()
        means = {k: v / max(updates, 1) for k, v in sums.items()}
        if self.symmetry and not self.symmetry.use_mirror_loss:
            means["symmetry"] = mirror_error
        if anchor_kls:
            means["anchor_kl"] = sum(anchor_kls) / len(anchor_kls)
        return means
