"""Per-iteration statistics, the console progress line, and the run's curves and summary
(CSV, PNG, markdown), all written atomically."""

from __future__ import annotations

import collections
import csv
import io
import math
from pathlib import Path
from typing import Any

import torch

from dexdribbler.utils.atomic import atomic_path, write_json_atomic, write_text_atomic

CURVE_COLUMNS = (
    "iteration", "env_steps", "wall_s", "steps_per_s", "mean_episode_reward", "mean_episode_length_s",
    "ball_vel_tracking_reward", "tracking_all_steps", "tracking_resting_ball", "ball_vel_error_mps",
    "command_speed_mps", "guidance_vel_error_mps", "shaping_factor", "lin_vel_error_mps", "yaw_rate_error_radps",
    "fall_rate", "value", "surrogate", "entropy", "estimator", "kl", "anchor_kl", "learning_rate", "action_std",
    "dr_scale", "command_scale", "collect_s", "update_s", "env_s", "inference_s",
)  # fmt: skip


class IterationStats:
    """Episode returns and the env's log, accumulated over one iteration's rollout."""

    def __init__(self, num_envs: int, device: str, dt_s: float) -> None:
        self.dt_s = dt_s
        self.returns = torch.zeros(num_envs, device=device)
        self.lengths = torch.zeros(num_envs, device=device)
        self.finished_returns: collections.deque[float] = collections.deque(maxlen=500)
        self.finished_lengths: collections.deque[float] = collections.deque(maxlen=500)
        self.carried: dict[str, float] = {}
        """The last iteration's log means: figures logged only when an episode ends keep their
        last value through an iteration in which none ended (and across a resume)."""
        self.log_sums: dict[str, float] = {}
        self.log_counts: dict[str, int] = {}
        self.begin()

    def begin(self) -> None:
        self.carried = self.log_means()
        self.log_sums: dict[str, float] = collections.defaultdict(float)
        self.log_counts: dict[str, int] = collections.defaultdict(int)
        self.episodes = 0
        self.falls = 0.0
        self.env_s = 0.0
        self.inference_s = 0.0

    def add_step(
        self, rewards: torch.Tensor, dones: torch.Tensor, extras: dict, inference_s: float, env_s: float
    ) -> None:
        self.returns += rewards
        self.lengths += 1
        ended = dones.nonzero().squeeze(-1)
        if len(ended):
            self.finished_returns.extend(self.returns[ended].tolist())
            self.finished_lengths.extend(self.lengths[ended].tolist())
            self.returns[ended] = 0.0
            self.lengths[ended] = 0.0
            self.episodes += len(ended)
        for key, value in extras.get("log", {}).items():
            self.log_sums[key] += float(value)
            self.log_counts[key] += 1
        self.falls += float(extras.get("log", {}).get("Episode_Termination/illegal_contact", 0.0))
        self.env_s += env_s
        self.inference_s += inference_s

    def log_means(self) -> dict[str, float]:
        return {**self.carried, **{k: self.log_sums[k] / self.log_counts[k] for k in self.log_sums}}

    def state_dict(self) -> dict[str, object]:
        """What a checkpoint keeps, so that the first row after a resume is complete."""
        return {"returns": list(self.finished_returns), "lengths": list(self.finished_lengths),
                "logs": self.log_means()}  # fmt: skip

    def load_state_dict(self, state: dict) -> None:
        self.finished_returns.extend(state["returns"])
        self.finished_lengths.extend(state["lengths"])
        self.carried = dict(state["logs"])

    def row(self, iteration: int, env_steps: int, losses: dict[str, float], collect_s: float, update_s: float) -> dict:
        logs = self.log_means()
        nan = float("nan")
        mean = lambda values: sum(values) / len(values) if values else nan  # noqa: E731
        row = {
            "iteration": iteration,
            "env_steps": env_steps,
            "steps_per_s": nan,
            "mean_episode_reward": mean(self.finished_returns),
            "mean_episode_length_s": mean(self.finished_lengths) * self.dt_s,
            "ball_vel_tracking_reward": logs.get("Episode_Reward/dribbling_ball_vel", nan),
            "tracking_all_steps": logs.get("Metrics/ball_vel_tracking_per_s", nan),
            "tracking_resting_ball": logs.get("Metrics/ball_vel_tracking_resting_per_s", nan),
            "ball_vel_error_mps": logs.get("Metrics/ball_vel_error_mps", nan),
            "command_speed_mps": logs.get("Metrics/command_speed_mps", nan),
            "guidance_vel_error_mps": logs.get("Metrics/guidance_vel_error_mps", nan),
            "shaping_factor": logs.get("Metrics/shaping_factor", nan),
            "lin_vel_error_mps": logs.get("Metrics/lin_vel_error_mps", nan),
            "yaw_rate_error_radps": logs.get("Metrics/yaw_rate_error_radps", nan),
            "fall_rate": self.falls / self.episodes if self.episodes else 0.0,
            "collect_s": collect_s,
            "update_s": update_s,
            "env_s": self.env_s,
            "inference_s": self.inference_s,
            "anchor_kl": nan,  # KL(pi_init || pi) of a run with an anchor (learning/anchor.py)
            **{k: v for k, v in losses.items() if "/" not in k},
        }
        return row


