"""The config schemas of the depth-supervised backbones: ``backbone=dsnerf`` (the NeRF backbone's keys,
:class:`dofnerf.backbones.nerf.config.NeRFConfig`) and ``backbone=dsgrid`` (the grid's,
:class:`dofnerf.backbones.grid.config.GridConfig`), each plus the depth loss's. Registered in Hydra's
ConfigStore by this plugin's config package (:mod:`dofnerf_dsnerf.conf`), so that importing it
imports no model code."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

from dofnerf.backbones.grid.config import GridConfig
from dofnerf.backbones.nerf.config import NeRFConfig


@dataclass
class DepthLossConfig:
    """The depth loss's keys (DS-NeRF, Deng et al. CVPR 2022: the released code's weighted MSE, or the
    paper's ray-termination KL loss), shared by ``backbone=dsnerf`` and ``backbone=dsgrid``."""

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


@dataclass
class DSNeRFConfig(NeRFConfig, DepthLossConfig):
    """DS-NeRF: NeRF's keys plus the depth loss's (:class:`DepthLossConfig`)."""


@dataclass
class DSGridConfig(GridConfig, DepthLossConfig):
    """The grid backbone's keys plus the depth loss's (:class:`DepthLossConfig`; the grid has no coarse
    network, so ``coarse_lambda`` has no effect)."""


#: The defaults of every field (the constructor's defaults).
DSNERF_DEFAULTS = DSNeRFConfig()
