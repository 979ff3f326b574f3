# @package _global_
# The grid at real resolutions on CPU (backbone_profile/grid_cpu_hd.yaml) and 128 depth rays a step.
defaults:
  - grid_cpu_hd
  - _self_
backbone:
  max_depth_rays: 128
