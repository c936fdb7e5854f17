"""The ``dexdribbler`` command line.

Every leaf command is a typed config dataclass; its options are generated from the
dataclass by tyro (``dexdribbler bench sim --help`` lists them with their docstrings).
"""

from __future__ import annotations

import contextlib
import io
import sys
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import tyro

from dexdribbler.utils.malloc import keep_freed_memory

EXPECTED_ERRORS = (ValueError, FileNotFoundError, NotADirectoryError, PermissionError, IsADirectoryError)
"""What bad input raises (``CheckpointError`` is a ValueError): one line, exit 2."""


@dataclass(frozen=True)
class Command:
    """A leaf command: its config type, what it does, and a one-line summary."""

    config: type
    run: Callable[[Any], object]
    summary: str


def _commands() -> dict[tuple[str, ...], Command]:
    from dexdribbler.bench.deploy import BenchDeployCfg
    from dexdribbler.bench.deploy import main as bench_deploy
    from dexdribbler.bench.train import BenchTrainCfg
    from dexdribbler.bench.train import main as bench_train
    from dexdribbler.deploy.log import ReplayCfg, replay
    from dexdribbler.deploy.runtime import DeployCfg
    from dexdribbler.deploy.runtime import main as deploy
    from dexdribbler.describe import DescribeCfg
    from dexdribbler.describe import main as describe
    from dexdribbler.eval import report as ev
    from dexdribbler.eval.track import EvalTrackCfg, eval_track
    from dexdribbler.learning.config import TrainCfg
    from dexdribbler.learning.distill import DistillCfg
    from dexdribbler.learning.distill import main as distill
    from dexdribbler.learning.export import ExportCfg
    from dexdribbler.learning.export import main as export
    from dexdribbler.learning.runner import main as train
    from dexdribbler.perception.dataset import DatasetCfg
    from dexdribbler.perception.dataset import main as perception_dataset
    from dexdribbler.perception.evaluation import PerceptionEvalCfg
    from dexdribbler.perception.evaluation import main as perception_eval
    from dexdribbler.perception.training import (
        DetectCfg,
        DetectorTrainCfg,
        ScoreCfg,
        main_detect,
        main_score,
        main_train,
    )
    from dexdribbler.play import PlayCfg
    from dexdribbler.play import main as play
    from dexdribbler.sim.bench import BenchSimCfg
    from dexdribbler.sim.bench import main as bench_sim

    return {
        ("train",): Command(TrainCfg, train, "train a method preset (PPO + context estimator) with checkpoints"),
        ("distill",): Command(DistillCfg, distill, "a dribbling student imitating a planner-driven walker (DAgger)"),
        ("export",): Command(ExportCfg, export, "checkpoint -> one ONNX graph (history -> joint targets) + metadata"),
        ("bench", "sim"): Command(BenchSimCfg, bench_sim, "simulation throughput against plain batched MuJoCo"),
        ("bench", "train"): Command(BenchTrainCfg, bench_train, "end-to-end training throughput with its breakdown"),
        ("bench", "deploy"): Command(BenchDeployCfg, bench_deploy, "deployment loop and detector timing per step"),
        ("eval", "ate"): Command(ev.EvalAteCfg, ev.eval_ate, "ball-velocity tracking error per terrain"),
        ("eval", "circle"): Command(ev.EvalCircleCfg, ev.eval_circle, "5 m circle in velocity space, C_D 0.2 and 0"),
        ("eval", "stop"): Command(ev.EvalStopCfg, ev.eval_stop, "dribble forward 5 s, then stop the ball"),
        ("eval", "curves"): Command(ev.EvalCurvesCfg, ev.eval_curves, "learning curves of training runs"),
        ("eval", "all"): Command(ev.EvalAllCfg, ev.eval_all, "every experiment for several policies, one report"),
        ("eval", "track"): Command(EvalTrackCfg, eval_track, "velocity tracking of a locomotion policy per terrain"),
        ("perception", "dataset"): Command(
            DatasetCfg, perception_dataset, "synthetic fisheye images of the ball with boxes (also YOLO labels)"
        ),
        ("perception", "train"): Command(
            DetectorTrainCfg, main_train, "train the ball detector; held-out mAP@0.5, CPU time, ONNX export"
        ),
        ("perception", "detect"): Command(DetectCfg, main_detect, "draw the detector's ball boxes on images"),
        ("perception", "score"): Command(ScoreCfg, main_score, "a detector's AP@0.5 on a dataset folder"),
        ("perception", "eval"): Command(
            PerceptionEvalCfg, perception_eval, "observer RMSE on rendered dribbling; ATE with perceived ball"
        ),
        ("deploy", "replay"): Command(ReplayCfg, replay, "re-run observer and policy on a deploy log; plots"),
        ("deploy",): Command(DeployCfg, deploy, "run an exported dribbler on a robot: safety, ball observer, log"),
        ("describe",): Command(DescribeCfg, describe, "observation layout, reward terms, robot, terrains, DR ranges"),
        ("play",): Command(PlayCfg, play, "run a scripted or trained policy: viewer, or an MP4 when headless"),
    }


