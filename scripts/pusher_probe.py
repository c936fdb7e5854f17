"""The pusher planner's ATE with other planner parameters or a heavier ball (the probes of
``docs/experiments/2026-12-21-pusher-front-foot.md``).

    python scripts/pusher_probe.py --terrains mid --ball-mass-kg 4.5
    python scripts/pusher_probe.py --terrains mid --planner gain_per_s=1.5 align_m=0.1
    python scripts/pusher_probe.py --terrains low --trace

``--ball-mass-kg M`` sets the evaluation's DR range of the ball's mass to [2/3 M, 4/3 M];
``--planner k=v`` passes keyword arguments to ``behind_ball_command`` (``GuidedPolicy``'s
``planner_kwargs``; none: its defaults); ``--trace`` prints, beside the ATE of the same
rollout, where the runs lose the ball (``docs/experiments/2026-12-22-pusher-low-drag.md``):
kicks (a run of 20 ms steps in each of which the ball's speed rises by more than 0.3 m/s counts
once) and the ball's speed after them, the time (s) at which each run's ball first rolls faster
than 1.2 m/s, and per 10 s segment the ball's speed and distance. Seeded like ``eval ate``.
"""

from __future__ import annotations

import argparse
import dataclasses
from functools import partial

import numpy as np

from dexdribbler.eval.common import EditCfg, PolicyFactory, PolicySpec, resolve_policy_spec
from dexdribbler.eval.experiments import absolute_tracking_error, ate_rollout, run_ate
from dexdribbler.guidance.planner import GuidedPolicy
from dexdribbler.tasks.config import DribbleEnvCfg


def trace(spec: PolicySpec, terrain: str, runs: int, seed: int, make_policy: PolicyFactory,
          edit_cfg: EditCfg | None) -> None:  # fmt: skip
    """Print the ATE and where the runs lose the ball (module docstring); the rollout is run_ate's."""
    out, dt_s = ate_rollout(spec, terrain, runs, seed, make_policy=make_policy, edit_cfg=edit_cfg, progress=False)
    per_segment = round(10.0 / dt_s)
    speed = np.linalg.norm(out.ball_vel_w, axis=-1)  # (steps, runs)
    dist = np.linalg.norm(out.ball_pos_w - out.base_pos_w, axis=-1)
    rising = np.diff(speed, axis=0) > 0.3
    ends = rising & ~np.vstack([rising[1:], np.zeros_like(rising[:1])])  # the last step of each kick
    kicks = np.vstack([rising[:1], rising[1:] & ~rising[:-1]])  # the first
    after = speed[1:][ends]
    ate = absolute_tracking_error(out.command_w, out.ball_vel_w).mean()
    print(f"{terrain}: ATE {ate:.3f}, falls {out.fallen.any(axis=0).mean():.2f}")
    after_kick = f"median {np.median(after):.2f}, p90 {np.percentile(after, 90):.2f} m/s" if after.size else "-"
    print(f"{terrain}: kicks per run {kicks.sum(0).mean():.1f}, the ball's speed after a kick {after_kick}")
    fast = speed > 1.2
    first = sorted(int(np.argmax(fast[:, i])) * dt_s for i in range(runs) if fast[:, i].any())
    print(f"  runs whose ball rolls faster than 1.2 m/s: {len(first)} of {runs}; first at (s): "
          + " ".join(f"{t:.1f}" for t in first))  # fmt: skip
    for k in range(len(speed) // per_segment):
        sl = slice(k * per_segment, (k + 1) * per_segment)
        print(f"  segment {k}: ball speed {speed[sl].mean():.2f} m/s, distance {dist[sl].mean():.2f} m, "
              f"within 0.5 m {(dist[sl] < 0.5).mean():.2f}")  # fmt: skip


def with_ball_mass(cfg: DribbleEnvCfg, mass_kg: float) -> DribbleEnvCfg:
    """The evaluation env with the ball's mass range [2/3 M, 4/3 M] (kg)."""
    rnd = dataclasses.replace(cfg.world.randomization, ball_mass_kg=(mass_kg * 2 / 3, mass_kg * 4 / 3))
    return dataclasses.replace(cfg, world=dataclasses.replace(cfg.world, randomization=rnd))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--walker", default="pretrained:go1_locomotion")
    parser.add_argument("--terrains", nargs="+", default=["mid"])
    parser.add_argument("--runs", type=int, default=32)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--ball-mass-kg", type=float, default=None)
    parser.add_argument("--planner", nargs="*", default=[], help="behind_ball_command keyword=value pairs")
    parser.add_argument("--trace", action="store_true", help="the ATE and where the runs lose the ball")
    args = parser.parse_args()
    kwargs = {k: float(v) for k, v in (p.split("=", 1) for p in args.planner)}
    edit_cfg: EditCfg | None = None
    if args.ball_mass_kg is not None:
        if args.ball_mass_kg <= 0:
            raise SystemExit(f"--ball-mass-kg must be > 0, got {args.ball_mass_kg}")
        edit_cfg = partial(with_ball_mass, mass_kg=args.ball_mass_kg)

    spec = resolve_policy_spec(f"pusher:{args.walker}")

    def make_policy(env):
        extra = {"planner_kwargs": kwargs} if kwargs else {}  # none: also runs with an older planner checked out
        return GuidedPolicy(args.walker, env, planner="behind-ball", state=spec.state, **extra)

    for terrain in args.terrains:
        if args.trace:
            trace(spec, terrain, args.runs, args.seed, make_policy, edit_cfg)
            continue
        r = run_ate(spec, terrain, args.runs, args.seed, make_policy=make_policy, edit_cfg=edit_cfg)
        print(f"ball mass {args.ball_mass_kg or 'default'}, planner {kwargs or 'defaults'}, {terrain}: "
              f"ATE {r['mean_ate_mps']:.3f}, falls {r['fall_fraction']:.2f}")  # fmt: skip


if __name__ == "__main__":
    main()
