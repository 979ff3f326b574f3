# @package _global_
# The paper's settings (GPU): 400k steps, 200k pretrain, 1024 rays, 48x48 patches, 64+64 samples.
train:
  steps: 400000
  pretrain_steps: 200000
  batch_rays: 1024
  patch_size: 48
  anchor_stride: 16
eval:
  curve_every: 10000
checkpoint:
  every_steps: 10000
