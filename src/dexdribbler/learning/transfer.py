"""Warm starts: a new run's networks from a trained policy of another task (``train --init``).

The locomotion policy and the dribbling policies share the proprioceptive slots of their step
observation (``tasks/locomotion.py``) and the body-state targets of their estimators. Every
input and output is matched by *name* through the two observation layouts:

- each linear layer that reads an observation group (the actor's and the estimator's first
  layers over the history, or the actor's over the newest step with ``--model.actor-input
  current``, which P must share; the critic's first layer) takes P's weight columns for the
  blocks both layouts name with the same width, at every history step, and the ball-velocity
  command (yaw frame) takes those of P's body-velocity command (vx, vy) (:data:`ALIASES`);
  columns P did not have (the ball terms) start at **zero weight**, so the new inputs do not
  change the behaviour until training gives them weight;
- the actor's inputs from the estimate z_t likewise: the body-state targets carry over,
  the new targets (DR parameters, ball state, prediction) enter at zero weight;
- the estimator's output rows of shared targets carry over, new rows keep their fresh
  initialisation; hidden layers, the action layer and the action std are copied as they are;
- the running normalisers carry their mean, variance and count for the shared columns; the
  new columns (ball terms, new targets) take the statistics of the new task's first rollouts
  (``EstimatorPPO.fresh_columns``: with the source's count, tens of millions of samples, the
  running update would leave them at mean 0, variance 1 for the whole run).

So at step 0 the new actor outputs what P outputs for the same proprioceptive history and
the body-velocity command (c_x, c_y, yaw rate at its running mean), c the ball's commanded
velocity in the yaw frame, whatever the ball terms hold: a dribbler warm-started from the
locomotion policy starts by walking at the ball's commanded velocity
(``tests/learning/test_transfer.py``).
"""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

Layout = list[tuple[str, slice]]


ALIASES = {"command_yaw": ("velocity_command_yaw", 0)}
"""Blocks that carry over under another name: new block -> (old block, first old column). The
dribbling task's ball-velocity command (yaw frame) takes the columns of the locomotion
command's (vx, vy), so a warm-started dribbler first walks at the velocity the ball is
commanded to have; the locomotion yaw-rate column has no counterpart and is dropped."""


def column_map(
    new: Layout, old: Layout, repeats: int = 1, new_width: int = 0, old_width: int = 0
) -> list[tuple[int, int]]:
    """(new column, old column) pairs of the blocks both layouts name with the same width (or
    that :data:`ALIASES` pairs), repeated ``repeats`` times with strides ``new_width`` /
    ``old_width`` (history steps)."""
    old_by_name = {name: sl for name, sl in old}
    pairs = []
    for name, sl in new:
        match = old_by_name.get(name)
        if match is None and name in ALIASES and ALIASES[name][0] in old_by_name:
            alias, offset = ALIASES[name]
            start = old_by_name[alias].start + offset
            match = slice(start, min(start + sl.stop - sl.start, old_by_name[alias].stop))
        if match is None or match.stop - match.start != sl.stop - sl.start:
            continue
        for step in range(repeats):
            columns = zip(range(sl.start, sl.stop), range(match.start, match.stop), strict=True)
            pairs += [(step * new_width + c, step * old_width + o) for c, o in columns]
    return pairs


def _copy_columns(target: torch.Tensor, source: torch.Tensor, pairs: list[tuple[int, int]], fill: float | None) -> None:
    """target[..., new] = source[..., old] for the pairs; with ``fill``, every other column = fill."""
    if fill is not None:
        target.fill_(fill)
    if pairs:
        new, old = (torch.tensor(p) for p in zip(*pairs, strict=True))
        target[..., new] = source[..., old].to(target.device, target.dtype)


def _copy_normalizer(new: dict[str, torch.Tensor], old: dict[str, torch.Tensor], prefix: str, pairs) -> list[int]:
    """The shared columns' statistics and the count; returns the other (fresh) columns."""
    for stat in ("_mean", "_var", "_std"):
        _copy_columns(new[prefix + stat], old[prefix + stat], pairs, 0.0 if stat == "_mean" else 1.0)
    new[prefix + "count"] = old[prefix + "count"].clone()
    carried = {n for n, _ in pairs}
    return [c for c in range(new[prefix + "_mean"].shape[-1]) if c not in carried]


