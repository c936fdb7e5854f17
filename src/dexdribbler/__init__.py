"""dexdribbler: learning dexterous soccer dribbling with dynamic supervision, on MuJoCo.

The pipeline, one package per stage: ``sim`` (robot models, scene, terrains, domain
randomisation, backends), then the task, learning, evaluation and perception stages.
"""

__version__ = "0.1.0"
