# @package _global_
# Real resolutions on 2 CPU cores: the built-in scene at 504x378 (the paper's LLFF size at factor 8),
# 24 views, the paper's 48 px joint patches (CoC radii in pixels grow with the image width, about 4x
# those at 128x96, so the patch keeps the paper's ratio of patch to blur). The backbone's schedule and
# sizes come from backbone_profile/<backbone>_cpu_hd.yaml (grid: grid_cpu_hd; nerf: the cpu sizes).
#
#   dofnerf-train backbone=grid method=dof profile=cpu_hd threads=2
#
# Wall time: UNMEASURED (no full run at this size has been made on 2 cores). What is known
# (docs/benchmarks.md, "Scaling"): a grid step's cost does not depend on the image size (the rays per
# step are fixed), so the training time is about that of profile=cpu times steps / 1200 and the joint
# patch's 2304 / 1024 rays; evaluation and the lens search grow with the pixels. The first use
# generates the 504x378 scene into the cache (Monte-Carlo renders at the scene's default sample counts,
# about 16x the time of the 128x96 scene: an estimate, not measured at this size).
defaults:
  - cpu
  - _self_

data:
  width: 504
  height: 378
  num_views: 24
train:
  patch_size: 48
  anchor_stride: 16
eval:
  chunk_rays: 8192
