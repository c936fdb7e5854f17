"""Plant named faults in the critical modules one at a time and check that the tests notice.

    python scripts/mutation_check.py             # every fault, about 15 minutes on 2 cores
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
    # robots: what the robot definition decides reaches the task
    Fault("robot_gait_groups_ignored", T + "step.py",
          "feet_idx = foot_indices(env.state.gait_index, cfg.gait, env.robot.gait_groups)",
          "feet_idx = foot_indices(env.state.gait_index, cfg.gait)", ("tests/tasks/test_robots.py",)),
    Fault("robot_speed_scale_ignored", T + "env.py",
          "len(ids), self.cfg.commands, self.generator, self.command_scale, self.robot.speed_scale",
          "len(ids), self.cfg.commands, self.generator, self.command_scale", ("tests/tasks/test_robots.py",)),
    Fault("robot_ball_mass_range_unscaled", S + "randomization.py",
          "factor = nominal_mass_kg / PAPER_BALL_MASS_KG", "factor = 1.0",
          ("tests/tasks/test_robots.py",)),
    Fault("robot_passive_joints_not_reset", S + "world.py", "qpos[:, idx.robot_qpos] = self.standing_robot_qpos",
          "qpos[:, idx.joint_qpos] = self.standing_robot_qpos[np.r_[idx.joint_qpos] - idx.robot_qpos.start]",
          ("tests/sim/test_bipeds.py",)),
    # frames
    Fault("frame_unrotated", S + "state.py", '"base_lin_vel_b": body[:, 0],', '"base_lin_vel_b": base_vel,',
          ("tests/tasks/test_wiring.py",)),
    Fault("ball_frame_unrotated", S + "state.py", '"ball_vel_b": body[:, 3],', '"ball_vel_b": ball_vel,',
          ("tests/tasks/test_wiring.py",)),
    Fault("yaw_sign", T + "locomotion.py", "return torch.stack([c * vx + s * vy, -s * vx + c * vy], dim=-1)",
          "return torch.stack([c * vx - s * vy, s * vx + c * vy], dim=-1)", ("tests/tasks/test_locomotion.py",)),
    # terminations
    Fault("termination_cause_dropped", T + "dribbling.py",
          "lambda c: T.ball_too_fast(c.s.ball_vel_w, _tc(c).max_ball_speed_mps),",
          "lambda c: torch.zeros_like(c.s.ball_vel_w[:, 0], dtype=torch.bool),", ("tests/tasks/test_wiring.py",)),
    Fault("ball_speed_one_sided", T + "terminations.py", "return (ball_vel_w[:, :2].abs() > max_speed_mps).any(dim=-1)",
          "return (ball_vel_w[:, :2] > max_speed_mps).any(dim=-1)", ("tests/tasks/test_wiring.py",)),
    Fault("timeout_counted_as_failure", T + "step.py",
          'causes["time_out"] = T.timeout(env.episode_length_buf, env.max_episode_length) & ~failed',
          'causes["time_out"] = T.timeout(env.episode_length_buf, env.max_episode_length) & failed',
          ("tests/tasks/test_wiring.py",)),
    # observation noise and groups
    Fault("noise_removed", T + "observations.py", 'ObsTerm("joint_vel", num_joints, 0.05, 0.1, "rad/s",',
          'ObsTerm("joint_vel", num_joints, 0.05, 0.0, "rad/s",', ("tests/tasks/test_wiring.py",)),
    Fault("noise_in_critic", T + "observation_groups.py", "critic = torch.cat([clean, concat(self.privileged, ctx)]",
          "critic = torch.cat([noisy, concat(self.privileged, ctx)]", ("tests/tasks/test_wiring.py",)),
    Fault("ball_lag_ignored", T + "task_state.py", "lagged = ball_pos_in_body(self.ball_history_b[:, -1, :3])",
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
    Fault("command_left_in_world_frame", T + "dribbling.py",
          "get=lambda c: rotate_yaw_inverse(c.s.yaw, c.env.command_w)),",
          "get=lambda c: c.env.command_w),", ("tests/tasks/test_wiring.py",)),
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
          "command, arrived = content[1:], content[0]  # type: ignore[index]",
          "command, arrived = command or content[1:], content[0]  # type: ignore[index]",
          ("tests/deploy/test_sim_process.py",)),
    Fault("deploy_detector_on_torch", "src/dexdribbler/deploy/runtime.py",
          'return BallDetector.load(path, engine="onnxruntime")', "return BallDetector.load(path)",
          ("tests/deploy/test_deploy.py",)),
    Fault("detector_graph_without_flip", P + "detector.py",
          "graph = onnx_graph(net, self.height, self.width, flip_test)",
          "graph = onnx_graph(net, self.height, self.width, False)", ("tests/perception/test_detector.py",)),
    Fault("deploy_period_without_frames", "src/dexdribbler/deploy/log.py",
          'np.percentile(a["compute_ms"] + a["frames_ms"], 99)', 'np.percentile(a["compute_ms"], 99)',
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
    Fault("mirror_keeps_the_hip_sign", S + "robots/go1.py", "MIRROR_SIGNS = (-1.0, 1.0, 1.0) * 4",
          "MIRROR_SIGNS = (1.0, 1.0, 1.0) * 4", ("tests/learning/test_symmetry.py",)),
    Fault("mirror_ignores_the_ball_side", L + "symmetry.py", '"ball_pos_b": POLAR,', '"ball_pos_b": SAME,',
          ("tests/learning/test_symmetry.py",)),
    Fault("current_actor_transfers_the_oldest_step", L + "transfer.py",
          "first, old_first = (steps - 1) * actor.step_obs_dim, (steps - 1) * old_step", "first, old_first = 0, 0",
          ("tests/learning/test_transfer.py",)),
    Fault("detector_unsafe_load", P + "detector.py",
          'state = torch.load(path, map_location="cpu", weights_only=True)',
          'state = torch.load(path, map_location="cpu", weights_only=False)', ("tests/perception/test_detector.py",)),
    # dribbling-stage training options
    Fault("ball_contact_rule_ignored", T + "dribbling.py", "    if c.env.cfg.terminations.ball_contact_ends:",
          "    if True:", ("tests/tasks/test_wiring.py",)),
    Fault("foot_impact_feet_swapped", T + "dribbling.py",
          "R.ball_foot_impact(c.s.foot_pos_w, c.s.foot_speed, c.s.ball_pos_w,",
          "R.ball_foot_impact(c.s.foot_pos_w, c.s.foot_speed.flip(-1), c.s.ball_pos_w,",
          ("tests/tasks/test_wiring.py",)),
    Fault("pusher_term_world_frame", T + "dribbling.py", "rotate_yaw_inverse(c.s.yaw, c.s.base_lin_vel_w[:, :2]),",
          "c.s.base_lin_vel_w[:, :2],", ("tests/tasks/test_wiring.py",)),
    Fault("pusher_term_roll_rate", T + "dribbling.py", "_pusher_command(c)[:, 2], c.s.base_ang_vel_b[:, 2],",
          "_pusher_command(c)[:, 2], c.s.base_ang_vel_b[:, 0],", ("tests/tasks/test_wiring.py",)),
    Fault("pusher_term_ball_sigma", T + "dribbling.py",
          "rotate_yaw_inverse(c.s.yaw, c.s.base_lin_vel_w[:, :2]),\n            _rc(c).body_vel_sigma",
          "rotate_yaw_inverse(c.s.yaw, c.s.base_lin_vel_w[:, :2]),\n            _rc(c).ball_vel_sigma",
          ("tests/tasks/test_wiring.py",)),
    Fault("pusher_ball_centred", G + "behind_ball.py",
          "(behind_m + cone * off_line.abs()) * c_hat - ball_side * foot_offset_m * n_hat",
          "(behind_m + cone * off_line.abs()) * c_hat", ("tests/learning/test_distill.py",)),
    Fault("pusher_rounds_on_the_far_side", G + "behind_ball.py",
          "round_target = ball_pos_w[:, :2] - clear_m * c_hat - ball_side * clear_m * n_hat",
          "round_target = ball_pos_w[:, :2] - clear_m * c_hat + ball_side * clear_m * n_hat",
          ("tests/learning/test_distill.py",)),
    Fault("pusher_speed_uncapped", G + "behind_ball.py", "(target - base_pos_w[:, :2])), speed_mps)",
          "(target - base_pos_w[:, :2])), 1.0)", ("tests/learning/test_distill.py",)),
    Fault("frozen_head_not_restored", L + "ppo.py", "for p, k in zip(head, kept, strict=True):",
          "for p, k in zip(head, kept[:0], strict=False):", ("tests/learning/test_ppo_wiring.py",)),
    # independent audit (2026-12-20): written from the source alone, before running any test
    # sim
    Fault("audit_quat_rotate_forward", "src/dexdribbler/utils/rotations.py",
          "return vec_w - w * t + torch.cross(xyz, t, dim=-1)",
          "return vec_w + w * t + torch.cross(xyz, t, dim=-1)",
          ("tests/sim/test_world.py", "tests/tasks/test_state.py")),
    Fault("audit_ball_spin_sign", S + "ball.py", "qvel[:, v + 3] = -qvel[:, v + 1] / radius_m",
          "qvel[:, v + 3] = qvel[:, v + 1] / radius_m", ("tests/sim/test_world.py", "tests/sim/test_physics.py")),
    Fault("audit_state_first_substep", S + "cpu_backend.py", "np.copyto(self._state, self._out_state[:, -1])",
          "np.copyto(self._state, self._out_state[:, 0])", ("tests/sim/test_world.py", "tests/sim/test_physics.py")),
    Fault("audit_kd_scaled_by_kp_factor", S + "randomization.py",
          "kd = kd_cmd[env_ids] * p.motor_damping_scale[env_ids]",
          "kd = kd_cmd[env_ids] * p.motor_stiffness_scale[env_ids]",
          ("tests/sim/test_randomization.py", "tests/sim/test_physics.py")),
    Fault("deploy_commanded_gains_forgotten", S + "randomization.py", "            commanded[env_ids] = gain\n",
          "", ("tests/sim/test_randomization.py",)),
    Fault("fresh_columns_never_estimated", L + "ppo.py", "        self._estimate_fresh_columns(obs)\n", "",
          ("tests/learning/test_transfer.py",)),
    Fault("fresh_state_not_checkpointed", L + "runner.py", '"fresh_columns": self.alg.fresh_state(),',
          '"fresh_columns": None,', ("tests/learning/test_transfer.py",)),
    Fault("anchor_never_applied", L + "ppo.py", "loss = loss + self.anchor_coef * anchor_kl", "loss = loss",
          ("tests/learning/test_transfer.py",)),
    Fault("audit_contact_damping_halved", S + "restitution.py",
          "return np.stack([-k, -2.0 * zeta / timeconst_s], axis=-1)",
          "return np.stack([-k, -zeta / timeconst_s], axis=-1)",
          ("tests/sim/test_randomization.py", "tests/sim/test_physics.py")),
    # tasks
    Fault("audit_foot_xy_yaw_turned_back", S + "state.py",
          '"foot_xy_yaw": rotate_yaw_inverse(yaw, foot_pos[..., :2] - base_pos[:, None, :2]),',
          '"foot_xy_yaw": rotate_yaw_inverse(-yaw, foot_pos[..., :2] - base_pos[:, None, :2]),',
          ("tests/tasks/test_state.py", "tests/tasks/test_wiring.py")),
    Fault("audit_gait_pace_not_trot", S + "robots/base.py",
          "gait_groups: tuple[int, ...] = (0, 1, 1, 0)",
          "gait_groups: tuple[int, ...] = (0, 1, 0, 1)", ("tests/tasks/test_wiring.py", "tests/tasks/test_terms.py")),
    Fault("audit_history_wrap_off_by_one", T + "history.py",
          "buffers[:, :, : self.length - 1] = buffers[:, :, start : start + self.length - 1]",
          "buffers[:, :, : self.length - 1] = buffers[:, :, start - 1 : start + self.length - 2]",
          ("tests/tasks/test_history.py",)),
    Fault("audit_ball_vel_sigma_not_doubled", T + "rewards.py",
          "return torch.exp(-(command_w - ball_vel_w[:, :2]).square().sum(dim=-1) / (2.0 * sigma))",
          "return torch.exp(-(command_w - ball_vel_w[:, :2]).square().sum(dim=-1) / sigma)",
          ("tests/tasks/test_terms.py",)),
    Fault("audit_kickoff_heading_xy_swapped", T + "commands.py",
          "return torch.atan2(command_w[:, 1], command_w[:, 0]) + noise_rad",
          "return torch.atan2(command_w[:, 0], command_w[:, 1]) + noise_rad", ("tests/tasks/test_env.py",)),
    Fault("audit_guidance_integral_not_reset", T + "task_state.py", "for buffer in (self.gait_index, self.integral_w,",
          "for buffer in (self.gait_index,", ("tests/tasks/test_wiring.py", "tests/tasks/test_env.py")),
    # guidance
    Fault("audit_integral_sign", G + "feedback.py", "return integral_w + (ball_vel_w - robot_vel_w) * dt_s",
          "return integral_w + (robot_vel_w - ball_vel_w) * dt_s", ("tests/guidance/test_feedback.py",)),
    Fault("audit_raibert_yaw_uses_side_sign", G + "raibert.py",
          "lateral = foot_signs[:, 0] * yaw_rate[:, None] * stance_m[0] / 2",
          "lateral = foot_signs[:, 1] * yaw_rate[:, None] * stance_m[0] / 2",
          ("tests/guidance/test_raibert.py",)),
    Fault("audit_shaping_near_mask_inverted", G + "shaping.py", "return (error * (~near)).sum(dim=-1)",
          "return (error * near).sum(dim=-1)", ("tests/guidance/test_shaping.py",)),
    Fault("audit_planner_turn_xy_swapped", G + "planner.py",
          "turn = (yaw_gain * torch.atan2(ball_b[:, 1], ball_b[:, 0])).clamp(-1.0, 1.0)",
          "turn = (yaw_gain * torch.atan2(ball_b[:, 0], ball_b[:, 1])).clamp(-1.0, 1.0)",
          ("tests/guidance/test_planner.py",)),
    # learning
    Fault("audit_target_normaliser_frozen", L + "models.py", "self.target_normalizer.update(obs[self.estimator_group])",
          "pass", ("tests/learning/test_models.py", "tests/learning/test_ppo_wiring.py")),
    Fault("audit_current_input_oldest_step", L + "models.py", "history_normalised[:, -self.step_obs_dim :]",
          "history_normalised[:, : self.step_obs_dim]", ("tests/learning/test_models.py",)),
    Fault("audit_ratio_inverted", L + "ppo.py",
          "ratio = torch.exp(log_prob - torch.squeeze(batch.old_actions_log_prob))",
          "ratio = torch.exp(torch.squeeze(batch.old_actions_log_prob) - log_prob)",
          ("tests/learning/test_ppo_wiring.py",)),
    Fault("audit_lr_raised_on_high_kl", L + "ppo.py",
          "self.learning_rate = max(self.MIN_LEARNING_RATE, self.learning_rate / 1.5)",
          "self.learning_rate = max(self.MIN_LEARNING_RATE, self.learning_rate * 1.5)",
          ("tests/learning/test_ppo_wiring.py",)),
    Fault("audit_distill_beta_inverted", L + "distill.py",
          "return 0.0 if teacher_iterations == 0 else max(0.0, 1.0 - iteration / teacher_iterations)",
          "return 0.0 if teacher_iterations == 0 else min(1.0, iteration / teacher_iterations)",
          ("tests/learning/test_distill.py",)),
    # perception
    Fault("audit_kalman_process_noise_dropped", P + "kalman.py", "self.P = self.F @ self.P @ self.F.T + self.Q",
          "self.P = self.F @ self.P @ self.F.T", ("tests/perception/test_kalman.py",)),
    Fault("audit_unproject_xy_swapped", P + "camera.py",
          "return np.stack([s * np.cos(alpha), s * np.sin(alpha), np.cos(theta)], axis=-1)",
          "return np.stack([s * np.sin(alpha), s * np.cos(alpha), np.cos(theta)], axis=-1)",
          ("tests/perception/test_geometry.py",)),
    Fault("audit_observer_plane_height_sign", P + "observer.py", "plane_z = self.ball_radius_m - base_height_m",
          "plane_z = base_height_m - self.ball_radius_m", ("tests/perception/test_observer.py",)),
    Fault("audit_flip_offset_not_mirrored", P + "detector.py",
          "offset_x = (torch.sigmoid(out[:, 1]) + 1.0 - torch.sigmoid(mirrored[:, 1])) / 2",
          "offset_x = (torch.sigmoid(out[:, 1]) + torch.sigmoid(mirrored[:, 1])) / 2",
          ("tests/perception/test_detector.py",)),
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
    for folder in sorted({f.path.split("/")[2] for f in faults}):  # src/dexdribbler/<folder>/...
        planted = [f for f in faults if f.path.split("/")[2] == folder]
        caught = sum(f.name not in survived for f in planted)
        print(f"  {folder + '/':<12} {caught} of {len(planted)}")


if __name__ == "__main__":
    main()
