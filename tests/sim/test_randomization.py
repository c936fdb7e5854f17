"""Domain randomisation: ranges, per-env values in the engine, restitution, intervals."""

from __future__ import annotations

from dataclasses import fields

import numpy as np
import pytest

from dexdribbler.sim.dr_params import DRParams
from dexdribbler.sim.randomization import DomainRandCfg
from dexdribbler.sim.restitution import restitution_to_dampratio
from dexdribbler.sim.world import World, WorldCfg
from tests.sim.helpers import quiet_world, stand, state


def test_samples_stay_in_their_ranges_and_differ_per_env() -> None:
    world = World(WorldCfg(randomization=DomainRandCfg()), 64, seed=0, threads=1)
    cfg = world.randomizer.cfg  # the ball-mass range resolved for this ball
    params = world.randomizer.params
    for f in fields(params):
        values = getattr(params, f.name)
        low, high = getattr(cfg, f.name)
        assert values.min() >= low and values.max() <= high, f.name
        assert values.std() > 0, f.name
    assert params.payload_kg.shape == (64, 1) and params.motor_stiffness_scale.shape == (64, 12)
    priv = params.privileged(cfg, cfg.ball_drag)
    assert priv.shape == (64, 51)
    assert sum(w for _, w in params.layout()) == 51
    drag_col = priv[:, -1]
    np.testing.assert_array_equal(drag_col, params.ball_drag[:, 0])  # physical, not normalised
    assert priv[:, :-1].min() >= 0 and priv[:, :-1].max() <= 1
    with pytest.raises(ValueError, match="ball_mass_kg is None"):  # the unresolved default: one clear line
        params.privileged(DomainRandCfg(), cfg.ball_drag)


def test_extremes_put_every_value_at_one_end_of_its_range() -> None:
    cfg = DomainRandCfg(extremes=True)
    world = World(WorldCfg(randomization=cfg), 64, seed=0, threads=1)
    params = world.randomizer.params
    for f in fields(params):
        values = getattr(params, f.name)
        low, high = world.randomizer.sampling_range(f.name)
        at_low, at_high = np.isclose(values, low), np.isclose(values, high)
        assert (at_low | at_high).all(), f.name
        assert 0.3 < at_low.mean() < 0.7, f.name  # both ends, about equally often


def test_one_draw_gives_the_values_of_one_uniform_draw_per_parameter() -> None:
    world = World(WorldCfg(), 4, seed=0, threads=1)
    dr = world.randomizer
    dr.rng = np.random.default_rng(7)
    reference = np.random.default_rng(7)
    ids = np.array([3, 1])
    dr.sample(ids, ("motor_damping_scale", "payload_kg", "ball_drag"))
    for name in ("motor_damping_scale", "payload_kg", "ball_drag"):  # field order
        array = getattr(dr.params, name)
        low, high = dr.sampling_range(name)
        np.testing.assert_array_equal(array[ids], reference.uniform(low, high, size=(2, array.shape[1])))
    assert dr.rng.random() == reference.random()  # and the stream goes on in step
    world.close()


def test_sampled_values_reach_each_env_model() -> None:
    world = World(WorldCfg(), 3, seed=1, threads=1)
    p, idx, base = world.randomizer.params, world.index, world.model
    for env in range(3):
        mass = world.backend.get_model_field("body_mass", env)
        assert mass[idx.base_body_id] == pytest.approx(base.body_mass[idx.base_body_id] + p.payload_kg[env, 0])
        assert mass[idx.ball_body_id] == pytest.approx(p.ball_mass_kg[env, 0])
        ipos = world.backend.get_model_field("body_ipos", env)[idx.base_body_id]
        np.testing.assert_allclose(ipos, base.body_ipos[idx.base_body_id] + p.com_displacement_m[env])
        gain = world.backend.get_model_field("actuator_gainprm", env)[:, 0]
        bias = world.backend.get_model_field("actuator_biasprm", env)
        np.testing.assert_allclose(gain, 20.0 * p.motor_stiffness_scale[env])
        np.testing.assert_allclose(bias[:, 1], -gain)
        np.testing.assert_allclose(bias[:, 2], -0.5 * p.motor_damping_scale[env])
        friction = world.backend.get_model_field("geom_friction", env)[idx.foot_geom_ids, 0]
        np.testing.assert_allclose(friction, p.foot_friction[env])


