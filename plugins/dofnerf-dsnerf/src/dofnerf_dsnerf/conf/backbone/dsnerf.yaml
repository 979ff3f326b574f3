# DS-NeRF (Deng et al. CVPR 2022): the NeRF backbone plus a depth loss on sparse points: the released
# code's weighted MSE (its LLFF setting, the default) or the paper's ray-termination (KL) loss. Needs
# data.sparse_points=colmap|groundtruth. Keys, types and defaults: dofnerf_dsnerf.config.DSNeRFConfig
# (NeRF's keys and the depth loss's; the constructor's defaults).
defaults:
  - /schema/backbone/dsnerf@_here_
  - _self_
_target_: dofnerf_dsnerf.model.DSNeRFBackbone
