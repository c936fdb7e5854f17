"""Sim-to-sim: the dribble-and-stop through the deployment runtime against ``eval stop``.

Runs ``--runs`` deployments of ``--policy`` on the simulated robot process (``deploy --robot sim
--script dribble-and-stop --seconds 10 --terrain low --randomize``, seeds 0..runs-1: perceived
ball from both cameras' boxes through the Kalman filter, real time, the safety layer; each world
one draw of the training DR table with the low-drag terrain's C_D, as in ``eval stop``), reads
each log's verdict (the ``eval stop`` rule: ``deploy/runtime.py dribble_and_stop_verdict``), and
runs ``eval stop`` with as many runs on ``low`` drag (its own draws, from ``--seed``). Prints both
success rates and mean forward ball distances, and each difference with its two-sided 95 %
interval (normal approximation): the distance compares a policy that moves the ball but never
succeeds as well.

    python scripts/sim_to_sim.py --policy pretrained:go1_dexdribbler --runs 10
"""

from __future__ import annotations

import argparse
import math
import tempfile
from pathlib import Path

import numpy as np

from dexdribbler.deploy.runtime import DeployCfg, resolve_onnx, run
from dexdribbler.eval.common import resolve_policy_spec
from dexdribbler.eval.experiments import run_stop


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--policy", default="pretrained:go1_dexdribbler")
    parser.add_argument("--runs", type=int, default=10)
    parser.add_argument("--seed", type=int, default=1000, help="eval stop's seed")
    args = parser.parse_args()
    if args.runs < 1:
        raise SystemExit(f"--runs must be >= 1, got {args.runs}")
    with tempfile.TemporaryDirectory() as tmp:
        onnx = resolve_onnx(args.policy, Path(tmp))
        deployed = []
        for k in range(args.runs):
            summary = run(DeployCfg(policy=str(onnx), robot="sim", script="dribble-and-stop", seconds=10.0, seed=k,
                                    terrain="low", randomize=True, log=str(Path(tmp) / f"log{k}.npz")))  # fmt: skip
            deployed.append((summary["stop_success"], summary["ball_forward_m"], bool(summary["stop_reason"])))
            reason = summary["stop_reason"] or "-"
            print(f"deploy {k + 1}/{args.runs}: success {summary['stop_success']:.0f}, "
                  f"ball forward {summary['ball_forward_m']:.2f} m, stop: {reason}", flush=True)  # fmt: skip
    stop = run_stop(resolve_policy_spec(args.policy), "low", args.runs, args.seed)
    p_deploy = float(np.mean([s for s, _, _ in deployed]))
    p_eval = float(stop["success_rate"])  # type: ignore[arg-type]
    half = 1.96 * math.sqrt(max(p_deploy * (1 - p_deploy) + p_eval * (1 - p_eval), 1e-12) / args.runs)
    f_deploy = np.array([f for _, f, _ in deployed])
    falls = float(np.mean([d for _, _, d in deployed]))
    print("| | success | ball forward in 5 s (m) | falls (deploy: damping stops) |\n| --- | --- | --- | --- |")
    print(f"| deploy, sim process ({args.runs} runs) | {p_deploy:.2f} | {f_deploy.mean():.2f} | {falls:.2f} |")
    print(f"| eval stop, low drag ({args.runs} runs) | {p_eval:.2f} | {stop['mean_ball_forward_m']:.2f} "
          f"| {stop['fall_fraction']:.2f} |")  # fmt: skip
    if p_deploy == p_eval == 0.0:
        print("success: no run succeeded either way (the policy does not dribble)")
    else:
        print(f"success: difference {p_deploy - p_eval:+.2f} (95 % interval +-{half:.2f})")
    f_eval = np.asarray(stop["ball_forward_m"], dtype=float)
    half_m = 1.96 * math.sqrt(f_deploy.var(ddof=1 if args.runs > 1 else 0) / args.runs
                              + f_eval.var(ddof=1 if args.runs > 1 else 0) / args.runs)  # fmt: skip
    print(f"ball forward: difference {f_deploy.mean() - f_eval.mean():+.2f} m (95 % interval +-{half_m:.2f})")
    q_eval = float(stop["fall_fraction"])  # type: ignore[arg-type]
    half_f = 1.96 * math.sqrt(max(falls * (1 - falls) + q_eval * (1 - q_eval), 1e-12) / args.runs)
    print(
        f"falls: difference {falls - q_eval:+.2f} (95 % interval +-{half_f:.2f}; the rules differ: a damping stop "
        "(tilt, stale state) against the trunk, a hip or a thigh on the ground)"
    )


if __name__ == "__main__":
    main()
