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
  patch_size: 24          # 576 rays per joint step, about the 512 of a pretrain step
  anchor_stride: 8
  sparse_batch_rays: 128  # DS-NeRF's sparse-depth rays per step
eval:
  curve_every: 250