def transfer_actor(
    actor: nn.Module, old_state: dict[str, torch.Tensor], new_layout: dict, old_layout: dict
) -> tuple[list[int], dict[str, list[int]]]:
    """Initialise ``actor`` (an ``EstimatorActor``) from another task's actor state (see module
    docstring). Layouts: ``observation_layout()`` of the new env and the one saved with P.
    Returns the columns of the actor's first layer that start at zero weight (new inputs) and
    the fresh columns of its two normalisers (``obs_normalizer``, ``target_normalizer``)."""
    state = {k: v.clone() for k, v in actor.state_dict().items()}
    steps = actor.obs_dim // actor.step_obs_dim
    old_step = old_state["obs_normalizer._mean"].shape[-1] // steps
    history = column_map(new_layout["policy_step"], old_layout["policy_step"], steps, actor.step_obs_dim, old_step)
    targets = column_map(new_layout["estimator"], old_layout["estimator"])
    old_obs_dim = old_state["obs_normalizer._mean"].shape[-1]
    old_targets = old_state["target_normalizer._mean"].shape[-1]
    old_input = "history" if old_state["mlp.0.weight"].shape[1] - old_targets == old_obs_dim else "current"
    if actor.actor_input != old_input:
        raise ValueError(
            f"--model.actor-input {actor.actor_input}: the source's actor reads --model.actor-input "
            f"{old_input}; a warm start needs the same"
        )
    fresh = {
        "obs_normalizer": _copy_normalizer(state, old_state, "obs_normalizer.", history),
        "target_normalizer": _copy_normalizer(state, old_state, "target_normalizer.", targets),
    }
    # actor input: [history, z] or [the newest step, z]
    if old_input == "history":
        obs_pairs, width, old_width = history, actor.obs_dim, old_obs_dim
    else:
        first, old_first = (steps - 1) * actor.step_obs_dim, (steps - 1) * old_step
        obs_pairs = [(n - first, o - old_first) for n, o in history if n >= first]
        width, old_width = actor.step_obs_dim, old_step
    latent = obs_pairs + [(width + n, old_width + o) for n, o in targets]
    _copy_columns(state["mlp.0.weight"], old_state["mlp.0.weight"], latent, 0.0)
    _copy_columns(state["estimator.0.weight"], old_state["estimator.0.weight"], history, 0.0)
    last = max(int(k.split(".")[1]) for k in state if k.startswith("estimator.") and k.endswith(".weight"))
    for name in (f"estimator.{last}.weight", f"estimator.{last}.bias"):
        rows_new, rows_old = state[name].movedim(0, -1), old_state[name].movedim(0, -1)
        _copy_columns(rows_new, rows_old, targets, None)  # new targets keep their fresh rows
        state[name] = rows_new.movedim(-1, 0)
    for key, value in old_state.items():
        first = key.startswith(("mlp.0.", "estimator.0.")) and key.endswith("weight")
        shared = key in state and state[key].shape == value.shape and "normalizer" not in key
        if shared and not first and not key.startswith(f"estimator.{last}."):
            state[key] = value.clone()
    for key in ("mlp.0.bias", "estimator.0.bias"):
        state[key] = old_state[key].clone()
    actor.load_state_dict(state)
    carried = {n for n, _ in latent}
    return [c for c in range(state["mlp.0.weight"].shape[1]) if c not in carried], fresh


def transfer_critic(
    critic: nn.Module, old_state: dict[str, torch.Tensor], new_layout: Layout, old_layout: Layout
) -> list[int]:
    """The critic likewise: its first layer by named columns, the rest copied where shapes match;
    returns the fresh columns of its normaliser."""
    state = {k: v.clone() for k, v in critic.state_dict().items()}
    pairs = column_map(new_layout, old_layout)
    fresh = _copy_normalizer(state, old_state, "obs_normalizer.", pairs)
    _copy_columns(state["mlp.0.weight"], old_state["mlp.0.weight"], pairs, 0.0)
    for key, value in old_state.items():
        if key in state and key != "mlp.0.weight" and "normalizer" not in key and state[key].shape == value.shape:
            state[key] = value.clone()
    critic.load_state_dict(state)
    return fresh


def warm_start(alg: Any, env: Any, source: str) -> dict[str, Any]:
    """Load ``source`` (checkpoint, policy file or ``pretrained:NAME``) into ``alg``'s networks
    for ``env``; returns what was transferred (for the log)."""
    from dexdribbler.learning.checkpoint import load_checkpoint

    state = load_checkpoint(source)
    layout = env.observation_layout()
    new_columns, fresh = transfer_actor(alg.actor, state["actor"], layout, state["layout"])
    alg.new_input_columns = torch.tensor(new_columns, dtype=torch.long)
    alg.fresh_columns = [(getattr(alg.actor, name), cols) for name, cols in fresh.items() if cols]
    report = {"actor": True, "critic": False, "new_input_columns": len(new_columns)}
    if "critic" in state:
        cols = transfer_critic(alg.critic, state["critic"], layout["critic"], state["layout"]["critic"])
        alg.fresh_columns += [(alg.critic.obs_normalizer, cols)] if cols else []
        report["critic"] = True
    shared = column_map(layout["policy_step"], state["layout"]["policy_step"])
    report["shared_step_slots"] = len(shared)
    report["shared_estimator_targets"] = len(column_map(layout["estimator"], state["layout"]["estimator"]))
    return report
