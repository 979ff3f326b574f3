# @package _global_
# Built-in benchmark protocol with shallow-DoF inputs (stand-in for Tables 2, 3 and 6): a generated
# scene (data/builtin.yaml: 128x96, 24 views, ground-truth lens), training on the alternating
# f4_bak (odd) / f4_obj (even) images, evaluation all-in-focus on the held-out f11 images
# (data/builtin.yaml's holdout, 8 as in the paper configs; profile=smoke sets 4), on the grid backbone:
# four times cheaper a step than the MLP NeRF, so that the five built-in tables fit 30 minutes on 2 CPU
# cores (docs/benchmarks.md, "make tables"); backbone=nerf runs the paper's backbone (twice the time).
# Profile bench (profile/bench.yaml, backbone_profile/grid_bench.yaml): about 70 s a cell on 2 CPU
# cores; profile=smoke: seconds.
defaults:
  - override /data: builtin
  - override /profile: bench
  - override /backbone: grid
  - _self_

data:
  train_mix: alternate
