# @package _global_
# Table 3: NeRF vs DoF-NeRF on the synthetic shallow-DoF dataset, 8 scenes x 2 models = 16 cells.
#   dofnerf-train +sweep=paper/tab3 data.root=/path/to/synth_dof
hydra:
  mode: MULTIRUN
  sweep:
    dir: ${output_root}/sweeps/paper/tab3
  sweeper:
    params:
      experiment: paper/synth_dof
      data.scene: fortress,leaves,room,trex,fern,flower,horns,orchids
      method: nerf,dof
# Read by dofnerf-report.
report:
  table: 3
  suite: paper
