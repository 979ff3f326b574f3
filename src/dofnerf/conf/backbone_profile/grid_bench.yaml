# @package _global_
# The grid backbone at profile=bench: the bench schedule (profile/bench.yaml), with the joint phase at
# the pretraining rate as in grid_cpu.yaml (profile cpu lowers it for MLP fields only).
train:
  joint_lr: null
  joint_warmup_steps: 0
