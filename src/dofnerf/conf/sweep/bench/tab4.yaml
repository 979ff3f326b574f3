# @package _global_
# Table 4 on built-in scenes: DS-NeRF vs DS-NeRF + DoF, 2 scenes x 2 = 4 cells (needs the dofnerf-dsnerf plugin;
# the depth loss on the grid backbone, experiment/bench/dof_dsnerf.yaml).
#   dofnerf-train +sweep=bench/tab4            (profile=smoke for a seconds-long check)
# Cells land in ${output_root}/sweeps/bench/tab4/<run_name>; a rerun skips finished cells.
hydra:
  mode: MULTIRUN
  sweep:
    dir: ${output_root}/sweeps/bench/tab4
  sweeper:
    params:
      experiment: bench/dof_dsnerf
      data.scene: cards,deep
      method: nerf,dof
# Read by dofnerf-report: which table this is, and the paper scene each built-in scene stands in for
# (the paper's numbers are shown beside it for orientation; the scenes differ, so no difference).
report:
  table: 4
  suite: bench
  paper_scenes: {cards: fortress, deep: room}

# cells shared with another table (equal config hash) are copied, not trained again
reuse_from: ${output_root}/sweeps/bench
