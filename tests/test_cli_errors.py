"""Bad input on the command line: exit code 2 and one line naming the value, no traceback
(the CLI run as a user runs it, in a subprocess)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest


def _cases(tmp: Path) -> list[tuple[list[str], str]]:
    (tmp / "junk.pt").write_bytes(b"junk")
    (tmp / "junk.onnx").write_bytes(b"not a protobuf at all")
    (tmp / "junk.png").write_bytes(b"not an image")
    (tmp / "data").mkdir()
    (tmp / "data" / "boxes.json").write_text("{not json")
    (tmp / "bad.csv").write_text("0,1,0\n1,x,0\n")
    return [
        (["train", "--ppo.num-mini-batches", "0"], "--ppo.num-mini-batches must be >= 1, got 0"),
        (["train", "--env.rewards.ball-vel-sigma", "0"], "--env.rewards.ball-vel-sigma must be > 0"),
        (["train", "--num-envs", "many"], "--num-envs"),
        (["train", "--resume", str(tmp / "junk.pt"), "--log-dir", str(tmp / "runs")], "corrupted or not a torch file"),
        (["train", "--device", "cuda", "--log-dir", str(tmp / "runs")], "cuda"),
        (["eval", "track", "--terrain", "moon"], "unknown terrain(s) ['moon']"),
        (["eval", "ate", "--policy", str(tmp / "junk.onnx"), "--out", str(tmp / "r")], "not a readable ONNX file"),
        (["eval", "track", "--policy", "pretrained:nothing"], "unknown pretrained policy 'nothing'"),
        (["perception", "train", "--data", str(tmp / "data"), "--out", str(tmp / "det")], "is not a dataset index"),
        (["train", "--log-dir", str(tmp / "junk.png")], "cannot write there (Not a directory)"),
        (["eval", "stop", "--out", str(tmp / "junk.png" / "r")], "--out"),
        (["deploy", "--robot", "go2"], "--robot must be one of"),
        (["deploy", "--robot", "go1"], "--robot go1 needs --detector"),
        (["deploy", "--cameras", "images"], "--cameras images needs --robot sim and --detector"),
        (["deploy", "--joystick", str(tmp / "no_js"), "--log", str(tmp / "j" / "log.npz")], "cannot open it"),
        (["bench", "deploy", "--steps", "0"], "--steps must be >= 1"),
        (["bench", "deploy", "--engine", "tvm"], "--engine"),
        (["deploy", "--policy", str(tmp / "junk.onnx"), "--log", str(tmp / "d" / "log.npz")], "is not an ONNX graph"),
        (["deploy", "--command-file", str(tmp / "bad.csv")], "line 2 ['1', 'x', '0'] is not t_s,vx_mps,vy_mps"),
        (["deploy", "replay", str(tmp / "missing.npz")], "does not exist"),
    ]


@pytest.mark.slow
def test_bad_inputs_exit_2_with_one_line(tmp_path: Path) -> None:
    failures = []
    for argv, text in _cases(tmp_path):
        result = subprocess.run([sys.executable, "-m", "dexdribbler", *argv], capture_output=True, text=True,
                                timeout=120)  # fmt: skip
        err = result.stderr.strip().splitlines()
        lines = [line for line in err if not line.startswith(("W", "  warnings"))]  # library warnings
        ok = result.returncode == 2 and len(lines) == 1 and text in lines[0] and "Traceback" not in result.stderr
        if not ok:
            failures.append((argv, result.returncode, result.stderr[-600:]))
    assert not failures, failures
    assert not (tmp_path / "runs").exists()  # refused starts leave no run folder