def format_progress(row: dict[str, float], total: int, eta_s: float) -> str:
    steps_per_s = row["steps_per_s"]
    eta = f"{int(eta_s // 60):d}:{int(eta_s % 60):02d}"
    if math.isnan(row.get("lin_vel_error_mps", float("nan"))):
        tracking = f"|c-v_ball| {row['ball_vel_error_mps']:.3f} m/s"
    else:
        tracking = f"|c-v| {row['lin_vel_error_mps']:.3f} m/s |c-w| {row['yaw_rate_error_radps']:.3f} rad/s"
    return (
        f"it {row['iteration']:>5}/{total} | {steps_per_s / 1000:6.1f}k steps/s | ETA {eta:>6} | "
        f"reward {row['mean_episode_reward']:8.3f} | ep {row['mean_episode_length_s']:5.1f} s | {tracking} | "
        f"fall rate {row['fall_rate']:.2f} | est {row.get('estimator', float('nan')):.3f}"
    )


def write_curves(run_dir: Path, rows: list[dict[str, float]], cfg: Any) -> None:
    """curves.csv, curves.png and summary.{json,md} of a run."""
    if not rows:
        return
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(CURVE_COLUMNS), extrasaction="ignore")
    writer.writeheader()
    writer.writerows(rows)
    write_text_atomic(run_dir / "curves.csv", buf.getvalue())
    plot_curves({cfg.name: rows}, run_dir / "curves.png")
    last = rows[-1]
    summary = {
        "method": cfg.method,
        "iterations": last["iteration"],
        "env_steps": last["env_steps"],
        "wall_s": last["wall_s"],
        "final": {k: last[k] for k in CURVE_COLUMNS if k in last},
        "best_mean_episode_reward": max(
            (r["mean_episode_reward"] for r in rows if not math.isnan(r["mean_episode_reward"])), default=None
        ),
    }
    write_json_atomic(run_dir / "summary.json", summary)
    lines = [f"# {cfg.name}", "", f"method `{cfg.method}`, {last['iteration']} iterations, "
             f"{last['env_steps']:,} env steps, {last['wall_s'] / 60:.1f} min", "", "| figure | first | last |",
             "| --- | --- | --- |"]  # fmt: skip
    for key in ("mean_episode_reward", "ball_vel_tracking_reward", "tracking_all_steps", "tracking_resting_ball",
                "ball_vel_error_mps", "guidance_vel_error_mps",
                "fall_rate", "steps_per_s"):  # fmt: skip
        lines.append(f"| {key} | {rows[0].get(key, float('nan')):.4g} | {last.get(key, float('nan')):.4g} |")
    write_text_atomic(run_dir / "summary.md", "\n".join(lines) + "\n")


def moving_average(values: list[float], window: int) -> list[float]:
    """Trailing mean over the last ``window`` finite values (NaNs skipped)."""
    out, recent = [], collections.deque(maxlen=window)
    for v in values:
        if not math.isnan(v):
            recent.append(v)
        out.append(sum(recent) / len(recent) if recent else float("nan"))
    return out


def plot_curves(runs: dict[str, list[dict[str, float]]], path: Path) -> None:
    """Total reward, ball-velocity tracking reward, guidance error and ball error over env steps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = (
        ("mean_episode_reward", "mean episode return (shaped where the preset shapes)"),
        ("tracking_all_steps", "ball-velocity tracking reward / s (dashed: ball at rest)"),
        ("guidance_vel_error_mps", "guidance error |v - v_ref| (m/s)"),
        ("ball_vel_error_mps", "ball tracking error |c - v_ball| (m/s)"),
    )
    fig, axes = plt.subplots(2, 2, figsize=(11, 7), constrained_layout=True)
    for ax, (key, title) in zip(axes.ravel(), panels, strict=True):
        for k, (name, rows) in enumerate(runs.items()):
            x = [r["env_steps"] / 1e6 for r in rows]
            y = [r.get(key, float("nan")) for r in rows]
            ax.plot(x, y, color=f"C{k}", alpha=0.25, lw=0.8)
            ax.plot(x, moving_average(y, 15), color=f"C{k}", label=f"{name} (15-iteration mean)")
            if key == "tracking_all_steps":  # what the same commands earn with the ball at rest
                rest = [r.get("tracking_resting_ball", float("nan")) for r in rows]
                ax.plot(x, moving_average(rest, 15), color=f"C{k}", ls="--", lw=0.8)
        ax.set_title(title)
        ax.set_xlabel("env steps (M)")
        ax.grid(alpha=0.3)
    axes[0, 0].legend()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)
