"""The grid backbone's config schema (``backbone=grid``): the constructor arguments of
:class:`~dofnerf.backbones.grid.model.GridBackbone`, with their defaults (the constructor's defaults
are these) and what each does. ``conf/backbone/grid.yaml`` extends it; the framework adds
``scene_info`` when it builds the backbone. docs/backbones.md has the design and the figures.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import List, Optional

from omegaconf import MISSING


@dataclass
class GridConfig:
    """Two multi-scale tri-plane fields (density, appearance), small MLP heads, an occupancy grid and a
    density-only sampler pass."""

    _target_: str = MISSING
    """the backbone class (set by conf/backbone/grid.yaml)"""
    resolutions: List[int] = field(default_factory=lambda: [17, 65])
    """tri-plane fields: final resolution per scale, each (base_resolution - 1) * 2**k + 1"""
    base_resolution: int = 17
    """plane resolution at the start of the coarse-to-fine schedule"""
    appearance_resolutions: Optional[List[int]] = None
    """the appearance field's scales; null = the same as resolutions"""
    upsample_steps: List[int] = field(default_factory=lambda: [100, 200])
    """coarse-to-fine: the level goes up by one at each of these steps (the 65 scale reads 17 -> 33 -> 65)"""
    density_features: int = 8
    """channels per scale of the density field (read at every sample)"""
    appearance_features: int = 16
    """channels per scale of the appearance field (read where samples contribute)"""
    density_hidden: int = 16
    """hidden width of the density head (0: one linear layer)"""
    hidden: int = 64
    """hidden width of the colour head"""
    dir_freqs: int = 2
    """positional-encoding frequencies of the viewing direction"""
    density_activation: str = "trunc_exp"
    """relu | softplus | trunc_exp"""
    sampler: str = "field"
    """field (a forward-only pass of the density field) | proposal (a tiny proposal grid trained with
    the interlevel loss; 9% more time per step for the same PSNR on the built-in scene)"""
    num_coarse_samples: int = 32
    """sampler-pass intervals per ray (at the final coarse-to-fine level)"""
    num_samples: int = 24
    """main intervals per ray (at the final coarse-to-fine level)"""
    level_sample_fractions: List[float] = field(default_factory=lambda: [0.5, 0.75])
    """fraction of both interval counts while the planes are at the coarser levels (17, 33): 16 / 12
    and 24 / 18 intervals; empty = the final counts at every level"""
    pdf_padding: float = 0.8
    """fraction of each ray's sampling mass spread uniformly (exploration), in [0, 1)"""
    proposal_resolution: int = 65
    """the proposal grid's plane resolution (sampler: proposal)"""
    proposal_features: int = 4
    """the proposal grid's channels (sampler: proposal)"""
    proposal_hidden: int = 16
    """the proposal grid's head width (sampler: proposal)"""
    occupancy: bool = True
    """skip empty space with an occupancy grid"""
    occupancy_resolution: int = 64
    """occupancy grid cells per axis"""
    occupancy_update_every: int = 16
    """steps between occupancy updates"""
    occupancy_update_parts: int = 4
    """an update after the first refreshes one of this many interleaved cell subsets (each cell every
    update_every * parts steps)"""
    occupancy_warmup_steps: int = 128
    """step of the first occupancy update"""
    occupancy_ema_decay: float = 0.95
    """decay of the occupancy grid's density average"""
    occupancy_alpha_threshold: float = 0.01
    """cells whose averaged opacity is below this are empty"""
    min_proposal_weight: float = 1e-4
    """main samples on which the sampler puts less weight are skipped"""
    min_color_weight: float = 1e-3
    """main samples with a smaller compositing weight get no colour evaluation"""
    interlevel_weight: float = 1.0
    """weight of the proposal (interlevel) loss (sampler: proposal)"""
    tv_weight: float = 1e-4
    """weight of the planes' total variation (all grids)"""
    distortion_weight: float = 0.01
    """weight of the distortion loss (mip-NeRF 360) on the main weights: pulls each ray's weight into one surface"""
    perturb: bool = True
    """stratified / random sampling while training"""


#: The defaults of every field (the constructor's defaults).
GRID_DEFAULTS = GridConfig()
