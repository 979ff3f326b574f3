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
  # the joint phase keeps the pretraining rate (profile cpu lowers it for MLP fields): a grid does not
  # lose quality at the switch, and the lower rate cost 1.2 dB on cards (docs/benchmarks.md)
  joint_lr: null
  joint_warmup_steps: 0
  # evaluate the average of the last ~50 steps' parameters (dofnerf.train.ema): about +0.1 dB from step 500 on
  ema_decay: 0.98
eval:
  # 24 curve points over the run (NeRF's cpu profile has 12 over 3000 steps): the time to reach a PSNR is
  # read to 50 steps (about 2 s) instead of 100
  curve_every: 50
checkpoint:
  every_steps: 300
