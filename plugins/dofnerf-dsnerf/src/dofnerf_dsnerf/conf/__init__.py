"""Hydra config package of the dsnerf plugin: backbone/dsnerf.yaml, backbone_profile/dsnerf_<profile>.yaml
and the schema ``schema/backbone/dsnerf`` (:class:`dofnerf_dsnerf.config.DSNeRFConfig`), registered on
import (Hydra imports this package when it looks for the backbone's files; the model is imported only
through ``_target_`` when backbone=dsnerf is selected)."""

from dofnerf.config.store import register_backbone_schema
from dofnerf_dsnerf.config import DSNeRFConfig

register_backbone_schema("dsnerf", DSNeRFConfig)
