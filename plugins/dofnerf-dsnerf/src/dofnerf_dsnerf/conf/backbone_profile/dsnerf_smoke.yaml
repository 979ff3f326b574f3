# @package backbone
# Seconds, for tests: the NeRF smoke sizes and a few depth rays.
defaults:
  - nerf_smoke
  - _self_
max_depth_rays: 32
