"""Whether two training runs made the same run: their curves and their final actor weights.

    python scripts/compare_runs.py RUN_A RUN_B

Prints the worst relative difference over the learning columns of ``curves.csv`` and the
largest absolute difference between the ``last.pt`` actor weights; exits 1 if either exceeds
``--tolerance`` (default 1e-5). The restructurings of the code are checked with it against a
fixed-seed run on the commit before (``docs/experiments/2026-12-20-task-declarations.md``).
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

COLUMNS = ("mean_episode_reward", "tracking_all_steps", "ball_vel_error_mps", "lin_vel_error_mps", "value",
           "surrogate", "estimator", "kl", "action_std", "fall_rate")  # fmt: skip


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path) as f:
        return list(csv.DictReader(f))


def compare(a: Path, b: Path) -> tuple[float, float]:
    from dexdribbler.learning.checkpoint import load_checkpoint

    rows_a, rows_b = (_rows(run / "curves.csv") for run in (a, b))
    if len(rows_a) != len(rows_b):
        raise SystemExit(f"{a} has {len(rows_a)} iterations, {b} {len(rows_b)}")
    worst = 0.0
    for x, y in zip(rows_a, rows_b, strict=True):
        for column in COLUMNS:
            if column in x and x[column] not in ("", "nan"):
                u, v = float(x[column]), float(y[column])
                worst = max(worst, abs(u - v) / max(1e-6, abs(u)))
    actor_a, actor_b = (load_checkpoint(run / "last.pt")["actor"] for run in (a, b))
    shapes = {k: (tuple(v.shape), tuple(actor_b[k].shape)) for k, v in actor_a.items() if v.shape != actor_b[k].shape}
    if shapes:
        raise SystemExit(f"the actors differ in shape (another task or method?): {shapes}")
    weights = max(float((actor_a[k] - actor_b[k]).abs().max()) for k in actor_a)
    return worst, weights


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_a", type=Path)
    parser.add_argument("run_b", type=Path)
    parser.add_argument("--tolerance", type=float, default=1e-5)
    args = parser.parse_args()
    curves, weights = compare(args.run_a, args.run_b)
    print(f"curves: worst relative difference {curves:.2e}; actor weights: max |difference| {weights:.2e}")
    sys.exit(int(max(curves, weights) > args.tolerance))


if __name__ == "__main__":
    main()
