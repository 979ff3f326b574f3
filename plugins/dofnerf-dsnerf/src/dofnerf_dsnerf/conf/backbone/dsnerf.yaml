# DS-NeRF (Deng et al. CVPR 2022): the NeRF backbone plus the ray-termination (KL) depth loss on sparse
# points. Needs data.sparse_points=colmap|groundtruth. Keys, types and defaults:
# dofnerf_dsnerf.config.DSNeRFConfig (NeRF's keys and the depth loss's; the constructor's defaults).
defaults:
  - /schema/backbone/dsnerf@_here_
  - _self_
_target_: dofnerf_dsnerf.model.DSNeRFBackbone
