# @package _global_
# The grid backbone under profile=cpu_hd (504x378 on 2 CPU cores): grid_cpu's rates and averages, three
# times its length (more pixels to fit). At 2400 steps the built-in scene's PSNR still rose by 0.1 dB per
# 200 steps at the end; at 3600 the curves of the tuning seed proc-0 and of cards gain 0.13 and 0.21 dB
# over their last 400 steps, under the jitter of one curve point to the next (docs/benchmarks.md,
# "profile=cpu_hd").
defaults:
  - grid_cpu
  - _self_

train:
  steps: 3600
  pretrain_steps: 1200
  lr_decay_steps: 3600
eval:
  curve_every: 100
checkpoint:
  every_steps: 600
