"""Put a trained policy into the package: policy file, ONNX, manifest entry with its checksum.

    python scripts/ship_policy.py --checkpoint runs/go1_locomotion/model_450.pt --name go1_locomotion \
        --command "dexdribbler train --task locomotion ..." --figures eval_track/track.json

Writes ``src/dexdribbler/pretrained/<name>.pt`` (weights, normalisers, configs, layout: plain
data) and its entry in ``manifest.json`` (file, sha256, training command, training iteration
and wall time, the figures of the given JSON). The ONNX graph is not committed (another 5.7 MB
a policy): ``dexdribbler export --checkpoint pretrained:<name>`` writes it from the file, and
this script checks that it exports.
"""

from __future__ import annotations

import argparse
import csv
import json
import tempfile
from pathlib import Path

from dexdribbler.learning.build import make_env
from dexdribbler.learning.checkpoint import load_checkpoint, restore_actor, train_cfg_from_state
from dexdribbler.learning.export import export_onnx
from dexdribbler.learning.policy_file import write_policy_file
from dexdribbler.utils.atomic import write_json_atomic

PRETRAINED = Path(__file__).resolve().parents[1] / "src" / "dexdribbler" / "pretrained"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", required=True)
    parser.add_argument("--name", required=True)
    parser.add_argument("--command", required=True, help="the command that trained it")
    parser.add_argument("--figures", help="a JSON of evaluation figures to record (eval track --json output)")
    args = parser.parse_args()
    state = load_checkpoint(args.checkpoint)
    policy_path = PRETRAINED / f"{args.name}.pt"
    digest = write_policy_file(state, policy_path)
    train_cfg = train_cfg_from_state(state, num_envs=1, device="cpu")
    env = make_env(train_cfg, 1, threads=1)
    method = "locomotion" if train_cfg.task == "locomotion" else train_cfg.method
    with tempfile.TemporaryDirectory() as tmp:
        onnx_path = export_onnx(restore_actor(state, env, args.checkpoint), env, method, Path(tmp) / "policy.onnx")
        onnx_mb = onnx_path.stat().st_size / 1e6
    env.close()
    curves = Path(args.checkpoint).parent / "curves.csv"
    rows = list(csv.DictReader(curves.open())) if curves.is_file() else []
    row = next((r for r in rows if int(r["iteration"]) == state["iteration"]), None)
    manifest_path = PRETRAINED / "manifest.json"
    manifest = json.loads(manifest_path.read_text())
    manifest[args.name] = {
        "file": policy_path.name,
        "sha256": digest,
        "onnx_export_mb": round(onnx_mb, 1),
        "task": train_cfg.task,
        "method": method,
        "command": args.command,
        "iteration": state["iteration"],
        "env_steps": int(float(row["env_steps"])) if row else None,
        "training_wall_s": round(float(row["wall_s"]), 1) if row else None,
        "figures": json.loads(Path(args.figures).read_text()) if args.figures else None,
    }
    write_json_atomic(manifest_path, manifest)
    print(f"shipped {args.name}: {policy_path.stat().st_size / 1e6:.1f} MB policy file, sha256 {digest[:12]}...")


if __name__ == "__main__":
    main()
