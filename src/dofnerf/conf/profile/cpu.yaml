# @package _global_
# Trains in a few minutes on 2 CPU cores (the built-in default scene, 128x96).
train:
  steps: 3000
  pretrain_steps: 1500
  batch_rays: 512
  patch_size: 32
  anchor_stride: 8
  lr: 5.0e-3
  # the joint phase trains on one patch of one image per step: an MLP field (NeRF, DS-NeRF) at the
  # pretraining rate loses up to 5 dB within 50 steps of the switch and spends the phase regaining it.
  # From the switch the rate is a tenth of lr and ramps up over 200 steps (docs/method.md, "The joint
  # phase's field rate"; chosen on the tuning seeds proc-0 and proc-2). The grid backbone has its
  # own (backbone_profile/grid_cpu.yaml, grid_bench.yaml): a patch moves only the cells it sees.
  joint_lr: 5.0e-4
  joint_warmup_steps: 200
  lr_decay_steps: 3000
eval:
  curve_every: 250
checkpoint:
  every_steps: 500
lens:
  lr: 5.0e-2            # a short joint phase needs the lens to move faster than the paper's schedule
  # the lens search renders these patches of every training image: 6 cost half of 12 and decided the same
  # on the tuning seeds (docs/benchmarks.md, "Lens estimation")
  init_patches: 6
