# @package _global_
# Built-in benchmark stand-in for Table 4: the shallow-DoF protocol (bench/dof.yaml) on the DS-NeRF
# backbone (plugin dofnerf-dsnerf; built-in scenes ship sparse points for its depth loss).
defaults:
  - bench/dof
  - override /backbone: dsnerf
  - _self_

data:
  sparse_points: groundtruth   # the built-in scenes' depth maps, projected to sparse points (DS-NeRF's depth loss)
