# Fast grid backbone (docs/backbones.md): multi-scale tri-plane field (K-Planes style) with a small MLP
# decoder, an occupancy grid that skips empty space, and a tiny density-only proposal grid trained with
# the interlevel loss instead of a second full field. NDC space for forward-facing scenes. The framework
# adds scene_info at instantiate time. Only constructor arguments live here; the suggested learning
# rates per parameter group (field / decoder / proposal) come from GridBackbone.default_lrs().
_target_: dofnerf.backbones.grid.model.GridBackbone
# tri-plane field: final resolution per scale, each (base_resolution - 1) * 2**k + 1
resolutions: [65, 129]
base_resolution: 17
# coarse-to-fine: the level goes up by one at each of these steps (17 -> 33 -> 65 -> 129)
upsample_steps: [200, 400, 800]
num_features: 16
# decoder
hidden: 64
geo_features: 15
dir_freqs: 2
density_activation: trunc_exp
# sampling
num_proposal_samples: 48
num_samples: 24
proposal_resolution: 65
proposal_features: 8
proposal_hidden: 16
# occupancy grid
occupancy: true
occupancy_resolution: 64
occupancy_update_every: 16
occupancy_warmup_steps: 256
occupancy_ema_decay: 0.95
occupancy_alpha_threshold: 0.01
# skipping thresholds
min_proposal_weight: 1.0e-4
min_color_weight: 1.0e-4
# losses
interlevel_weight: 1.0
tv_weight: 1.0e-4
perturb: true
