# @package _global_
# Built-in benchmark protocol with shallow-DoF inputs (stand-in for Tables 2, 3 and 6): a generated
# scene (data/builtin.yaml: 128x96, 24 views, ground-truth lens), training on the alternating
# f4_bak (odd) / f4_obj (even) images, evaluation all-in-focus on the held-out f11 images
# (data/builtin.yaml's holdout, 8 as in the paper configs; profile=smoke sets 4). Profile bench (cpu at
# half length, profile/bench.yaml): about two minutes a cell on 2 CPU cores; profile=smoke: seconds.
defaults:
  - override /data: builtin
  - override /profile: bench
  - _self_

data:
  train_mix: alternate
