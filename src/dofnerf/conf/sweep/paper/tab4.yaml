# @package _global_
# Table 4: DS-NeRF vs DS-NeRF + DoF on the synthetic shallow-DoF dataset, 8 scenes x 2 = 16 cells.
# Needs the dofnerf-dsnerf plugin (pip install -e plugins/dofnerf-dsnerf).
#   dofnerf-train +sweep=paper/tab4 data.root=/path/to/synth_dof
hydra:
  mode: MULTIRUN
  sweep:
    dir: ${output_root}/sweeps/paper/tab4
  sweeper:
    params:
      experiment: paper/synth_dof_dsnerf
      data.scene: fortress,leaves,room,trex,fern,flower,horns,orchids
      method: nerf,dof
# Read by dofnerf-report.
report:
  table: 4
  suite: paper
