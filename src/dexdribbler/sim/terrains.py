"""Terrains, selectable by name (paper Sec. "Ball Controllability on Different Terrain").

Every terrain is one function registered with :func:`register_terrain`; it returns a
:class:`Terrain` that says how to add its geoms to a scene, the gravity it needs, the ball
drag range it stands for, its height at any point and, for a periodic surface, its period.

Definitions used here:

- ``flat``: plane, ball drag from the whole DR range (training).
- ``low`` / ``mid`` / ``high``: plane, C_D in [-0.1, 0.1), [0.1, 0.3), [0.3, 0.5] (paper).
- ``ramp``: a 3 deg incline felt by robot and ball alike, made by tilting gravity by the
  ramp angle about the world y axis (uphill is +x). This is exactly an infinite inclined
  plane seen in the plane's frame; "horizontal" in every quantity means along the slope.
  C_D from the DR range.
- ``gravel``: a heightfield of random smooth bumps (default peak 25 mm on a 0.15 m lattice,
  periodic with period 4.2 m), C_D from the DR range. The world wraps robot and ball by
  one period when the robot leaves the central period, so the field never runs out; the
  positions the world reports are unwrapped.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

Vec3 = tuple[float, float, float]
GRAVITY_MPS2 = 9.81
FLOOR_CONTYPE = "2"
FLOOR_CONAFFINITY = "5"


@dataclass(frozen=True)
class TerrainCfg:
    """Parameters of the built-in terrains.

    Attributes:
        name: one of the registered terrains (``available_terrains()``).
        ramp_deg: incline of ``ramp`` (deg).
        gravel_bump_height_m: peak bump height of ``gravel``.
        gravel_lattice_m: spacing of the random bump lattice of ``gravel``.
        gravel_period_m: repeat period of ``gravel`` (a multiple of the lattice).
        gravel_cell_m: heightfield cell size of ``gravel``.
        gravel_margin_m: field extent beyond the central period (covers the ball up to
            the 3 m termination distance).
        seed: seed of the random gravel heights.
        floor_friction: sliding friction of the floor (feet override it: they carry
            their own randomised friction with contact priority).
    """

    name: str = "flat"
    ramp_deg: float = 3.0
    gravel_bump_height_m: float = 0.025
    gravel_lattice_m: float = 0.15
    gravel_period_m: float = 4.2
    gravel_cell_m: float = 0.05
    gravel_margin_m: float = 3.5
    seed: int = 0
    floor_friction: float = 1.0


@dataclass(frozen=True)
class Terrain:
    """A built terrain.

    Attributes:
        name: registry name.
        description: one line for ``describe`` and the docs.
        drag_range: C_D range this terrain stands for, or None for the DR range.
        gravity_mps2: world gravity vector.
        period_m: horizontal period of the surface (None: no wrapping needed).
        add_to: adds assets and geoms to a scene (``asset``, ``worldbody``).
        height_at: surface height (m) at world x, y arrays.
        flat: the ground is the plane z = 0 everywhere (``height_at`` is 0; no wrapping).
    """

    name: str
    description: str
    drag_range: tuple[float, float] | None
    gravity_mps2: Vec3
    period_m: float | None
    add_to: Callable[[ET.Element, ET.Element], None]
    height_at: Callable[[np.ndarray, np.ndarray], np.ndarray]
    flat: bool = False


TERRAINS: dict[str, Callable[[TerrainCfg], Terrain]] = {}


def register_terrain(name: str) -> Callable[[Callable[[TerrainCfg], Terrain]], Callable[[TerrainCfg], Terrain]]:
    """Decorator: register a terrain factory under ``name``."""

    def wrap(factory: Callable[[TerrainCfg], Terrain]) -> Callable[[TerrainCfg], Terrain]:
        TERRAINS[name] = factory
        return factory

    return wrap


def available_terrains() -> list[str]:
    return sorted(TERRAINS)


def make_terrain(cfg: TerrainCfg) -> Terrain:
    """Build the terrain named in ``cfg``; unknown names raise a ValueError."""
    if cfg.name not in TERRAINS:
        raise ValueError(f"unknown terrain {cfg.name!r}; available: {available_terrains()}")
    return TERRAINS[cfg.name](cfg)


def _plane(cfg: TerrainCfg, z: float = 0.0) -> Callable[[ET.Element, ET.Element], None]:
    def add(asset: ET.Element, worldbody: ET.Element) -> None:
        ET.SubElement(
            asset, "texture", name="grid", type="2d", builtin="checker", width="64", height="64",
            rgb1="0.25 0.42 0.25", rgb2="0.2 0.36 0.2",
        )  # fmt: skip
        ET.SubElement(asset, "material", name="grid", texture="grid", texrepeat="2 2", texuniform="true")
        ET.SubElement(
            worldbody, "geom", name="floor", type="plane", size="0 0 0.05", pos=f"0 0 {z:g}", material="grid",
            friction=f"{cfg.floor_friction:g} 0.005 0.0001", contype=FLOOR_CONTYPE, conaffinity=FLOOR_CONAFFINITY,
        )  # fmt: skip

    return add


def _flat_height(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return np.zeros(np.broadcast(x, y).shape)


def _flat(name: str, drag: tuple[float, float] | None, text: str) -> Callable[[TerrainCfg], Terrain]:
    def factory(cfg: TerrainCfg) -> Terrain:
        return Terrain(name, text, drag, (0.0, 0.0, -GRAVITY_MPS2), None, _plane(cfg), _flat_height, flat=True)

    return factory


register_terrain("flat")(_flat("flat", None, "flat floor, ball drag over the whole DR range"))
register_terrain("low")(_flat("low", (-0.1, 0.1), "flat floor, low drag C_D in [-0.1, 0.1)"))
register_terrain("mid")(_flat("mid", (0.1, 0.3), "flat floor, mid drag C_D in [0.1, 0.3)"))
register_terrain("high")(_flat("high", (0.3, 0.5), "flat floor, high drag C_D in [0.3, 0.5]"))


@register_terrain("ramp")
def ramp(cfg: TerrainCfg) -> Terrain:
    """Incline of ``cfg.ramp_deg`` uphill along +x: gravity tilted about the y axis."""
    a = math.radians(cfg.ramp_deg)
    gravity = (-GRAVITY_MPS2 * math.sin(a), 0.0, -GRAVITY_MPS2 * math.cos(a))
    text = f"{cfg.ramp_deg:g} deg ramp, uphill +x (tilted gravity), C_D over the DR range"
    return Terrain("ramp", text, None, gravity, None, _plane(cfg), _flat_height, flat=True)


def gravel_lattice(cfg: TerrainCfg) -> np.ndarray:
    """Random bump heights on the periodic lattice, U[0, peak], shape (n, n)."""
    n = round(cfg.gravel_period_m / cfg.gravel_lattice_m)
    if n < 2 or not math.isclose(n * cfg.gravel_lattice_m, cfg.gravel_period_m, rel_tol=1e-9):
        raise ValueError(
            f"gravel_period_m={cfg.gravel_period_m} must be a multiple (>= 2) of "
            f"gravel_lattice_m={cfg.gravel_lattice_m}"
        )
    rng = np.random.default_rng(cfg.seed)
    return rng.uniform(0.0, cfg.gravel_bump_height_m, size=(n, n))


def gravel_height(cfg: TerrainCfg, lattice: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Gravel surface height: periodic smooth (cosine) interpolation of the lattice."""
    n = lattice.shape[0]
    u = np.mod(np.asarray(x, dtype=float), cfg.gravel_period_m) / cfg.gravel_lattice_m
    v = np.mod(np.asarray(y, dtype=float), cfg.gravel_period_m) / cfg.gravel_lattice_m
    i0 = np.floor(u).astype(int) % n
    j0 = np.floor(v).astype(int) % n
    fu = 0.5 - 0.5 * np.cos(np.pi * (u - np.floor(u)))
    fv = 0.5 - 0.5 * np.cos(np.pi * (v - np.floor(v)))
    i1, j1 = (i0 + 1) % n, (j0 + 1) % n
    h00, h10 = lattice[j0, i0], lattice[j0, i1]
    h01, h11 = lattice[j1, i0], lattice[j1, i1]
    return (h00 * (1 - fu) + h10 * fu) * (1 - fv) + (h01 * (1 - fu) + h11 * fu) * fv


