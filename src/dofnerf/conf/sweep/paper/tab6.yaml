# @package _global_
# Table 6: ablation of the learnable lens parameters on "room" (synthetic) and "camera" (real):
# 2 scenes x {NeRF, aperture only, focus only, both} = 8 cells. The row is the `cell` option group
# (method + lens row together: there is no "neither learnable" row). Each scene is its own experiment
# because the two scenes come from different datasets (set DOFNERF_SYNTH_DOF and DOFNERF_REAL_DOF).
#   dofnerf-train +sweep=paper/tab6
hydra:
  mode: MULTIRUN
  sweep:
    dir: ${output_root}/sweeps/paper/tab6
  sweeper:
    params:
      experiment: paper/ablation_room,paper/ablation_camera
      +cell: nerf,aperture_only,focus_only,both
# Read by dofnerf-report.
report:
  table: 6
  suite: paper
