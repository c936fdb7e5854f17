"""``dexdribbler describe``: what the simulated world is made of, as tables."""

from __future__ import annotations

from dataclasses import dataclass, fields

from dexdribbler.sim.randomization import DomainRandCfg
from dexdribbler.sim.robots import get_robot
from dexdribbler.sim.terrains import TerrainCfg, available_terrains, make_terrain
from dexdribbler.sim.world import WorldCfg, compile_scene


@dataclass
class DescribeCfg:
    """Options of ``dexdribbler describe``.

    Attributes:
        robot: robot registry name.
        xml: print the compiled scene's MJCF instead of the tables.
    """

    robot: str = "go1"
    xml: bool = False


def describe_text(cfg: DescribeCfg) -> str:
    """The tables ``describe`` prints."""
    robot = get_robot(cfg.robot)
    _, _, model, _ = compile_scene(WorldCfg(robot=cfg.robot))
    lines = [
        f"robot {robot.name}: {model.nbody - 2} bodies, {robot.num_joints} joints, total mass "
        f"{model.body_mass[1:].sum() - model.body_mass[-1]:.3f} kg (without the ball)",
        "",
    ]
    lines.append(f"{'joint':<16} {'default':>8} {'range [rad]':>18} {'kp':>5} {'kd':>5} {'torque [N m]':>12}")
    for i, name in enumerate(robot.joint_names):
        low, high = robot.joint_range_rad[i]
        lines.append(
            f"{name:<16} {robot.default_joint_pos_rad[i]:>8.3f} {f'[{low:.3f}, {high:.3f}]':>18} "
            f"{robot.kp_nm_per_rad[i]:>5g} {robot.kd_nms_per_rad[i]:>5g} {robot.torque_limit_nm[i]:>12g}"
        )
    lines += [
        "",
        f"feet: {', '.join(robot.foot_sites)}",
        f"termination contacts: {', '.join(robot.termination_bodies)}",
    ]
    lines += [f"camera {c.name}: pos {c.pos_m} m in {robot.base_body}, {c.description}" for c in robot.cameras]
    lines += ["", "terrains:"]
    lines += [f"  {name:<8} {make_terrain(TerrainCfg(name=name)).description}" for name in available_terrains()]
    lines += ["", "domain randomisation (uniform ranges; see docs/simulation.md):"]
    dr = DomainRandCfg()
    lines += [f"  {f.name:<32} {getattr(dr, f.name)}" for f in fields(dr)]
    return "\n".join(lines)


def main(cfg: DescribeCfg) -> None:
    if cfg.xml:
        from dexdribbler.sim.scene import build_scene_xml
        from dexdribbler.sim.world import WorldCfg as _W

        w = _W(robot=cfg.robot)
        print(build_scene_xml(get_robot(cfg.robot), make_terrain(w.terrain), w.ball, w.physics))
        return
    print(describe_text(cfg))
