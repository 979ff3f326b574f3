# The paper's NeRF backbone (Mildenhall et al. 2020 as used by DoF-NeRF): 8 x 256 MLP with a skip at
# layer 4, 10 / 4 positional-encoding frequencies, 64 coarse + 64 fine samples. Keys, types and
# defaults: dofnerf.backbones.nerf.config.NeRFConfig (the constructor's defaults). The framework adds
# scene_info at instantiate time.
defaults:
  - /schema/backbone/nerf@_here_
  - _self_
_target_: dofnerf.backbones.nerf.model.NeRFBackbone
