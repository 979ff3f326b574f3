# Fast grid backbone (docs/backbones.md): two multi-scale tri-plane fields (K-Planes style), a density
# field read at every sample and an appearance field read where samples contribute, small MLP heads, an
# occupancy grid that skips empty space, and importance sampling from a forward-only pass of the
# density field itself (sampler: field; sampler: proposal uses a tiny density-only proposal grid trained
# with the interlevel loss instead). NDC space for forward-facing scenes. The framework
# adds scene_info at instantiate time. Only constructor arguments live here; the suggested learning
# rates per parameter group (field / decoder, and proposal with sampler: proposal) come from
# GridBackbone.default_lrs().
_target_: dofnerf.backbones.grid.model.GridBackbone
# tri-plane fields: final resolution per scale, each (base_resolution - 1) * 2**k + 1
resolutions: [17, 65]
base_resolution: 17
# the appearance field's scales; null = the same as `resolutions`
appearance_resolutions: null
# coarse-to-fine: the level goes up by one at each of these steps (the 65 scale reads 17 -> 33 -> 65;
# the 17 scale stays at 17)
upsample_steps: [100, 200]
density_features: 8
appearance_features: 16
# heads
density_hidden: 16
hidden: 64
dir_freqs: 2
density_activation: trunc_exp
# sampling: field (a forward-only pass of the density field) | proposal (a tiny proposal grid trained
# with the interlevel loss; 9% more time per step for the same PSNR on the built-in scene)
sampler: field
num_coarse_samples: 32
num_samples: 24
# fraction of both interval counts while the planes are at the coarser levels (17, 33): 16 / 12 and
# 24 / 18 intervals; a coarse plane has no detail that more samples would resolve (docs/backbones.md)
level_sample_fractions: [0.5, 0.75]
pdf_padding: 0.8       # fraction of the sampling mass spread uniformly (docs/backbones.md)
proposal_resolution: 65
proposal_features: 4
proposal_hidden: 16
# occupancy grid
occupancy: true
occupancy_resolution: 64
occupancy_update_every: 16
# an update after the first refreshes one of this many interleaved cell subsets (each cell every 64 steps)
occupancy_update_parts: 4
occupancy_warmup_steps: 128
occupancy_ema_decay: 0.95
occupancy_alpha_threshold: 0.01
# skipping thresholds
min_proposal_weight: 1.0e-4
min_color_weight: 1.0e-3
# losses
interlevel_weight: 1.0
tv_weight: 1.0e-4
# distortion loss (mip-NeRF 360) on the main weights: pulls each ray's weight into one surface
distortion_weight: 0.01
perturb: true
