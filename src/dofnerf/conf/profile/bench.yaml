# @package _global_
# The built-in benchmark tables (conf/sweep/bench, `make tables`): profile cpu at half length, so that
# the five tables (20 distinct cells) finish in under 45 minutes on 2 CPU cores (about 39 min measured,
# docs/benchmarks.md; DoF-NeRF's gain needs the cpu length). Backbone sizes
# are those of cpu (backbone_profile/<backbone>_bench.yaml includes <backbone>_cpu.yaml).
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
