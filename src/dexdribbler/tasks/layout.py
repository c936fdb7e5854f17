"""Named layouts of the ``critic`` and ``estimator`` groups (the ``policy`` step layout is
``observations.POLICY_TERMS``). The env concatenates its blocks in exactly this order; a
test checks every width against the tensors."""

from __future__ import annotations

from typing import TYPE_CHECKING

from dexdribbler.tasks.observations import ObsTerm

if TYPE_CHECKING:
    from dexdribbler.tasks.env import DribbleEnv


def dr_terms(env: DribbleEnv) -> tuple[ObsTerm, ...]:
    return tuple(
        ObsTerm(f"dr/{name}", w, unit="physical" if name == "ball_drag" else "normalised [0, 1]")
        for name, w in env.world.randomizer.params.layout()
    )


def body_terms() -> tuple[ObsTerm, ...]:
    return (
        ObsTerm("base_lin_vel_b", 3, unit="m/s"),
        ObsTerm("base_ang_vel_b", 3, unit="rad/s"),
        ObsTerm("base_height", 1, unit="m"),
    )


def critic_terms(env: DribbleEnv) -> tuple[ObsTerm, ...]:
    """Step observation without noise, then the privileged state (76 values for Go1)."""
    lags = env.cfg.observations.vision_lag_steps + 1
    ball = tuple(ObsTerm(f"ball_pos_vel_b_lag{k}", 6, unit="m, m/s") for k in range(lags))
    return (
        tuple(ObsTerm(t.name, t.width, t.scale, 0.0, t.unit) for t in env.policy_terms)
        + body_terms()
        + ball
        + dr_terms(env)
    )


def estimator_terms(env: DribbleEnv) -> tuple[ObsTerm, ...]:
    """The estimator's regression targets (paper Sec. "Environment Design": i, ii, iii)."""
    ball = (ObsTerm("ball_pos_b", 3, unit="m"), ObsTerm("ball_vel_b", 3, unit="m/s"))
    if env.cfg.observations.estimator_targets == "reduced":
        return body_terms() + ball
    predicted = (ObsTerm("ball_pos_pred_b", 6, unit="m (t+1, t+2)"),)
    return dr_terms(env) + body_terms() + ball + predicted
