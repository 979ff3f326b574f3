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
    """DS-NeRF (Deng et al. CVPR 2022): NeRF plus a depth loss on sparse points (the released code's
    weighted MSE, or the paper's ray-termination KL loss)."""

    depth_loss: str = "mse"
    """mse (the released LLFF configs' depth_loss, weighted by the point weight) | kl (the paper's Eq. 8-9;
    the released code's sigma_loss)"""
    depth_lambda: float = 0.1
    """weight of the depth loss (DS-NeRF's released LLFF configs: depth_lambda 0.1, the MSE loss's weight)"""
    coarse_lambda: Optional[float] = None
    """the same loss on the coarse weights; null = depth_lambda, 0 = fine only"""
    sigma: float = 0.02
    """(kl only) Gaussian width at the mean reprojection error, ray-parameter units (NDC t)"""
    max_depth_rays: Optional[int] = None
    """at most this many sparse-depth rays per step; null = all the data layer gives"""


#: The defaults of every field (the constructor's defaults).
DSNERF_DEFAULTS = DSNeRFConfig()
