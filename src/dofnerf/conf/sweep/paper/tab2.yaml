# @package _global_
# Table 2: NeRF vs DoF-NeRF on the real-world dataset, 7 scenes x 2 models = 14 cells.
#   dofnerf-train +sweep=paper/tab2 data.root=/path/to/real_dof
# Cells land in ${output_root}/sweeps/paper/tab2/<run_name>; a rerun skips finished cells.
hydra:
  mode: MULTIRUN
  sweep:
    dir: ${output_root}/sweeps/paper/tab2
  sweeper:
    params:
      experiment: paper/real_dof
      data.scene: amiya,camera,plant,turtle,kendo,desk,shelf
      method: nerf,dof
# Read by dofnerf-report.
report:
  table: 2
  suite: paper
