"""Plant named faults in the critical modules one at a time and check that the tests notice.

    python scripts/mutation_check.py             # every fault, about 10 minutes on 2 cores
    python scripts/mutation_check.py --list      # the faults
    python scripts/mutation_check.py --only noise_removed frame_unrotated

Each fault is a one-line edit of a source file (the text must occur exactly once) and the test
files that should catch it. The edit is applied to the working tree, the tests run with
``pytest -x -q``, and the file is restored whatever happens. A fault counts as caught when the
tests fail. The score (caught / planted) is printed with the faults that survived.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class Fault:
    name: str
    path: str
    original: str
    mutated: str
    tests: tuple[str, ...]


S, T, L, G = "src/dexdribbler/sim/", "src/dexdribbler/tasks/", "src/dexdribbler/learning/", "src/dexdribbler/guidance/"
P, E = "src/dexdribbler/perception/", "src/dexdribbler/eval/"
FAULTS = (
    # frames
    Fault("frame_unrotated", T + "state.py", '"base_lin_vel_b": body[:, 0],', '"base_lin_vel_b": base_vel,',
          ("tests/tasks/test_wiring.py",)),
    Fault("ball_frame_unrotated", T + "state.py", '"ball_vel_b": body[:, 3],', '"ball_vel_b": ball_vel,',
          ("tests/tasks/test_wiring.py",)),
    Fault("yaw_sign", T + "locomotion.py", "return torch.stack([c * vx + s * vy, -s * vx + c * vy], dim=-1)",
          "return torch.stack([c * vx - s * vy, s * vx + c * vy], dim=-1)", ("tests/tasks/test_locomotion.py",)),
    # terminations
    Fault("termination_cause_dropped", T + "env.py",
          '"ball_too_fast": T.ball_too_fast(s.ball_vel_w, cfg.terminations.max_ball_speed_mps),',
          '"ball_too_fast": torch.zeros_like(unstable),', ("tests/tasks/test_wiring.py",)),
    Fault("ball_speed_one_sided", T + "terminations.py", "return (ball_vel_w[:, :2].abs() > max_speed_mps).any(dim=-1)",
          "return (ball_vel_w[:, :2] > max_speed_mps).any(dim=-1)", ("tests/tasks/test_wiring.py",)),
    Fault("timeout_counted_as_failure", T + "env.py",
          'causes["time_out"] = T.timeout(self.episode_length_buf, self.max_episode_length) & ~failed',
          'causes["time_out"] = T.timeout(self.episode_length_buf, self.max_episode_length) & failed',
          ("tests/tasks/test_wiring.py",)),
    # observation noise and groups
    Fault("noise_removed", T + "observations.py", 'ObsTerm("joint_vel", 12, 0.05, 0.1, "rad/s"),',
          'ObsTerm("joint_vel", 12, 0.05, 0.0, "rad/s"),', ("tests/tasks/test_wiring.py",)),
    Fault("noise_in_critic", T + "env.py", "critic = self._critic(clean, s, params).clamp_(-clip, clip)",
          "critic = self._critic(noisy, s, params).clamp_(-clip, clip)", ("tests/tasks/test_wiring.py",)),
    Fault("ball_lag_ignored", T + "env.py", "lagged = ball_pos_in_body(self.ball_history_b[:, -1, :3])",
          "lagged = ball_pos_in_body(self.ball_history_b[:, 0, :3])", ("tests/tasks/test_env.py",)),
    # PPO and the estimator
    Fault("surrogate_sign", L + "ppo.py", "-advantages * ratio, -advantages * ratio.clamp(",
          "advantages * ratio, advantages * ratio.clamp(", ("tests/learning/test_ppo_wiring.py",)),
    Fault("estimator_loss_dropped", L + "ppo.py", "\n                + self.estimator_loss_coef * estimator_loss",
          "\n                + 0.0 * estimator_loss", ("tests/learning/test_ppo_wiring.py",)),
    Fault("value_clip_dropped", L + "ppo.py",
          "value_loss = torch.max((values - batch.returns).pow(2), (clipped - batch.returns).pow(2)).mean()",
          "value_loss = (values - batch.returns).pow(2).mean()", ("tests/learning/test_ppo_wiring.py",)),
    Fault("entropy_dropped", L + "ppo.py", "- self.entropy_coef * entropy.mean()", "- 0.0 * entropy.mean()",
          ("tests/learning/test_ppo_wiring.py",)),
    Fault("estimate_not_detached", L + "models.py", "z = estimate.detach() if self.detach_estimate else estimate",
          "z = estimate", ("tests/learning/test_models.py",)),
    # domain randomisation reaching the engine
    Fault("payload_wrong_field", S + "randomization.py",
          '("body_mass", base, model.body_mass[base] + p.payload_kg[env_ids, 0]),',
          '("body_mass", base, model.body_mass[base] + 0 * p.payload_kg[env_ids, 0]),', ("tests/sim/test_physics.py",)),
    Fault("ball_inertia_stale", S + "randomization.py",
          '("body_inertia", ball_id, np.repeat(inertia[:, None], 3, axis=1)),',
          '("body_inertia", ball_id, np.repeat(inertia[:, None] * 0 + 0.0016, 3, axis=1)),',
          ("tests/sim/test_physics.py",)),
    Fault("set_const_skipped", S + "cpu_backend.py", "            mujoco.mj_setConst(self.models[env], data)",
          "            pass", ("tests/sim/test_physics.py",)),
    Fault("drag_mass_ignored", S + "ball.py", "return np.asarray(c_d) * np.asarray(mass_kg) * (1.0 + ratio)",
          "return np.asarray(c_d) * 0.3 * (1.0 + ratio)", ("tests/sim/test_physics.py",)),
    Fault("friction_not_written", S + "randomization.py",
          '("geom_friction", (idx.foot_geom_ids, 0), p.foot_friction[env_ids]),',
          '("geom_friction", (idx.foot_geom_ids, 1), p.foot_friction[env_ids]),', ("tests/sim/test_physics.py",)),
    Fault("bounce_never_clears", S + "restitution.py",
          "new = (vz_w < -self.cfg.bounce_threshold_mps) | (self.bouncy & in_contact)",
          "new = (vz_w < -self.cfg.bounce_threshold_mps) | self.bouncy", ("tests/sim/test_physics.py",)),
    Fault("restitution_not_combined", S + "restitution.py",
          "return np.minimum(0.5 * (np.asarray(e_body) + cfg.ground_restitution), cfg.max_restitution)",
          "return np.minimum(np.asarray(e_body), cfg.max_restitution)", ("tests/sim/test_physics.py",)),
    # guidance
    Fault("guidance_integral_dropped", G + "feedback.py",
          "return cfg.kp * (ball_vel_w - robot_vel_w) + cfg.ki * integral_w + cfg.kcmd * (ball_vel_w - command_w)",
          "return cfg.kp * (ball_vel_w - robot_vel_w) + cfg.kcmd * (ball_vel_w - command_w)",
          ("tests/guidance/test_feedback.py",)),
    # warm start
    Fault("transfer_new_inputs_kept", L + "transfer.py",
          '_copy_columns(state["mlp.0.weight"], old_state["mlp.0.weight"], latent, 0.0)',
          '_copy_columns(state["mlp.0.weight"], old_state["mlp.0.weight"], latent, None)',
          ("tests/learning/test_transfer.py",)),
    Fault("transfer_command_alias_dropped", L + "transfer.py",
          'ALIASES = {"command_yaw": ("velocity_command_yaw", 0)}', "ALIASES = {}",
          ("tests/learning/test_transfer.py",)),
    Fault("resume_forgets_episode_stats", L + "runner.py",
          'self.stats.load_state_dict(state["episode_stats"])', "pass", ("tests/learning/test_runner.py",)),
    # the command the policy sees, the guided baseline, the shaping's free feet
    Fault("command_left_in_world_frame", T + "env.py",
          "return [self.ball_observed_b, rotate_yaw_inverse(s.yaw, self.command_w)]",
          "return [self.ball_observed_b, self.command_w]", ("tests/tasks/test_wiring.py",)),
    Fault("planner_v_ref_unrotated", G + "planner.py", "v_yaw = saturate(rotate_yaw_inverse(yaw, v_ref_w), 1.0)",
          "v_yaw = saturate(v_ref_w, 1.0)", ("tests/guidance/test_planner.py",)),
    Fault("shaping_free_foot_radius_dropped", G + "shaping.py",
          "near = near_ball_mask(foot_pos_w, ball_pos_w, ball_radius_m + cfg.near_ball_surface_m)",
          "near = near_ball_mask(foot_pos_w, ball_pos_w, cfg.near_ball_surface_m)", ("tests/tasks/test_wiring.py",)),
    # perception
    Fault("kalman_no_velocity_in_predict", P + "kalman.py",
          "self.F = np.block([[np.eye(2), self.dt_s * np.eye(2)], [np.zeros((2, 2)), np.eye(2)]])",
          "self.F = np.block([[np.eye(2), 0 * np.eye(2)], [np.zeros((2, 2)), np.eye(2)]])",
          ("tests/perception/test_kalman.py",)),
    Fault("kalman_covariance_not_reduced", P + "kalman.py", "self.P = (np.eye(4) - K @ H) @ self.P",
          "self.P = self.P", ("tests/perception/test_kalman.py",)),
    Fault("fisheye_not_equidistant", P + "camera.py", "rho > 1e-12, self.focal_px * theta / np.maximum(rho, 1e-12),",
          "rho > 1e-12, self.focal_px * np.tan(theta) / np.maximum(rho, 1e-12),",
          ("tests/perception/test_geometry.py",)),
    Fault("observer_rotation_ignored", P + "observer.py",
          "v -= np.cross(np.asarray(base_ang_vel_b, dtype=float), p)[:2]", "pass",
          ("tests/perception/test_observer.py",)),
    # evaluation
    Fault("ate_against_the_robot", E + "experiments.py",
          "return np.linalg.norm(command_w - ball_vel_w, axis=-1).mean(axis=0)",
          "return np.linalg.norm(command_w, axis=-1).mean(axis=0)", ("tests/eval/test_experiments.py",)),
    Fault("checkpoint_unsafe_load", L + "checkpoint.py",
          'state = torch.load(path, map_location="cpu", weights_only=True)',
          'state = torch.load(path, map_location="cpu", weights_only=False)', ("tests/learning/test_policy_file.py",)),
    # deployment
    Fault("deploy_command_in_world_frame", "src/dexdribbler/deploy/policy.py",
          "command_yaw = rotate_yaw_inverse(yaw[None], ", "command_yaw = rotate_yaw_inverse(0 * yaw[None], ",
          ("tests/deploy/test_deploy.py",)),
    Fault("deploy_no_rate_limit", "src/dexdribbler/deploy/safety.py",
          "out = np.clip(out, self.last - step, self.last + step)", "pass", ("tests/deploy/test_deploy.py",)),
    Fault("deploy_tilt_unchecked", "src/dexdribbler/deploy/safety.py",
          "elif tilt_rad(quat_wxyz) > cfg.max_tilt_rad:", "elif False:", ("tests/deploy/test_deploy.py",)),
    Fault("sim_process_ignores_commands", "src/dexdribbler/deploy/sim_server.py",
          "command = content[1:]  # type: ignore[index]", "command = command or content[1:]  # type: ignore[index]",
          ("tests/deploy/test_sim_process.py",)),
    Fault("stop_verdict_ignores_falls", E + "experiments.py",
          "success = (distance.max(axis=0) <= 0.5) & ~fallen & (travelled >= 0.5 * commanded_m)",
          "success = (distance.max(axis=0) <= 0.5) & (travelled >= 0.5 * commanded_m)",
          ("tests/deploy/test_sim_process.py",)),
    Fault("distill_imitates_the_wrong_sign", L + "distill.py",
          "imitation = (actor(obs[idx]) - actions[idx]).square().mean()",
          "imitation = (actor(obs[idx]) + actions[idx]).square().mean()", ("tests/learning/test_distill.py",)),
    Fault("mirror_keeps_the_yaw_rate_command", L + "symmetry.py",
          '"velocity_command_yaw": _signs(1.0, -1.0, -1.0),', '"velocity_command_yaw": _signs(1.0, -1.0, 1.0),',
          ("tests/learning/test_symmetry.py",)),
    Fault("mirror_keeps_the_hip_sign", L + "symmetry.py", "HIP_SIGN = (-1.0, 1.0, 1.0) * 4",
          "HIP_SIGN = (1.0, 1.0, 1.0) * 4", ("tests/learning/test_symmetry.py",)),
    Fault("mirror_ignores_the_ball_side", L + "symmetry.py", '"ball_pos_b": POLAR,', '"ball_pos_b": SAME,',
          ("tests/learning/test_symmetry.py",)),
    Fault("current_actor_transfers_the_oldest_step", L + "transfer.py",
          "first, old_first = (steps - 1) * actor.step_obs_dim, (steps - 1) * old_step", "first, old_first = 0, 0",
          ("tests/learning/test_transfer.py",)),
    Fault("detector_unsafe_load", P + "detector.py",
          'state = torch.load(path, map_location="cpu", weights_only=True)',
          'state = torch.load(path, map_location="cpu", weights_only=False)', ("tests/perception/test_detector.py",)),
    # dribbling-stage training options
    Fault("ball_contact_rule_ignored", T + "env.py",
          "ending = body_force if cfg.terminations.ball_contact_ends else s.ground_contact_force",
          "ending = body_force", ("tests/tasks/test_wiring.py",)),
    Fault("frozen_head_not_restored", L + "ppo.py", "for p, k in zip(head, kept, strict=True):",
          "for p, k in zip(head, kept[:0], strict=False):", ("tests/learning/test_ppo_wiring.py",)),
)  # fmt: skip


def run(fault: Fault) -> tuple[bool, float]:
    path = ROOT / fault.path
    text = path.read_text()
    if text.count(fault.original) != 1:
        raise SystemExit(f"fault {fault.name}: the text occurs {text.count(fault.original)} times in {fault.path}")
    start = time.perf_counter()
    try:
        path.write_text(text.replace(fault.original, fault.mutated))
        result = subprocess.run(
            [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", *fault.tests],
            cwd=ROOT, capture_output=True, text=True,
        )  # fmt: skip
    finally:
        path.write_text(text)
    return result.returncode != 0, time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--list", action="store_true")
    parser.add_argument("--only", nargs="*", default=None)
    args = parser.parse_args()
    faults = [f for f in FAULTS if args.only is None or f.name in args.only]
    if args.list:
        for f in faults:
            print(f"{f.name:<28} {f.path}  ->  {' '.join(f.tests)}")
        return
    survived = []
    for f in faults:
        caught, seconds = run(f)
        print(f"{'caught  ' if caught else 'SURVIVED'} {f.name:<28} ({seconds:.0f} s)", flush=True)
        if not caught:
            survived.append(f.name)
    print(f"\nscore: {len(faults) - len(survived)} of {len(faults)} planted faults caught"
          f" ({(len(faults) - len(survived)) / len(faults):.0%}); survived: {survived or 'none'}")  # fmt: skip


if __name__ == "__main__":
    main()
