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
  # a joint patch step trains the field at 3x the pretraining rate (profile cpu lowers it for MLP fields):
  # the decay has brought the pretraining rate to a third of lr by the switch, and this starts the joint
  # phase at about lr again. Chosen on the tuning seeds (docs/benchmarks.md, "The grid's joint-phase
  # rate"): mean gain over NeRF of the shallow scenes +0.65 dB at null (keep lr), +0.82 at 1.5e-2, and
  # 3e-2 was lower on the three scenes run; a lower rate than lr cost 1.2 dB on cards. Steps on random
  # rays of in-focus images keep lr.
  joint_lr: 1.5e-2
  joint_warmup_steps: 0
  # evaluate the average of the last ~50 steps' parameters (dofnerf.train.ema): about +0.1 dB from step 500 on
  ema_decay: 0.98
eval:
  # 24 curve points over the run (NeRF's cpu profile has 12 over 3000 steps): the time to reach a PSNR is
  # read to 50 steps (about 2 s) instead of 100
  curve_every: 50
checkpoint:
  every_steps: 300
