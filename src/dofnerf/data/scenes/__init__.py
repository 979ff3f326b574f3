"""Built-in benchmark scenes: procedural forward-facing scenes rendered with an exact thin lens.

See :mod:`dofnerf.data.scenes.catalog` for the scenes and docs/scenes.md for figures.
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = ["builtin_scene_path", "generate_scene"]


def __getattr__(name: str) -> Any:
    """The generator's functions, imported on first use: the catalog (scene names, used when a config
    is checked) must not pull in torch and the renderer."""
    if name in __all__:
        return getattr(importlib.import_module("dofnerf.data.scenes.generate"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
