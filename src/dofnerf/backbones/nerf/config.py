"""The NeRF backbone's config schema (``backbone=nerf``): the constructor arguments of
:class:`~dofnerf.backbones.nerf.model.NeRFBackbone`, with their defaults (the constructor's defaults
are these) and what each does. ``conf/backbone/nerf.yaml`` extends it; the framework adds
``scene_info`` when it builds the backbone.
"""

from __future__ import annotations

from dataclasses import dataclass

from omegaconf import MISSING


@dataclass
class NeRFConfig:
    """The paper's NeRF backbone (Mildenhall et al. 2020 as used by DoF-NeRF)."""

    _target_: str = MISSING
    """the backbone class (set by conf/backbone/nerf.yaml)"""
    depth: int = 8
    """layers of the MLP"""
    width: int = 256
    """units per layer"""
    skip: int = 4
    """the encoded position is concatenated to the output of this layer (0-based)"""
    xyz_freqs: int = 10
    """positional-encoding frequencies of the position"""
    dir_freqs: int = 4
    """positional-encoding frequencies of the viewing direction"""
    n_coarse: int = 64
    """stratified samples per ray (coarse network)"""
    n_fine: int = 64
    """importance samples per ray drawn from the coarse weights (fine network); 0 = no fine network"""
    density_activation: str = "relu"
    """relu | softplus | trunc_exp"""
    raw_noise_std: float = 1.0
    """Gaussian noise on the raw density while training (NeRF and DoF-NeRF LLFF configs: 1); 0 = off"""
    use_viewdirs: bool = True
    """colour depends on the viewing direction"""
    lindisp: bool = False
    """sample linearly in disparity instead of depth"""
    perturb: bool = True
    """stratified (jittered) sampling while training"""
    chunk: int = 32768
    """samples evaluated per MLP call"""


#: The defaults of every field (the constructor's defaults).
NERF_DEFAULTS = NeRFConfig()
