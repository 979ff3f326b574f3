# @package _global_
# The grid backbone under profile=cpu_hd (504x378 on 2 CPU cores): grid_cpu's rates and averages, twice
# its length (more pixels to fit; on the built-in scene the PSNR still rises by 0.1 dB per 200 steps at
# the end: docs/benchmarks.md, "profile=cpu_hd").
defaults:
  - grid_cpu
  - _self_

train:
  steps: 2400
  pretrain_steps: 1200
  lr_decay_steps: 2400
eval:
  curve_every: 100
checkpoint:
  every_steps: 600
