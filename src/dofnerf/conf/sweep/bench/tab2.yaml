# @package _global_
# Table 2 on built-in scenes: NeRF vs DoF-NeRF, 2 scenes (highlights, floor: standing in for the real-world camera, kendo) x 2 = 4 cells.
#   dofnerf-train +sweep=bench/tab2            (profile=smoke for a seconds-long check)
# Cells land in ${output_root}/sweeps/bench/tab2/<run_name>; a rerun skips finished cells.
hydra:
  mode: MULTIRUN
  sweep:
    dir: ${output_root}/sweeps/bench/tab2
  sweeper:
    params:
      experiment: bench/dof
      data.scene: highlights,floor
      method: nerf,dof
# Read by dofnerf-report: which table this is, and the paper scene each built-in scene stands in for
# (the paper's numbers are shown beside it for orientation; the scenes differ, so no difference).
report:
  table: 2
  suite: bench
  paper_scenes: {highlights: camera, floor: kendo}

# cells shared with another table (equal config hash) are copied, not trained again
reuse_from: ${output_root}/sweeps/bench