def _usage(commands: dict[tuple[str, ...], Command]) -> str:
    lines = ["usage: dexdribbler COMMAND [OPTIONS]", "", "commands:"]
    width = max(len(" ".join(k)) for k in commands)
    lines += [f"  {' '.join(k):<{width}}  {c.summary}" for k, c in commands.items()]
    lines += ["", "'dexdribbler COMMAND --help' lists a command's options."]
    return "\n".join(lines)


def _parse(config: type, args: list[str], prog: str, debug: bool) -> Any:
    """tyro's parse; its error boxes (a bad value, an unknown flag) become one line on stderr
    (``prog: error: ...``) with exit 2, unless ``debug``."""
    if debug:
        return tyro.cli(config, args=args, prog=prog)
    captured = io.StringIO()
    try:
        with contextlib.redirect_stderr(captured):
            return tyro.cli(config, args=args, prog=prog)
    except SystemExit as exit_:
        text = captured.getvalue()
        if exit_.code in (0, None):
            sys.stderr.write(text)
            raise
        lines = [line.strip(" │╭╮╰╯─\t") for line in text.splitlines()]
        lines = [line for line in lines if line and not line.startswith("For full helptext")]
        title = lines[0] if lines else "invalid arguments"
        message = " ".join(lines[1:]) if len(lines) > 1 else title
        message = message.split("Error parsing ", 1)[-1]
        print(f"{prog}: error: {message}", file=sys.stderr)
        raise SystemExit(2) from None


def main(argv: list[str] | None = None) -> int:
    """Run a command. Expected errors (a bad value, a missing or unusable file) print one line
    naming the value and what is allowed, and exit 2; ``--debug`` shows the traceback instead."""
    argv = list(sys.argv[1:] if argv is None else argv)
    keep_freed_memory()  # every command steps envs and networks on large batches (utils/malloc.py)
    debug = "--debug" in argv
    argv = [a for a in argv if a != "--debug"]
    commands = _commands()
    for length in (2, 1):
        key = tuple(argv[:length])
        if key in commands:
            command = commands[key]
            prog = f"dexdribbler {' '.join(key)}"
            try:
                cfg = _parse(command.config, argv[length:], prog, debug)
                command.run(cfg)
            except EXPECTED_ERRORS as err:
                if debug:
                    raise
                message = " ".join(str(err).split()) or type(err).__name__
                print(f"{prog}: error: {message}", file=sys.stderr)
                return 2
            return 0
    if argv and argv[0] not in ("-h", "--help"):
        print(f"dexdribbler: unknown command {' '.join(argv[:2])!r}\n", file=sys.stderr)
        print(_usage(commands), file=sys.stderr)
        return 2
    print(_usage(commands))
    return 0


if __name__ == "__main__":
    sys.exit(main())
