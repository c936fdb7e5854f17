"""A failure in the middle of writing a checkpoint or a report leaves the previous file and no temporary."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from dexdribbler.learning.checkpoint import save_checkpoint
from dexdribbler.utils.atomic import write_json_atomic


def _half_write_then_fail(obj: object, path: str | Path, *args: object, **kwargs: object) -> None:
    Path(path).write_bytes(b"half a checkpoint")
    raise OSError("disk full")


def test_a_failed_checkpoint_write_keeps_the_previous_one(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "last.pt"
    save_checkpoint(path, {"iteration": 1})
    monkeypatch.setattr(torch, "save", _half_write_then_fail)
    with pytest.raises(OSError, match="disk full"):
        save_checkpoint(path, {"iteration": 2})
    monkeypatch.undo()
    assert torch.load(path, weights_only=True)["iteration"] == 1
    assert [p.name for p in tmp_path.iterdir()] == ["last.pt"]


def test_a_failed_report_write_keeps_the_previous_one(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "ate.json"
    write_json_atomic(path, {"mean_ate_mps": 0.5})
    original = Path.write_text

    def half(self: Path, text: str, *args: object, **kwargs: object) -> int:
        original(self, text[: len(text) // 2])
        raise OSError("disk full")

    monkeypatch.setattr(Path, "write_text", half)
    with pytest.raises(OSError, match="disk full"):
        write_json_atomic(path, {"mean_ate_mps": 0.25})
    monkeypatch.undo()
    assert '"mean_ate_mps": 0.5' in path.read_text()
    assert [p.name for p in tmp_path.iterdir()] == ["ate.json"]


def test_an_unwritable_output_folder_is_refused_before_any_work(tmp_path: Path) -> None:
    from dexdribbler.utils.atomic import writable_folder

    assert writable_folder(tmp_path / "a" / "b").is_dir() and not list((tmp_path / "a" / "b").iterdir())
    (tmp_path / "file").write_text("x")
    with pytest.raises(ValueError, match=r"--out '.*file/r': cannot write there \(Not a directory\)"):
        writable_folder(tmp_path / "file" / "r")
