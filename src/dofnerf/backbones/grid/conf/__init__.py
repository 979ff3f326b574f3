"""Hydra config package of the built-in grid backbone: backbone/grid.yaml and its schema
``schema/backbone/grid`` (:class:`dofnerf.backbones.grid.config.GridConfig`), registered on import
(Hydra imports this package when it looks for the backbone's files)."""

from dofnerf.backbones.grid.config import GridConfig
from dofnerf.config.store import register_backbone_schema

register_backbone_schema("grid", GridConfig)
