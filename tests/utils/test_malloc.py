"""glibc's malloc kept from handing large tensors back to the kernel (utils/malloc.py)."""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys

import pytest

import dexdribbler.utils.malloc as malloc

GLIBC = platform.system() == "Linux" and platform.libc_ver()[0] == "glibc"

PROBE = """
import json, resource, sys, torch
from dexdribbler.utils.malloc import keep_freed_memory
state = keep_freed_memory()
torch.manual_seed(0)
elu, linear = torch.nn.ELU, torch.nn.Linear
net = torch.nn.Sequential(linear(256, 512), elu(), linear(512, 256), elu(), linear(256, 1))
x = torch.randn(24576, 256)  # a mirrored mini-batch: activations of 50 MB (24,576 x 512 fp32)
faults = []
for _ in range(int(sys.argv[1])):  # forward and backward passes, as in a PPO update
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    net.zero_grad()
    net(x).square().mean().backward()
    faults.append(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
print(json.dumps({"state": state, "faults": faults}))
"""


def _probe(passes: int, **env: str) -> dict:
    clean = {k: v for k, v in os.environ.items() if k not in (*malloc.USER_SETTINGS, malloc.OPT_OUT)}
    command = [sys.executable, "-c", PROBE, str(passes)]
    out = subprocess.run(command, env={**clean, **env}, capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.skipif(not GLIBC, reason="glibc's malloc only")
def test_freed_large_tensors_are_reused_without_page_faults_unless_opted_out() -> None:
    kept, system = _probe(12), _probe(12, **{malloc.OPT_OUT: "1"})
    assert kept["state"] == "kept" and system["state"] == "system"
    steady_kept, steady_system = kept["faults"][4:], system["faults"][4:]  # after the heap has grown
    # glibc as it comes: fresh pages for the tensors above its mmap threshold at most passes (a pass
    # that happens to reuse a block faults 0 times; measured means 13,000-17,000 a pass over 8 passes)
    assert sum(steady_system) > 5000 * len(steady_system)
    assert sum(steady_kept) < 0.25 * sum(steady_system)  # tuned: the freed blocks are reused (measured 0-0.11)
    assert _probe(0, MALLOC_TRIM_THRESHOLD_="131072")["state"] == "user"  # the user's own glibc settings stand


def test_the_state_is_decided_once_per_process(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(malloc, "_state", None)
    monkeypatch.setenv(malloc.OPT_OUT, "1")
    assert malloc.keep_freed_memory() == "system"
    monkeypatch.delenv(malloc.OPT_OUT)
    assert malloc.keep_freed_memory() == "system"  # not re-decided later in the process
