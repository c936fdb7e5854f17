"""Multi-process training (torch.distributed, gloo on CPU): parameters stay identical."""

from __future__ import annotations

import os
import socket
from pathlib import Path

import torch
import torch.multiprocessing as mp


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _worker(rank: int, port: int, out_dir: str) -> None:
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port), WORLD_SIZE="2", RANK=str(rank),
                      LOCAL_RANK=str(rank))  # fmt: skip
    torch.set_num_threads(1)
    from dexdribbler.learning.runner import Trainer
    from tests.learning.helpers import tiny_cfg

    trainer = Trainer(tiny_cfg(Path(out_dir), iterations=2, run_name=f"rank{rank}"), quiet=True)
    trainer.learn()
    params = torch.cat([p.detach().flatten() for p in trainer.alg.actor.parameters()])
    torch.save({"params": params, "obs": trainer.env.get_observations()["policy"]}, Path(out_dir) / f"p{rank}.pt")
    torch.distributed.destroy_process_group()


def test_two_processes_keep_identical_parameters(tmp_path: Path) -> None:
    mp.spawn(_worker, args=(_free_port(), str(tmp_path)), nprocs=2, join=True)
    a, b = torch.load(tmp_path / "p0.pt"), torch.load(tmp_path / "p1.pt")
    assert torch.equal(a["params"], b["params"])
    assert not torch.equal(a["obs"], b["obs"])  # different envs (seed + rank): real data parallelism
