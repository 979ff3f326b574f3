# @package _global_
# The grid backbone on 2 CPU cores (profile=cpu): its own, shorter schedule, since a grid converges in
# far fewer steps than the MLP NeRF (docs/benchmarks.md, "Grid backbone"). 512-ray pretraining steps
# (at the grid's default rates, half the rays and twice the steps reach a given PSNR sooner); the joint
# phase's 32 px patch is 1024 rays.
train:
  steps: 1200
  pretrain_steps: 600
  batch_rays: 512
  lr_decay_steps: 1200
eval:
  curve_every: 100
checkpoint:
  every_steps: 300
