# @package _global_
# Built-in benchmark stand-in for Table 4: the shallow-DoF protocol (bench/dof.yaml) with DS-NeRF's
# depth loss (plugin dofnerf-dsnerf; built-in scenes ship sparse points for it), on the grid backbone
# like the other built-in tables (backbone=dsgrid; backbone=dsnerf runs it on the MLP NeRF, the paper's).
defaults:
  - bench/dof
  - override /backbone: dsgrid
  - _self_

data:
  sparse_points: groundtruth   # the built-in scenes' depth maps, projected to sparse points (DS-NeRF's depth loss)
