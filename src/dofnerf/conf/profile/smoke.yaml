# @package _global_
# Seconds, for tests: both phases, a few steps each, on one torch thread (its batches are too small to
# gain from more, and a test suite runs one process per core).
threads: 1
train:
  steps: 12
  pretrain_steps: 6
  batch_rays: 64
  patch_size: 8
  anchor_stride: 8
  lr_decay_steps: 100
eval:
  curve_every: 6
  chunk_rays: 4096
checkpoint:
  every_steps: 4
data:
  holdout: 4  # the scene size of a built-in scene: data_profile/builtin_smoke.yaml
trainer:
  log_every_n_steps: 1
lens:
  # a smoke field (12 steps) cannot tell blur from noise: keep the plain best of the lens search, so
  # that smoke runs exercise the scatter (the in-focus path has its own tests)
  init_in_focus_tolerance: 0.0
  init_in_focus_max_radius_px: 0.0
