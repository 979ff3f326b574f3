# @package _global_
# The built-in benchmark tables (conf/sweep/bench, `make tables`): profile cpu at half length. The
# tables run the grid backbone (experiment/bench/dof.yaml): the five tables (20 distinct cells) took
# 23-27 min on 2 CPU cores from an empty scene cache (docs/benchmarks.md, "make tables"). The MLP
# backbones keep their cpu sizes (backbone_profile/nerf_bench.yaml includes nerf_cpu.yaml); the grid
# keeps its default sizes with this schedule (backbone_profile/grid_bench.yaml).
defaults:
  - cpu
  - _self_

train:
  steps: 1500
  pretrain_steps: 750
  lr_decay_steps: 1500
  # 576 rays in every step of both phases: a joint step is one 24 x 24 patch, so NeRF and DoF-NeRF
  # train on equal rays per step and the report's cost table compares like with like
  batch_rays: 576
  patch_size: 24
  anchor_stride: 8
  sparse_batch_rays: 128  # DS-NeRF's sparse-depth rays per step
eval:
  curve_every: 250
