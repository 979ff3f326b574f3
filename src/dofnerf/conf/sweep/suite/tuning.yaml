# @package _global_
# The generalisation suite on the TUNING seeds 0-9 (defaults may be chosen by looking at these): NeRF vs DoF-NeRF with the NeRF and the grid backbone on
# procedural scenes (data/scenes/procedural.py), profile=cpu, 10 scenes x 2 methods x 2 backbones.
#   dofnerf-suite seeds=tuning                      (runs this sweep, then prints and writes the summary)
#   dofnerf-train +sweep=suite/tuning               (the sweep alone; narrow it: backbone=grid data.scene=proc-0)
# Cells land in ${output_root}/sweeps/suite/tuning/<run_name>; a rerun skips finished cells.
defaults:
  - override /data: builtin
  - override /profile: cpu
  - _self_

hydra:
  mode: MULTIRUN
  sweep:
    dir: ${output_root}/sweeps/suite/tuning
  sweeper:
    params:
      data.scene: proc-0,proc-1,proc-2,proc-3,proc-4,proc-5,proc-6,proc-7,proc-8,proc-9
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
  seeds: tuning
