"""Run folders are never silently overwritten or shared; an interrupted run saves and resumes."""

from __future__ import annotations

import signal
import subprocess
import sys
from pathlib import Path

import pytest

from dexdribbler.learning.checkpoint import load_checkpoint
from dexdribbler.learning.run_folder import RunLock
from dexdribbler.learning.runner import Trainer
from tests.learning.helpers import tiny_cfg


def test_a_run_folder_with_a_run_is_refused_unless_resumed_or_overwritten(tmp_path: Path) -> None:
    Trainer(tiny_cfg(tmp_path, iterations=1), quiet=True).learn()
    with pytest.raises(ValueError, match="already holds a run"):
        Trainer(tiny_cfg(tmp_path, iterations=1), quiet=True)
    run = tmp_path / "dexdribbler_seed0"
    (run / "old_note.txt").write_text("from an older run")
    trainer = Trainer(tiny_cfg(tmp_path, iterations=1, overwrite=True), quiet=True)
    assert not (run / "old_note.txt").exists()
    trainer.close()


def test_a_second_writer_is_refused_and_a_failed_start_leaves_no_folder(tmp_path: Path) -> None:
    run = tmp_path / "dexdribbler_seed0"
    lock = RunLock(run)
    with pytest.raises(ValueError, match="in use by another training"):
        Trainer(tiny_cfg(tmp_path, iterations=1), quiet=True)
    lock.release()
    with pytest.raises(ValueError, match="does not exist"):
        Trainer(tiny_cfg(tmp_path, iterations=1, run_name="fresh", resume=str(tmp_path / "none.pt")), quiet=True)
    assert not (tmp_path / "fresh").exists()


def test_resume_below_the_checkpoint_says_so(tmp_path: Path) -> None:
    Trainer(tiny_cfg(tmp_path, iterations=2), quiet=True).learn()
    last = tmp_path / "dexdribbler_seed0" / "last.pt"
    with pytest.raises(ValueError, match="nothing to train"):
        Trainer(tiny_cfg(tmp_path, iterations=2, resume=str(last)), quiet=True)


def test_sigint_saves_last_and_the_run_resumes_from_it(tmp_path: Path) -> None:
    args = [sys.executable, "-m", "dexdribbler.cli", "train", "--num-envs", "8", "--iterations", "1000",
            "--threads", "1", "--log-dir", str(tmp_path), "--save-interval", "1000", "--no-compile",
            "--model.actor-hidden-dims", "32", "--model.critic-hidden-dims", "32",
            "--model.estimator-hidden-dims", "32", "--ppo.num-steps-per-env", "4", "--init", "none"]  # fmt: skip
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    seen = []
    for line in proc.stdout:  # type: ignore[union-attr]
        seen.append(line)
        if line.startswith("it "):
            proc.send_signal(signal.SIGINT)
            break
    out = proc.communicate(timeout=120)[0]
    assert proc.returncode == 130, "".join(seen) + out
    assert "resume with" in out
    last = tmp_path / "dexdribbler_seed0" / "last.pt"
    done = load_checkpoint(last)["iteration"]
    assert 1 <= done < 1000
    at = args.index("--iterations") + 1
    cmd = [*args[:at], str(done + 1), *args[at + 1 :], "--resume", str(last)]
    result = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr
    assert load_checkpoint(last)["iteration"] == done + 1
