"""Hydra config package of the dsnerf plugin: backbone/{dsnerf,dsgrid}.yaml,
backbone_profile/{dsnerf,dsgrid}_<profile>.yaml and the schemas ``schema/backbone/dsnerf`` and
``schema/backbone/dsgrid`` (:mod:`dofnerf_dsnerf.config`), registered on import (Hydra imports this
package when it looks for the backbone's files; the model is imported only through ``_target_`` when
backbone=dsnerf or dsgrid is selected)."""

from dofnerf.config.store import register_backbone_schema
from dofnerf_dsnerf.config import DSGridConfig, DSNeRFConfig

register_backbone_schema("dsnerf", DSNeRFConfig)
register_backbone_schema("dsgrid", DSGridConfig)
