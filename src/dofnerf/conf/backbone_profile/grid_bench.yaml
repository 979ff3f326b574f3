# @package _global_
# The grid backbone at profile=bench: the bench schedule (profile/bench.yaml: 1500 steps, 576 rays in
# every step) with grid_cpu.yaml's joint phase and parameter averages: the joint patch steps train the
# field at 3x the pretraining rate (profile cpu lowers it for MLP fields only), and evaluation reads the
# average of the last ~50 steps' parameters. On the tuning seeds at this length the two together gave
# DoF-NeRF minus NeRF +1.34 / +0.14 dB on proc-0 / proc-1, against +1.31 / -0.10 with the pretraining
# rate kept and no averages (docs/benchmarks.md, "make tables").
train:
  joint_lr: 1.5e-2
  joint_warmup_steps: 0
  ema_decay: 0.98
