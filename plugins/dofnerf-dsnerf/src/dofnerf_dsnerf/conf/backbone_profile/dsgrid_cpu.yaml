# @package _global_
# The grid's cpu schedule (backbone_profile/grid_cpu.yaml) and as many depth rays as a quarter of its
# 512 colour rays.
defaults:
  - grid_cpu
  - _self_
backbone:
  max_depth_rays: 128
