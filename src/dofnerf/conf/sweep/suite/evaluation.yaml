# @package _global_
# The generalisation suite on the EVALUATION seeds 100-109 (reported, never tuned on): NeRF vs DoF-NeRF with the NeRF and the grid backbone on
# procedural scenes (data/scenes/procedural.py), profile=cpu, 10 scenes x 2 methods x 2 backbones.
#   dofnerf-suite seeds=evaluation                      (runs this sweep, then prints and writes the summary)
#   dofnerf-train +sweep=suite/evaluation               (the sweep alone; narrow it: backbone=grid data.scene=proc-100)
# Cells land in ${output_root}/sweeps/suite/evaluation/<run_name>; a rerun skips finished cells.
defaults:
  - override /data: builtin
  - override /profile: cpu
  - _self_

hydra:
  mode: MULTIRUN
  sweep:
    dir: ${output_root}/sweeps/suite/evaluation
  sweeper:
    params:
      data.scene: proc-100,proc-101,proc-102,proc-103,proc-104,proc-105,proc-106,proc-107,proc-108,proc-109
      backbone: nerf,grid
      method: nerf,dof

data:
  train_mix: alternate
eval:
  # every curve point is the mean over all test views, so the time to reach a PSNR (grid vs NeRF) is
  # read off curves comparable with the final scores (the callback takes the first curve_views views)
  curve_views: 10000

# Read by dofnerf-suite: which seed set this sweep holds.
report:
  suite: generalisation
  seeds: evaluation