def test_restitution_maps_to_damping_ratio() -> None:
    e = np.array([0.0, 0.25, 0.5, 0.9])
    zeta = restitution_to_dampratio(e, max_restitution=0.95)
    assert zeta[0] == 1.0
    # inverse map: e = exp(-zeta pi / sqrt(1 - zeta^2))
    np.testing.assert_allclose(np.exp(-zeta[1:] * np.pi / np.sqrt(1 - zeta[1:] ** 2)), e[1:])
    assert restitution_to_dampratio(np.array([2.0]), 0.95)[0] == pytest.approx(
        restitution_to_dampratio(np.array([0.95]), 0.95)[0]
    )


def test_motor_parameters_resample_on_their_interval() -> None:
    cfg = DomainRandCfg(motor_resample_interval_steps=5, ball_teleport_interval_s=0, ball_perturb_interval_s=0)
    world = World(WorldCfg(randomization=cfg), 2, seed=0, threads=1)
    before = world.backend.get_model_field("actuator_gainprm", 0)[:, 0].copy()
    for _ in range(5):
        world.step(stand(world))
    np.testing.assert_array_equal(world.backend.get_model_field("actuator_gainprm", 0)[:, 0], before)
    world.step(stand(world))
    after = world.backend.get_model_field("actuator_gainprm", 0)[:, 0]
    assert not np.allclose(after, before)
    np.testing.assert_allclose(after, 20.0 * world.randomizer.params.motor_stiffness_scale[0])


def test_commanded_gains_keep_their_motor_scales_and_survive_a_resample() -> None:
    """A controller's gains (a deploy runtime's damping stop: kp 0) reach the actuators times each
    env's motor scales, and a motor resample or a reset keeps them (it used to write the nominal ones)."""
    cfg = DomainRandCfg(motor_resample_interval_steps=5, ball_teleport_interval_s=0, ball_perturb_interval_s=0)
    world = World(WorldCfg(randomization=cfg), 2, seed=0, threads=1)
    kp, kd = np.zeros(12), np.full(12, 1.5)
    world.set_pd_gains(np.array([1]), kp, kd)
    p = world.randomizer.params
    scale_before = p.motor_damping_scale[1].copy()
    for _ in range(6):  # past the resample
        world.step(stand(world))
    assert not np.allclose(p.motor_damping_scale[1], scale_before)  # a resample happened
    np.testing.assert_array_equal(world.backend.get_model_field("actuator_gainprm", 1)[:, 0], 0.0)
    np.testing.assert_allclose(
        world.backend.get_model_field("actuator_biasprm", 1)[:, 2], -1.5 * p.motor_damping_scale[1]
    )
    np.testing.assert_allclose(
        world.backend.get_model_field("actuator_gainprm", 0)[:, 0], 20.0 * p.motor_stiffness_scale[0]
    )
    world.reset(np.array([1]))
    np.testing.assert_array_equal(world.backend.get_model_field("actuator_gainprm", 1)[:, 0], 0.0)


def test_disabled_randomisation_gives_nominal_values() -> None:
    world = quiet_world(2)
    p = world.randomizer.params
    np.testing.assert_array_equal(p.payload_kg, 0.0)
    np.testing.assert_array_equal(p.motor_stiffness_scale, 1.0)
    np.testing.assert_array_equal(p.ball_drag, np.mean(DomainRandCfg().ball_drag))


def test_bad_ranges_are_rejected_with_their_name() -> None:
    with pytest.raises(ValueError, match=r"payload_kg=\(2.0, -1.0\)"):
        DomainRandCfg(payload_kg=(2.0, -1.0))
    with pytest.raises(ValueError, match="max_restitution"):
        DomainRandCfg(max_restitution=1.5)


def test_privileged_order_is_the_released_one() -> None:
    assert DRParams.PRIVILEGED[:3] == ("motor_stiffness_scale", "motor_damping_scale", "joint_calibration_rad")
    assert DRParams.PRIVILEGED[-1] == "ball_drag"


