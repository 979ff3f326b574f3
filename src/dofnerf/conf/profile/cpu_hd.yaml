# @package _global_
# Real resolutions on 2 CPU cores: the built-in scene at 504x378 (the paper's LLFF size at factor 8),
# 24 views. CoC radii in pixels grow with the image width: the built-in cards scene's largest is 6 px at
# 128x96 and 23.6 px here. A joint patch must hold the blur it fits (the lens search reaches radii up
# to a quarter of the patch, dof/init.py MAX_RADIUS_FRACTION_OF_PATCH), so the patch is 96 px (9216 rays
# a joint step). With the paper's 48 px patch the grid's K shrank to an eighth of the truth during the
# joint phase and DoF-NeRF ended 0.32 dB below NeRF; with 96 px it ends +2.91 dB above it, K within 9%
# (docs/benchmarks.md, "profile=cpu_hd"; measured on that scene, the only one generated at this size).
# The backbone's schedule and sizes come from backbone_profile/<backbone>_cpu_hd.yaml (grid:
# grid_cpu_hd; nerf: the cpu sizes).
#
#   dofnerf-train backbone=grid method=dof profile=cpu_hd threads=2
#
# Wall time on 2 cores (machine A of docs/benchmarks.md, grid, 3600 steps): about 21 min for DoF-NeRF
# (1085-1121 s of training, 102-105 s of it the lens search on 96 px patches; 378-386 ms a joint step)
# and about 4 min for NeRF; the first use of a scene at this size generates it into the cache (10-14 min).
defaults:
  - cpu
  - _self_
data:
  width: 504
  height: 378
  num_views: 24
train:
  patch_size: 96
  anchor_stride: 32
eval:
  chunk_rays: 8192
