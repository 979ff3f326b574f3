# @package _global_
# Trains in a few minutes on 2 CPU cores (the built-in default scene, 128x96).
train:
  steps: 3000
  pretrain_steps: 1500
  batch_rays: 512
  patch_size: 32
  anchor_stride: 8
  lr: 5.0e-3
  joint_lr: null
  lr_decay_steps: 3000
eval:
  curve_every: 250
checkpoint:
  every_steps: 500
lens:
  lr: 5.0e-2            # a short joint phase needs the lens to move faster than the paper's schedule
