"""The pusher planner's ATE with other planner parameters or a heavier ball (the probes of
``docs/experiments/2026-12-21-pusher-front-foot.md``).

    python scripts/pusher_probe.py --terrains mid --ball-mass-kg 4.5
    python scripts/pusher_probe.py --terrains mid --planner gain_per_s=1.5 align_m=0.1

``--ball-mass-kg M`` sets the evaluation's DR range of the ball's mass to [2/3 M, 4/3 M];
``--planner k=v`` passes keyword arguments to ``behind_ball_command`` (``GuidedPolicy``'s
``planner_kwargs``; none: its defaults). Seeded like ``eval ate``.
"""

from __future__ import annotations

import argparse
import dataclasses

import dexdribbler.eval.common as common
from dexdribbler.eval.experiments import run_ate
from dexdribbler.guidance.planner import GuidedPolicy


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--walker", default="pretrained:go1_locomotion")
    parser.add_argument("--terrains", nargs="+", default=["mid"])
    parser.add_argument("--runs", type=int, default=32)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--ball-mass-kg", type=float, default=None)
    parser.add_argument("--planner", nargs="*", default=[], help="behind_ball_command keyword=value pairs")
    args = parser.parse_args()
    kwargs = {k: float(v) for k, v in (p.split("=", 1) for p in args.planner)}
    if args.ball_mass_kg is not None:
        if args.ball_mass_kg <= 0:
            raise SystemExit(f"--ball-mass-kg must be > 0, got {args.ball_mass_kg}")
        base_cfg, mass = common.eval_env_cfg, args.ball_mass_kg

        def heavier(method: str, terrain: str, robot: str):  # the evaluation env with another ball mass range
            cfg = base_cfg(method, terrain, robot)
            rnd = dataclasses.replace(cfg.world.randomization, ball_mass_kg=(mass * 2 / 3, mass * 4 / 3))
            return dataclasses.replace(cfg, world=dataclasses.replace(cfg.world, randomization=rnd))

        common.eval_env_cfg = heavier

    spec = common.resolve_policy_spec(f"pusher:{args.walker}")

    def make_policy(env):
        extra = {"planner_kwargs": kwargs} if kwargs else {}  # none: also runs with an older planner checked out
        return GuidedPolicy(args.walker, env, planner="behind-ball", state=spec.state, **extra)

    for terrain in args.terrains:
        r = run_ate(spec, terrain, args.runs, args.seed, make_policy=make_policy)
        print(f"ball mass {args.ball_mass_kg or 'default'}, planner {kwargs or 'defaults'}, {terrain}: "
              f"ATE {r['mean_ate_mps']:.3f}, falls {r['fall_fraction']:.2f}")  # fmt: skip


if __name__ == "__main__":
    main()
