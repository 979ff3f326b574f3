"""Built-in benchmark scenes: procedural forward-facing scenes rendered with an exact thin lens.

See :mod:`dofnerf.data.scenes.catalog` for the scenes and docs/scenes.md for figures.
"""

from dofnerf.data.scenes.generate import builtin_scene_path, generate_scene

__all__ = ["builtin_scene_path", "generate_scene"]
