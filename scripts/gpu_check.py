"""GPU check: the Warp backend on one NVIDIA GPU, in one command (about 5 minutes).

    pip install -e ".[dev,warp]"          # torch with CUDA on a GPU machine
    python scripts/gpu_check.py --out gpu_check

1. Equivalence on the GPU: ``tests/sim/test_warp_backend.py`` with
   ``DEXDRIBBLER_TEST_WARP_DEVICE=cuda`` (the same tests CI runs on Warp's CPU device:
   trajectories against the CPU backend, per-world drag, resets, sensors, NaN resets, the
   dribbling task end to end).
2. ``bench sim --backend warp`` (world step) at 4096 and 8192 envs.
3. ``bench train --backend warp --device cuda`` (the released PPO values) at 4096 and 8192 envs.

Prints a markdown table and writes ``<out>/gpu_check.json`` and ``<out>/gpu_check.md``.
Every step runs even when an earlier one fails; the exit status is 1 if any failed.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
import traceback
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def _environment() -> dict[str, object]:
    import mujoco
    import torch
    import warp as wp

    info: dict[str, object] = {
        "python": platform.python_version(),
        "torch": torch.__version__,
        "mujoco": mujoco.__version__,
        "warp": wp.__version__,
        "cuda_available": torch.cuda.is_available(),
    }
    try:
        import mujoco_warp

        info["mujoco_warp"] = getattr(mujoco_warp, "__version__", "installed")
    except ImportError as exc:
        info["mujoco_warp"] = f"missing: {exc}"
    if torch.cuda.is_available():
        info["gpu"] = torch.cuda.get_device_name(0)
    return info


def _equivalence(timeout_s: float) -> dict[str, object]:
    env = dict(os.environ, DEXDRIBBLER_TEST_WARP_DEVICE="cuda")
    cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "tests/sim/test_warp_backend.py"]
    start = time.perf_counter()
    proc = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=timeout_s)
    tail = (proc.stdout + proc.stderr).strip().splitlines()[-1:] or [""]
    return {"ok": proc.returncode == 0, "summary": tail[0], "seconds": time.perf_counter() - start}


def _bench_sim(num_envs: int, seconds: float) -> dict[str, object]:
    from dexdribbler.sim.bench import BenchSimCfg, run_bench_sim

    r = run_bench_sim(BenchSimCfg(num_envs=num_envs, backend="warp", seconds=seconds, blocks=3))
    keys = ("env_steps_per_s", "raw_env_steps_per_s", "ratio", "physics_steps_per_s", "unstable_resets")
    return {k: r[k] for k in keys}


def _bench_train(num_envs: int) -> dict[str, object]:
    from dexdribbler.bench.train import BenchTrainCfg, run_bench_train
    from dexdribbler.learning.config import PPOCfg

    r = run_bench_train(BenchTrainCfg(num_envs=num_envs, iterations=2, device="cuda", backend="warp", ppo=PPOCfg()))
    return {"env_steps_per_s": r["env_steps_per_s"], "seconds_per_iteration": r["seconds_per_iteration"],
            **r["breakdown_s_per_iteration"]}  # fmt: skip


def _table(results: dict[str, dict[str, object]]) -> str:
    lines = ["| check | result |", "| --- | --- |"]
    for name, r in results.items():
        if "error" in r:
            lines.append(f"| {name} | FAILED: {r['error']} |")
        elif name == "equivalence":
            lines.append(f"| {name} | {'ok' if r['ok'] else 'FAILED'}: {r['summary']} ({r['seconds']:.0f} s) |")
        elif name.startswith("bench sim"):
            lines.append(
                f"| {name} | {r['env_steps_per_s']:,.0f} env steps/s ({r['physics_steps_per_s']:,.0f} physics "
                f"steps/s; raw {r['raw_env_steps_per_s']:,.0f}) |"
            )
        else:
            lines.append(
                f"| {name} | {r['env_steps_per_s']:,.0f} env steps/s end to end; s/iteration: physics "
                f"{r['physics']:.2f}, env logic {r['env_logic']:.2f}, inference {r['inference']:.2f}, "
                f"update {r['update']:.2f} |"
            )
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", default="gpu_check", help="folder for gpu_check.json and gpu_check.md")
    parser.add_argument("--sizes", default="4096,8192", help="comma-separated env counts")
    parser.add_argument("--sim-seconds", type=float, default=8.0, help="measuring time of each bench sim")
    parser.add_argument("--test-timeout", type=float, default=150.0, help="time limit of the equivalence tests (s)")
    args = parser.parse_args()
    sizes = [int(s) for s in args.sizes.split(",") if s]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    info = _environment()
    print(json.dumps(info, indent=1), flush=True)
    if not info["cuda_available"]:
        print("no CUDA GPU visible to torch: this script needs one", file=sys.stderr)
        return 1
    steps = {"equivalence": lambda: _equivalence(args.test_timeout)}
    for n in sizes:
        steps[f"bench sim {n} envs"] = lambda n=n: _bench_sim(n, args.sim_seconds)
    for n in sizes:
        steps[f"bench train {n} envs"] = lambda n=n: _bench_train(n)
    results: dict[str, dict[str, object]] = {}
    for name, fn in steps.items():
        t0 = time.perf_counter()
        try:
            results[name] = fn()
        except Exception as exc:  # report every step, keep going
            traceback.print_exc()
            results[name] = {"error": f"{type(exc).__name__}: {exc}"}
        print(f"{name}: {results[name]} ({time.perf_counter() - t0:.0f} s)", flush=True)
    table = _table(results)
    total = time.perf_counter() - start
    report = f"# GPU check on {info.get('gpu', '?')}\n\n{table}\n\ntotal {total:.0f} s\n"
    print("\n" + report)
    (out / "gpu_check.json").write_text(json.dumps({"environment": info, "results": results, "seconds": total}))
    (out / "gpu_check.md").write_text(report)
    failed = any("error" in r or r.get("ok") is False for r in results.values())
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
