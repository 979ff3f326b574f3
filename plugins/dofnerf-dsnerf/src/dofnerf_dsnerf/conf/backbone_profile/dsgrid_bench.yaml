# @package _global_
# The grid's bench schedule (backbone_profile/grid_bench.yaml; profile bench's sparse_batch_rays: 128
# depth rays a step).
defaults:
  - grid_bench
  - _self_
backbone:
  max_depth_rays: 128
