# Depth supervision on the grid backbone: the grid (backbone/grid.yaml) plus DS-NeRF's depth loss on
# sparse points (the released code's weighted MSE by default, or the paper's KL loss). Needs
# data.sparse_points=colmap|groundtruth. The built-in Table 4 (sweep/bench/tab4.yaml) runs it at the
# grid's cost. Keys, types and defaults: dofnerf_dsnerf.config.DSGridConfig (the grid's keys and the
# depth loss's; the grid has no coarse network, so coarse_lambda has no effect).
defaults:
  - /schema/backbone/dsgrid@_here_
  - _self_
_target_: dofnerf_dsnerf.model.DSGridBackbone