def test_ball_teleports_kicks_and_robot_pushes_fire_on_their_intervals() -> None:
    still = {"ball_perturb_interval_s": 0.0, "ball_teleport_interval_s": 0.0, "push_interval_s": 1e9}
    nominal = {k: (v, v) for k, v in (("ball_drag", 0.0),)}
    base = World(WorldCfg(randomization=DomainRandCfg(**still, **nominal)), 8, seed=0, threads=1)
    teleport = World(WorldCfg(randomization=DomainRandCfg(**{**still, "ball_teleport_interval_s": 0.02}, **nominal)),
                     8, seed=0, threads=1)  # fmt: skip
    push = World(WorldCfg(randomization=DomainRandCfg(**{**still, "push_interval_s": 0.02}, **nominal)),
                 8, seed=0, threads=1)  # fmt: skip
    for w in (base, teleport, push):
        w.step(stand(w))  # step 1: nothing periodic yet (step count 0 before it)
        w.step(stand(w))
    jump = (state(teleport).ball_pos_w - state(base).ball_pos_w)[:, :2].norm(dim=1)
    assert (jump > 1e-3).all() and (jump < 2 * 1.0 + 0.05).all()  # two teleports of at most 1 m
    kick = (state(push).base_lin_vel_w - state(base).base_lin_vel_w)[:, :2].norm(dim=1)
    assert (kick > 1e-3).all()


def test_scale_narrows_sampling_towards_nominal_but_not_the_normalisation() -> None:
    cfg = DomainRandCfg()
    world = World(WorldCfg(randomization=cfg), 64, seed=0, threads=1)
    dr = world.randomizer
    ids = np.arange(64)
    dr.scale = 0.0
    dr.sample(ids)
    np.testing.assert_array_equal(dr.params.payload_kg, 0.0)
    np.testing.assert_array_equal(dr.params.foot_friction, 1.0)
    np.testing.assert_array_equal(dr.params.camera_frame_rate, 0.7)  # nominal 1.0 clipped into [0.3, 0.7]
    np.testing.assert_allclose(dr.params.ball_drag, 0.2)  # the middle of [-0.1, 0.5]
    assert dr.event_magnitude(cfg.robot_push_velocity_mps) == (0.0, 0.0)
    dr.scale = 0.5
    dr.sample(ids)
    assert dr.sampling_range("payload_kg") == (-0.5, 1.0)  # centre 0 + 0.5 (range - 0)
    assert dr.sampling_range("foot_friction") == pytest.approx((0.55, 1.5))
    p = dr.params
    assert p.payload_kg.min() >= -0.5 and p.payload_kg.max() <= 1.0 and p.payload_kg.std() > 0
    assert dr.event_magnitude(cfg.ball_teleport_m) == (0.0, 0.5)
    priv = p.privileged(dr.cfg, cfg.ball_drag)  # still normalised by the full ranges
    layout = dict(p.layout())
    payload = priv[:, sum(w for n, w in p.layout()[: list(layout).index("payload_kg")])]
    np.testing.assert_allclose(payload, (p.payload_kg[:, 0] + 1.0) / 3.0)
    with pytest.raises(ValueError, match=r"scale must be in \[0, 1\], got 1.5"):
        dr.scale = 1.5


def test_privileged_float32_array_follows_samples_and_marked_edits() -> None:
    cfg = DomainRandCfg()
    world = World(WorldCfg(randomization=cfg), 6, seed=0, threads=1)
    dr = world.randomizer
    full = lambda: dr.params.privileged(dr.cfg, dr.drag_range).astype(np.float32)  # noqa: E731
    np.testing.assert_array_equal(dr.privileged_f32, full())
    dr.sample(np.array([4, 1]))
    dr.sample(np.array([2]), ("ball_drag",))
    np.testing.assert_array_equal(dr.privileged_f32, full())
    version = dr.version
    dr.params.ball_drag[3] = 0.123  # an edit from outside, then marked
    dr.mark_changed(np.array([3]))
    assert dr.privileged_f32[3, -1] == np.float32(0.123) and dr.version == version + 1
    assert dr.row_version[3] == dr.version and dr.row_version[0] < dr.version
    with pytest.raises(ValueError, match=r"unknown DR parameters \['ball_dragg'\]"):
        dr.sample(np.array([0]), ("ball_dragg",))
    world.close()
