# @package _global_
# Table 6 on built-in scenes: lens ablation, 2 scenes (standing in for room, camera) x {NeRF, aperture only, focus only, both} = 8 cells.
#   dofnerf-train +sweep=bench/tab6            (profile=smoke for a seconds-long check)
# Cells land in ${output_root}/sweeps/bench/tab6/<run_name>; a rerun skips finished cells.
hydra:
  mode: MULTIRUN
  sweep:
    dir: ${output_root}/sweeps/bench/tab6
  sweeper:
    params:
      experiment: bench/dof
      data.scene: deep,highlights
      +cell: nerf,aperture_only,focus_only,both
# Read by dofnerf-report: which table this is, and the paper scene each built-in scene stands in for
# (the paper's numbers are shown beside it for orientation; the scenes differ, so no difference).
report:
  table: 6
  suite: bench
  paper_scenes: {deep: room, highlights: camera}

# cells shared with another table (equal config hash) are copied, not trained again
reuse_from: ${output_root}/sweeps/bench
