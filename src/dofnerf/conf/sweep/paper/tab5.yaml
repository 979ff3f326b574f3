# @package _global_
# Table 5: NeRF vs DoF-NeRF on all-in-focus inputs (train_mix f11, 400k + 400k steps), 8 scenes x 2 = 16.
#   dofnerf-train +sweep=paper/tab5 data.root=/path/to/nerf_llff_data
hydra:
  mode: MULTIRUN
  sweep:
    dir: ${output_root}/sweeps/paper/tab5
  sweeper:
    params:
      experiment: paper/synth_aif
      data.scene: fortress,leaves,room,trex,fern,flower,horns,orchids
      method: nerf,dof
# Read by dofnerf-report.
report:
  table: 5
  suite: paper
