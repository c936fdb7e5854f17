"""Which part of the robot moves the ball: the ball's speed jumps under a policy, ATE protocol.

Runs ``eval ate``'s protocol (``--runs`` runs of 40 s on one terrain, ``--seed``) and, at every
control step where the ball's horizontal velocity changed by more than ``--jump-mps`` since the
previous step (a touch; the default 0.4 m/s lies above the DR's random ball pushes, at most
0.3 m/s), records the ball's speed after it, the distance from the ball's centre to the nearest
foot's centre and that foot's speed, the distance to the base, and the base's speed. Prints the
ATE, the ball's and the base's speed quantiles over all steps, and those of the touches, with the
feet's speed over the touches with a foot at the ball (centres closer than ``--near-m``; Go1: the
ball's radius 0.09 m plus the foot's 0.02 m in contact): a foot there moving faster than the base
is a swing foot kicking.
Any policy the evaluation accepts (``pusher:pretrained:go1_locomotion``, a checkpoint, ...).

    python scripts/ball_kicks.py --policy pusher:pretrained:go1_locomotion --terrain low --runs 32 --seed 0
"""

from __future__ import annotations

import argparse

import torch

from dexdribbler.eval.common import resolve_policy_spec
from dexdribbler.eval.experiments import run_ate


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", default="pusher:pretrained:go1_locomotion")
    parser.add_argument("--terrain", default="low")
    parser.add_argument("--runs", type=int, default=32)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--jump-mps", type=float, default=0.4, help="a touch: |dv_ball| above this in one step")
    parser.add_argument("--near-m", type=float, default=0.12, help="a foot 'at' the ball: centres closer than this")
    args = parser.parse_args()
    if args.runs < 1 or args.jump_mps <= 0 or args.near_m <= 0:
        got = f"{args.runs}, {args.jump_mps}, {args.near_m}"
        raise SystemExit(f"need --runs >= 1, --jump-mps > 0, --near-m > 0; got {got}")
    names = ("ball", "base", "dv", "after", "foot_d", "foot_v", "base_d", "base_v")
    rec: dict[str, list[torch.Tensor]] = {k: [] for k in names}
    previous: list[torch.Tensor] = []

    def observe(env, obs):  # the rollout's hook: (env, obs) -> obs, before the policy acts
        s = env.world.snapshot(env.device)
        v_ball, v_base = s.ball_vel_w[:, :2], s.base_lin_vel_w[:, :2]
        rec["ball"].append(v_ball.norm(dim=1))
        rec["base"].append(v_base.norm(dim=1))
        if previous and len(previous[0]) == len(v_ball):
            dv = (v_ball - previous[0]).norm(dim=1)
            touch = dv > args.jump_mps
            d_feet = (s.foot_pos_w[touch] - s.ball_pos_w[touch, None, :]).norm(dim=-1)
            nearest = d_feet.argmin(dim=1, keepdim=True)
            rec["dv"].append(dv[touch])
            rec["after"].append(v_ball[touch].norm(dim=1))
            rec["foot_d"].append(d_feet.gather(1, nearest)[:, 0])
            rec["foot_v"].append(s.foot_speed[touch].gather(1, nearest)[:, 0])
            rec["base_d"].append(s.ball_pos_b[touch, :2].norm(dim=1))
            rec["base_v"].append(v_base[touch].norm(dim=1))
        previous[:] = [v_ball.clone()]
        return obs

    result = run_ate(resolve_policy_spec(args.policy), args.terrain, args.runs, args.seed, observe=lambda env: observe)
    cat = {k: torch.cat(v).float() for k, v in rec.items()}
    levels = torch.tensor([0.5, 0.9, 0.99])

    def q(name: str) -> str:
        if cat[name].numel() == 0:
            return "-"
        return " / ".join(f"{x:.2f}" for x in torch.quantile(cat[name], levels).tolist())

    print(f"{args.policy} on {args.terrain}, {args.runs} runs, seed {args.seed}: ATE {result['mean_ate_mps']:.3f} m/s")
    print(f"speed over all steps, p50 / p90 / p99 (m/s): ball {q('ball')}; base {q('base')}")
    touches = cat["dv"].numel()
    print(f"touches (|dv_ball| > {args.jump_mps} m/s in one step): {touches}, |dv| {q('dv')}, ball after {q('after')}")
    print(f"  nearest foot: centre distance {q('foot_d')} m")
    print(f"  base: distance {q('base_d')} m, speed {q('base_v')} m/s")
    at_foot = cat["foot_d"] < args.near_m
    for name in ("foot_v", "after", "base_v"):
        cat[name] = cat[name][at_foot]
    print(f"  touches with a foot within {args.near_m} m of the ball's centre: {int(at_foot.sum())} "
          f"({at_foot.float().mean().item() if touches else 0.0:.2f}); that foot's speed {q('foot_v')} m/s, "
          f"ball after {q('after')}, base speed {q('base_v')}")  # fmt: skip
    print(f"unstable resets: {result['unstable_resets']}")


if __name__ == "__main__":
    main()
