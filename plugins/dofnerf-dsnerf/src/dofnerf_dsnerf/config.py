"""The DS-NeRF backbone's config schema (``backbone=dsnerf``): the NeRF backbone's keys
(:class:`dofnerf.backbones.nerf.config.NeRFConfig`) plus the depth loss's. Registered in Hydra's
ConfigStore by this plugin's config package (:mod:`dofnerf_dsnerf.conf`), so that importing it
imports no model code."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

from dofnerf.backbones.nerf.config import NeRFConfig


@dataclass
class DSNeRFConfig(NeRFConfig):
    """DS-NeRF (Deng et al. CVPR 2022): NeRF plus the ray-termination (KL) depth loss on sparse points."""

    depth_lambda: float = 0.1
    """weight of the depth loss (DS-NeRF's released LLFF configs: 0.1)"""
    coarse_lambda: Optional[float] = None
    """the same loss on the coarse weights; null = depth_lambda, 0 = fine only"""
    sigma: float = 0.02
    """Gaussian width at the mean reprojection error, ray-parameter units (NDC t)"""
    max_depth_rays: Optional[int] = None
    """at most this many sparse-depth rays per step; null = all the data layer gives"""


#: The defaults of every field (the constructor's defaults).
DSNERF_DEFAULTS = DSNeRFConfig()
