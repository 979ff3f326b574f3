"""Hydra config package of the built-in NeRF backbone: backbone/nerf.yaml and its schema
``schema/backbone/nerf`` (:class:`dofnerf.backbones.nerf.config.NeRFConfig`), registered on import
(Hydra imports this package when it looks for the backbone's files)."""

from dofnerf.backbones.nerf.config import NeRFConfig
from dofnerf.config.store import register_backbone_schema

register_backbone_schema("nerf", NeRFConfig)
