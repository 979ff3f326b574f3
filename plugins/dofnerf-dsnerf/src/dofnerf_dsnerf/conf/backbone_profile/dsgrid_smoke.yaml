# @package backbone
# Seconds, for tests: the grid smoke sizes and a few depth rays.
defaults:
  - grid_smoke
  - _self_
max_depth_rays: 32
