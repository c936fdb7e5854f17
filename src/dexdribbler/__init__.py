"""dexdribbler: learning dexterous soccer dribbling with dynamic supervision, on MuJoCo.

The pipeline, one package per stage: ``sim`` (robot models, scene, terrains, domain
randomisation, backends), ``tasks`` (the dribbling MDP), ``guidance`` (the dynamic
supervision), then learning, evaluation and perception.
"""

import os as _os

# Offscreen rendering on a machine without a display needs EGL; it must be chosen before
# MuJoCo is first imported. An explicit MUJOCO_GL always wins.
if not (_os.environ.get("DISPLAY") or _os.environ.get("WAYLAND_DISPLAY")):
    _os.environ.setdefault("MUJOCO_GL", "egl")

__version__ = "0.1.0"
