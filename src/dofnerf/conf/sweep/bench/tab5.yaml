# @package _global_
# Table 5 on built-in scenes: NeRF vs DoF-NeRF on all-in-focus inputs (train_mix f11), 2 scenes x 2 = 4 cells.
#   dofnerf-train +sweep=bench/tab5            (profile=smoke for a seconds-long check)
# Cells land in ${output_root}/sweeps/bench/tab5/<run_name>; a rerun skips finished cells.
hydra:
  mode: MULTIRUN
  sweep:
    dir: ${output_root}/sweeps/bench/tab5
  sweeper:
    params:
      experiment: bench/aif
      data.scene: cards,deep
      method: nerf,dof
# Read by dofnerf-report: which table this is, and the paper scene each built-in scene stands in for
# (the paper's numbers are shown beside it for orientation; the scenes differ, so no difference).
report:
  table: 5
  suite: bench
  paper_scenes: {cards: fortress, deep: room}

# cells shared with another table (equal config hash) are copied, not trained again
reuse_from: ${output_root}/sweeps/bench
