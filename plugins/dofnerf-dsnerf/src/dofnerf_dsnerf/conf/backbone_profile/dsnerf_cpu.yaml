# @package backbone
# DS-NeRF sized for 2 CPU cores: the NeRF cpu sizes, and as many depth rays as the cpu profile's 1024 colour rays / 4.
defaults:
  - nerf_cpu
  - _self_
max_depth_rays: 256
