# Fast grid backbone (docs/backbones.md): two multi-scale tri-plane fields (K-Planes style), a density
# field read at every sample and an appearance field read where samples contribute, small MLP heads, an
# occupancy grid that skips empty space, and importance sampling from a forward-only pass of the
# density field itself (sampler: field; sampler: proposal uses a tiny density-only proposal grid trained
# with the interlevel loss instead). NDC space for forward-facing scenes. Keys, types and defaults:
# dofnerf.backbones.grid.config.GridConfig (the constructor's defaults). The framework adds scene_info at
# instantiate time; the learning rates per parameter group (field / decoder, and proposal with
# sampler: proposal) come from GridBackbone.default_lrs().
defaults:
  - /schema/backbone/grid@_here_
  - _self_
_target_: dofnerf.backbones.grid.model.GridBackbone