def gravel_grid(cfg: TerrainCfg, lattice: np.ndarray) -> tuple[np.ndarray, float]:
    """Heightfield samples (rows along y, columns along x) and the field's half-extent."""
    half = cfg.gravel_period_m / 2 + cfg.gravel_margin_m
    n = round(2 * half / cfg.gravel_cell_m) + 1
    coords = np.linspace(-half, half, n)
    xx, yy = np.meshgrid(coords, coords)
    return gravel_height(cfg, lattice, xx, yy), half


@register_terrain("gravel")
def gravel(cfg: TerrainCfg) -> Terrain:
    """Periodic heightfield of random bumps (see the module docstring)."""
    lattice = gravel_lattice(cfg)
    heights, half = gravel_grid(cfg, lattice)
    low, high = float(heights.min()), float(heights.max())

    def add(asset: ET.Element, worldbody: ET.Element) -> None:
        n = heights.shape[0]
        # MuJoCo rescales elevation data to [0, 1] and multiplies by size[2]; store data
        # that already span [0, 1] and lift the geom by the minimum, so that the surface
        # is exactly low + data * (high - low) = the heights built above (tested by ray).
        # MuJoCo's first elevation row is the +y edge (image order): flip the rows.
        data = (heights[::-1] - low) / (high - low)
        ET.SubElement(
            asset, "hfield", name="gravel", nrow=str(n), ncol=str(n),
            size=f"{half:.9g} {half:.9g} {high - low:.9g} 0.05",
            elevation=" ".join(f"{v:.9g}" for v in data.ravel()),
        )  # fmt: skip
        ET.SubElement(
            worldbody, "geom", name="floor", type="hfield", hfield="gravel", pos=f"0 0 {low:.9g}",
            rgba="0.55 0.5 0.45 1", friction=f"{cfg.floor_friction:g} 0.005 0.0001",
            contype=FLOOR_CONTYPE, conaffinity=FLOOR_CONAFFINITY,
        )  # fmt: skip
        _plane(cfg, z=-0.05)(asset, worldbody)
        worldbody[-1].set("name", "floor_below")

    text = (
        f"gravel: random bumps up to {cfg.gravel_bump_height_m * 1000:g} mm on a "
        f"{cfg.gravel_lattice_m:g} m lattice, period {cfg.gravel_period_m:g} m; C_D over the DR range"
    )
    return Terrain(
        "gravel",
        text,
        None,
        (0.0, 0.0, -GRAVITY_MPS2),
        cfg.gravel_period_m,
        add,
        lambda x, y: gravel_height(cfg, lattice, x, y),
    )
