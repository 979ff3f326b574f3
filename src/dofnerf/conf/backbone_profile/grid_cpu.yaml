# @package _global_
# The grid backbone on 2 CPU cores (profile=cpu): its own, shorter schedule, since a grid converges in
# far fewer steps than the MLP NeRF (docs/benchmarks.md, "Grid backbone"). 1024-ray steps; the joint
# phase's 32 px patch is the same 1024 rays.
train:
  steps: 1200
  pretrain_steps: 600
  batch_rays: 1024
  lr_decay_steps: 1200
eval:
  curve_every: 100
checkpoint:
  every_steps: 300
